"""Calibrations of a DeepSDF method's predictive fitted on validation hearts, stored beside the atlas.

`<atlas>.calibration.json` holds, per base configuration (`base_key`: the method and every setting
that shapes its latent predictive), what `shapeuq calibrate` fitted on the cohort's `val` hearts:
the split-conformal scales (per observation scenario: the calibration holds only for the scenario
it was calibrated on), the constant inflation of the predictive std and the temperature of the
likelihood, each with its provenance and the leave-one-heart-out comparison. The methods of
`methods/calibrated.py` read it (the "calibration" resource, `Calibrations`); its sha256 joins their cells' keys (`input_digests`).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from shapeuq.core.digest import file_sha256
from shapeuq.core.types import MethodUnavailable
from shapeuq.methods.deepsdf.misfit_model import FittedBesideAtlas, missing_beside

COMMAND = "shapeuq calibrate"


def calibration_path(atlas_path: str | Path) -> Path:
    p = Path(atlas_path)
    return p.with_name(p.stem + ".calibration.json")


def base_key(method: str, params: Any, fields: tuple[str, ...]) -> str:
    """`method|name=value|...` over `fields` of `params` (sorted): the configuration a calibration belongs to."""
    values = dataclasses.asdict(params) if dataclasses.is_dataclass(params) else dict(params)
    return method + "".join(f"|{k}={json.dumps(values[k], sort_keys=True)}" for k in sorted(fields))


def scenario_key(scenario: str, params: dict[str, Any]) -> str:
    """The observation scenario a conformal calibration holds for: its name and parameters (canonical)."""
    return f"{scenario}{json.dumps(params, sort_keys=True, separators=(',', ':'))}"


def input_digests(atlas_path: str) -> dict[str, str]:
    """{"calibration_sha256": digest of `<atlas>.calibration.json` (or "missing")}: the "calibration"
    resource's digest, the checkpoint's path its spec."""
    file = calibration_path(atlas_path)
    return {"calibration_sha256": file_sha256(file) if file.is_file() else "missing"}


def missing_calibration(atlas: str, atlas_path: str | Path) -> str | None:
    """Why the atlas has no calibration file, naming the command that writes it; None when it is there."""
    return missing_beside("predictive calibration", atlas, calibration_path(atlas_path), _fix(atlas))


def _fix(atlas: str) -> str:
    return (f"fit it with `{COMMAND} --atlas {atlas}` (runs the base method on the cohort's val hearts), "
            "or use the base method")


class Calibrations(FittedBesideAtlas):
    """The entries of one `<atlas>.calibration.json` (the "calibration" resource)."""

    path_of, missing_of, fix = staticmethod(calibration_path), staticmethod(missing_calibration), staticmethod(_fix)

    def entry(self, key: str, part: str) -> dict[str, Any]:
        """The `part` ("conformal", "inflation", "temperature") of the calibration for `key`;
        MethodUnavailable naming the command that fits it when there is none for this atlas."""
        return self._entry(key, f"{part} calibration", part)[part]


def calibrations_beside(atlas: Any) -> Calibrations:
    """The calibrations beside a loaded atlas's checkpoint (for a caller that builds its own Context)."""
    from shapeuq.methods.deepsdf.atlas import resolve

    return Calibrations(atlas.name, Path(getattr(atlas, "path", None) or resolve(atlas.name)))
