"""The trained shape atlas: network + coordinate normalisation + training latents, in mm.

x_norm = (x_mm - center) / scale and sdf_mm = scale * S_theta(x_norm, z). `load_atlas("default")`
loads the committed checkpoint (cached per process); the benchmark never trains silently.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from shapeuq.core.types import SURFACES, MethodUnavailable, surface_index
from shapeuq.methods.deepsdf.checkpoint import load_checkpoint
from shapeuq.methods.deepsdf.covariance import candidate, ledoit_wolf_weight
from shapeuq.methods.deepsdf.jax_net import jax_forward, to_jax_params
from shapeuq.methods.deepsdf.level_grid import level_grid
from shapeuq.methods.deepsdf.network import SDFNet

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
NAMED = ("tiny", "default", "paper")
_CHUNK_FLOATS = 1 << 22  # hidden activations per batch in numpy evaluation (~16 MB of float32)
_JAX_ROWS = 1 << 13  # (latent, point) pairs per jitted batch: 8 MB of activations at width 256 stay in cache
ENGINES = ("auto", "jax", "torch")
MESH_MARGIN_MM = 10.0  # room beyond the outermost observed point: an RV endocardial contour's epicardium and its closing


def _pow2_floor(n: float) -> int:
    return 1 << max(0, int(np.floor(np.log2(max(n, 1)))))


def _pow2_ceil(n: int) -> int:
    return 1 << max(0, int(np.ceil(np.log2(max(n, 1)))))


def jax_chunk(n_points: int, n_latents: int, rows: int = _JAX_ROWS) -> int:
    """Points per jitted batch: a power of two (few distinct compiles), about `rows` / `n_latents`,
    but no larger than needed for `n_points` (small queries are not padded to a full batch)."""
    return max(1, min(_pow2_floor(rows / max(n_latents, 1)), _pow2_ceil(n_points)))


def ledoit_wolf(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Mean, Ledoit-Wolf (2004) shrunk covariance towards (trace/D) I, and the shrinkage weight.

    With N = 60 training latents in D = 64 dimensions the sample covariance is singular; the
    Ledoit-Wolf weight minimises the expected Frobenius error and makes it well conditioned.
    """
    weight = ledoit_wolf_weight(x)
    mean, cov = candidate(x, {"kind": "shrinkage", "weight": weight})
    return mean, cov, weight


def largest_interior(vol: np.ndarray, name: str, bounds: np.ndarray) -> np.ndarray:
    """The grid with every interior region but the largest made exterior.

    A surface of the heart is one closed sheet; small negative blobs elsewhere (the network's
    extrapolation far from the training data) are dropped. If the largest region reaches the box
    boundary the level set is open there, which is an error.
    """
    from scipy import ndimage

    labels, n = ndimage.label(vol < 0)
    sizes = np.bincount(labels.ravel())[1:]
    main = int(np.argmax(sizes)) + 1
    inside = labels == main
    border = [inside[0], inside[-1], inside[:, 0], inside[:, -1], inside[:, :, 0], inside[:, :, -1]]
    if any(b.any() for b in border):
        raise ValueError(f"the {name} level set is open: it reaches the boundary of the box "
                         f"{bounds.tolist()}; pass larger bounds (or the latent code is implausible)")
    if n == 1:
        return vol
    out = vol.copy()
    out[(labels > 0) & ~inside] = np.abs(vol).max()
    return out


class Atlas:
    """A trained DeepSDF atlas of the four surfaces, with a millimetre API (see module doc)."""

    n_surfaces = len(SURFACES)
    engine = "auto"  # the default engine of `sdf_mm_numpy` (predictives): see there
    #: the engine of the mesh grid. Engines differ in float32 rounding, which moves mesh nodes by ~1e-6 mm;
    #: a predictive whose noise draws are seeded by the exact query points (the observation predictive)
    #: then draws other noise at those nodes. "torch" reproduces meshes of runs before the JAX path.
    mesh_engine = "auto"

    def __init__(self, net: SDFNet, training_latents: np.ndarray, meta: dict[str, Any], name: str = ""):
        self.net = net.eval()
        for p in self.net.parameters():
            p.requires_grad_(False)
        self.meta = meta
        self.name = name or meta.get("profile", "")
        self.center = np.asarray(meta["normalisation"]["center"], dtype=np.float64)
        self.scale = float(meta["normalisation"]["scale"])
        self.training_latents = np.asarray(training_latents, dtype=np.float32)
        self.latent_dim = int(net.arch.latent_dim)
        self.sigma = float(meta["config"]["sigma"])
        self._center_t = torch.tensor(self.center, dtype=torch.float32)
        self.jax_params = to_jax_params(net.effective_params())
        self._grid_cache: tuple[Any, np.ndarray] | None = None

    def __repr__(self) -> str:
        return (f"Atlas({self.name!r}, latent_dim={self.latent_dim}, {len(self.training_latents)} training "
                f"shapes, scale={self.scale:.2f} mm)")

    # ---- evaluation -------------------------------------------------------------------------
    def sdf_mm_torch(self, points_mm: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Signed distances in mm, (K, 4) for z (D,) or (B, K, 4) for z (B, D); differentiable in z."""
        x = (points_mm.to(torch.float32) - self._center_t) / self.scale
        return self.scale * self.net(x, z.to(torch.float32))

    def sdf_mm_numpy(self, points_mm: np.ndarray, z: np.ndarray, engine: str | None = None) -> np.ndarray:
        """Like `sdf_mm_torch` for numpy inputs: (K, 4) for z (D,), (B, K, 4) for z (B, D), float32.

        engine (default: the atlas's `engine`, "auto"): "jax" (what "auto" picks when JAX is
        installed) evaluates every latent against fixed-size batches of points in one jitted XLA
        program (`sdf_mm_jax_batched`); "torch" runs the torch network in memory-bounded chunks.
        Both compute the same float32 network.
        """
        engine = self.engine if engine is None else engine
        if engine not in ENGINES:
            raise ValueError(f"unknown atlas engine {engine!r}; choose one of {', '.join(ENGINES)}")
        if engine == "jax" or (engine == "auto" and _has_jax()):
            return self.sdf_mm_jax_batched(points_mm, z)
        pts = np.asarray(points_mm, dtype=np.float32).reshape(-1, 3)
        zt = torch.as_tensor(np.asarray(z, dtype=np.float32))
        b = 1 if zt.ndim == 1 else zt.shape[0]
        chunk = max(1, _CHUNK_FLOATS // (b * max(self.net.arch.hidden, 1)))
        out = []
        with torch.no_grad():
            for i in range(0, len(pts), chunk):
                out.append(self.sdf_mm_torch(torch.from_numpy(pts[i:i + chunk]), zt).numpy())
        if not out:
            return np.zeros((0, self.n_surfaces) if zt.ndim == 1 else (b, 0, self.n_surfaces), np.float32)
        return np.concatenate(out, axis=-2)

    def _jax_program(self):
        program = self.__dict__.get("_jax_sdf_program")
        if program is None:
            import jax
            import jax.numpy as jnp

            coord_dim = self.net.arch.coord_dim
            center = np.asarray(self.center, dtype=np.float32)
            scale = np.float32(self.scale)

            def sdf(params, pts, z):
                x = (pts - jnp.asarray(center)) / scale
                return scale * jax_forward(params, x, z, coord_dim)

            program = self.__dict__["_jax_sdf_program"] = jax.jit(sdf)
        return program

    def sdf_mm_jax_batched(self, points_mm: np.ndarray, z: np.ndarray, rows: int = _JAX_ROWS) -> np.ndarray:
        """`sdf_mm_numpy` through one jitted JAX program: all latents x `jax_chunk` points per call.

        The last batch of points is padded to the batch size, so a process compiles one program per
        (batch size, number of latents) and reuses it for every query of any length.
        """
        import jax

        pts = np.asarray(points_mm, dtype=np.float32).reshape(-1, 3)
        zz = np.asarray(z, dtype=np.float32)
        if zz.ndim not in (1, 2) or zz.shape[-1] != self.latent_dim:
            raise ValueError(f"z must have shape ({self.latent_dim},) or (B, {self.latent_dim}), got {zz.shape}")
        b = 1 if zz.ndim == 1 else zz.shape[0]
        k = len(pts)
        if k == 0:
            return np.zeros((0, self.n_surfaces) if zz.ndim == 1 else (b, 0, self.n_surfaces), np.float32)
        chunk = jax_chunk(k, b, rows)
        n_chunks = -(-k // chunk)
        padded = np.empty((n_chunks * chunk, 3), np.float32)
        padded[:k] = pts
        padded[k:] = pts[-1]
        program = self._jax_program()
        zj = jax.numpy.asarray(zz)
        outs = [program(self.jax_params, padded[i * chunk:(i + 1) * chunk], zj) for i in range(n_chunks)]
        out = np.concatenate([np.asarray(o) for o in outs], axis=-2)
        return out[..., :k, :]

    def jax_sdf_mm(self, points_mm, z):
        """Pure-JAX twin of `sdf_mm_torch` (jit-able, differentiable in z), same outputs in float32."""
        import jax.numpy as jnp

        x = (jnp.asarray(points_mm, dtype=jnp.float32) - jnp.asarray(self.center, dtype=jnp.float32)) / self.scale
        return self.scale * jax_forward(self.jax_params, x, jnp.asarray(z, dtype=jnp.float32),
                                        self.net.arch.coord_dim)

    # ---- priors -----------------------------------------------------------------------------
    def prior(self, kind: str = "paper", sigma: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(mean (D,), cov (D, D)) of a latent prior.

        "paper": N(0, sigma_tilde^2 I) with sigma_tilde = `sigma` or the training sigma;
        "data": mean of the training latents and the covariance chosen by held-out likelihood
        (`data_prior`; `sigma` unused); "data-lw": their Ledoit-Wolf shrunk covariance.
        """
        d = self.latent_dim
        if kind == "paper":
            s = self.sigma if sigma is None else float(sigma)
            if not s > 0:
                raise ValueError(f"prior sigma must be positive, got {sigma}")
            return np.zeros(d), s**2 * np.eye(d)
        if kind == "data":
            return self.data_prior()
        if kind == "data-lw":
            mean, cov, _ = ledoit_wolf(self.training_latents)
            return mean, cov
        raise ValueError(f"unknown prior {kind!r}; choose 'paper' (N(0, sigma^2 I)), 'data' (the training "
                         "latents' mean and the covariance chosen by held-out likelihood) or 'data-lw' "
                         "(their Ledoit-Wolf shrunk covariance)")

    def data_prior(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, cov) of the data prior: the candidate recorded in `<checkpoint>.prior.json`
        (`prior_fit.py`: the covariance under which validation hearts' latents are most likely), or
        Ledoit-Wolf for an atlas without that file. A file written for another checkpoint is refused."""
        import json

        from shapeuq.core.digest import file_sha256
        from shapeuq.methods.deepsdf.prior_file import prior_path

        ckpt = getattr(self, "path", None)
        file = prior_path(ckpt) if ckpt is not None else None
        if file is None or not file.is_file():
            mean, cov, _ = ledoit_wolf(self.training_latents)
            return mean, cov
        stat = file.stat()
        ident = (str(file), stat.st_size, stat.st_mtime_ns)
        cached = self.__dict__.get("_data_prior")
        if cached is not None and cached[0] == ident:
            return cached[1], cached[2]
        entry = json.loads(file.read_text())
        if entry.get("atlas_sha256") != file_sha256(ckpt):
            raise ValueError(f"{file} was written for another version of atlas {self.name!r}; refit it with "
                             f"`python -m shapeuq.methods.deepsdf.prior_fit --atlas {self.name}` or delete it "
                             "(the data prior is then Ledoit-Wolf)")
        mean, cov = candidate(self.training_latents, entry["choice"])
        self.__dict__["_data_prior"] = (ident, mean, cov)
        return mean, cov

    # ---- meshing ----------------------------------------------------------------------------
    def default_bounds(self) -> np.ndarray:
        """(2, 3) mm box of the training points (where the network was fitted; beyond it, it only
        extrapolates), or the normalised cube [-1, 1]^3 for checkpoints that do not store it."""
        box = self.meta["normalisation"].get("box_mm")
        if box is not None:
            return np.asarray(box, dtype=np.float64)
        return np.stack([self.center - self.scale, self.center + self.scale])

    def bounds_for(self, points_mm: np.ndarray | None, margin_mm: float = MESH_MARGIN_MM) -> np.ndarray:
        """The meshing box of a fit to `points_mm`: the training box (`default_bounds`), each side that
        an observed point lies beyond moved out to that point plus `margin_mm`, so that a heart larger
        than the training hearts is meshed whole, not cut open. Points inside the box keep it exactly."""
        box = self.default_bounds()
        if points_mm is None or len(points_mm) == 0:
            return box
        pts = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(pts)):
            raise ValueError("observed points must be finite to set the meshing box")
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return np.stack([np.where(lo < box[0], lo - margin_mm, box[0]), np.where(hi > box[1], hi + margin_mm, box[1])])

    def grid(self, z: np.ndarray, resolution: int = 128, bounds: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(sdf_mm grid (n, n, n, 4), bounds (2, 3)) on a regular grid for meshing; the last one is cached.

        Exact near the zero level sets, interpolated (with the same sign) elsewhere: see `level_grid`.
        """
        z = np.asarray(z, dtype=np.float32).reshape(self.latent_dim)
        bounds = self.default_bounds() if bounds is None else np.asarray(bounds, dtype=np.float64).reshape(2, 3)
        n = int(resolution)
        if n < 2:
            raise ValueError(f"mesh resolution must be at least 2, got {resolution}")
        if np.any(bounds[1] <= bounds[0]):
            raise ValueError(f"mesh bounds must have min < max on every axis, got {bounds.tolist()}")
        key = hashlib.sha1(z.tobytes() + bounds.tobytes() + f"{n} {self.mesh_engine}".encode()).hexdigest()
        if self._grid_cache is not None and self._grid_cache[0] == key:
            return self._grid_cache[1], bounds
        axes = [np.linspace(bounds[0, i], bounds[1, i], n) for i in range(3)]
        vol, _ = level_grid(lambda pts: self.sdf_mm_numpy(pts, z, engine=self.mesh_engine), axes)
        self._grid_cache = (key, vol)
        return vol, bounds

    def mesh(self, z: np.ndarray, surface: int | str, resolution: int = 128,
             bounds: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(verts_mm (V, 3), faces (F, 3)) of the zero level set of one surface (marching cubes).

        Only the largest interior region is meshed (see `largest_interior`).
        """
        from skimage.measure import marching_cubes

        s = surface_index(surface)
        vol_all, bounds = self.grid(z, resolution, bounds)
        vol = vol_all[..., s]
        name = SURFACES[s]
        if not (vol.min() < 0 < vol.max()):
            raise ValueError(f"the {name} level set is empty in the box {bounds.tolist()} (SDF range "
                             f"{vol.min():.2f}..{vol.max():.2f} mm); the latent code is far from the atlas "
                             "or the box misses the heart: check z or pass larger bounds")
        vol = largest_interior(vol, name, bounds)
        spacing = (bounds[1] - bounds[0]) / (vol.shape[0] - 1)
        verts, faces, _, _ = marching_cubes(vol, level=0.0, spacing=tuple(spacing))
        return verts + bounds[0], faces.astype(np.int64)


@functools.lru_cache(maxsize=1)
def _has_jax() -> bool:
    try:
        import jax  # noqa: F401
    except ImportError:
        return False
    return True


def resolve(name_or_path: str | Path) -> Path:
    """Path of a named checkpoint ("tiny", "default", "paper") or of a given file."""
    if str(name_or_path) in NAMED:
        return CHECKPOINT_DIR / f"{name_or_path}.safetensors"
    return Path(name_or_path)


class AtlasCohortMismatch(ValueError):
    """The atlas was trained on another cohort version than the one the code generates now."""


ALLOW_OTHER_COHORT_ENV = "SHAPEUQ_ALLOW_OTHER_COHORT"  # "1": load atlases trained on another cohort


def check_cohort(meta: dict[str, Any], path: Path, name: str) -> None:
    """Refuse an atlas whose training cohort version differs from the current cohort's.

    Atlases trained on data of their own (no cohort in the metadata) are not checked.
    """
    from shapeuq.datasets.cohort import COHORT_VERSION

    trained_on = (meta.get("cohort") or {}).get("version")
    if trained_on is None or trained_on == COHORT_VERSION or os.environ.get(ALLOW_OTHER_COHORT_ENV) == "1":
        return
    profile = meta.get("profile", name)
    raise AtlasCohortMismatch(
        f"atlas {name!r} ({path}) was trained on cohort {trained_on}, but the cohort is now {COHORT_VERSION}: "
        f"its results would not be comparable. Retrain it with `shapeuq train-atlas --profile {profile}`, "
        f"or set {ALLOW_OTHER_COHORT_ENV}=1 (or pass allow_other_cohort=True) to use it anyway")


@functools.lru_cache(maxsize=8)
def _load(path: str) -> Atlas:
    net, latents, meta, _ = load_checkpoint(path)
    atlas = Atlas(net, latents, meta, name=Path(path).stem)
    atlas.path = Path(path)  # the checkpoint file: files kept beside it (misfit models) are found from here
    return atlas


def load_atlas(name_or_path: str | Path = "default", allow_other_cohort: bool = False) -> Atlas:
    """The atlas named "tiny"/"default"/"paper" (committed checkpoints) or stored at a path.

    An atlas trained on another cohort version raises `AtlasCohortMismatch` unless
    `allow_other_cohort` (or the environment variable `SHAPEUQ_ALLOW_OTHER_COHORT=1`) allows it.
    """
    path = resolve(name_or_path)
    if not path.is_file():
        if str(name_or_path) in NAMED:
            raise MethodUnavailable(
                f"the {name_or_path!r} atlas is missing ({path}); train it with "
                f"`shapeuq train-atlas --profile {name_or_path}` (or `python -m "
                f"shapeuq.methods.deepsdf.train --profile {name_or_path}`)")
        raise MethodUnavailable(f"no atlas checkpoint at {path}; give 'tiny', 'default' or an existing "
                                "file written by `shapeuq train-atlas`")
    atlas = _load(str(path.resolve()))
    if not allow_other_cohort:
        check_cohort(atlas.meta, path, str(name_or_path))
    return atlas
