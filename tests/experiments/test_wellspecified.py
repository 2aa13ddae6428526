"""The well-specified control with the tiny atlas: its observations follow the model, and the
samplers' coverage pooled over 12 replicates is calibrated (ECE <= 0.03) while one replicate's
ECE sits at its Monte Carlo floor."""

import numpy as np
import pytest

from shapeuq.metrics.calibration import LEVELS, ece, level_column
from shapeuq.metrics.control import SBC_DIRECTIONS, expected_coverage_test, sbc_uniformity
from shapeuq.runners.store import Store

DRAWS = [f"draw-{i}" for i in range(12)]
SUITE = f'''name = "control-tiny"
description = "the well-specified control with the tiny atlas"
seed = 0
atlas = "tiny"

[defaults]
timeout_s = 600
repetitions = 1
dataset = "atlas-tiny"
shapes = {DRAWS!r}

[experiments.wellspecified]

[[experiments.wellspecified.methods]]
method = "laplace"
params = {{ n_maps = 4, map_steps = 150, samples = 300, n_predictive = 100, prior = "data", likelihood = "sum" }}

[[experiments.wellspecified.methods]]
method = "nuts-numpyro"
params = {{ chains = 2, warmup = 150, samples = 150, n_predictive = 100, max_tree_depth = 6, prior = "data", likelihood = "sum" }}

[[experiments.wellspecified.scenarios]]
scenario = "implicit_points"
params = {{ n = 100, sigma = 1.0 }}
'''


@pytest.fixture(scope="module")
def control_rows(tmp_path_factory):
    from shapeuq.cli import main

    root = tmp_path_factory.mktemp("control")
    (root / "control.toml").write_text(SUITE)
    assert main(["run", str(root / "control.toml"), "--jobs", "2", "--quiet", "--results", str(root / "results")]) == 0
    with Store(root / "results") as store:
        return store.rows(suite="control-tiny")


def test_observations_follow_the_model():
    from shapeuq.core.registry import DATASETS, SCENARIOS
    from shapeuq.runners.discovery import discover

    discover()
    shape = DATASETS.get("atlas-tiny").load("draw-1")
    obs = SCENARIOS.get("implicit_points")(shape, np.random.default_rng(0), n=4000, sigma=1.0)
    atlas_values = shape.atlas.sdf_mm_numpy(obs.points, shape.params["latent"])[np.arange(len(obs)), obs.surface]
    noise = obs.sdf - atlas_values
    assert abs(noise.mean()) < 0.05 and noise.std() == pytest.approx(1.0, abs=0.04)
    assert np.abs(atlas_values).max() < 0.5  # the points lie on the atlas's own surfaces


@pytest.mark.parametrize("method", ["laplace", "nuts-numpyro"])
def test_pooled_coverage_is_calibrated(control_rows, method):
    rows = [r for r in control_rows if r["method"] == method]
    assert len(rows) == len(DRAWS) and all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    ac = np.array([[r["metrics"][level_column(q)] for q in LEVELS] for r in rows])
    assert ece(ac.mean(axis=0)) <= 0.03
    single = np.mean([r["metrics"]["ece"] for r in rows])
    floor = np.mean([r["metrics"]["ece_floor"] for r in rows])
    assert single < 2.0 * floor  # one replicate's ECE is at its floor, not above it
    ranks = np.array([r["metrics"][f"sbc_rank_pc{j + 1}"] for r in rows for j in range(SBC_DIRECTIONS)
                      if f"sbc_rank_pc{j + 1}" in r["metrics"]])
    assert len(ranks) == 7 * len(rows)  # the tiny atlas's 8 training latents span 7 directions
    assert sbc_uniformity(ranks)[1] > 0.01
    assert expected_coverage_test([r["metrics"]["coverage_excess"] for r in rows])[1] > 0.01


def test_atlas_draws_are_cached_and_reload_equal(tmp_path, monkeypatch):
    from shapeuq.methods.deepsdf.draws import AtlasDraws

    monkeypatch.setenv("SHAPEUQ_CACHE", str(tmp_path))
    built = AtlasDraws("tiny").load("draw-2")
    files = list(tmp_path.rglob("draw-2.npz"))
    assert len(files) == 1
    again = AtlasDraws("tiny").load("draw-2")  # a fresh dataset object: from the file
    assert np.array_equal(built.params["latent"], again.params["latent"])
    assert all(np.array_equal(x, y) for x, y in zip(built.faces, again.faces))
    pts = built.vertices[0][:20]
    assert np.array_equal(built.sdf(pts, 0), again.sdf(pts, 0))
    files[0].write_bytes(b"broken")
    assert np.array_equal(AtlasDraws("tiny").load("draw-2").params["latent"], built.params["latent"])


def test_the_control_adds_to_the_samplers_table_without_dropping_what_other_extras_wrote(monkeypatch):
    from shapeuq.experiments import wellspecified as ws
    from shapeuq.publisher.publish import Table

    monkeypatch.setattr(ws, "control_summary", lambda rows: ["a control row"])
    monkeypatch.setattr(ws, "control_lines", lambda summary: ["| pooled |"])
    monkeypatch.setattr(ws, "beside_hearts", lambda rows, summary: ["| beside |"])
    tables = {"wellspecified": Table("wellspecified", []), "samplers": Table("samplers", [])}
    tables["samplers"].extra.append("### samplers: clinical volumes")
    ws.add_to_tables([], tables, None)
    assert tables["samplers"].extra[0] == "### samplers: clinical volumes" and "| beside |" in tables["samplers"].extra
    assert "| pooled |" in tables["wellspecified"].extra
