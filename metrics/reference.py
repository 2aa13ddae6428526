"""Accuracy of a posterior against long reference draws of the same posterior (posteriordb practice).

`compare_to_reference` takes reference draws (N, d) and a method's draws (M, d) (or a Gaussian
mean and covariance) and reports, along the reference's k leading principal directions u_j, the
standardised error of the posterior mean, (mean_m - mean_ref) . u_j / sd_ref,j, the ratio of the
posterior std's, sd_m,j / sd_ref,j, and a two-sample test of the whole distribution: the energy
distance (Szekely & Rizzo 2004) of the reference-whitened draws with a permutation p-value.

`reference_key` names what defines a posterior (atlas digest, prior file digest, observation
digest, likelihood, prior, sigma, zeta^2), and `ReferenceCache` stores reference draws under it,
so that a reference run is made once and found again by every row scored against it. Exact
definitions: docs/metrics.md.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

REFERENCE_DIRECTIONS = 8
ENERGY_MAX_DRAWS = 400  # per sample, evenly thinned: the test costs O((N + M)^2) per permutation
ENERGY_PERMUTATIONS = 500


def _draws(x: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    a = a.reshape(-1, a.shape[-1]) if a.ndim >= 2 else a
    if a.ndim != 2 or len(a) < 3:
        raise ValueError(f"{name} must be draws (N, d) or (chains, N, d) with at least 3 draws, got shape {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contain NaN or inf")
    return a


def _thin(x: np.ndarray, n: int) -> np.ndarray:
    return x if len(x) <= n else x[np.linspace(0, len(x) - 1, n).round().astype(int)]


def reference_directions(reference: np.ndarray, k: int = REFERENCE_DIRECTIONS) -> tuple[np.ndarray, np.ndarray]:
    """(k, d) leading principal directions of the reference draws (sign: largest entry positive) and
    the reference's std along each."""
    ref = _draws(reference, "reference draws")
    w, v = np.linalg.eigh(np.cov(ref.T, ddof=1).reshape(ref.shape[1], ref.shape[1]))
    order = np.argsort(-w)[: min(int(k), ref.shape[1])]
    dirs = v[:, order].T
    dirs *= np.sign(dirs[np.arange(len(dirs)), np.argmax(np.abs(dirs), axis=1)])[:, None]
    return dirs, np.sqrt(np.maximum(w[order], 0.0))


def energy_distance(x: np.ndarray, y: np.ndarray) -> float:
    """2 E|X - Y| - E|X - X'| - E|Y - Y'| with the V-statistic means over all pairs."""
    z = np.concatenate([x, y])
    dist = np.sqrt(np.maximum(np.sum((z[:, None, :] - z[None, :, :]) ** 2, axis=-1), 0.0))
    return _energy_from(dist, len(x))


def _energy_from(dist: np.ndarray, n: int, perm: np.ndarray | None = None) -> float:
    if perm is not None:
        dist = dist[np.ix_(perm, perm)]
    xx, yy, xy = dist[:n, :n], dist[n:, n:], dist[:n, n:]
    return float(2 * xy.mean() - xx.mean() - yy.mean())


def energy_test(x: np.ndarray, y: np.ndarray, permutations: int = ENERGY_PERMUTATIONS,
                seed: int = 0) -> tuple[float, float]:
    """(energy distance, permutation p-value) of two samples; p = (1 + #{E_perm >= E}) / (1 + B)."""
    z = np.concatenate([x, y])
    dist = np.sqrt(np.maximum(np.sum((z[:, None, :] - z[None, :, :]) ** 2, axis=-1), 0.0))
    stat = _energy_from(dist, len(x))
    rng = np.random.default_rng(seed)
    hits = sum(_energy_from(dist, len(x), rng.permutation(len(z))) >= stat for _ in range(int(permutations)))
    return stat, (1.0 + hits) / (1.0 + permutations)


def compare_to_reference(reference: np.ndarray, draws: np.ndarray | None = None, *,
                         mean: np.ndarray | None = None, cov: np.ndarray | None = None,
                         k: int = REFERENCE_DIRECTIONS, permutations: int = ENERGY_PERMUTATIONS,
                         max_draws: int = ENERGY_MAX_DRAWS, seed: int = 0) -> dict[str, Any]:
    """Standardised mean and std errors along the reference's k leading directions and the energy test.

    Give either the method's `draws` or a Gaussian (`mean`, `cov`); a Gaussian is compared exactly
    for the mean and std and through `max_draws` seeded draws for the energy test. Returns the
    per-direction arrays `mean_error_sd` and `std_ratio` and the scalars `mean_error_max` (max |.|),
    `std_ratio_min`, `std_ratio_max`, `energy` and `energy_p`.
    """
    ref = _draws(reference, "reference draws")
    d = ref.shape[1]
    rng = np.random.default_rng(seed)
    if (draws is None) == (mean is None):
        raise ValueError("give the method's draws or its Gaussian mean (and cov), not both and not neither")
    if draws is not None:
        sample = _draws(draws, "method draws")
        if sample.shape[1] != d:
            raise ValueError(f"method draws have {sample.shape[1]} dimensions, the reference {d}")
        m_mean, m_cov = sample.mean(axis=0), np.cov(sample.T, ddof=1).reshape(d, d)
    else:
        m_mean = np.asarray(mean, dtype=np.float64).reshape(-1)
        m_cov = np.asarray(cov, dtype=np.float64)
        if m_mean.shape != (d,) or m_cov.shape != (d, d):
            raise ValueError(f"the Gaussian must have mean ({d},) and cov ({d}, {d}), got {m_mean.shape}, {m_cov.shape}")
        sample = rng.multivariate_normal(m_mean, m_cov, size=max_draws, method="eigh")
    # cross-fitted: the directions from the reference's first half, its mean and std along them from
    # the second, since a sample's own leading directions overstate its variance along them
    # (by about (1 + sqrt(d / n))^2: 1.2 for 64 dimensions and 8000 draws)
    if len(ref) < 4:
        raise ValueError(f"the reference has {len(ref)} draws; the comparison needs at least 4")
    dirs, _ = reference_directions(ref[: len(ref) // 2], k)
    held = ref[len(ref) // 2:]
    ref_sd = np.sqrt(np.maximum(np.einsum("jd,de,je->j", dirs, np.cov(held.T, ddof=1).reshape(d, d), dirs), 0.0))
    if np.any(ref_sd <= 0):
        raise ValueError("the reference draws have no spread along a leading direction; the reference run is broken")
    mean_err = dirs @ (m_mean - held.mean(axis=0)) / ref_sd
    std_ratio = np.sqrt(np.maximum(np.einsum("jd,de,je->j", dirs, m_cov, dirs), 0.0)) / ref_sd
    # whiten by the reference: every direction with reference spread counts the same in the distance
    w, v = np.linalg.eigh(np.cov(ref.T, ddof=1).reshape(d, d))
    keep = w > w.max() * 1e-10
    white = v[:, keep] / np.sqrt(w[keep])
    centre = ref.mean(axis=0)
    energy, p = energy_test((_thin(ref, max_draws) - centre) @ white, (_thin(sample, max_draws) - centre) @ white,
                            permutations, seed)
    return {"mean_error_sd": mean_err, "std_ratio": std_ratio, "mean_error_max": float(np.max(np.abs(mean_err))),
            "std_ratio_min": float(std_ratio.min()), "std_ratio_max": float(std_ratio.max()),
            "energy": energy, "energy_p": p}


# ---- the reference-run cache ---------------------------------------------------------------------
def observation_digest(points: np.ndarray, surface: np.ndarray, sdf: np.ndarray) -> str:
    """sha256 of an observation's points, surface labels and target values (float64, int64, float64)."""
    h = hashlib.sha256()
    for arr, dtype in ((points, np.float64), (surface, np.int64), (sdf, np.float64)):
        a = np.ascontiguousarray(np.asarray(arr, dtype=dtype))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def reference_key(*, atlas_sha256: str, prior_sha256: str, observation_sha256: str, likelihood: str, prior: str,
                  sigma: float | None, zeta2: float | str) -> tuple[str, dict[str, Any]]:
    """(sha256 key, readable definition) of a posterior: everything that defines it and nothing else
    (zeta2: the fixed noise variance in mm^2, or "inferred" when it is sampled jointly)."""
    for name, val in (("atlas_sha256", atlas_sha256), ("prior_sha256", prior_sha256),
                      ("observation_sha256", observation_sha256)):
        if not isinstance(val, str) or not val:
            raise ValueError(f"reference key: {name} must be a non-empty digest string, got {val!r}")
    definition = {"atlas_sha256": atlas_sha256, "prior_sha256": prior_sha256,
                  "observation_sha256": observation_sha256, "likelihood": str(likelihood), "prior": str(prior),
                  "sigma": None if sigma is None else float(sigma),
                  "zeta2": zeta2 if isinstance(zeta2, str) else float(zeta2)}
    text = json.dumps(definition, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest(), definition


class ReferenceCache:
    """Reference draws on disk, one `<key>.npz` (draws, zeta2 draws if any) and `<key>.json`
    (definition, run settings, diagnostics) per posterior, under one folder."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def _paths(self, key: str) -> tuple[Path, Path]:
        return self.root / f"{key}.npz", self.root / f"{key}.json"

    def has(self, key: str) -> bool:
        return all(p.is_file() for p in self._paths(key))

    def save(self, key: str, definition: dict[str, Any], draws: np.ndarray, info: dict[str, Any],
             zeta2: np.ndarray | None = None) -> Path:
        """Store draws (chains, N, d) under `key`; `info` (settings, R-hat, ESS) goes beside them."""
        npz, meta = self._paths(key)
        self.root.mkdir(parents=True, exist_ok=True)
        arrays = {"draws": np.asarray(draws, dtype=np.float32)}
        if zeta2 is not None:
            arrays["zeta2"] = np.asarray(zeta2, dtype=np.float32)
        tmp = npz.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        tmp.replace(npz)
        meta.write_text(json.dumps({"key": key, "definition": definition, **info}, indent=1, sort_keys=True) + "\n")
        return npz

    def load(self, key: str, definition: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]] | None:
        """(draws, info) under `key`, or None if there is no reference run for it. A stored definition
        that differs from `definition` (a corrupted or hand-edited cache) is an error."""
        if not self.has(key):
            return None
        npz, meta = self._paths(key)
        info = json.loads(meta.read_text())
        if definition is not None and info.get("definition") != definition:
            raise ValueError(f"reference cache {meta} holds another posterior than its key says; delete "
                             f"{npz.name} and {meta.name} and rebuild the reference")
        with np.load(npz) as data:
            return data["draws"], info

    def load_zeta2(self, key: str) -> np.ndarray | None:
        """The reference's zeta^2 draws under `key` (None: no such reference, or zeta^2 was fixed)."""
        if not self.has(key):
            return None
        with np.load(self._paths(key)[0]) as data:
            return data["zeta2"] if "zeta2" in data else None
