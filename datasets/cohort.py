"""The seeded synthetic cohort: 40 training and 4 test hearts, built once and cached on disk.

Every heart is generated independently from `SeedSequence([seed, split, index])`, so one heart
can be built without the others and the same seed always gives the same meshes. The cache
lives under `$SHAPEUQ_CACHE` (default `~/.cache/shapeuq`) in a folder named after
`COHORT_VERSION`; bump it whenever the generator's output changes.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from shapeuq.core.registry import dataset
from shapeuq.core.types import SURFACES
from shapeuq.datasets import generator
from shapeuq.datasets.shape import Shape

COHORT_VERSION = f"1-{generator.GENERATOR_VERSION}"
N_TRAIN = 40
N_TEST = 4
_SPLIT_CODE = {"train": 1, "test": 2}
_ID_RE = re.compile(r"^(train)-(\d{2})$|^(test)-(\d)$")

# Defaults of the DeepSDF training samples (mm).
NEAR_POINTS = 200_000
UNIFORM_POINTS = 20_000
NEAR_SCALES = (1.0, 3.0)
BOX_PADDING = 10.0


def cache_dir() -> Path:
    """Root of the on-disk cache: `$SHAPEUQ_CACHE` or `~/.cache/shapeuq`."""
    root = os.environ.get("SHAPEUQ_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "shapeuq")
    return Path(root)


def _cohort_dir(seed: int) -> Path:
    return cache_dir() / f"synthetic-v{COHORT_VERSION}" / f"seed-{int(seed)}"


def shape_ids(split: str = "test", seed: int = 0) -> list[str]:
    """Ids of a split: "test" (test-0..test-3), "train" (train-00..train-39) or "all"."""
    if split == "test":
        return [f"test-{i}" for i in range(N_TEST)]
    if split == "train":
        return [f"train-{i:02d}" for i in range(N_TRAIN)]
    if split == "all":
        return shape_ids("train", seed) + shape_ids("test", seed)
    raise ValueError(f"unknown split {split!r}; choose 'train', 'test' or 'all'")


def _parse(shape_id: str) -> tuple[str, int]:
    m = _ID_RE.match(shape_id)
    if m and int(m.group(2) or m.group(4)) >= (N_TRAIN if m.group(1) else N_TEST):
        m = None
    if not m:
        raise ValueError(f"unknown synthetic shape id {shape_id!r}; ids are test-0..test-{N_TEST - 1} "
                         f"and train-00..train-{N_TRAIN - 1:02d}")
    split, idx = (m.group(1), m.group(2)) if m.group(1) else (m.group(3), m.group(4))
    return split, int(idx)


def _seed_sequence(shape_id: str, seed: int, *salt: int) -> np.random.SeedSequence:
    split, idx = _parse(shape_id)
    return np.random.SeedSequence([int(seed), _SPLIT_CODE[split], idx, *salt])


def _atomic_savez(path: Path, **arrays: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def build_shape(shape_id: str, seed: int = 0) -> Shape:
    """Generate one heart from scratch (no cache): sample parameters, mesh the four surfaces."""
    rng = np.random.default_rng(_seed_sequence(shape_id, seed))
    params = generator.sample_accepted_params(rng)
    verts, faces, info = generator.generate_heart(params)
    params = dict(params, **info, cohort_version=COHORT_VERSION, seed=int(seed))
    return Shape(shape_id, verts, faces, params)


def _shape_path(shape_id: str, seed: int) -> Path:
    return _cohort_dir(seed) / f"{shape_id}.npz"


def _save_shape(shape: Shape, path: Path) -> None:
    arrays: dict[str, Any] = {"params": np.array(json.dumps(shape.params))}
    for s in range(len(SURFACES)):
        arrays[f"v{s}"] = shape.vertices[s]
        arrays[f"f{s}"] = shape.faces[s].astype(np.int32)
    _atomic_savez(path, **arrays)


def _load_shape(shape_id: str, path: Path) -> Shape:
    with np.load(path, allow_pickle=False) as z:
        verts = [z[f"v{s}"] for s in range(len(SURFACES))]
        faces = [z[f"f{s}"] for s in range(len(SURFACES))]
        params = json.loads(str(z["params"]))
    return Shape(shape_id, verts, faces, params)


def get_shape(shape_id: str, seed: int = 0) -> Shape:
    """The heart `shape_id` of the cohort `seed`, built on first use and cached on disk."""
    path = _shape_path(shape_id, seed)
    if not path.exists():
        _save_shape(build_shape(shape_id, seed), path)
    return _load_shape(shape_id, path)


def _build_one(args: tuple[str, int]) -> str:
    get_shape(*args)
    return args[0]


def build_cohort(seed: int = 0, jobs: int = 2, progress: bool = True) -> list[str]:
    """Build (or find in the cache) every heart of the cohort; returns the ids, train then test."""
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    ids = shape_ids("all", seed)
    todo = [(i, seed) for i in ids if not _shape_path(i, seed).exists()]
    bar = tqdm(total=len(ids), initial=len(ids) - len(todo), desc="cohort", disable=not progress)
    if jobs <= 1 or len(todo) <= 1:
        for item in todo:
            _build_one(item)
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for _ in pool.map(_build_one, todo):
                bar.update()
    bar.close()
    return ids


def training_samples(shape_id: str, seed: int = 0, n_near: int = NEAR_POINTS, n_uniform: int = UNIFORM_POINTS,
                     scales: tuple[float, ...] = NEAR_SCALES) -> dict[str, np.ndarray]:
    """DeepSDF training samples of one heart: points (N, 3) float32 mm and sdf (N, 4) float32.

    `n_near` points lie near the surfaces: split equally over the four surfaces and over the
    Gaussian scales `scales` (isotropic std in mm around area-uniform surface points);
    `n_uniform` points are uniform in the heart's bounding box padded by `BOX_PADDING` mm.
    Deterministic in (shape_id, seed, sizes) and cached as compressed .npz.
    """
    key = hashlib.sha1(json.dumps([int(n_near), int(n_uniform), [float(s) for s in scales]]).encode()).hexdigest()[:10]
    path = _cohort_dir(seed) / f"{shape_id}.samples-{key}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            return {"points": z["points"], "sdf": z["sdf"]}
    shape = get_shape(shape_id, seed)
    rng = np.random.default_rng(_seed_sequence(shape_id, seed, 1000))
    groups = len(SURFACES) * len(scales)
    counts = np.full(groups, n_near // groups)
    counts[: n_near % groups] += 1
    parts = []
    g = 0
    for s in range(len(SURFACES)):
        for scale in scales:
            base, _ = shape.sample_surface(int(counts[g]), s, rng)
            parts.append(base + rng.normal(scale=scale, size=base.shape))
            g += 1
    allv = np.concatenate(shape.vertices)
    lo, hi = allv.min(axis=0) - BOX_PADDING, allv.max(axis=0) + BOX_PADDING
    parts.append(lo + (hi - lo) * rng.random((int(n_uniform), 3)))
    points = np.concatenate(parts).astype(np.float32)
    sdf = shape.sdf_all(points).astype(np.float32)
    _atomic_savez(path, points=points, sdf=sdf)
    return {"points": points, "sdf": sdf}


class SyntheticDataset:
    """The synthetic cohort as a registered dataset: `ids(split)` and `load(shape_id)`."""

    version = COHORT_VERSION  # part of every cell key: a new generator recomputes the cells

    def __init__(self, seed: int = 0):
        self.seed = seed

    def ids(self, split: str = "test") -> list[str]:
        return shape_ids(split, self.seed)

    def load(self, shape_id: str) -> Shape:
        return get_shape(shape_id, self.seed)


SYNTHETIC = dataset("synthetic")(SyntheticDataset())
