import numpy as np

from shapeuq.publisher.bootstrap import bootstrap_mean


def test_bootstrap_interval_matches_normal_theory():
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, size=400)
    s = bootstrap_mean(x, n_boot=4000, seed=0)
    half = 1.96 * x.std(ddof=1) / np.sqrt(len(x))
    assert s.n == 400 and abs(s.mean - x.mean()) < 1e-12
    assert abs((s.hi - s.lo) / 2 - half) / half < 0.1
    assert s.lo < x.mean() < s.hi


def test_bootstrap_ignores_missing_and_is_deterministic():
    vals = [1.0, float("nan"), None, 2.0, 4.0]
    a, b = bootstrap_mean(vals, seed=3), bootstrap_mean(vals, seed=3)
    assert a == b and a.n == 3 and a.mean == 7.0 / 3
    assert bootstrap_mean([]).format() == "—"
    assert bootstrap_mean([float("nan")]).n == 0
