"""Reference rows that know the ground truth: `oracle` (calibrated by construction), `overconfident`
and `error-oracle` (perfect uncertainty localisation).

They show readers what good and bad calibration look like in every table, and they exercise the
scoring pipeline end to end. Neither reconstructs anything: their mesh is the ground-truth mesh.

Construction at K query points with true SDF f*: a per-point offset e ~ N(0, sigma^2) gives the
predictive mean m = f* + e, and the predictive is S samples of N(m, (sigma * std_factor)^2).
Then f* - m = -e ~ N(0, sigma^2), so with std_factor = 1 the truth is distributed exactly like
a predictive draw: AC(q) = q in expectation at every level (oracle). With std_factor = 1/4 the
mean is the same but the intervals are four times too narrow: AC(q) = 2 Phi(z_{(1+q)/2} / 4) - 1
(overconfident). The error-oracle has the same mean and the Gaussian predictive
N(m, |m - f*|^2): its std is its own error, so it ranks the points perfectly (AUSE 0) while its
intervals are not calibrated (the truth always lies exactly one std from the mean).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from shapeuq.core.params import param
from shapeuq.core.registry import method
from shapeuq.core.types import SURFACES, Context, Method, Observation, Predictive, Reconstruction


@dataclass(frozen=True)
class ReferenceParams:
    """sigma_mm: the stated predictive noise (mm); n_samples: samples per query point."""

    sigma_mm: float = param(0.5, above=0.0)
    n_samples: int = param(500, minimum=2)


def _query_rng(seed_word: int, points: np.ndarray, surface: int) -> np.random.Generator:
    """Generator from (cell seed word, surface, hash of the query points): same query, same numbers."""
    digest = hashlib.blake2b(np.ascontiguousarray(points).tobytes(), digest_size=16).digest()
    words = np.frombuffer(digest, dtype=np.uint32).tolist()
    return np.random.default_rng(np.random.SeedSequence([seed_word, surface, *words]))


class ReferenceReconstruction(Reconstruction):
    """Predictive = samples of N(f* + e, (sigma * std_factor)^2), e ~ N(0, sigma^2) per point.

    The noise at a query is derived from (cell seed word, surface, hash of the query points), so the
    same query gives the same numbers, independent of the order of calls.
    """

    def __init__(self, truth, sigma_mm: float, std_factor: float, n_samples: int, seed_word: int):
        super().__init__(covers=tuple(range(len(SURFACES))),
                         diagnostics={"sigma_mm": sigma_mm, "std_factor": std_factor})
        self._truth = truth
        self._sigma = float(sigma_mm)
        self._factor = float(std_factor)
        self._n = int(n_samples)
        self._seed_word = int(seed_word)

    def _predictive(self, points: np.ndarray, surface: int) -> Predictive:
        rng = _query_rng(self._seed_word, points, surface)
        truth = self._truth.sdf(points, surface)
        mean = truth + self._sigma * rng.standard_normal(len(points))
        spread = self._sigma * self._factor * rng.standard_normal((self._n, len(points)))
        return Predictive(samples=mean[None, :] + spread)

    def _mesh(self, surface: int, resolution: int | None) -> tuple[np.ndarray, np.ndarray]:
        """The ground-truth mesh itself (`resolution` does not apply)."""
        v, f = self._truth.mesh(surface)
        return v.copy(), f.copy()

    def field_draws(self, points: np.ndarray, surfaces: tuple[int, ...], n: int) -> np.ndarray:
        """Shape draws f* - c_i: the truth's level sets at levels c_i ~ N(e, (sigma * std_factor)^2),
        e ~ N(0, sigma^2) once per surface (seeded by the cell and the surface, not the points).
        A volume is monotone in the level, so the truth (level 0) is distributed like a draw for
        the oracle (its volume intervals are calibrated) and too far out for `overconfident`."""
        truth = np.stack([self._truth.sdf(points, s) for s in surfaces], axis=-1)
        levels = []
        for s in surfaces:
            rng = np.random.default_rng(np.random.SeedSequence([self._seed_word, s, len(SURFACES)]))
            offset = self._sigma * rng.standard_normal()
            levels.append(offset + self._sigma * self._factor * rng.standard_normal(min(int(n), self._n)))
        return truth[None] - np.stack(levels, axis=-1)[:, None, :]


class _Reference(Method):
    Params = ReferenceParams
    needs = frozenset({"truth"})
    reference = True
    version = "1"
    std_factor = 1.0

    def fit(self, observation: Observation, context: Context) -> Reconstruction:
        seed_word = int(context.rng().integers(2**63))
        return ReferenceReconstruction(context.truth, self.params.sigma_mm, self.std_factor,
                                       self.params.n_samples, seed_word)


@method("oracle")
class Oracle(_Reference):
    """Calibrated by construction: samples of N(f* + e, sigma^2), e ~ N(0, sigma^2) per point.

    Needs the ground truth (reference row). Returns all four surfaces; mesh = ground-truth mesh.
    Params: sigma_mm (0.5), n_samples (500). Cost: one exact SDF query per predictive call.
    """

    std_factor = 1.0


@method("overconfident")
class Overconfident(_Reference):
    """The oracle's mean with std sigma/4: intervals four times too narrow (badly calibrated).

    Needs the ground truth (reference row). Returns all four surfaces; mesh = ground-truth mesh.
    Params: sigma_mm (0.5), n_samples (500). Cost: one exact SDF query per predictive call.
    """

    std_factor = 0.25


@dataclass(frozen=True)
class ErrorOracleParams:
    """sigma_mm: the std of the mean's error (mm)."""

    sigma_mm: float = param(0.5, above=0.0)


class ErrorOracleReconstruction(Reconstruction):
    """Predictive = N(m, |m - f*|^2) with m = f* + e, e ~ N(0, sigma^2) per point (the oracle's mean)."""

    def __init__(self, truth, sigma_mm: float, seed_word: int):
        super().__init__(covers=tuple(range(len(SURFACES))), diagnostics={"sigma_mm": sigma_mm})
        self._truth = truth
        self._sigma = float(sigma_mm)
        self._seed_word = int(seed_word)

    def _predictive(self, points: np.ndarray, surface: int) -> Predictive:
        rng = _query_rng(self._seed_word, points, surface)
        truth = self._truth.sdf(points, surface)
        mean = truth + self._sigma * rng.standard_normal(len(points))  # drawn as the oracle draws its mean
        return Predictive(mean=mean, std=np.abs(mean - truth))

    def _mesh(self, surface: int, resolution: int | None) -> tuple[np.ndarray, np.ndarray]:
        """The ground-truth mesh itself (`resolution` does not apply)."""
        v, f = self._truth.mesh(surface)
        return v.copy(), f.copy()


@method("error-oracle")
class ErrorOracle(Method):
    """Perfect localisation: the oracle's mean with std = its true |error| at every point.

    Ranks the points by error exactly (AUSE 0, Spearman 1) but is not calibrated: the truth lies
    exactly one std from the mean, so AC(q) = 0 for q <= 0.65, 1 for q >= 0.70, ECE = 0.28.
    Needs the ground truth (reference row). Returns all four surfaces; mesh = ground-truth mesh.
    Params: sigma_mm (0.5). Cost: one exact SDF query per predictive call.
    """

    Params = ErrorOracleParams
    needs = frozenset({"truth"})
    reference = True
    version = "1"

    def fit(self, observation: Observation, context: Context) -> Reconstruction:
        seed_word = int(context.rng().integers(2**63))
        return ErrorOracleReconstruction(context.truth, self.params.sigma_mm, seed_word)
