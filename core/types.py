"""The core types every layer shares: Observation, Predictive, Reconstruction, Context, Method.

`Shape` lives in `shapeuq.datasets.shape` because its signed distance needs the mesh code.
Everything here is plain numpy so that every layer can import it cheaply.
"""

from __future__ import annotations

import abc
import hashlib
import weakref
from collections import OrderedDict
from dataclasses import dataclass, field, fields
from typing import Any, Callable, ClassVar

import numpy as np

from shapeuq.core.params import check_values, coerce, dataclass_specs
from shapeuq.core.timing import phase

SURFACES: tuple[str, ...] = ("lv_endo", "lv_epi", "rv_endo", "rv_epi")
NORMALS_SOURCES = ("none", "oracle", "estimated")


def surface_index(surface: int | str) -> int:
    """Index 0..3 of a surface given by index or name (`lv_endo, lv_epi, rv_endo, rv_epi`)."""
    if isinstance(surface, str):
        if surface not in SURFACES:
            raise ValueError(f"unknown surface {surface!r}; choose one of {', '.join(SURFACES)}")
        return SURFACES.index(surface)
    s = int(surface)
    if not 0 <= s < len(SURFACES):
        raise ValueError(f"surface index {surface} out of range 0..{len(SURFACES) - 1}")
    return s


class ObservationError(ValueError):
    """A method cannot handle this observation (raised before any work is done)."""


class MethodUnavailable(RuntimeError):
    """A method's optional dependency or resource (e.g. its atlas) is missing."""


@dataclass
class Observation:
    """A sparse, possibly noisy point cloud of one heart, in mm.

    `sdf` is the target signed distance of each point (0 for surface points, the paper's s_k);
    `true_points` are the noise-free positions the points were drawn from, when known.
    """

    points: np.ndarray
    surface: np.ndarray
    sdf: np.ndarray
    shape_id: str = ""
    scenario: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    normals: np.ndarray | None = None
    normals_source: str = "none"
    normal_error_deg: float | None = None
    true_points: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"Observation.points must have shape (K, 3), got {self.points.shape}")
        k = len(self.points)
        self.surface = np.asarray(self.surface, dtype=np.int64).reshape(-1)
        self.sdf = np.asarray(self.sdf, dtype=np.float64).reshape(-1)
        if len(self.surface) != k or len(self.sdf) != k:
            raise ValueError(
                f"Observation has {k} points but {len(self.surface)} surface labels and "
                f"{len(self.sdf)} target distances; give one of each per point"
            )
        if k and (self.surface.min() < 0 or self.surface.max() >= len(SURFACES)):
            raise ValueError(f"surface labels must lie in 0..{len(SURFACES) - 1}")
        if self.normals_source not in NORMALS_SOURCES:
            raise ValueError(f"normals_source must be one of {NORMALS_SOURCES}, got {self.normals_source!r}")
        if self.normals is not None:
            self.normals = np.asarray(self.normals, dtype=np.float64)
            if self.normals.shape != self.points.shape:
                raise ValueError(f"normals must have shape {self.points.shape}, got {self.normals.shape}")
            if self.normals_source == "none":
                raise ValueError("normals are given but normals_source is 'none'; say 'oracle' or 'estimated'")
        elif self.normals_source != "none":
            raise ValueError(f"normals_source is {self.normals_source!r} but no normals are given")

    def __len__(self) -> int:
        return len(self.points)

    @property
    def surfaces_present(self) -> tuple[int, ...]:
        """Indices of the surfaces that have at least one observed point."""
        return tuple(int(s) for s in np.unique(self.surface))

    def on(self, surface: int) -> np.ndarray:
        """Boolean mask of the points on one surface."""
        return self.surface == surface_index(surface)


class Predictive:
    """Distribution of the signed distance at K query points.

    Either samples (S, K) or Gaussian mean/std (K,). A point estimate is a Gaussian with std 0.
    Every metric is written against this type, never against a method.
    """

    def __init__(self, *, samples: np.ndarray | None = None, mean: np.ndarray | None = None,
                 std: np.ndarray | None = None):
        if samples is not None:
            if mean is not None or std is not None:
                raise ValueError("give either samples or mean/std, not both")
            samples = np.asarray(samples, dtype=np.float64)
            if samples.ndim != 2 or samples.shape[0] < 1:
                raise ValueError(f"samples must have shape (S, K) with S >= 1, got {samples.shape}")
            self.samples: np.ndarray | None = samples
            self._mean = samples.mean(axis=0)
            self._std = samples.std(axis=0, ddof=1) if samples.shape[0] > 1 else np.zeros(samples.shape[1])
        else:
            if mean is None:
                raise ValueError("a Predictive needs samples or a mean")
            self.samples = None
            self._mean = np.asarray(mean, dtype=np.float64).reshape(-1)
            self._std = (np.zeros_like(self._mean) if std is None
                         else np.broadcast_to(np.asarray(std, dtype=np.float64), self._mean.shape).copy())
            if np.any(self._std < 0):
                raise ValueError("std must be non-negative")

    def freeze(self) -> Predictive:
        """Make the arrays read-only views (a cached predictive is shared by several metrics)."""
        def readonly(arr: np.ndarray | None) -> np.ndarray | None:
            if arr is None:
                return None
            view = arr.view()
            view.setflags(write=False)
            return view

        self.samples, self._mean, self._std = readonly(self.samples), readonly(self._mean), readonly(self._std)
        return self

    @classmethod
    def point(cls, values: np.ndarray) -> Predictive:
        """A point estimate (zero spread), e.g. a MAP reconstruction."""
        return cls(mean=values, std=np.zeros(np.shape(values)))

    @property
    def kind(self) -> str:
        return "samples" if self.samples is not None else "gaussian"

    def __len__(self) -> int:
        return len(self._mean)

    @property
    def mean(self) -> np.ndarray:
        return self._mean

    @property
    def std(self) -> np.ndarray:
        return self._std

    def quantile(self, q: float | np.ndarray) -> np.ndarray:
        """Quantile(s) per point; shape (K,) for scalar q, (len(q), K) otherwise."""
        q_arr = np.asarray(q, dtype=np.float64)
        if np.any((q_arr < 0) | (q_arr > 1)):
            raise ValueError("quantile levels must lie in [0, 1]")
        if self.samples is not None:
            return np.quantile(self.samples, q_arr, axis=0)
        from scipy.stats import norm

        z = norm.ppf(q_arr)  # -inf at q=0, +inf at q=1; a zero std keeps the mean there
        if q_arr.ndim == 0:
            with np.errstate(invalid="ignore"):
                out = self._mean + np.where(self._std > 0, z * self._std, 0.0)
            return out
        with np.errstate(invalid="ignore"):
            return self._mean[None, :] + np.where(self._std[None, :] > 0, z[:, None] * self._std[None, :], 0.0)

    def interval(self, q: float) -> tuple[np.ndarray, np.ndarray]:
        """Central q-interval [Q(0.5 - q/2), Q(0.5 + q/2)] per point (the paper's eq. 12)."""
        if not 0 <= q <= 1:
            raise ValueError("coverage level q must lie in [0, 1]")
        lo, hi = self.quantile(np.array([0.5 - q / 2, 0.5 + q / 2]))
        return lo, hi


class Reconstruction(abc.ABC):
    """What a method returns: a distribution over (some of) the four surfaces.

    Subclasses implement `_predictive` and `_mesh`; `covers` lists the surface indices the
    method reconstructs (others are "not covered": their metrics are missing, never zero).
    `diagnostics` holds scalars (runtime, gradient evaluations, ESS, R-hat, ...);
    `artifacts` holds arrays (posterior samples, ...) that the store writes as .npz.
    """

    def __init__(self, covers: tuple[int, ...], diagnostics: dict[str, Any] | None = None,
                 artifacts: dict[str, np.ndarray] | None = None):
        self.covers = tuple(sorted(int(s) for s in covers))
        self.diagnostics: dict[str, Any] = dict(diagnostics or {})
        self.artifacts: dict[str, np.ndarray] = dict(artifacts or {})

    def _check(self, surface: int | str) -> int:
        s = surface_index(surface)
        if s not in self.covers:
            raise ObservationError(
                f"this reconstruction does not cover surface {SURFACES[s]} (covers "
                f"{', '.join(SURFACES[c] for c in self.covers) or 'nothing'})"
            )
        return s

    #: Keep meshes, predictives and `memo` values for reuse by the metrics of a cell (False: recompute).
    caching: ClassVar[bool] = True
    #: Predictives kept (least recently used dropped first); a mesh is kept per (surface, resolution).
    PREDICTIVE_CACHE_SIZE: ClassVar[int] = 16

    def _cache(self) -> dict[str, Any]:
        # created lazily: subclasses need not call Reconstruction.__init__ for caching to work
        cache = self.__dict__.get("_scoring_cache")
        if cache is None:
            cache = self.__dict__["_scoring_cache"] = {"mesh": {}, "predictive": OrderedDict(), "memo": {}}
        return cache

    def clear_cache(self) -> None:
        """Forget cached meshes, predictives and memo values (e.g. after changing the reconstruction)."""
        self.__dict__.pop("_scoring_cache", None)

    def predictive(self, points: np.ndarray, surface: int | str) -> Predictive:
        """Distribution of the signed distance (mm) of `surface` at `points` (K, 3) in mm.

        The same points and surface give the same (cached, read-only) Predictive while `caching`.
        """
        s = self._check(surface)
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        key = None
        if self.caching:
            key = (s, pts.shape, hashlib.sha1(pts.tobytes()).hexdigest())
            cached = self._cache()["predictive"]
            if key in cached:
                cached.move_to_end(key)
                return cached[key]
        with phase("predictive"):
            pred = self._predictive(pts, s)
        if len(pred) != len(pts):  # metrics would broadcast or misalign it silently
            raise ValueError(f"{type(self).__name__}._predictive returned {len(pred)} values for {len(pts)} "
                             f"points of surface {SURFACES[s]!r}; it must return one per query point")
        bad = ~np.isfinite(pred.std)
        if bad.any():  # a metric would score it (a NaN std is never below a threshold): refuse it here
            raise ValueError(f"{type(self).__name__}._predictive returned a non-finite std ({pred.std[bad][0]}) at "
                             f"{int(bad.sum())} of {len(pts)} points of surface {SURFACES[s]!r}; the predictive "
                             "std must be finite")
        if key is not None:
            pred.freeze()
            cached[key] = pred
            while len(cached) > self.PREDICTIVE_CACHE_SIZE:
                cached.popitem(last=False)
        return pred

    def mesh(self, surface: int | str, resolution: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3) mm, faces (F, 3)) of the method's mean/MAP surface (cached, read-only)."""
        s = self._check(surface)
        if not self.caching:
            with phase("mesh"):
                return self._mesh(s, resolution)
        cached = self._cache()["mesh"]
        key = (s, resolution)
        if key not in cached:
            try:
                with phase("mesh"):
                    v, f = self._mesh(s, resolution)
            except (ValueError, RuntimeError) as exc:  # e.g. an empty level set: every metric gets the same error
                cached[key] = exc
                raise
            v, f = np.array(v), np.array(f)  # own copies, so that nobody changes what others reuse
            v.setflags(write=False)
            f.setflags(write=False)
            cached[key] = (v, f)
        found = cached[key]
        if isinstance(found, Exception):
            raise found
        return found

    def share_meshes(self, other: Reconstruction) -> Reconstruction:
        """Reuse `other`'s mesh cache (for a view of the same surfaces, e.g. the predictive in other
        units: same meshes, other predictive); returns self."""
        if self.caching and other.caching:
            self._cache()["mesh"] = other._cache()["mesh"]
        return self

    def memo(self, key: Any, compute: Callable[[], Any]) -> Any:
        """`compute()` once per hashable `key` while `caching` (metrics share derived values this way)."""
        if not self.caching:
            return compute()
        memo = self._cache()["memo"]
        if key not in memo:
            memo[key] = compute()
        return memo[key]

    def field_draws(self, points: np.ndarray, surfaces: tuple[int, ...], n: int) -> np.ndarray | None:
        """Joint draws of the signed distance fields: (S <= n, K, len(surfaces)) at points (K, 3) mm,
        each draw one shape (a whole-shape quantity such as a volume needs them; a Predictive's
        samples need not be joint, e.g. when they carry per-point noise). None (the default): no
        shape draws, as for a point estimate or a marginal Gaussian predictive."""
        return None

    @abc.abstractmethod
    def _predictive(self, points: np.ndarray, surface: int) -> Predictive:
        """Predictive of a covered surface at points (K, 3) mm."""

    @abc.abstractmethod
    def _mesh(self, surface: int, resolution: int | None) -> tuple[np.ndarray, np.ndarray]:
        """Mean/MAP mesh of a covered surface."""


@dataclass
class Context:
    """What a method may use besides the observation.

    `truth` (the ground-truth Shape) is handed only to methods whose `needs` contains "truth"
    (the reference rows); `atlas`, `misfit` and `calibration` (the registered resources of those
    names: the DeepSDF atlas, the misfit models and the predictive calibrations fitted beside it) only
    to cells whose method needs them.
    """

    seed: int = 0
    threads: int = 1
    atlas: Any = None
    truth: Any = None
    misfit: Any = None
    calibration: Any = None

    def rng(self, *salt: int) -> np.random.Generator:
        """A numpy Generator derived from the cell seed (and optional salt words)."""
        return np.random.default_rng(np.random.SeedSequence([self.seed, *salt]))


_CHECKED: dict[int, weakref.ref] = {}  # id -> Params built by Method.make_params (checked there)


def _mark_checked(params: Any) -> None:
    """Remember that `params` passed its checks in `make_params` (by identity, while it lives)."""
    key = id(params)
    try:
        _CHECKED[key] = weakref.ref(params, lambda _ref, key=key: _CHECKED.pop(key, None))
    except TypeError:  # a type without weak references is simply checked again by Method()
        pass


def _already_checked(params: Any) -> bool:
    ref = _CHECKED.get(id(params))
    return ref is not None and ref() is params


class Method(abc.ABC):
    """Base class of every method; subclasses register with `@method("name")`.

    Class attributes:
      Params     frozen dataclass of parameters (defaults = the suite defaults); declare choices and
                 ranges with `core.params.param`, cross-field rules in `Params.validate()`
      needs      what it needs: "normals", "truth" (reference rows) or a registered resource
                 (`core.registry.RESOURCES`, e.g. "atlas"), which the harness loads into the Context
                 (once per worker) and the suite checks when it loads; `needs_for(params)` adds
                 what only some parameters need (e.g. the misfit models for predictive="misfit")
      requires   importable module names; missing ones make the method "unavailable"
      version    code version; bump it when results change, so that cached cells recompute
      reference  True for reference rows (oracle, overconfident) that know the truth

    Callers use `run()` (final); subclasses implement `fit()` and may extend `check()`.
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type] = None  # type: ignore[assignment]
    needs: ClassVar[frozenset[str]] = frozenset()
    requires: ClassVar[tuple[str, ...]] = ()
    version: ClassVar[str] = "1"
    reference: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        if "run" in cls.__dict__:
            raise TypeError(f"{cls.__name__} overrides Method.run, which is final (it checks before "
                            "and validates after fit); implement fit() and check() instead")

    def __init__(self, params: Any = None):
        if self.Params is None:
            raise TypeError(f"{type(self).__name__} must define a frozen dataclass `Params`")
        params = params if params is not None else self.Params()
        self.params = params if _already_checked(params) else self.checked_params(params)

    @classmethod
    def make_params(cls, values: dict[str, Any] | None = None, *, where: str = "") -> Any:
        """Build Params from a dict (e.g. a suite's), refusing unknown keys, wrong types and values
        outside the declared choices and ranges with a message naming parameter, value and what is allowed.

        One pass: `coerce` checks types and declared rules, then `Params.validate()` the rules across
        fields; the method built from the result does not check them again."""
        values = coerce(dataclass_specs(cls.Params), dict(values or {}), owner=cls.name, kind="method",
                        where=where)
        params = cls._validated(cls.Params(**values), where)
        _mark_checked(params)
        return params

    @classmethod
    def checked_params(cls, params: Any, where: str = "") -> Any:
        """`params` after checking the declared rules of every field and `Params.validate()`."""
        check_values(dataclass_specs(type(params)), {f.name: getattr(params, f.name) for f in fields(params)},
                     owner=cls.name, where=where)
        return cls._validated(params, where)

    @classmethod
    def _validated(cls, params: Any, where: str) -> Any:
        """`params` after `Params.validate()` (the rules across fields)."""
        validate = getattr(params, "validate", None)
        if callable(validate):
            try:
                validate()
            except ValueError as exc:
                raise ValueError(f"{where + ': ' if where else ''}{cls.name}: {exc}") from None
        return params

    @classmethod
    def needs_for(cls, params: dict[str, Any]) -> frozenset[str]:
        """What a cell with these parameters (a suite's canonical values) needs: `needs`, plus what a
        subclass declares for some parameter values only."""
        return frozenset(cls.needs)

    @classmethod
    def input_digests(cls, params: dict[str, Any], atlas_path: str) -> dict[str, str]:
        """Digests of files besides the atlas that these params make the method read (they join the
        cell's key, so that a refitted file recomputes the cells that use it); none by default."""
        return {}

    def check(self, observation: Observation, context: Context) -> None:
        """Raise ObservationError if this method cannot handle the observation, MethodUnavailable if
        a resource is missing (before any work)."""
        if "normals" in self.needs and observation.normals is None:
            raise ObservationError(
                f"method {self.name!r} needs oriented normals but the observation has none; "
                "use a scenario with normals='oracle' or normals='estimated'"
            )
        if "atlas" in self.needs and context.atlas is None:
            raise MethodUnavailable(f"method {self.name!r} needs a shape atlas but none was loaded")
        if "truth" in self.needs and context.truth is None:
            raise MethodUnavailable(f"method {self.name!r} is a reference that needs the ground-truth shape")

    def run(self, observation: Observation, context: Context) -> Reconstruction:
        """`check()`, then `fit()`, then validate what it returned (final: subclasses implement `fit`).

        ObservationError and MethodUnavailable come only from `check()`, before any work (a caller
        treats them as a refusal, e.g. a skipped cell); raised later by `fit()` they become a
        RuntimeError, since a refusal after work has started is a bug of the method.
        """
        self.check(observation, context)
        try:
            reconstruction = self.fit(observation, context)
        except (ObservationError, MethodUnavailable) as exc:
            raise RuntimeError(f"method {self.name!r} refused the observation inside fit() "
                               f"({type(exc).__name__}: {exc}); refusals belong in check()") from exc
        self._validate_result(reconstruction)
        return reconstruction

    def _validate_result(self, rec: Any) -> None:
        """Refuse a fit result that is no Reconstruction, covers no valid surface or has non-scalar diagnostics."""
        who = f"method {self.name or type(self).__name__!r}"
        if not isinstance(rec, Reconstruction):
            raise TypeError(f"{who}: fit() returned {type(rec).__name__}, not a Reconstruction")
        covers = tuple(getattr(rec, "covers", ()))
        if not covers:
            raise ValueError(f"{who}: the reconstruction covers no surface; refuse such an observation "
                             "in check() instead")
        bad = [s for s in covers if isinstance(s, bool) or not isinstance(s, (int, np.integer))
               or not 0 <= s < len(SURFACES)]
        if bad or len(set(covers)) != len(covers):
            raise ValueError(f"{who}: covers {covers!r} must list distinct surface indices 0..{len(SURFACES) - 1}")
        for key, val in rec.diagnostics.items():
            if not (val is None or isinstance(val, (str, bool, int, float, np.generic))
                    or (isinstance(val, np.ndarray) and val.ndim == 0)):
                raise TypeError(f"{who}: diagnostic {key!r} is a {type(val).__name__}, not a scalar; "
                                "put arrays into reconstruction.artifacts")

    @abc.abstractmethod
    def fit(self, observation: Observation, context: Context) -> Reconstruction:
        """Reconstruct the heart from the observation (called by `run()` after `check()`)."""
