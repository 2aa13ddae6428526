"""Bulk ESS against AR(1) chains (closed form), R-hat on mixed vs stuck chains, sampling/cost metrics."""

from __future__ import annotations

import numpy as np
import pytest

from shapeuq.core.types import ObservationError, Predictive, Reconstruction
from shapeuq.metrics.convergence import ess_bulk, ess_tail, is_unconverged, rhat, unconverged_reason
from shapeuq.metrics.sampling import cost, sampling


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.8])
def test_bulk_ess_matches_ar1_closed_form(phi, ar1):
    chains, draws = 4, 50_000
    x = ar1(np.random.default_rng(int(phi * 10)), phi, chains, draws, dims=4)
    expected = chains * draws * (1 - phi) / (1 + phi)  # integrated autocorrelation time (1+phi)/(1-phi)
    ess = ess_bulk(x)
    assert ess.shape == (4,)
    # estimator noise at this length is ~2-3% per dimension (more for larger phi)
    assert np.allclose(ess, expected, rtol=0.07)
    assert ess.mean() == pytest.approx(expected, rel=0.04)


def test_ess_accepts_chains_by_draws():
    x = np.random.default_rng(0).standard_normal((2, 1000))
    assert ess_bulk(x).shape == (1,)


def test_rhat_is_near_one_for_mixed_chains_and_large_for_stuck_chains():
    rng = np.random.default_rng(7)
    mixed = rng.standard_normal((4, 1000, 3))
    assert np.all(rhat(mixed) < 1.01)
    stuck = mixed + np.array([0.0, 3.0, -3.0, 6.0])[:, None, None]  # chains in different places
    assert np.all(rhat(stuck) > 1.5)


def test_bad_inputs_are_explained():
    with pytest.raises(ValueError, match="at least 2 chains"):
        rhat(np.zeros((1, 100, 2)))
    with pytest.raises(ValueError, match="NaN"):
        ess_bulk(np.full((2, 100, 1), np.nan))
    with pytest.raises(ValueError, match="shape"):
        ess_bulk(np.zeros(10))


class _Rec(Reconstruction):
    def _predictive(self, points, surface):
        return Predictive.point(np.zeros(len(points)))

    def _mesh(self, surface, resolution):
        raise ValueError("no mesh")


def test_sampling_metric_reads_artifacts_and_diagnostics(ar1):
    x = ar1(np.random.default_rng(3), 0.5, 4, 2000, dims=3).astype(np.float32)
    diag = {"grad_evals": 1000, "runtime_s": 2.0, "accept_rate": 0.8, "divergences": 0}
    out = sampling(None, None, _Rec((0,), diagnostics=diag, artifacts={"latent_samples": x}))
    ess = ess_bulk(x)
    assert out["ess_bulk_mean"] == pytest.approx(ess.mean())
    assert out["ess_bulk_min"] == pytest.approx(ess.min())
    assert out["rhat_max"] == pytest.approx(rhat(x).max())
    assert out["ess_per_s"] == pytest.approx(ess.mean() / 2.0)
    assert out["ess_per_grad"] == pytest.approx(ess.mean() / 1000)
    assert out["accept_rate"] == 0.8 and out["divergences"] == 0.0


def test_sampling_metric_single_chain_has_no_rhat_and_falls_back_to_sampler_time(ar1):
    x = ar1(np.random.default_rng(4), 0.0, 1, 1000)
    out = sampling(None, None, _Rec((0,), diagnostics={"warmup_s": 1.0, "sampling_s": 3.0},
                                    artifacts={"latent_samples": x}))
    assert "rhat_max" not in out and "ess_per_grad" not in out
    assert out["ess_per_s"] == pytest.approx(out["ess_bulk_mean"] / 4.0)


def test_sampling_metric_without_samples_is_not_applicable():
    with pytest.raises(ObservationError, match="latent_samples"):
        sampling(None, None, _Rec((0,)))


def test_cost_metric_reports_present_diagnostics_only():
    out = cost(None, None, _Rec((0,), diagnostics={"runtime_s": 1.5, "grad_evals": 20, "step_size": 0.1}))
    assert out == {"grad_evals": 20.0}  # runtime_s is the cell's own column
    with pytest.raises(ObservationError):
        cost(None, None, _Rec((0,)))


def test_sampling_metric_gives_the_verdict_for_mcmc_cells_only():
    rng = np.random.default_rng(6)
    good = rng.standard_normal((4, 1000, 3)).astype(np.float32)
    mcmc = sampling(None, None, _Rec((0,), diagnostics={"divergences": 0, "tree_depth_saturation": 0.25},
                                    artifacts={"latent_samples": good}))
    assert mcmc["converged"] == 1.0 and mcmc["tree_depth_saturation"] == 0.25 and not is_unconverged(mcmc)
    assert mcmc["ess_tail_min"] == pytest.approx(ess_tail(good).min())
    # zeta^2 stuck in one chain: the cell is unconverged although the latents mixed
    zeta2 = np.abs(rng.standard_normal((4, 1000))) + np.array([0.0, 0.0, 0.0, 5.0])[:, None]
    noisy = sampling(None, None, _Rec((0,), diagnostics={"divergences": 0},
                                     artifacts={"latent_samples": good, "zeta2_samples": zeta2}))
    assert noisy["converged"] == 0.0 and is_unconverged(noisy) and "R-hat" in unconverged_reason(noisy)
    iid = sampling(None, None, _Rec((0,), artifacts={"latent_samples": good[:1]}))  # e.g. Laplace
    assert "converged" not in iid and not is_unconverged(iid)
