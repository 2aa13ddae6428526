"""A misfit-aware predictive: S(x, z) + e(x), e a zero-mean Gaussian field whose variance depends on x.

The latent posterior only knows what the atlas can represent; on a real heart the atlas's misfit
dominates the error, and it is larger where the data are far (the RV seen from LV points) and on
some surfaces more than others. The field e models it. Its variance at a query point x is

    v(x) = exp(a_{j} + b log(1 + d(x) / D0) + c log(sigma(x) + S0) + g . u(x) + h . u(x)^2
               + k log(rho + S0)),

j the surface, d(x) the distance (mm) to the nearest observed point, sigma(x) the latent
predictive's own std at x, u(x) = (x - centre) / scale the position in the atlas's normalised
frame (where in the heart the atlas tends to misfit: base, apex, septum), u^2 elementwise, and rho
the RMS residual of the posterior mean at the observed points, s_k - S(x_k, z-bar) (one number per
fit: an atlas that cannot fit the data it sees misfits elsewhere too, which is what should widen
the predictive on a heart unlike the training hearts). theta = (a_0..a_3, b, c, g_1..g_3,
h_1..h_3, k) is fitted by maximum likelihood,

    max_theta  sum_i log N(r_i; 0, sigma_i^2 + v_theta(x_i)),   r_i = truth_i - mean_i,

on a method's own fits to sparse observations of validation hearts (the cohort's `val` split:
neither trains the atlas nor is tested), at the evaluation points of the `calibration` metric
(`shapeuq fit-misfit` collects them). Only the marginal variance is modelled (every metric here is
pointwise); draws of e are independent across points.

One model per (method, likelihood, prior, noise inference), stored beside the atlas checkpoint as
`<atlas>.misfit.json` with its provenance (atlas sha256, cohort version, validation ids, scenarios,
points, log-likelihood). A method asked for `predictive="misfit"` without a model is unavailable
and says which command fits it.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from shapeuq.core.digest import file_sha256
from shapeuq.core.types import SURFACES, MethodUnavailable

D0_MM = 10.0   # distance scale of the data-distance feature
S0_MM = 0.05   # floor of the posterior-std feature (a MAP's std is 0)
N_THETA = len(SURFACES) + 2 + 6 + 1


def features(dist: np.ndarray, post_std: np.ndarray, surface: np.ndarray, position: np.ndarray,
             fit_rms: np.ndarray | float) -> np.ndarray:
    """Design matrix (K, 13): one-hot surface, log(1 + d / D0), log(sigma + S0), u, u^2, log(rho + S0)
    (`position` u: (K, 3) points in the atlas's normalised frame; `fit_rms` rho: one value or one per point)."""
    d = np.asarray(dist, dtype=np.float64).reshape(-1)
    s = np.asarray(post_std, dtype=np.float64).reshape(-1)
    j = np.asarray(surface, dtype=np.int64).reshape(-1)
    u = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    if not (len(d) == len(s) == len(j) == len(u)):
        raise ValueError(f"need one distance, std, surface and position per point, got {len(d)}, {len(s)}, "
                         f"{len(j)}, {len(u)}")
    x = np.zeros((len(d), N_THETA))
    x[np.arange(len(d)), j] = 1.0
    k = len(SURFACES)
    x[:, k] = np.log1p(d / D0_MM)
    x[:, k + 1] = np.log(s + S0_MM)
    x[:, k + 2:k + 5] = u
    x[:, k + 5:k + 8] = u * u
    x[:, k + 8] = np.log(np.broadcast_to(np.asarray(fit_rms, dtype=np.float64), d.shape) + S0_MM)
    return x


def negative_log_likelihood(theta: np.ndarray, x: np.ndarray, residual: np.ndarray,
                            post_std: np.ndarray) -> tuple[float, np.ndarray]:
    """(mean negative log-likelihood, its gradient) of the residuals under N(0, sigma^2 + exp(x theta))."""
    v = np.exp(x @ theta)
    total = np.asarray(post_std, dtype=np.float64) ** 2 + v
    r2 = np.asarray(residual, dtype=np.float64) ** 2
    nll = 0.5 * np.mean(np.log(2 * np.pi * total) + r2 / total)
    dnll_dv = 0.5 * (1.0 / total - r2 / total**2)
    return float(nll), (x * (dnll_dv * v)[:, None]).mean(axis=0)


@dataclass
class MisfitModel:
    """theta of v(x) (see module docstring) and where it came from."""

    theta: np.ndarray
    provenance: dict[str, Any] = field(default_factory=dict)

    def variance(self, dist: np.ndarray, post_std: np.ndarray, surface: np.ndarray | int,
                 position: np.ndarray, fit_rms: np.ndarray | float) -> np.ndarray:
        """v(x) in mm^2 at points with these features (surface: one index for all, or one per point;
        position: normalised atlas-frame coordinates, see `normalised`; fit_rms: see `fit_residual_rms`)."""
        s = np.broadcast_to(np.asarray(surface), np.shape(dist))
        return np.exp(features(dist, post_std, s, position, fit_rms) @ self.theta)

    def to_json(self) -> dict[str, Any]:
        return {"theta": [float(t) for t in self.theta], "d0_mm": D0_MM, "s0_mm": S0_MM, **self.provenance}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> MisfitModel:
        if data.get("d0_mm") != D0_MM or data.get("s0_mm") != S0_MM or len(data.get("theta", ())) != N_THETA:
            raise ValueError("misfit model has other features than this code; refit it with `shapeuq fit-misfit`")
        prov = {k: v for k, v in data.items() if k not in ("theta", "d0_mm", "s0_mm")}
        return cls(np.asarray(data["theta"], dtype=np.float64), prov)


def normalised(atlas: Any, points_mm: np.ndarray) -> np.ndarray:
    """Points in the atlas's normalised frame, (x - centre) / scale (the network's own input frame)."""
    return (np.asarray(points_mm, dtype=np.float64) - atlas.center) / atlas.scale


def fit_residual_rms(mean_at_observed: np.ndarray, targets: np.ndarray) -> float:
    """rho: RMS of s_k - (posterior mean at x_k) over the observed points (mm)."""
    r = np.asarray(targets, dtype=np.float64) - np.asarray(mean_at_observed, dtype=np.float64)
    return float(np.sqrt(np.mean(r * r)))


def fit_misfit(residual: np.ndarray, post_std: np.ndarray, dist: np.ndarray, surface: np.ndarray,
               position: np.ndarray, fit_rms: np.ndarray, provenance: dict[str, Any] | None = None) -> MisfitModel:
    """Maximum-likelihood theta (L-BFGS on the exact gradient) from per-point residuals and features."""
    from scipy.optimize import minimize

    r = np.asarray(residual, dtype=np.float64).reshape(-1)
    s = np.asarray(post_std, dtype=np.float64).reshape(-1)
    if len(r) < 4 * N_THETA:
        raise ValueError(f"fitting the misfit model needs at least {4 * N_THETA} points, got {len(r)}")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(s))):
        raise ValueError("residuals and stds must be finite")
    x = features(dist, s, surface, position, fit_rms)
    theta0 = np.zeros(N_THETA)
    theta0[:len(SURFACES)] = np.log(max(np.mean(r * r), 1e-6))
    res = minimize(negative_log_likelihood, theta0, args=(x, r, s), jac=True, method="L-BFGS-B",
                   options={"maxiter": 500, "gtol": 1e-9})
    if not np.all(np.isfinite(res.x)):
        raise ValueError(f"the misfit fit did not converge: {res.message}")
    prov = dict(provenance or {})
    prov.update(points=int(len(r)), mean_log_likelihood=float(-res.fun), converged=bool(res.success))
    return MisfitModel(res.x, prov)


# --- storage beside the atlas ------------------------------------------------------------------

def model_key(method: str, params: Any) -> str:
    """The configuration a misfit model belongs to: method, likelihood, prior, noise inference."""
    return (f"{method}|likelihood={params.likelihood}|prior={params.prior}|"
            f"infer_noise={str(bool(params.infer_noise)).lower()}")


def misfit_path(atlas_path: str | Path) -> Path:
    p = Path(atlas_path)
    return p.with_name(p.stem + ".misfit.json")


def save_models(atlas_path: str | Path, models: dict[str, MisfitModel]) -> Path:
    """Write (merge) models into `<atlas>.misfit.json`, each stamped with the atlas's sha256."""
    out = misfit_path(atlas_path)
    data = json.loads(out.read_text()) if out.is_file() else {"models": {}}
    sha = file_sha256(atlas_path)
    for key, model in models.items():
        entry = model.to_json()
        entry.update(atlas_sha256=sha, fitted_at=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"))
        data["models"][key] = entry
    out.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    return out


def input_digests(params: dict[str, Any], atlas_path: str) -> dict[str, str]:
    """{"misfit_sha256": digest of `<atlas>.misfit.json` (or "missing")} when params ask for the misfit predictive."""
    if params.get("predictive") != "misfit":
        return {}
    file = misfit_path(atlas_path)
    return {"misfit_sha256": file_sha256(file) if file.is_file() else "missing"}


def missing_beside(what: str, atlas: str, file: Path, fix: str) -> str | None:
    """Why atlas `atlas` (a shipped name or a checkpoint path) lacks the `what` file fitted beside it,
    with `fix` (the command that writes it); None when the file is there."""
    return None if file.is_file() else f"no {what} for atlas {atlas!r} ({file} is missing); {fix}"


def missing_models(atlas: str, atlas_path: str | Path) -> str | None:
    """Why the atlas has no misfit model file, naming the command that writes it; None when it is there."""
    return missing_beside("misfit model", atlas, misfit_path(atlas_path), _fix(atlas))


def _fix(atlas: str) -> str:
    return (f"fit it with `shapeuq fit-misfit --atlas {atlas}` (runs the method on the cohort's val split); "
            "or use predictive='latent' / 'observation'")


class FittedBesideAtlas:
    """The entries ("models": key -> entry) of one JSON file fitted beside an atlas's checkpoint, parsed
    once: what a file resource gives a cell (`methods/deepsdf/resources.py`; a worker keeps it across
    cells). `atlas` is the suite's spec (a shipped name or a checkpoint path); MethodUnavailable,
    naming the fix, when the file is missing. A subclass names its file (`path_of`), why it may be
    missing (`missing_of`) and the fix (`fix`)."""

    path_of: Callable[[Path], Path]
    missing_of: Callable[[str, Path], str | None]
    fix: Callable[[str], str]

    def __init__(self, atlas: str, atlas_path: str | Path):
        self.atlas, self.atlas_path = str(atlas), Path(atlas_path)
        reason = self.missing_of(self.atlas, self.atlas_path)
        if reason is not None:
            raise MethodUnavailable(reason)
        self.file = self.path_of(self.atlas_path)
        self.entries: dict[str, Any] = json.loads(self.file.read_text())["models"]

    def _entry(self, key: str, what: str, part: str | None = None) -> dict[str, Any]:
        """The entry for `key` (holding `part`, if given); MethodUnavailable naming the fix if there is
        none, or it was fitted for another version of the atlas."""
        entry = self.entries.get(key)
        if entry is None or (part is not None and part not in entry):
            raise MethodUnavailable(f"{self.file} has no {what} for {key}; {self.fix(self.atlas)}")
        if self.atlas_path.is_file() and entry.get("atlas_sha256") != file_sha256(self.atlas_path):
            raise MethodUnavailable(f"the {what} for {key} in {self.file} was fitted for another version "
                                    f"of atlas {self.atlas!r}; {self.fix(self.atlas)}")
        return entry


class MisfitModels(FittedBesideAtlas):
    """The models of one `<atlas>.misfit.json` (the "misfit" resource)."""

    path_of, missing_of, fix = staticmethod(misfit_path), staticmethod(missing_models), staticmethod(_fix)

    def model(self, key: str) -> MisfitModel:
        """The model for `key` (MethodUnavailable, naming the fix, if there is none for this atlas)."""
        return MisfitModel.from_json(self._entry(key, "misfit model"))


def models_beside(atlas: Any) -> MisfitModels:
    """The misfit models beside a loaded atlas's checkpoint (for a caller that builds its own Context)."""
    from shapeuq.methods.deepsdf.atlas import resolve

    return MisfitModels(atlas.name, Path(getattr(atlas, "path", None) or resolve(atlas.name)))


def load_model(atlas: Any, key: str) -> MisfitModel:
    """The model for `key` beside the atlas's checkpoint; MethodUnavailable (naming the fix) if none fits."""
    return models_beside(atlas).model(key)
