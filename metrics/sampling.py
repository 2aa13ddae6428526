"""Sampling diagnostics (bulk and tail ESS, rank-normalised split R-hat, ESS per cost, the
convergence gate's verdict) and cost columns.

`sampling` and `cost` are the registered metrics reading a reconstruction's artifacts and
diagnostics; the estimators on arrays (chains, draws, D) (bulk and tail ESS, R-hat) and the gate's
thresholds and verdict live in `convergence.py`.
"""

from __future__ import annotations

import numpy as np

from shapeuq.core.registry import MetricSpec, metric
from shapeuq.core.types import ObservationError


_SAMPLING_COLUMNS = [
    MetricSpec("ess_bulk_mean", "", "higher", "bulk ESS (ArviZ, rank-normalised), mean over latent dimensions"),
    MetricSpec("ess_bulk_min", "", "higher", "bulk ESS, min over latent dimensions"),
    MetricSpec("ess_tail_min", "", "higher", "tail ESS (5 % and 95 % quantiles, ArviZ), min over latent dimensions"),
    MetricSpec("ess_bulk_at_cap", "", "info",
               "fraction of latent dimensions whose bulk ESS sits at ArviZ's cap N log10 N (a lower bound there)"),
    MetricSpec("rhat_max", "", "target:1", "rank-normalised split R-hat (ArviZ), max over dimensions; >= 2 chains"),
    MetricSpec("ess_per_s", "1/s", "higher", "ess_bulk_mean per second of the method's wall time"),
    MetricSpec("ess_per_grad", "", "higher", "ess_bulk_mean per potential/gradient evaluation"),
    MetricSpec("accept_rate", "", "info", "mean acceptance probability of the sampler"),
    MetricSpec("divergences", "", "lower", "number of divergent transitions"),
    MetricSpec("tree_depth_saturation", "", "lower", "fraction of NUTS iterations whose tree reached max_tree_depth"),
    MetricSpec("converged", "", "info",
               "1 if the chains meet the gate (R-hat <= 1.01, bulk and tail ESS >= 400, no divergence), else 0; "
               "MCMC only"),
]


def _wall_time(diagnostics: dict) -> float | None:
    if diagnostics.get("runtime_s") is not None:
        return float(diagnostics["runtime_s"])
    parts = [diagnostics.get(k) for k in ("warmup_s", "sampling_s")]
    return float(sum(parts)) if all(p is not None for p in parts) else None


@metric("sampling", columns=_SAMPLING_COLUMNS)
def sampling(shape, observation, reconstruction) -> dict[str, float]:
    """ESS, R-hat, ESS per cost and the convergence verdict from `artifacts["latent_samples"]`
    (chains, draws, D), with `artifacts["zeta2_samples"]` as one more dimension when present.

    Not applicable (ObservationError) for methods without latent samples.
    """
    del shape, observation
    samples = reconstruction.artifacts.get("latent_samples")
    if samples is None:
        raise ObservationError("no artifacts['latent_samples']: sampling diagnostics apply to sample-based methods")
    from shapeuq.metrics.convergence import chain_diagnostics, unconverged_reason

    diag = reconstruction.diagnostics
    draws = samples
    if reconstruction.artifacts.get("zeta2_samples") is not None:  # zeta^2 inferred jointly: gate it too
        zeta2 = np.asarray(reconstruction.artifacts["zeta2_samples"], dtype=np.float64)
        draws = np.concatenate([np.asarray(samples, dtype=np.float64), zeta2.reshape(*zeta2.shape[:2], 1)], axis=-1)
    out = chain_diagnostics(draws)
    wall = _wall_time(diag)
    if wall is not None and wall > 0:
        out["ess_per_s"] = out["ess_bulk_mean"] / wall
    if diag.get("grad_evals"):
        out["ess_per_grad"] = out["ess_bulk_mean"] / float(diag["grad_evals"])
    for key in ("accept_rate", "divergences", "tree_depth_saturation"):
        if diag.get(key) is not None:
            out[key] = float(diag[key])
    if diag.get("divergences") is not None:  # an MCMC sampler (i.i.d. draws have no chains to converge)
        out["converged"] = 0.0 if unconverged_reason(out) else 1.0
    return out


# the fit's wall time is the cell's own `runtime_s` column (the harness measures it), never a metric column
_COST_COLUMNS = [
    MetricSpec("warmup_s", "s", "lower", "wall time of the sampler's warm-up"),
    MetricSpec("sampling_s", "s", "lower", "wall time of the sampler after warm-up"),
    MetricSpec("grad_evals", "", "lower", "potential/gradient evaluations, warm-up included"),
    MetricSpec("peak_rss_mb", "MB", "lower", "peak resident memory of the cell's process"),
]


@metric("cost", columns=_COST_COLUMNS)
def cost(shape, observation, reconstruction) -> dict[str, float]:
    """The cost columns present in `reconstruction.diagnostics` (absent ones stay missing)."""
    del shape, observation
    out = {spec.name: float(reconstruction.diagnostics[spec.name]) for spec in _COST_COLUMNS
           if reconstruction.diagnostics.get(spec.name) is not None}
    if not out:
        raise ObservationError("the reconstruction reports no cost diagnostics (grad_evals, peak_rss_mb, ...)")
    return out


@metric("noise", columns=[
    MetricSpec("zeta2_mean", "mm^2", "info", "posterior mean of the noise variance zeta^2 (when it is inferred)"),
    MetricSpec("zeta2_std", "mm^2", "info", "posterior std of the noise variance zeta^2"),
])
def noise(shape, observation, reconstruction) -> dict[str, float]:
    """The noise-variance posterior reported by samplers that infer zeta^2 jointly with z."""
    del shape, observation
    draws = reconstruction.artifacts.get("zeta2_samples")
    if draws is None:
        raise ObservationError("zeta^2 was not inferred (no artifacts['zeta2_samples'])")
    draws = np.asarray(draws, dtype=np.float64).reshape(-1)
    return {"zeta2_mean": float(draws.mean()), "zeta2_std": float(draws.std(ddof=1)) if draws.size > 1 else 0.0}
