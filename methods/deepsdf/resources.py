"""The resources of the DeepSDF methods: "atlas" (the atlas in `Context.atlas`) and "misfit" (the
misfit models fitted beside its checkpoint, in `Context.misfit`, for predictive="misfit") and
"calibration" (the predictive calibrations beside it, in `Context.calibration`, for the calibrated
methods of `methods/calibrated.py`).

The suite's `atlas` (a shipped name or a checkpoint path) is the spec of both. The harness finds these
classes in `core.registry.RESOURCES` (it never imports the atlas code): the suite asks for the
checkpoint's digest (it joins every cell's key) and whether a needed resource is missing (its cells
are then unavailable, with the command that makes it), and a worker loads each one once and keeps it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from shapeuq.core.digest import file_sha256
from shapeuq.core.registry import resource


@resource("atlas")
class AtlasResource:
    """A DeepSDF atlas by name ("tiny", "default", "paper") or checkpoint path."""

    @classmethod
    def path(cls, spec: str) -> Path:
        """The checkpoint file the spec stands for."""
        from shapeuq.methods.deepsdf.atlas import resolve

        return resolve(spec)

    @classmethod
    def digest(cls, spec: str) -> str:
        """sha256 of the checkpoint; "missing" for a shipped name whose file is not there (its cells then
        say how to train it); ValueError for anything else that is no checkpoint."""
        from shapeuq.methods.deepsdf.atlas import CHECKPOINT_DIR, NAMED

        path = cls.path(spec)
        if not path.is_file():
            if spec in NAMED:
                return "missing"
            raise ValueError(f"unknown atlas {spec!r}: no checkpoint file at {path}; allowed: "
                             f"{', '.join(NAMED)} (shipped in {CHECKPOINT_DIR}) or the path of a "
                             ".safetensors file written by `shapeuq train-atlas`")
        return file_sha256(path)

    @classmethod
    def load(cls, spec: str) -> Any:
        """The atlas (MethodUnavailable, naming the command that trains it, when it is missing)."""
        from shapeuq.methods.deepsdf.atlas import load_atlas

        return load_atlas(spec)


@resource("misfit")
class MisfitResource:
    """The misfit models of an atlas: `<atlas>.misfit.json` beside its checkpoint (`shapeuq fit-misfit`)."""

    @classmethod
    def path(cls, spec: str) -> Path:
        from shapeuq.methods.deepsdf.misfit_model import misfit_path

        return misfit_path(AtlasResource.path(spec))

    @classmethod
    def digest(cls, spec: str) -> str:
        """sha256 of the model file, "missing" when it is not there."""
        path = cls.path(spec)
        return file_sha256(path) if path.is_file() else "missing"

    @classmethod
    def missing(cls, spec: str) -> str | None:
        """Why the model file is not there, naming `shapeuq fit-misfit`; None when it is."""
        from shapeuq.methods.deepsdf.misfit_model import missing_models

        return missing_models(spec, AtlasResource.path(spec))

    @classmethod
    def load(cls, spec: str) -> Any:
        """The parsed models (`MisfitModels`); MethodUnavailable, naming the fix, when the file is missing."""
        from shapeuq.methods.deepsdf.misfit_model import MisfitModels

        return MisfitModels(spec, AtlasResource.path(spec))


@resource("calibration")
class CalibrationResource:
    """The predictive calibrations of an atlas: `<atlas>.calibration.json` beside its checkpoint
    (`shapeuq calibrate`)."""

    @classmethod
    def path(cls, spec: str) -> Path:
        from shapeuq.methods.deepsdf.predictive_calibration import calibration_path

        return calibration_path(AtlasResource.path(spec))

    @classmethod
    def digest(cls, spec: str) -> str:
        """sha256 of the calibration file, "missing" when it is not there."""
        path = cls.path(spec)
        return file_sha256(path) if path.is_file() else "missing"

    @classmethod
    def missing(cls, spec: str) -> str | None:
        """Why the calibration file is not there, naming `shapeuq calibrate`; None when it is."""
        from shapeuq.methods.deepsdf.predictive_calibration import missing_calibration

        return missing_calibration(spec, AtlasResource.path(spec))

    @classmethod
    def load(cls, spec: str) -> Any:
        """The parsed calibrations (`Calibrations`); MethodUnavailable, naming the fix, when the file is missing."""
        from shapeuq.methods.deepsdf.predictive_calibration import Calibrations

        return Calibrations(spec, AtlasResource.path(spec))
