"""Hearts drawn from an atlas itself: the well-specified control.

Dataset `atlas-<name>` (one per shipped atlas): shape `draw-i` (i < N_DRAWS; split "test" holds the
first TEST_DRAWS, "all" every one) is the atlas's own shape at a latent code z* drawn from its data
prior N(mu, Sigma) with a seed of its id. The ground truth is the atlas
function itself, S(x, z*) (`AtlasShape.sdf`), so a sampler run on observations of it (the
`implicit_points` scenario: s_k = S(x_k, z*) + N(0, sigma^2)) meets the model it assumes, and any
miscalibration it shows is inference error, not model misfit.

A draw whose four level sets do not all close inside the atlas's box at MESH_RESOLUTION is redrawn
(the next seed of the same id): the control needs meshes to place observed points on. Built
shapes are cached on disk beside the cohort (`$SHAPEUQ_CACHE/atlas-draws/<atlas and prior digests>/`).
The shape keeps what simulation-based calibration needs in `params`: `latent` (z*), the prior's
mean and the SBC directions (`sbc_directions`: unit rows, largest training variance first).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from shapeuq.core import salts
from shapeuq.core.registry import DATASETS
from shapeuq.core.types import SURFACES, surface_index
from shapeuq.datasets.shape import Shape

N_DRAWS = 128  # split "all": enough replicates for a control with power (>= 100)
TEST_DRAWS = 24  # split "test": the first ones
MESH_RESOLUTION = 96
SBC_DIRECTIONS = 8
MAX_REDRAWS = 50


class AtlasShape(Shape):
    """Four marching-cubes meshes of S(., z*) whose signed distance is the atlas function itself."""

    def __init__(self, id: str, atlas: Any, z: np.ndarray, vertices: list[np.ndarray], faces: list[np.ndarray],
                 params: dict[str, Any]):
        super().__init__(id=id, vertices=vertices, faces=faces, params=params)
        self.atlas = atlas
        self.z = np.asarray(z, dtype=np.float32)

    def sdf(self, points: np.ndarray, surface: int | str) -> np.ndarray:
        """S(x, z*) of one surface (mm, float64): the truth of the control is the model's own function."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            return np.zeros(0)
        return self.atlas.sdf_mm_numpy(pts, self.z)[:, surface_index(surface)].astype(np.float64)

    def sdf_all(self, points: np.ndarray) -> np.ndarray:
        return self.atlas.sdf_mm_numpy(np.asarray(points, dtype=np.float64).reshape(-1, 3), self.z).astype(np.float64)

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state["atlas"] = None  # the network does not travel; reloaded by name on unpickling
        return state

    def __setstate__(self, state: dict) -> None:
        from shapeuq.methods.deepsdf.atlas import load_atlas

        self.__dict__.update(state)
        self.atlas = load_atlas(self.params["atlas"])


def principal_directions(cov: np.ndarray, k: int = SBC_DIRECTIONS) -> np.ndarray:
    """(k, D) unit eigenvectors of a covariance, largest eigenvalue first (sign: largest entry positive)."""
    w, v = np.linalg.eigh(np.asarray(cov, dtype=np.float64))
    dirs = v[:, np.argsort(-w)[:k]].T
    signs = np.sign(dirs[np.arange(len(dirs)), np.argmax(np.abs(dirs), axis=1)])
    return dirs * signs[:, None]


def sbc_directions(training_latents: np.ndarray, k: int = SBC_DIRECTIONS) -> np.ndarray:
    """The control's SBC directions: the leading eigenvectors of the training latents' sample
    covariance (divisor N), at most N - 1 of them (the rest of its spectrum is 0).

    Every data-prior candidate (shrinkage, PPCA) keeps these eigenvectors and their order, and the
    sample spectrum separates them where a shrunk or PPCA spectrum may tie; sign as in
    `principal_directions`.
    """
    x = np.asarray(training_latents, dtype=np.float64)
    xc = x - x.mean(axis=0)
    return principal_directions(xc.T @ xc / len(x), min(int(k), len(x) - 1, x.shape[1]))


class AtlasDraws:
    """Registered dataset of N_DRAWS shapes drawn from one atlas's data prior (see module docstring)."""

    split_names = ("test", "all")

    def __init__(self, atlas_name: str, seed: int = 0):
        self.atlas_name = atlas_name
        self.seed = seed
        self._shapes: dict[str, AtlasShape] = {}

    @property
    def version(self) -> str:
        """The atlas checkpoint's sha256 (first 16 hex) and its prior file's (first 8, see
        `prior_fit.prior_digests`), with the number of SBC directions: the draws come from that
        prior, so another atlas or another prior is another dataset."""
        from shapeuq.methods.deepsdf.atlas import resolve
        from shapeuq.methods.deepsdf.prior_file import prior_digests

        path = Path(resolve(self.atlas_name))
        if not path.is_file():
            return f"atlas-{self.atlas_name}-missing"
        prior = prior_digests(path)["prior_sha256"][:8]
        return (f"atlas-{self.atlas_name}-{hashlib.sha256(path.read_bytes()).hexdigest()[:16]}"
                f"-prior-{prior}-sbc{SBC_DIRECTIONS}")

    @property
    def description(self) -> str:
        return (f"{N_DRAWS} shapes S(., z*) (split test: the first {TEST_DRAWS}) of the {self.atlas_name!r} atlas at "
                "latent codes z* drawn from its data "
                "prior; the truth is the atlas itself (the well-specified control; ids draw-0..)")

    def ids(self, split: str = "test") -> list[str]:
        if split not in self.split_names:
            raise ValueError(f"dataset atlas-{self.atlas_name} has splits {', '.join(self.split_names)}, got {split!r}")
        return [f"draw-{i}" for i in range(TEST_DRAWS if split == "test" else N_DRAWS)]

    def load(self, shape_id: str) -> AtlasShape:
        """The shape, from memory, the on-disk cache (keyed by the atlas's digest) or built anew."""
        if shape_id not in self._shapes:
            self._shapes[shape_id] = self._cached(shape_id)
        return self._shapes[shape_id]

    def _cached(self, shape_id: str) -> AtlasShape:
        from shapeuq.datasets.cohort import atomic_savez, cache_dir
        from shapeuq.methods.deepsdf.atlas import load_atlas

        path = cache_dir() / "atlas-draws" / f"{self.version}-r{MESH_RESOLUTION}-seed{self.seed}" / f"{shape_id}.npz"
        if path.is_file():
            try:
                with np.load(path) as data:
                    arrays = {k: data[k] for k in data.files}
                params = {"latent": arrays["latent"], "prior_mean": arrays["prior_mean"],
                          "sbc_directions": arrays["sbc_directions"], "atlas": self.atlas_name,
                          "redraws": int(arrays["redraws"])}
                return AtlasShape(shape_id, load_atlas(self.atlas_name), arrays["latent"].astype(np.float32),
                                  [arrays[f"v{s}"] for s in range(len(SURFACES))],
                                  [arrays[f"f{s}"] for s in range(len(SURFACES))], params)
            except (OSError, KeyError, ValueError):
                path.unlink(missing_ok=True)  # a broken cache file is rebuilt
        shape = self._build(shape_id)
        atomic_savez(path, latent=shape.params["latent"], prior_mean=shape.params["prior_mean"],
                      sbc_directions=shape.params["sbc_directions"], redraws=np.int64(shape.params["redraws"]),
                      **{f"v{s}": shape.vertices[s] for s in range(len(SURFACES))},
                      **{f"f{s}": shape.faces[s] for s in range(len(SURFACES))})
        return shape

    def _build(self, shape_id: str) -> AtlasShape:
        from shapeuq.methods.deepsdf.atlas import load_atlas

        if shape_id not in self.ids("all"):
            raise KeyError(f"unknown shape {shape_id!r} in dataset atlas-{self.atlas_name}; ids are draw-0..draw-{N_DRAWS - 1}")
        index = int(shape_id.split("-")[1])
        atlas = load_atlas(self.atlas_name)
        mean, cov = atlas.prior("data")
        chol = np.linalg.cholesky(np.asarray(cov, dtype=np.float64))
        for attempt in range(MAX_REDRAWS):
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, index, attempt, salts.ATLAS_DRAW]))
            z = (np.asarray(mean, dtype=np.float64) + chol @ rng.standard_normal(atlas.latent_dim)).astype(np.float32)
            try:
                meshes = [atlas.mesh(z, s, MESH_RESOLUTION) for s in range(len(SURFACES))]
            except ValueError:  # a level set open at the box or empty: redraw
                continue
            params = {"latent": z.astype(np.float64), "prior_mean": np.asarray(mean, dtype=np.float64),
                      "sbc_directions": sbc_directions(atlas.training_latents), "atlas": self.atlas_name, "redraws": attempt}
            return AtlasShape(shape_id, atlas, z, [m[0] for m in meshes], [m[1] for m in meshes], params)
        raise ValueError(f"atlas {self.atlas_name!r}: {MAX_REDRAWS} data-prior draws for {shape_id} all give a level "
                         "set that is open or empty in the atlas's box; the atlas is too rough for the control")


for _name in ("default", "tiny"):
    DATASETS.add(f"atlas-{_name}", AtlasDraws(_name), where=__file__)
