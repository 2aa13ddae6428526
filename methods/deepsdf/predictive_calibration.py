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
from shapeuq.methods.deepsdf.misfit_model import missing_beside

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


class Calibrations:
    """The entries of one `<atlas>.calibration.json`, parsed once: what the "calibration" resource gives
    a cell (`methods/deepsdf/resources.py`; a worker keeps it across cells). `atlas` is the suite's spec
    (a shipped name or a checkpoint path); MethodUnavailable, naming the fix, when the file is missing."""

    def __init__(self, atlas: str, atlas_path: str | Path):
        self.atlas, self.atlas_path = str(atlas), Path(atlas_path)
        reason = missing_calibration(self.atlas, self.atlas_path)
        if reason is not None:
            raise MethodUnavailable(reason)
        self.file = calibration_path(self.atlas_path)
        self.entries: dict[str, Any] = json.loads(self.file.read_text())["models"]

    def entry(self, key: str, part: str) -> dict[str, Any]:
        """The `part` ("conformal", "inflation", "temperature") of the calibration for `key`;
        MethodUnavailable naming the command that fits it when there is none (or it was fitted for
        another version of the atlas)."""
        entry = self.entries.get(key)
        if entry is None or part not in entry:
            raise MethodUnavailable(f"{self.file} has no {part} calibration for {key}; {_fix(self.atlas)}")
        if self.atlas_path.is_file() and entry.get("atlas_sha256") != file_sha256(self.atlas_path):
            raise MethodUnavailable(f"the calibration for {key} in {self.file} was fitted for another version "
                                    f"of atlas {self.atlas!r}; {_fix(self.atlas)}")
        return entry[part]


def calibrations_beside(atlas: Any) -> Calibrations:
    """The calibrations beside a loaded atlas's checkpoint (for a caller that builds its own Context)."""
    from shapeuq.methods.deepsdf.atlas import resolve

    return Calibrations(atlas.name, Path(getattr(atlas, "path", None) or resolve(atlas.name)))
