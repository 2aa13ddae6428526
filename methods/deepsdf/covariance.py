"""Covariance estimators for the atlas's data prior and their held-out Gaussian log-likelihood.

With N = 60 training latents in D = 64 dimensions the sample covariance S (divisor N) is singular,
so every candidate regularises it: linear shrinkage towards (tr S / D) I with a given weight, the
Ledoit-Wolf (2004) and OAS (Chen et al. 2010) weights, and probabilistic PCA (Tipping & Bishop
1999: the k leading eigenpairs of S kept, the other eigenvalues replaced by their mean). The data
prior is the candidate under which latents fitted to held-out hearts are most likely
(`prior_fit.py` fits them and records the choice).
"""

from __future__ import annotations

import numpy as np

SHRINKAGE_GRID = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0)
PPCA_RANKS = (1, 2, 4, 8, 16, 32)


def _centred(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or len(x) < 2:
        raise ValueError(f"need at least 2 latents as an (N, D) array for a data-driven prior, got shape {x.shape}")
    mean = x.mean(axis=0)
    xc = x - mean
    return mean, xc, xc.T @ xc / len(x)


def shrunk(s: np.ndarray, weight: float) -> np.ndarray:
    """(1 - weight) S + weight (tr S / D) I."""
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"shrinkage weight must lie in [0, 1], got {weight}")
    d = len(s)
    return weight * (np.trace(s) / d) * np.eye(d) + (1.0 - weight) * s


def ledoit_wolf_weight(x: np.ndarray) -> float:
    """The Ledoit-Wolf (2004) shrinkage weight towards (tr S / D) I (min(1, beta^2 / delta^2))."""
    _, xc, s = _centred(x)
    n, d = xc.shape
    mu = np.trace(s) / d
    delta2 = np.sum((s - mu * np.eye(d)) ** 2)
    beta2 = sum(np.sum((np.outer(r, r) - s) ** 2) for r in xc) / n**2
    return float(min(1.0, beta2 / delta2)) if delta2 > 0 else 1.0


def oas_weight(x: np.ndarray) -> float:
    """The oracle approximating shrinkage weight of Chen, Wiesel, Eldar & Hero (2010), eq. (23)
    (the form scikit-learn's `OAS` uses)."""
    _, xc, s = _centred(x)
    n, d = xc.shape
    tr_s2, tr2_s = np.trace(s @ s), np.trace(s) ** 2
    num = (1.0 - 2.0 / d) * tr_s2 + tr2_s
    den = (n + 1.0 - 2.0 / d) * (tr_s2 - tr2_s / d)
    return float(min(1.0, num / den)) if den > 0 else 1.0


def ppca(s: np.ndarray, rank: int) -> np.ndarray:
    """The maximum-likelihood probabilistic-PCA covariance W W^T + s2 I of rank `rank` from S."""
    d = len(s)
    if not 1 <= rank < d:
        raise ValueError(f"PPCA rank must lie in 1..{d - 1}, got {rank}")
    w, v = np.linalg.eigh(s)
    order = np.argsort(-w)
    w, v = w[order], v[:, order]
    s2 = float(np.mean(w[rank:]))
    if not s2 > 0:
        raise ValueError("PPCA needs a positive residual variance; lower the rank")
    lead = np.maximum(w[:rank], s2)
    return (v[:, :rank] * (lead - s2)) @ v[:, :rank].T + s2 * np.eye(d)


def candidate(x: np.ndarray, spec: dict) -> tuple[np.ndarray, np.ndarray]:
    """(mean, covariance) of the latents x (N, D) under one candidate spec:
    {"kind": "shrinkage", "weight": w} | {"kind": "ledoit-wolf"} | {"kind": "oas"} | {"kind": "ppca", "rank": k}."""
    mean, _, s = _centred(x)
    kind = spec.get("kind")
    if kind == "shrinkage":
        return mean, shrunk(s, float(spec["weight"]))
    if kind == "ledoit-wolf":
        return mean, shrunk(s, ledoit_wolf_weight(x))
    if kind == "oas":
        return mean, shrunk(s, oas_weight(x))
    if kind == "ppca":
        return mean, ppca(s, int(spec["rank"]))
    raise ValueError(f"unknown covariance candidate {spec!r}; kinds: shrinkage (weight), ledoit-wolf, oas, ppca (rank)")


def candidate_specs(dim: int, n: int) -> list[dict]:
    """The candidates compared for n latents in `dim` dimensions: the shrinkage grid, Ledoit-Wolf,
    OAS and the PPCA ranks below both `dim` and n - 1 (so that the residual variance is positive)."""
    return ([{"kind": "shrinkage", "weight": w} for w in SHRINKAGE_GRID] + [{"kind": "ledoit-wolf"}, {"kind": "oas"}]
            + [{"kind": "ppca", "rank": k} for k in PPCA_RANKS if k < min(dim, n - 1)])


def spec_name(spec: dict) -> str:
    """A readable name: shrinkage-0.3, ledoit-wolf, oas, ppca-8."""
    if spec["kind"] == "shrinkage":
        return f"shrinkage-{spec['weight']:g}"
    if spec["kind"] == "ppca":
        return f"ppca-{spec['rank']}"
    return str(spec["kind"])


def gaussian_loglik(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """log N(x_i; mean, cov) per row of x (N, D) (Cholesky; cov must be positive definite)."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    chol = np.linalg.cholesky(np.asarray(cov, dtype=np.float64))
    u = np.linalg.solve(chol, (x - mean).T)
    d = x.shape[1]
    return -0.5 * (np.sum(u * u, axis=0) + d * np.log(2 * np.pi)) - np.sum(np.log(np.diag(chol)))


def heldout_scores(train: np.ndarray, heldout: np.ndarray) -> list[dict]:
    """Each candidate's mean held-out log-likelihood (nats per latent) of `heldout` under the
    covariance fitted to `train`, best first; each entry carries its spec, name and shrinkage weight."""
    out = []
    for spec in candidate_specs(np.shape(train)[1], len(train)):
        mean, cov = candidate(train, spec)
        entry = {"name": spec_name(spec), "spec": spec, "heldout_loglik": float(np.mean(gaussian_loglik(heldout, mean, cov)))}
        if spec["kind"] in ("ledoit-wolf", "oas"):
            entry["weight"] = ledoit_wolf_weight(train) if spec["kind"] == "ledoit-wolf" else oas_weight(train)
        out.append(entry)
    return sorted(out, key=lambda e: -e["heldout_loglik"])
