"""The convergence gate of an MCMC cell: the estimators on draws (chains, draws, D), declared
thresholds, the diagnostics they test, the verdict.

Estimators (named in docs/metrics.md): ArviZ's `ess(method="bulk")` and `ess(method="tail")`
(rank-normalised bulk ESS and tail ESS, Vehtari et al. 2021) and `rhat(method="rank")`
(rank-normalised split R-hat, the max of the bulk and folded versions), as `ess_bulk`, `ess_tail`, `rhat`.

A cell whose chains miss any threshold is still stored (status ok) but is *unconverged*: shown and
counted, never ranked and never used in a finding. Thresholds (Vehtari et al. 2021, "Rank-
normalization, folding, and localization: an improved R-hat"): rank-normalised split R-hat
<= 1.01 (max over dimensions), bulk and tail ESS >= 400 (min over dimensions, all chains
together) and no divergent transition. Tree-depth saturation and the fraction of dimensions whose
bulk ESS sits at ArviZ's cap are reported beside them (information: they bend ESS, not validity).

ArviZ (0.23) clamps the integrated autocorrelation time at 1 / log10(N), N the number of draws of
the split chains together, so bulk and tail ESS never exceed N log10 N (`ess_cap`): antithetic
chains, whose true ESS exceeds N, all report that cap. Exact definitions: docs/metrics.md.
"""

from __future__ import annotations

import logging
import math
from typing import Mapping

import numpy as np

RHAT_MAX = 1.01
ESS_BULK_MIN = 400.0
ESS_TAIL_MIN = 400.0
DIVERGENCES_MAX = 0
THRESHOLDS = {"rhat_max": RHAT_MAX, "ess_bulk_min": ESS_BULK_MIN, "ess_tail_min": ESS_TAIL_MIN,
              "divergences": DIVERGENCES_MAX}


def _as_chains(samples: np.ndarray) -> np.ndarray:
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim == 2:
        x = x[:, :, None]
    if x.ndim != 3:
        raise ValueError(f"samples must have shape (chains, draws) or (chains, draws, D), got {x.shape}")
    if x.shape[1] < 4:
        raise ValueError(f"need at least 4 draws per chain for ESS/R-hat, got {x.shape[1]}")
    if not np.all(np.isfinite(x)):
        raise ValueError("samples contain NaN or inf; the sampler diverged or failed")
    return x


def _arviz(fn_name: str, x: np.ndarray, **kw) -> np.ndarray:
    import arviz as az

    logging.getLogger("arviz").setLevel(logging.ERROR)  # single-chain shape warnings are expected
    ds = az.convert_to_dataset(x)
    return np.asarray(getattr(az, fn_name)(ds, **kw)["x"].values, dtype=np.float64).reshape(-1)


def ess_bulk(samples: np.ndarray) -> np.ndarray:
    """Bulk ESS (rank-normalised, ArviZ `ess(method="bulk")`) per dimension, summed over chains."""
    return _arviz("ess", _as_chains(samples), method="bulk")


def rhat(samples: np.ndarray) -> np.ndarray:
    """Rank-normalised split R-hat (ArviZ `rhat(method="rank")`) per dimension; needs >= 2 chains."""
    x = _as_chains(samples)
    if x.shape[0] < 2:
        raise ValueError(f"R-hat needs at least 2 chains, got {x.shape[0]}; run more chains")
    return _arviz("rhat", x, method="rank")


def ess_tail(samples: np.ndarray) -> np.ndarray:
    """Tail ESS (ArviZ `ess(method="tail")`: the min of the ESS of the 5 % and 95 % quantile
    indicators, split chains) per dimension."""
    return _arviz("ess", _as_chains(samples), method="tail")


def split_draws(chains: int, draws: int) -> int:
    """Draws of the split chains together: ArviZ halves each chain and drops an odd middle draw."""
    return 2 * int(chains) * (int(draws) // 2)


def ess_cap(chains: int, draws: int) -> float:
    """The largest ESS ArviZ reports for `chains` x `draws` draws: N log10 N with N = `split_draws`."""
    n = split_draws(chains, draws)
    return n * math.log10(n)


def fraction_at_cap(ess: np.ndarray, chains: int, draws: int, rtol: float = 1e-9) -> float:
    """Fraction of dimensions whose ESS equals the cap (there ESS says only "at least this")."""
    e = np.asarray(ess, dtype=np.float64).reshape(-1)
    return float(np.mean(e >= ess_cap(chains, draws) * (1 - rtol)))


def tree_depth_saturation(num_steps: np.ndarray, max_tree_depth: int) -> float:
    """Fraction of NUTS iterations whose tree reached `max_tree_depth` (depth = ceil(log2(steps + 1)))."""
    if int(max_tree_depth) < 1:
        raise ValueError(f"max_tree_depth must be at least 1, got {max_tree_depth}")
    steps = np.asarray(num_steps, dtype=np.float64).reshape(-1)
    if steps.size == 0:
        raise ValueError("no NUTS iterations to measure tree depth on")
    depth = np.ceil(np.log2(steps + 1.0))
    return float(np.mean(depth >= int(max_tree_depth)))


def chain_diagnostics(samples: np.ndarray) -> dict[str, float]:
    """Rank-normalised split R-hat (max), bulk and tail ESS (min, bulk also mean) and the fraction of
    dimensions with bulk ESS at the cap, of (chains, draws, D) draws; R-hat needs >= 2 chains."""
    x = _as_chains(samples)
    bulk, tail = ess_bulk(x), ess_tail(x)
    out = {"ess_bulk_mean": float(np.mean(bulk)), "ess_bulk_min": float(np.min(bulk)),
           "ess_tail_min": float(np.min(tail)),
           "ess_bulk_at_cap": fraction_at_cap(bulk, x.shape[0], x.shape[1])}
    if x.shape[0] >= 2:
        out["rhat_max"] = float(np.max(rhat(x)))
    return out


def unconverged_reason(metrics: Mapping[str, float | None]) -> str:
    """Why a cell misses the thresholds ("" when it meets them all), from its metric columns.

    A missing R-hat (a single chain) is a miss: convergence cannot be checked on one chain.
    """
    reasons = []
    r = metrics.get("rhat_max")
    if r is None:
        reasons.append("R-hat unavailable (fewer than 2 chains)")
    elif not r <= RHAT_MAX:
        reasons.append(f"R-hat {r:.3f} > {RHAT_MAX}")
    for col, limit, name in (("ess_bulk_min", ESS_BULK_MIN, "bulk"), ("ess_tail_min", ESS_TAIL_MIN, "tail")):
        v = metrics.get(col)
        if v is None:
            reasons.append(f"{name} ESS unavailable")
        elif not v >= limit:
            reasons.append(f"{name} ESS {v:.0f} < {limit:.0f}")
    d = metrics.get("divergences")
    if d is not None and d > DIVERGENCES_MAX:
        reasons.append(f"{int(d)} divergent transitions")
    return "; ".join(reasons)


def is_unconverged(metrics: Mapping[str, float | None]) -> bool:
    """True for an MCMC cell (it has a `converged` column) that misses a threshold."""
    flag = metrics.get("converged")
    return flag is not None and flag < 0.5
