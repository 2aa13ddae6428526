"""The machine rate of a run: the FLOP count of the measurement, and a run's provenance carrying it."""

from __future__ import annotations

import numpy as np
import pytest
from harness_helpers import toy_suite

from shapeuq.cli import main
from shapeuq.publisher.publish import provenance, provenance_lines
from shapeuq.runners import machine_rate
from shapeuq.runners.store import Store


def naive_matmul_flops(n: int) -> tuple[np.ndarray, int]:
    """A product computed entry by entry as c_ij += a_ik * b_kj, counting each multiply and add."""
    rng = np.random.default_rng(1)
    a, b = rng.standard_normal((n, n)), rng.standard_normal((n, n))
    c, ops = np.zeros((n, n)), 0
    for i in range(n):
        for j in range(n):
            for k in range(n):
                c[i, j] += a[i, k] * b[k, j]
                ops += 2
    assert np.allclose(c, a @ b)
    return c, ops


@pytest.mark.parametrize("n", [1, 3, 7])
def test_the_flop_count_is_two_n_cubed(n):
    assert machine_rate.matmul_flops(n) == naive_matmul_flops(n)[1] == 2 * n**3


def test_the_rate_is_the_counted_flops_over_the_timed_seconds():
    out = machine_rate.time_matmul(n=64, seconds=0.02)
    assert out["products"] >= 2 and out["flops"] == out["products"] * 2 * 64**3
    assert out["gflops"] == pytest.approx(out["flops"] / out["seconds"] / 1e9) and out["gflops"] > 0


def test_the_duration_is_bounded_and_checked(monkeypatch):
    monkeypatch.setenv(machine_rate.RATE_SECONDS_ENV, "0")
    assert machine_rate.measure() is None
    monkeypatch.setenv(machine_rate.RATE_SECONDS_ENV, "10")
    with pytest.raises(ValueError, match="SHAPEUQ_RATE_SECONDS='10' is outside 0..3 s"):
        machine_rate.rate_seconds()
    monkeypatch.delenv(machine_rate.RATE_SECONDS_ENV)
    assert 0 < machine_rate.rate_seconds() <= 3


def test_a_run_records_a_positive_rate_in_its_provenance(discovered, tmp_path, monkeypatch):
    monkeypatch.setenv(machine_rate.RATE_SECONDS_ENV, "0.05")
    suite = toy_suite(tmp_path, ['method = "toy-mean"'])
    results = tmp_path / "results"
    assert main(["run", str(suite), "--plugin", "shapeuq_testplugin", "--jobs", "1", "--quiet",
                 "--results", str(results)]) == 0
    with Store(results, create=False) as store:
        (run,) = store.runs("toyrun")
        prov = provenance(store, "toyrun")
    assert run["gflops"] > 0 and prov["gflops"] == [round(run["gflops"], 1)]
    assert any("machine rate" in line and "GFLOP/s" in line for line in provenance_lines(prov))
