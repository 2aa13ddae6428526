"""CLI: --help everywhere, status/export/publish, and the README's method example end to end."""

import re
from pathlib import Path

import pandas as pd
import pytest
from harness_helpers import toy_suite

from shapeuq.cli import EXPORT_PROVENANCE, EXTERNAL_COMMANDS, main

README = Path(__file__).resolve().parents[2] / "README.md"


def readme_method_code() -> str:
    text = README.read_text()
    section = text.split("## Adding a method", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.parametrize("command", ["list", "run", "status", "export", "publish"])
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0 and "usage: shapeuq" in capsys.readouterr().out


def test_readme_method_runs_and_is_published(discovered, tmp_path, monkeypatch, capsys):
    code = readme_method_code()
    assert len(code.strip().splitlines()) <= 45
    (tmp_path / "readme_sphere_plugin.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    suite = toy_suite(tmp_path, ['method = "sphere-fit"', 'method = "sphere-fit"\nlabel = "sphere-fit-x2"\n'
                                 'params = { inflate = 2.0 }', 'method = "toy-truth"', 'method = "toy-raise"'])
    results, board = tmp_path / "results", tmp_path / "board"
    args = ["--plugin", "readme_sphere_plugin", "--plugin", "shapeuq_testplugin", "--results", str(results)]
    assert main(["run", str(suite), "--jobs", "2", "--quiet", *args]) == 3  # some cells failed
    assert main(["publish", "--results", str(results), "--out", str(board)]) == 0
    table = (board / "toy.md").read_text()
    assert "suite: toyrun" in table and "total runtime:" in table and "git revision:" in table and "cores:" in table and "versions:" in table
    head = table.split("\n## All columns")[0]  # the headline table (rank, method, cells ok, ..., notes)
    rows = {line.split("|")[2].strip(): [c.strip() for c in line.split("|")[1:-1]]
            for line in head.splitlines() if line.startswith("| ") and "---" not in line}
    assert rows["method"][:4] == ["rank", "method", "cells ok", "toy_abs [mm] ↓"]
    assert rows["sphere-fit"][2] == "2/2" and rows["sphere-fit"][3] != "—"
    assert rows["toy-truth (reference)"][:3] == ["ref", "toy-truth (reference)", "2/2"]
    assert rows["toy-raise"][2:-1] == ["0/2", "—", "—", "—"]
    assert "2x failed" in rows["toy-raise"][-1]  # the reason why its cells are missing
    # the predictive std of the inflated variant is twice the plain one, in the CSV too
    csv = pd.read_csv(board / "toy.csv").set_index("label")
    assert csv.loc["sphere-fit-x2", "toy_std"] == pytest.approx(2 * csv.loc["sphere-fit", "toy_std"])
    assert csv.loc["toy-truth", "reference"] == 1 and csv.loc["sphere-fit", "reference"] == 0

    capsys.readouterr()
    assert main(["status", "--results", str(results)]) == 0
    status = capsys.readouterr().out.splitlines()
    assert status[0].split() == ["suite", "experiment", "ok", "failed", "timeout", "skipped", "unscored", "missing"]
    assert status[1].split() == ["toyrun", "toy", "6", "2", "0", "0", "0"]

    for fmt in ("csv", "parquet"):
        out = tmp_path / f"cells.{fmt}"
        assert main(["export", "--results", str(results), "--format", fmt, "--out", str(out)]) == 0
        frame = pd.read_csv(out) if fmt == "csv" else pd.read_parquet(out)
        assert list(frame.columns) == ["key", "experiment", "method", "shape", "scenario", "repetition", "status",
                                       "runtime_s", *EXPORT_PROVENANCE, "param.inflate", "param.jitter", "param.sleep_s",
                                       "scenario.n", "scenario.sigma", "toy_abs", "toy_std", "error", "metric_errors"]
        assert len(frame) == 8 and set(frame["status"]) == {"ok", "failed"}
    # the leaderboard value is the mean over the method's ok cells
    mean = frame[(frame["method"] == "sphere-fit") & (frame["status"] == "ok")]["toy_abs"].mean()
    assert csv.loc["sphere-fit", "toy_abs"] == pytest.approx(mean, rel=1e-12)


def test_run_errors_are_one_clear_line(discovered, tmp_path, capsys):
    suite = toy_suite(tmp_path, ['method = "toy-mean"'])
    assert main(["run", str(suite), "--plugin", "shapeuq_testplugin", "--methods", "nope",
                 "--results", str(tmp_path)]) == 2
    assert "--methods nope: not in the selected cells" in capsys.readouterr().err
    assert main(["publish", "--results", str(tmp_path / "empty")]) == 2
    assert "no results store at" in capsys.readouterr().err


def test_list_suites_and_kinds(discovered, capsys):
    assert main(["list", "suites"]) == 0
    assert "smoke" in capsys.readouterr().out
    assert main(["list", "experiments", "--plugin", "shapeuq_testplugin"]) == 0
    assert "reconstruction" in capsys.readouterr().out


def test_external_commands_are_handed_their_arguments(tmp_path, monkeypatch, capsys):
    (tmp_path / "regtest_cmd.py").write_text("def main(argv):\n    print('got', argv)\n    return 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(EXTERNAL_COMMANDS, "regtest-cmd", ("regtest_cmd", "a test command"))
    monkeypatch.setitem(EXTERNAL_COMMANDS, "regtest-gone", ("regtest_cmd_missing", "not installed"))
    assert main(["regtest-cmd", "--profile", "tiny"]) == 3
    assert "got ['--profile', 'tiny']" in capsys.readouterr().out
    assert main(["regtest-gone"]) == 2
    assert "unavailable here: regtest_cmd_missing could not be imported" in capsys.readouterr().err


@pytest.mark.parametrize("jobs", ["0", "-1", "two"])
def test_jobs_must_be_a_positive_integer(jobs, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["run", "smoke", "--jobs", jobs])
    assert exit_.value.code == 2
    assert f"argument --jobs: must be an integer >= 1, got {jobs if jobs == 'two' else int(jobs)}" \
        in capsys.readouterr().err.replace("'", "")


def test_results_path_errors_name_the_path(discovered, tmp_path, capsys):
    suite = toy_suite(tmp_path, ['method = "toy-mean"'])
    file = tmp_path / "results.txt"
    file.write_text("x")
    for command in (["run", str(suite), "--plugin", "shapeuq_testplugin", "--quiet"], ["status"],
                    ["export", "--format", "csv"]):
        assert main([*command, "--results", str(file)]) == 2
        err = capsys.readouterr().err
        assert f"error: results path {file} is a file, not a directory" in err and "Traceback" not in err


def test_second_runner_on_one_results_dir_is_refused(discovered, tmp_path, capsys):
    import os

    from shapeuq.runners.store import Store

    suite = toy_suite(tmp_path, ['method = "toy-mean"'])
    with Store(tmp_path / "results") as holder, holder.lock():
        assert main(["run", str(suite), "--plugin", "shapeuq_testplugin", "--quiet",
                     "--results", str(tmp_path / "results")]) == 2
    assert f"is in use by another run (PID {os.getpid()} on " in capsys.readouterr().err


def test_version_bump_and_export_refusals(discovered, tmp_path, monkeypatch, capsys):
    from shapeuq.core.registry import METHODS

    suite = toy_suite(tmp_path, ['method = "toy-mean"'])
    results, out = tmp_path / "results", tmp_path / "cells.csv"
    args = ["--plugin", "shapeuq_testplugin", "--results", str(results)]
    assert main(["run", str(suite), "--quiet", *args]) == 0
    monkeypatch.setattr(METHODS.get("toy-mean"), "version", "2")
    assert main(["run", str(suite), "--quiet", *args]) == 0
    assert "0 already ok, computed 2" in capsys.readouterr().err
    assert main(["status", "--results", str(results)]) == 0
    assert capsys.readouterr().out.splitlines()[1].split() == ["toyrun", "toy", "2", "0", "0", "0", "0"]
    assert main(["export", "--format", "csv", "--out", str(out), "--results", str(results)]) == 0
    assert len(pd.read_csv(out)) == 2
    from shapeuq.publisher.publish import build_tables
    from shapeuq.runners.store import Store

    with Store(results, create=False) as store:  # the leaderboard sees the current 2 cells, not 4
        (row,) = build_tables(store, "toyrun")["toy"].rows
        assert (row.n_ok, row.n_cells) == (2, 2)
    before = out.read_text()
    assert main(["export", "--format", "csv", "--out", str(out), "--results", str(results), "--suite", "typo"]) == 2
    err = capsys.readouterr().err
    assert "--suite 'typo' has no results in" in err and "it holds toyrun" in err
    assert out.read_text() == before  # refused before anything was written
    # a store without cells: refused, the earlier export stays as it was
    Store(tmp_path / "empty").close()
    assert main(["export", "--format", "csv", "--out", str(out), "--results", str(tmp_path / "empty")]) == 2
    assert "no cells to export" in capsys.readouterr().err and out.read_text() == before


COST_PLUGIN = '''
from shapeuq.experiments.base import Experiment, register

register(Experiment("toycost", "toy cells scored by the built-in cost metric", metrics=("toy-error", "cost")))
'''


def test_export_has_unique_columns_parameters_keys_and_reasons(discovered, tmp_path, monkeypatch):
    """A run scored by the real `cost` metric exports each column once, in CSV and Parquet alike."""
    (tmp_path / "shapeuq_costplugin.py").write_text(COST_PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    suite = tmp_path / "costrun.toml"
    suite.write_text('name = "costrun"\nseed = 3\n[defaults]\ntimeout_s = 20\nrepetitions = 1\ndataset = "toy"\n'
                     'shapes = "test"\n[experiments.toycost]\n'
                     '[[experiments.toycost.methods]]\nmethod = "toy-mean"\nsweep = { jitter = [0.0, 1.0] }\n'
                     '[[experiments.toycost.methods]]\nmethod = "toy-raise"\n'
                     '[[experiments.toycost.methods]]\nmethod = "toy-normals"\n'
                     '[[experiments.toycost.scenarios]]\nscenario = "toy-points"\nparams = { n = 7 }\n')
    results = tmp_path / "results"
    plugins = ["--plugin", "shapeuq_testplugin", "--plugin", "shapeuq_costplugin"]
    assert main(["run", str(suite), "--jobs", "2", "--quiet", "--results", str(results), *plugins]) == 3  # some cells failed
    frames = {}
    for fmt in ("csv", "parquet"):
        out = tmp_path / f"cells.{fmt}"
        assert main(["export", "--results", str(results), "--format", fmt, "--out", str(out)]) == 0
        frames[fmt] = frame = pd.read_csv(out) if fmt == "csv" else pd.read_parquet(out)
        cols = list(frame.columns)
        assert len(cols) == len(set(cols)), cols  # pandas renames a repeated CSV column to runtime_s.1
        assert cols[:8] == ["key", "experiment", "method", "shape", "scenario", "repetition", "status", "runtime_s"]
        assert {"param.jitter", "param.sleep_s", "scenario.n", "scenario.sigma",
                "peak_rss_mb", "toy_abs", "error", "metric_errors"} <= set(cols)
        assert not any(c.startswith("runtime_s") for c in cols[8:])
        assert len(frame) == 8 and frame["key"].is_unique  # 4 methods x 2 test shapes
        ok = frame[frame["status"] == "ok"]
        assert len(ok) == 4 and ok["runtime_s"].notna().all() and (ok["peak_rss_mb"] > 0).all()
        assert sorted(ok["param.jitter"].unique()) == [0.0, 1.0] and (frame["scenario.n"] == 7).all()
        assert (frame["scenario.sigma"] == 0.5).all()
        failed = frame[frame["method"] == "toy-raise"]
        assert (failed["status"] == "failed").all() and failed["error"].str.contains("toy-raise always fails").all()
        skipped = frame[frame["method"] == "toy-normals"]
        assert (skipped["status"] == "skipped").all() and skipped["error"].str.contains("normal").all()
        assert ok["error"].isna().all()
    assert list(frames["csv"].columns) == list(frames["parquet"].columns)
    assert frames["csv"]["key"].tolist() == frames["parquet"]["key"].tolist()


def test_export_refuses_a_metric_named_like_an_export_column(discovered, tmp_path):
    from shapeuq.cli import export_frame
    from shapeuq.runners.result import CellResult
    from shapeuq.runners.store import Store
    from shapeuq.runners.suite import Cell

    cell = Cell(suite="t", experiment="toy", method="m", method_label="m", params={"jitter": 1.0}, method_version="1",
                dataset="d", shape="s0", scenario="sc", scenario_label="sc", scenario_params={"n": 3},
                repetition=0, seed=0, atlas="tiny", timeout_s=10, metrics=(), metric_options={}, modules=(),
                reference=False).with_key()
    with Store(tmp_path) as store:
        store.write(cell, CellResult(cell.key, "ok", metrics={"runtime_s": 2.0, "status": 1.0}, runtime_s=2.0))
        store.plan("t", [cell], [("runtime_s", "s", "lower", "", "cost", 0)])
    with pytest.raises(ValueError, match="metric column.s. status have the name of an export column"):
        export_frame(str(tmp_path))
    with Store(tmp_path) as store:  # a metric that only repeats the harness's runtime_s is left out
        store.write(cell, CellResult(cell.key, "ok", metrics={"runtime_s": 2.0, "m": 1.0}, runtime_s=2.0))
    frame = export_frame(str(tmp_path))
    assert list(frame.columns) == ["key", "experiment", "method", "shape", "scenario", "repetition", "status",
                                   "runtime_s", *EXPORT_PROVENANCE, "param.jitter", "scenario.n", "m", "error",
                                   "metric_errors"]
    with Store(tmp_path) as store:  # one that differs from it is refused
        store.write(cell, CellResult(cell.key, "ok", metrics={"runtime_s": 3.0}, runtime_s=2.0))
    with pytest.raises(ValueError, match="runtime_s have the name of an export column"):
        export_frame(str(tmp_path))


def test_version_and_first_line_of_list_and_show(tmp_path, capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"shapeuq {version('shapeuq')}"
    assert main(["list", "suites"]) == 0
    assert capsys.readouterr().err.splitlines()[0] == "loading suites..."
    assert main(["show", "shape", "test-0", "--dataset", "no-such-set", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "loading the no-such-set dataset and the renderer..." and "no-such-set" in err[-1]


def _two_scenario_suite(tmp_path, methods):
    """The toy suite with two scenario conditions (n = 6 and n = 12 points)."""
    suite = toy_suite(tmp_path, methods, reps=1)
    text = suite.read_text().replace('[[experiments.toy.scenarios]]\nscenario = "toy-points"\n',
                                     '[[experiments.toy.scenarios]]\nscenario = "toy-points"\nsweep = { n = [6, 12] }\n')
    suite.write_text(text)
    return suite


def test_status_failed_and_show_cell(discovered, tmp_path, capsys):
    suite = toy_suite(tmp_path, ['method = "toy-mean"', 'method = "toy-raise"', 'method = "toy-normals"'])
    results = tmp_path / "results"
    args = ["--plugin", "shapeuq_testplugin", "--results", str(results)]
    assert main(["run", str(suite), "--quiet", "--jobs", "2", *args]) == 3  # some cells failed
    capsys.readouterr()
    assert main(["status", "--failed", *args]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert lines[0].split()[:3] == ["key", "status", "experiment"] and len(lines) == 5  # 2 failed, 2 skipped
    assert [ln.split()[1] for ln in lines[1:]] == ["failed", "failed", "skipped", "skipped"]
    assert all("RuntimeError: toy-raise always fails" in ln for ln in lines[1:3])
    assert "needs" in lines[3] and "4 cell(s) not ok" in err
    key = lines[1].split()[0]
    assert main(["show", "cell", key, *args]) == 0
    out, err = capsys.readouterr()
    assert err.splitlines()[0].startswith(f"loading cell {key} from ")
    assert "status: failed" in out and "traceback:" in out and "Traceback (most recent call last)" in out
    assert "method toy-raise (toy-raise)" in out and 'method parameters: {"jitter": 0.1, "sleep_s": 0.0}' in out
    assert "RuntimeError: toy-raise always fails" in out
    # an ok cell: metrics with units, diagnostics, artifacts; and its picture from a refit
    from shapeuq.runners.store import Store

    with Store(results, create=False) as store:
        ok = next(r for r in store.rows() if r["status"] == "ok")
    png = tmp_path / "cell.png"
    assert main(["show", "cell", ok["key"][:10], "--out", str(png), *args]) == 0
    out, err = capsys.readouterr()
    assert f"cell {ok['key']}" in out and "toy_abs" in out and " mm" in out and "radius" in out
    assert "latent_samples" in out and "refitting cell" in err and f"wrote {png}" in err
    from PIL import Image

    assert Image.open(png).size[0] > 500
    # refusals that name the fix
    assert main(["show", "cell", key, "--out", str(tmp_path / "no.png"), *args]) == 2
    assert "is failed (RuntimeError: toy-raise always fails); it has no reconstruction" in capsys.readouterr().err
    assert not (tmp_path / "no.png").exists()
    assert main(["show", "cell", "abc", *args]) == 2
    assert "too short; give at least 6 characters" in capsys.readouterr().err
    assert main(["show", "cell", "ffffffffffff", *args]) == 2
    assert "no cell with key 'ffffffffffff'" in capsys.readouterr().err
    assert main(["show", "shape", "s0", "--dataset", "toy", *args]) == 2
    assert "show shape: give --out FILE.png" in capsys.readouterr().err
    assert main(["status", "--failed", "--suite", "nope", *args]) == 2
    assert "--suite 'nope' has no results" in capsys.readouterr().err


def test_show_cell_refit_reproduces_the_stored_numbers(discovered, tmp_path):
    """The picture's refit is the cell's fit: same seed, same radius as the stored diagnostic."""
    from shapeuq.runners.cellview import cell_from_row, rebuild
    from shapeuq.runners.store import Store

    suite = toy_suite(tmp_path, ['method = "toy-mean"\nparams = { jitter = 2.0 }'])
    results = tmp_path / "results"
    assert main(["run", str(suite), "--quiet", "--plugin", "shapeuq_testplugin", "--results", str(results)]) == 0
    with Store(results, create=False) as store:
        rows = store.rows()
    for row in rows:
        _, _, rec, info = rebuild(cell_from_row(row))
        assert info["key"] == row["key"]
        assert rec.diagnostics["radius"] == pytest.approx(row["diagnostics"]["radius"], rel=1e-12)
    _, _, other, info = rebuild(cell_from_row(rows[0]), "s1")  # another heart: another key and fit
    assert info["key"] != rows[0]["key"] and other.diagnostics["radius"] != rows[0]["diagnostics"]["radius"]
    broken = {**rows[0], "definition": {**rows[0]["definition"], "seed": 99}}
    with pytest.raises(ValueError, match="stored definition gives key"):
        cell_from_row(broken)


def test_progress_in_a_log_file_names_running_and_failed_cells(discovered, tmp_path, capsys):
    suite = toy_suite(tmp_path, ['method = "toy-mean"\nparams = { sleep_s = 0.3 }', 'method = "toy-raise"'], reps=2)
    assert main(["run", str(suite), "--jobs", "2", "--plugin", "shapeuq_testplugin",
                 "--results", str(tmp_path / "results")]) == 3  # some cells failed
    err = capsys.readouterr().err.splitlines()  # captured stderr is not a terminal: plain lines
    assert err[0] == f"loading suite {suite} and its methods..."
    assert err[1].startswith("machine rate: ") and err[1].endswith(" GFLOP/s (float32 matmul, one thread)")
    assert err[2] == "8 cells to run on 2 worker(s)"
    progress = [ln for ln in err if ln.startswith("cells ")]
    assert [ln.split()[1] for ln in progress] == [f"{i}/8" for i in range(1, 9)]  # every cell for a small run
    assert progress[-1].startswith("cells 8/8 (100%) ok=4 failed=4 timeout=0 skipped=0 unscored=0 remaining=0")
    assert any("running: toy/" in ln for ln in progress[:-1])
    failed = [ln for ln in err if ln.startswith("  failed: ")]
    assert len(failed) == 4 and all("toy/toy-raise/s" in ln and "toy-raise always fails" in ln for ln in failed)
    assert "\r" not in "".join(err)  # no bar redraws in a log


def test_progress_lines_every_few_cells():
    import io

    from shapeuq.runners.execute import Progress

    class Fake:
        key, experiment, method_label, scenario_label, repetition = "k", "e", "m", "sc", 0

        def __init__(self, i):
            self.key, self.shape = f"k{i}", f"s{i}"

    stream = io.StringIO()
    prog = Progress(100, False, already=5, jobs=2, stream=stream)
    assert stream.getvalue() == "100 cells to run (5 already done) on 2 worker(s)\n"  # at once
    for i in range(100):
        prog.start(Fake(i))
        prog.update("ok", Fake(i))
    lines = stream.getvalue().splitlines()
    assert len(lines) == 1 + 20 and lines[1].startswith("cells 5/100 (5%)") and lines[-1].startswith("cells 100/100")
    quiet = io.StringIO()
    Progress(3, True, already=0, stream=quiet).update("failed", Fake(1), "boom")
    assert quiet.getvalue() == ""

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    bar = Progress(3, False, already=0, stream=term)
    bar.start(Fake(0))
    bar.start(Fake(1))
    assert "running 2: e/m/s0/sc, e/m/s1/sc" in term.getvalue()  # drawn at once, before any cell finished
    bar.update("failed", Fake(1), "Traceback ...\nRuntimeError: boom")
    bar.close()
    assert "\r" in term.getvalue() and "  failed: e/m/s1/sc (RuntimeError: boom)\n" in term.getvalue()


def test_publish_ranks_per_condition_and_rewrites_the_readme_block(discovered, tmp_path, capsys, browser_page):
    from shapeuq.publisher.findings import FINDINGS_BEGIN, FINDINGS_END

    suite = _two_scenario_suite(tmp_path, ['method = "toy-mean"', 'method = "toy-mean"\nlabel = "toy-mean-b"\n'
                                           'params = { jitter = 3.0 }', 'method = "toy-truth"'])
    results = tmp_path / "results"
    args = ["--plugin", "shapeuq_testplugin", "--results", str(results)]
    assert main(["run", str(suite), "--quiet", "--jobs", "2", *args]) == 0
    readme = tmp_path / "README.md"
    readme.write_text(f"# project\n{FINDINGS_BEGIN}\nold\n{FINDINGS_END}\nrest\n")
    board = tmp_path / "leaderboard"
    capsys.readouterr()
    assert main(["publish", "--out", str(board), *args]) == 0  # the README beside the folder has the markers
    err = capsys.readouterr().err
    assert err.splitlines()[0].startswith("loading the results store") and f"wrote {readme}" in err
    text = readme.read_text()
    assert "old" not in text and text.endswith(f"{FINDINGS_END}\nrest\n")
    assert "[leaderboard/README.md](leaderboard/README.md); suite toyrun, 12 cells" in text
    csv = pd.read_csv(board / "toy.csv")
    assert set(csv["scenario"]) == {"toy-points[n=6]", "toy-points[n=12]"}
    for _, rows in csv.groupby("scenario"):  # ranked within each condition, the reference unranked; with
        # this few hearts no paired test separates the two rows, so they share rank 1
        assert sorted(rows["rank"].dropna().astype(int)) == [1, 1]
        assert rows[rows["label"] == "toy-truth"]["rank"].isna().all()
    assert "among the non-reference rows of the same scenario" in (board / "toy.md").read_text()
    # --no-readme leaves it alone
    readme.write_text(f"{FINDINGS_BEGIN}\nkeep\n{FINDINGS_END}\n")
    assert main(["publish", "--out", str(board), "--no-readme", "--no-figures", *args]) == 0
    assert "keep" in readme.read_text()
    # the published page: a filter box and per-heart rows for every table, the comparison for the toy table
    page = browser_page
    page.goto((board / "index.html").as_uri())
    assert page.eval_on_selector_all("input.filter", "b => b.length") == page.eval_on_selector_all(
        "table.sortable", "t => t.length") == 1
    page.click("#table-0 tbody tr[data-i='0'] button.expand")
    hearts = page.eval_on_selector_all("#table-0 tr.detail table.hearts tbody tr", "rs => rs.map(r => r.cells[0].textContent)")
    assert hearts == ["s0", "s1"]
    page.click("#table-0-compare summary")
    page.click("#table-0-compare button")
    assert "2 paired hearts" in page.inner_text("#table-0-compare .compare-summary")


def test_leaderboard_surface_maps_refit_one_row_per_method(discovered, tmp_path, monkeypatch):
    from PIL import Image

    from shapeuq.experiments.base import Presentation
    from shapeuq.publisher import surface_maps
    from shapeuq.runners.store import Store

    suite = toy_suite(tmp_path, ['method = "toy-mean"', 'method = "toy-mean"\nlabel = "toy-mean-b"\n'
                                 'params = { jitter = 3.0 }', 'method = "toy-raise"', 'method = "toy-truth"'])
    results = tmp_path / "results"
    assert main(["run", str(suite), "--quiet", "--jobs", "2", "--plugin", "shapeuq_testplugin",
                 "--results", str(results)]) == 3  # some cells failed
    with Store(results, create=False) as store:
        rows = store.rows()
    monkeypatch.setattr(surface_maps, "presentation", lambda exp: Presentation(surface_maps="") if exp == "toy" else None)
    logged = []
    made = surface_maps.leaderboard_surface_maps(rows, tmp_path / "figs", log=logged.append)
    # one method label per method (the plain one), failed and reference rows left out; the toy set has no
    # pathological split, so one heart (the first ok cell's)
    assert logged == ["surface map: refitting toy/toy-mean on s0..."]
    (path,) = made["toy"]
    w, h = Image.open(path).size
    assert path.name == "toy_surface_maps.png" and w > 0.8 * h  # std and |error| side by side, a row per side
    assert surface_maps.pathological_heart("toy") is None and surface_maps.pathological_heart("synthetic") == "dcm-0"


def test_a_cell_that_reads_input_files_is_rebuilt_with_their_digests(tmp_path):
    """A misfit cell's key holds its misfit file's digest (`Cell.inputs`); rebuilding it from its row keeps it."""
    from shapeuq.runners.cellview import cell_from_row
    from shapeuq.runners.result import CellResult
    from shapeuq.runners.store import Store
    from shapeuq.runners.suite import Cell

    cell = Cell(suite="t", experiment="toy", method="m", method_label="m", params={}, method_version="1",
                dataset="d", shape="s0", scenario="sc", scenario_label="sc", scenario_params={}, repetition=0,
                seed=0, atlas="tiny", timeout_s=10, metrics=(), metric_options={}, modules=(),
                inputs={"misfit": "0123abcd"}).with_key()
    with Store(tmp_path) as store:
        store.write(cell, CellResult(cell.key, "ok", runtime_s=1.0))
        store.plan("t", [cell], [])
        (row,) = store.rows(suite="t")
    rebuilt = cell_from_row(row)
    assert rebuilt.key == cell.key and rebuilt.inputs == {"misfit": "0123abcd"}
