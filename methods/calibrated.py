"""Laplace with its predictive calibrated on validation hearts: split-conformal scales, a constant
inflation of the std, and a tempered likelihood (`shapeuq calibrate` fits all three).

- `conformal-laplace`: the Gaussian N(mu(x), (c_j sigma(x))^2), mu and sigma the mean and std of
  the Laplace latent predictive, c_j the split-conformal scale of surface j (`scope="surface"`) or
  one scale for the heart (`scope="heart"`), calibrated on the `val` hearts under the observation's
  scenario. A heart's score is the smallest c at which its central 90 % intervals mu +- z c sigma
  cover >= 90 % of its evaluation points (area-uniform points of the true surfaces, those of
  `calibration_truth`); with n calibration hearts, c is the k-th smallest score,
  k = ceil((n + 1)(1 - alpha)), and for a new heart exchangeable with them
  P(its coverage >= 90 %) >= k / (n + 1) (per surface, or over the pooled points with one scale).
- `inflated-laplace`: N(mu(x), (c sigma(x))^2) with one c, chosen by validation CRPS.
- `tempered-laplace`: Laplace under the likelihood raised to 1/T (the noise variance zeta2 times T),
  T chosen by validation CRPS on a grid; its predictive is the ordinary latent one.

Each reads its calibration from `<atlas>.calibration.json` (`deepsdf.predictive_calibration`; the
"calibration" resource the harness loads once per worker, whose absence marks the cells unavailable),
keyed by every Laplace setting, so a row whose settings differ from the calibrated ones is
unavailable and says which command fits it; the file's sha256 joins the cells' keys.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from shapeuq.core.params import param
from shapeuq.core.registry import method
from shapeuq.core.types import Context, MethodUnavailable, Observation, Predictive, Reconstruction
from shapeuq.methods.laplace import Laplace, LaplaceParams

# the Laplace settings a calibration is keyed by (`spread` makes a deliberately wrong posterior: not calibrated)
BASE_FIELDS = tuple(f.name for f in dataclasses.fields(LaplaceParams) if f.name != "spread")
SCOPES = ("surface", "heart")


@dataclass(frozen=True)
class CalibratedParams(LaplaceParams):
    """The Laplace settings the calibration was fitted for (the default suite's under the ordinary
    likelihood and the data prior); its latent predictive only (no noise inference)."""

    n_maps: int = 8
    map_steps: int = 150
    samples: int = 300
    n_predictive: int = 100
    prior: str = "data"
    likelihood: str = "sum"
    predictive: str = param("latent", choices=("latent",), doc="the calibrated predictive is built on the latent one")

    def validate(self) -> None:
        if self.infer_noise:
            raise ValueError("a calibrated predictive is fitted for the latent posterior; set infer_noise = false")
        if self.spread != 1.0:
            raise ValueError("a calibrated predictive rescales the posterior itself; leave spread at 1")


@dataclass(frozen=True)
class ConformalParams(CalibratedParams):
    scope: str = param("surface", choices=SCOPES,
                       doc="'surface': one conformal scale per surface; 'heart': one for all (pooled coverage)")


def laplace_base(params: Any) -> Laplace:
    """The Laplace method these settings wrap."""
    return Laplace(LaplaceParams(**{f: getattr(params, f) for f in BASE_FIELDS}))


def calibration_key(params: Any) -> str:
    from shapeuq.methods.deepsdf.predictive_calibration import base_key

    return base_key("laplace", params, BASE_FIELDS)


class ScaledReconstruction(Reconstruction):
    """A base reconstruction's predictive as the Gaussian N(mean, (scale_j std)^2) per surface j;
    its meshes are the base's (the scale changes the spread, not the shape)."""

    def __init__(self, base: Reconstruction, scales: np.ndarray, diagnostics: dict[str, Any]):
        super().__init__(base.covers, {**base.diagnostics, **diagnostics}, base.artifacts)
        self.base = base
        self.scales = np.asarray(scales, dtype=np.float64).reshape(-1)
        if self.scales.shape != (4,) or not np.all(np.isfinite(self.scales)) or np.any(self.scales <= 0):
            raise ValueError(f"need four finite positive scales (one per surface), got {self.scales}")
        self.share_meshes(base)

    def _predictive(self, points: np.ndarray, surface: int) -> Predictive:
        pred = self.base.predictive(points, surface)
        return Predictive(mean=pred.mean, std=self.scales[surface] * pred.std)

    def _mesh(self, surface: int, resolution: int | None):
        return self.base.mesh(surface, resolution)


class _CalibratedLaplace(Laplace):
    """Laplace that also needs its calibration (resource "calibration", in `Context.calibration`, or
    the file beside `context.atlas` for a caller that builds its own Context); its check finds the
    entry (MethodUnavailable before any work)."""

    part = ""

    @classmethod
    def needs_for(cls, params: dict[str, Any]) -> frozenset[str]:
        return super().needs_for(params) | {"calibration"}

    def calibration(self, observation: Observation, context: Context) -> dict[str, Any]:
        from shapeuq.methods.deepsdf.predictive_calibration import calibrations_beside

        found = context.calibration if context.calibration is not None else calibrations_beside(context.atlas)
        return found.entry(calibration_key(self.params), self.part)

    def check(self, observation: Observation, context: Context) -> None:
        super().check(observation, context)
        self.calibration(observation, context)

    @classmethod
    def input_digests(cls, params: dict[str, Any], atlas_path: str) -> dict[str, str]:
        from shapeuq.methods.deepsdf.predictive_calibration import input_digests

        return {**super().input_digests(params, atlas_path), **input_digests(atlas_path)}


@method("conformal-laplace")
class ConformalLaplace(_CalibratedLaplace):
    """Laplace's latent predictive rescaled by split-conformal scales from the val hearts (needs the
    atlas and `<atlas>.calibration.json`; see the module docstring for the guarantee)."""

    Params = ConformalParams
    version = "1"
    part = "conformal"

    def calibration(self, observation: Observation, context: Context) -> dict[str, Any]:
        from shapeuq.methods.deepsdf.predictive_calibration import COMMAND, scenario_key

        entry = super().calibration(observation, context)
        key = scenario_key(observation.scenario, observation.params)
        found = entry["scenarios"].get(key)
        if found is None:
            raise MethodUnavailable(f"the conformal calibration holds for the scenarios it was calibrated on "
                                    f"({', '.join(sorted(entry['scenarios']))}), not {key}; use one of them or "
                                    f"add the scenario to `{COMMAND}`")
        return found

    def fit(self, observation: Observation, context: Context):
        cal = self.calibration(observation, context)
        part = cal[self.params.scope]
        scales = np.asarray(part["scales"] if self.params.scope == "surface" else [part["scale"]] * 4)
        base = laplace_base(self.params).fit(observation, context)
        return ScaledReconstruction(base, scales, {
            "conformal_k": int(cal["k"]), "conformal_n": int(cal["n"]), "conformal_guarantee": float(cal["guarantee"]),
            **{f"conformal_scale_{j}": float(c) for j, c in enumerate(scales)}})


@method("inflated-laplace")
class InflatedLaplace(_CalibratedLaplace):
    """Laplace's latent predictive with its std times one constant chosen by validation CRPS (needs
    the atlas and `<atlas>.calibration.json`)."""

    Params = CalibratedParams
    version = "1"
    part = "inflation"

    def fit(self, observation: Observation, context: Context):
        scale = float(self.calibration(observation, context)["scale"])
        base = laplace_base(self.params).fit(observation, context)
        return ScaledReconstruction(base, np.full(4, scale), {"inflation": scale})


@method("tempered-laplace")
class TemperedLaplace(_CalibratedLaplace):
    """Laplace under the tempered likelihood (zeta2 times the temperature chosen by validation CRPS;
    needs the atlas and `<atlas>.calibration.json`); the latent predictive of that posterior."""

    Params = CalibratedParams
    version = "1"
    part = "temperature"

    def fit(self, observation: Observation, context: Context):
        temperature = float(self.calibration(observation, context)["temperature"])
        tempered = dataclasses.replace(laplace_base(self.params).params, zeta2=self.params.zeta2 * temperature)
        rec = Laplace(tempered).fit(observation, context)
        rec.diagnostics.update(temperature=temperature, zeta2_tempered=tempered.zeta2)
        return rec
