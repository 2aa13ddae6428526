"""`shapeuq show cell KEY --arviz FILE.nc`: the cell's draws and sampler statistics as ArviZ
InferenceData, read back by ArviZ with the same numbers."""

import arviz as az
import numpy as np
import pytest
from harness_helpers import toy_suite

from shapeuq.cli import main
from shapeuq.metrics.convergence import rhat
from shapeuq.runners.cellview import inference_data
from shapeuq.runners.result import CellResult
from shapeuq.runners.store import Store
from shapeuq.runners.suite import Cell


def stored_cell(root, artifacts):
    cell = Cell(suite="t", experiment="e", method="sampler", method_label="sampler (a label)", params={},
                method_version="1", dataset="d", shape="s0", scenario="sc", scenario_label="sc", scenario_params={},
                repetition=0, seed=0, atlas="tiny", timeout_s=10, metrics=(), metric_options={}, modules=(),
                reference=False).with_key()
    with Store(root) as store:
        store.write(cell, CellResult(cell.key, "ok", metrics={"m": 1.0}, runtime_s=1.0, artifacts=artifacts))
        store.plan("t", [cell], [("m", "mm", "lower", "", "toy", 0)])
    return cell.key


def test_draws_and_sampler_statistics_round_trip_through_netcdf(tmp_path, capsys):
    rng = np.random.default_rng(0)
    draws = rng.normal(size=(4, 50, 3)).astype(np.float32)
    draws[1] += 2.0  # one chain elsewhere: R-hat must see it
    steps = rng.integers(1, 32, size=(4, 50)).astype(np.int32)
    arrays = {"latent_samples": draws, "zeta2_samples": rng.uniform(1, 3, size=(4, 50)), "num_steps": steps,
              "tree_depth": np.ceil(np.log2(steps + 1.0)).astype(np.int8), "divergent": steps == 31}
    key = stored_cell(tmp_path, arrays)
    out = tmp_path / "cell.nc"
    assert main(["show", "cell", key[:10], "--results", str(tmp_path), "--arviz", str(out)]) == 0
    idata = az.from_netcdf(out)
    np.testing.assert_array_equal(idata.posterior["z"].values, draws)
    np.testing.assert_array_equal(idata.posterior["zeta2"].values, arrays["zeta2_samples"])
    np.testing.assert_array_equal(idata.sample_stats["n_steps"].values, steps)
    np.testing.assert_array_equal(idata.sample_stats["diverging"].values, arrays["divergent"])
    assert idata.posterior.attrs["shapeuq_cell"] == key and idata.posterior.attrs["method_label"] == "sampler (a label)"
    # ArviZ reads it as its own: its R-hat on the file is the suite's convergence metric on the stored draws
    assert az.rhat(idata, var_names=["z"])["z"].values == pytest.approx(rhat(draws), rel=1e-9)
    assert az.summary(idata, var_names=["z"])["r_hat"].max() > 1.1


def test_a_cell_without_draws_is_refused_with_its_artifacts(tmp_path):
    key = stored_cell(tmp_path, {"per_point": np.zeros(5)})
    with Store(tmp_path, create=False) as store:
        row = store.rows()[0]
        with pytest.raises(ValueError, match=r"stored no posterior draws \(artifacts: per_point"):
            inference_data(row, store.load_array)
    assert main(["show", "cell", key[:10], "--results", str(tmp_path), "--arviz", str(tmp_path / "x.nc")]) == 2


def test_a_toy_run_cell_exports(discovered, tmp_path):
    results = tmp_path / "results"
    args = ["--plugin", "shapeuq_testplugin", "--results", str(results)]
    assert main(["run", str(toy_suite(tmp_path, ['method = "toy-mean"'])), "--quiet", "--jobs", "1", *args]) == 0
    with Store(results, create=False) as store:
        row = store.rows()[0]
        idata = inference_data(row, store.load_array)
        np.testing.assert_array_equal(idata.posterior["z"].values, store.load_array(row["artifacts"]["latent_samples"]))
    assert "sample_stats" not in idata.groups()  # the toy method records no sampler statistics
