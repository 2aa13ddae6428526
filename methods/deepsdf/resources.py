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
from typing import Any, Callable

from shapeuq.core.digest import file_sha256
from shapeuq.core.registry import resource
from shapeuq.methods.deepsdf.misfit_model import MisfitModels, misfit_path, missing_models
from shapeuq.methods.deepsdf.predictive_calibration import Calibrations, calibration_path, missing_calibration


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


class _FileBesideAtlas:
    """A file fitted beside an atlas's checkpoint, given by three functions of its module:
    `path_of(atlas_path)`, `missing_of(spec, atlas_path)` (why it is not there, naming the command that
    writes it; None when it is) and `parse(spec, atlas_path)` (the parsed file)."""

    path_of: Callable[[Path], Path]
    missing_of: Callable[[str, Path], str | None]
    parse: Callable[[str, Path], Any]

    @classmethod
    def path(cls, spec: str) -> Path:
        return cls.path_of(AtlasResource.path(spec))

    @classmethod
    def digest(cls, spec: str) -> str:
        """sha256 of the file, "missing" when it is not there."""
        path = cls.path(spec)
        return file_sha256(path) if path.is_file() else "missing"

    @classmethod
    def missing(cls, spec: str) -> str | None:
        """Why the file is not there, naming the command that writes it; None when it is."""
        return cls.missing_of(spec, AtlasResource.path(spec))

    @classmethod
    def load(cls, spec: str) -> Any:
        """The parsed file; MethodUnavailable, naming the fix, when it is missing."""
        return cls.parse(spec, AtlasResource.path(spec))


@resource("misfit")
class MisfitResource(_FileBesideAtlas):
    """The misfit models of an atlas: `<atlas>.misfit.json` beside its checkpoint (`shapeuq fit-misfit`),
    loaded as `MisfitModels`."""

    path_of, missing_of, parse = staticmethod(misfit_path), staticmethod(missing_models), MisfitModels


@resource("calibration")
class CalibrationResource(_FileBesideAtlas):
    """The predictive calibrations of an atlas: `<atlas>.calibration.json` beside its checkpoint
    (`shapeuq calibrate`), loaded as `Calibrations`."""

    path_of, missing_of, parse = staticmethod(calibration_path), staticmethod(missing_calibration), Calibrations
