"""The control's SBC histograms: the 99 % band of a uniform rank histogram is the binomial's
(checked against scipy.stats.binom), and each method gets one panel per prior direction."""

import numpy as np
import pytest
from scipy.stats import binom

from shapeuq.experiments.wellspecified import (EXPERIMENT, binomial_quantile, control_summary, sbc_histograms,
                                               uniform_band)
from shapeuq.metrics.calibration import LEVELS, level_column
from shapeuq.metrics.control import SBC_DIRECTIONS, SBC_DRAWS


@pytest.mark.parametrize("n", [1, 6, 24, 48, 200])
@pytest.mark.parametrize("p", [0.01, 0.1, 0.1 + 1e-9, 0.37, 0.5, 0.9])
def test_binomial_quantile_matches_scipy(n, p):
    for q in (0.0005, 0.005, 0.025, 0.5, 0.975, 0.995, 0.9995):
        assert binomial_quantile(n, p, q) == int(binom.ppf(q, n, p)), (n, p, q)


def test_band_is_scipys_interval_per_bin_with_unequal_bins():
    edges = np.array([0, 10, 20, 35, 100])  # widths 10, 10, 15, 65 of 100 rank values
    lo, hi = uniform_band(48, edges, 100, level=0.99)
    ref = [binom.interval(0.99, 48, w / 100) for w in np.diff(edges)]
    assert lo.tolist() == [int(a) for a, _ in ref] and hi.tolist() == [int(b) for _, b in ref]
    # a band holds at least 99 % of uniform histograms' counts per bin (simulated, seeded)
    counts = np.random.default_rng(0).multinomial(48, np.diff(edges) / 100, size=20000)
    inside = ((counts >= lo) & (counts <= hi)).mean(axis=0)
    assert np.all(inside >= 0.985)


def test_quantile_refuses_bad_arguments():
    with pytest.raises(ValueError, match="p and q in"):
        binomial_quantile(5, 1.5, 0.5)
    assert binomial_quantile(7, 0.0, 0.9) == 0 and binomial_quantile(7, 1.0, 0.1) == 7


def _row(method, shape, ranks):
    m = {level_column(q): q for q in LEVELS}
    m.update(ece=0.05, ece_floor=0.04, **{f"sbc_rank_pc{j + 1}": r for j, r in enumerate(ranks)})
    return {"experiment": EXPERIMENT, "method": method, "method_label": method, "status": "ok", "error": None,
            "reference": False, "metrics": m, "scenario": "implicit_points", "scenario_label": "implicit_points",
            "scenario_params": {}, "diagnostics": {}, "shape": shape}


def test_ranks_pool_over_replicates_per_direction_and_each_method_gets_a_figure(tmp_path):
    rng = np.random.default_rng(1)
    ranks = rng.integers(0, SBC_DRAWS + 1, size=(6, SBC_DIRECTIONS))
    rows = [_row("nuts-numpyro", f"draw-{i}", ranks[i]) for i in range(6)]
    rows += [_row("laplace (noise model)", f"draw-{i}", ranks[i][:3]) for i in range(4)]
    nuts, laplace = control_summary(rows)
    assert sorted(nuts.direction_ranks) == list(range(1, SBC_DIRECTIONS + 1))
    assert all(nuts.direction_ranks[j + 1].tolist() == ranks[:, j].tolist() for j in range(SBC_DIRECTIONS))
    assert sorted(laplace.direction_ranks) == [1, 2, 3] and len(laplace.direction_ranks[1]) == 4
    made = sbc_histograms([nuts, laplace], tmp_path)
    assert [p.name for p in made] == [f"{EXPERIMENT}_sbc_nuts-numpyro.png", f"{EXPERIMENT}_sbc_laplace-noise-model.png"]
    from PIL import Image

    (w1, h1), (w2, h2) = (Image.open(p).size for p in made)
    assert w1 > w2 and h1 > h2  # eight panels in two rows of four, three panels in one row
