"""A fitted cell that no metric could score is `unscored` (with each metric's reason), one empty
surface leaves the others scored and counted, and settled cells are not rerun on resume."""

import sqlite3

import pytest

from shapeuq.core.status import Status, settled
from shapeuq.runners.execute import run_plan
from shapeuq.runners.store import Store
from shapeuq.runners.suite import load_suite


@pytest.fixture(scope="module")
def meshplugin():
    from shapeuq.runners.discovery import discover

    return discover(("shapeuq_testplugin", "shapeuq_meshplugin"))


def geometry_suite(tmp_path, methods):
    entries = "\n".join(f'[[experiments.toy-geometry.methods]]\nmethod = "{m}"\n' for m in methods)
    path = tmp_path / "geo.toml"
    path.write_text(f'name = "geo"\nseed = 1\n[defaults]\ntimeout_s = 60\nrepetitions = 1\ndataset = "toy"\n'
                    f'shapes = ["s0"]\n\n[experiments.toy-geometry]\n{entries}\n'
                    '[[experiments.toy-geometry.scenarios]]\nscenario = "toy-points"\n')
    return path


def run(root, path):
    suite = load_suite(str(path))
    with Store(root) as store:
        computed = run_plan(suite.cells, store, suite=suite.name, jobs=1, quiet=True)
        return {k: v for k, v in computed.items() if v}, {r["method"]: r for r in store.rows(suite=suite.name)}


def test_unscored_and_partly_meshed_cells(meshplugin, tmp_path):
    computed, rows = run(tmp_path / "r", geometry_suite(tmp_path, ["toy-unmeshed", "toy-lv-endo-unmeshed"]))
    assert computed == {Status.UNSCORED: 1, Status.OK: 1}
    bad = rows["toy-unmeshed"]
    assert bad["status"] == Status.UNSCORED and bad["metrics"] == {}
    assert bad["error"].startswith("no metric scored the reconstruction: geometry: ")
    assert "lv_endo mesh (OctaRecon) is empty" in bad["error"] and "lv_epi mesh (OctaRecon) is empty" in bad["error"]
    assert "latent" not in bad["error"]  # the cause is the reconstruction's, not an atlas's
    half = rows["toy-lv-endo-unmeshed"]["metrics"]
    assert half["surfaces_unmeshed"] == 1.0
    assert "cd_lv_endo_mm" not in half and half["cd_mm"] == pytest.approx(half["cd_lv_epi_mm"])
    assert half["cd_lv_epi_mm"] == pytest.approx(0.0, abs=1e-6)  # the true octahedron


def test_resume_keeps_settled_cells_and_retries_unavailable_ones(meshplugin, tmp_path):
    path = geometry_suite(tmp_path, ["toy-unmeshed", "toy-refuses", "toy-missing-dep", "toy-normals"])
    first, rows = run(tmp_path / "r", path)
    assert first == {Status.UNSCORED: 1, Status.SKIPPED: 3}
    assert rows["toy-refuses"]["diagnostics"]["refusal"] == "observation"
    assert "refusal" not in rows["toy-missing-dep"]["diagnostics"]
    again, _ = run(tmp_path / "r", path)
    # the unscored cell and the two refusals of the observation are settled; a missing package may be installed
    assert again == {Status.SKIPPED: 1}


def test_settled_statuses():
    assert settled("ok") and settled(Status.UNSCORED)
    assert settled("skipped", {"refusal": "observation"}) and not settled("skipped", {})
    assert not settled("failed") and not settled("timeout")


def test_a_store_of_the_four_status_schema_is_migrated(meshplugin, tmp_path):
    root = tmp_path / "r"
    root.mkdir()
    with Store(root):
        pass
    with sqlite3.connect(root / "results.sqlite") as db:  # the CHECK an older version created
        (sql,) = db.execute("SELECT sql FROM sqlite_master WHERE name = 'cells'").fetchone()
        db.execute("DROP TABLE cells")
        db.execute(sql.replace(", 'unscored'", ""))
    computed, rows = run(root, geometry_suite(tmp_path, ["toy-unmeshed"]))
    assert computed == {Status.UNSCORED: 1} and rows["toy-unmeshed"]["status"] == Status.UNSCORED


def test_the_leaderboard_counts_an_unscored_cell_with_its_reason(meshplugin, tmp_path):
    from shapeuq.publisher.publish import build_tables

    run(tmp_path / "r", geometry_suite(tmp_path, ["toy-unmeshed", "toy-lv-endo-unmeshed"]))
    with Store(tmp_path / "r", create=False) as store:
        rows = {r.method: r for r in build_tables(store, "geo")["toy-geometry"].rows}
    assert (rows["toy-unmeshed"].n_ok, rows["toy-unmeshed"].n_cells) == (0, 1)
    assert rows["toy-unmeshed"].reasons[0].startswith("1x unscored: no metric scored the reconstruction")
    assert rows["toy-lv-endo-unmeshed"].mean("surfaces_unmeshed") == 1.0
