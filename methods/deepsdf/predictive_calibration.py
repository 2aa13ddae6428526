"""Calibrations of a DeepSDF method's predictive fitted on validation hearts, stored beside the atlas.

`<atlas>.calibration.json` holds, per base configuration (`base_key`: the method and every setting
that shapes its latent predictive), what `shapeuq calibrate` fitted on the cohort's `val` hearts:
the split-conformal scales (per observation scenario: the calibration holds only for the scenario
it was calibrated on), the constant inflation of the predictive std and the temperature of the
likelihood, each with its provenance and the leave-one-heart-out comparison. The methods of
`methods/calibrated.py` read it; its sha256 joins their cells' keys (`input_digests`).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from shapeuq.core.digest import file_sha256
from shapeuq.core.types import MethodUnavailable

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
    """{"calibration_sha256": digest of `<atlas>.calibration.json` (or "missing")}."""
    file = calibration_path(atlas_path)
    return {"calibration_sha256": file_sha256(file) if file.is_file() else "missing"}


_FILES: dict[str, dict[str, Any]] = {}


def _entries(file: Path) -> dict[str, Any]:
    """The entries of a calibration file, parsed once per version of the file."""
    digest = file_sha256(file)
    if digest not in _FILES:
        _FILES[digest] = json.loads(file.read_text())["models"]
    return _FILES[digest]


def load_entry(atlas: Any, key: str, part: str) -> dict[str, Any]:
    """The `part` ("conformal", "inflation", "temperature") of the calibration for `key` beside the
    atlas's checkpoint; MethodUnavailable naming the command that fits it when there is none (or it
    was fitted for another version of the atlas)."""
    from shapeuq.methods.deepsdf.atlas import resolve

    path = Path(getattr(atlas, "path", None) or resolve(atlas.name))
    file = calibration_path(path)
    fix = (f"fit it with `{COMMAND} --atlas {atlas.name}` (runs the base method on the cohort's val hearts), "
           "or use the base method")
    if not file.is_file():
        raise MethodUnavailable(f"no predictive calibration for atlas {atlas.name!r} ({file} is missing); {fix}")
    entry = _entries(file).get(key)
    if entry is None or part not in entry:
        raise MethodUnavailable(f"{file} has no {part} calibration for {key}; {fix}")
    if path.is_file() and entry.get("atlas_sha256") != file_sha256(path):
        raise MethodUnavailable(f"the calibration for {key} in {file} was fitted for another version of atlas "
                                f"{atlas.name!r}; {fix}")
    return entry[part]
