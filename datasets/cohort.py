"""The seeded synthetic cohort: healthy training, validation and test hearts and pathological
test hearts, built once and cached on disk.

Splits: `train` (60 healthy hearts, the atlas learns them), `val` (8 healthy hearts for model
checks that must neither train nor test), `test` (12 healthy) and `test-ood` (2 each of dilated
cardiomyopathy, hypertrophic cardiomyopathy and RV dilation, never in training). Within each
healthy split, sexes alternate and the size factor is stratified over its quantiles, so the
splits follow the population without sampling luck. Every heart is generated independently from
`SeedSequence([seed, split, index])`, so one heart can be built without the others and the same
seed always gives the same meshes. The cache lives under `$SHAPEUQ_CACHE` (default
`~/.cache/shapeuq`) in a folder named after `COHORT_VERSION`; bump it whenever the generator's
output changes.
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

from shapeuq.core import salts
from shapeuq.core.registry import dataset
from shapeuq.core.types import SURFACES
from shapeuq.datasets import generator, stats
from shapeuq.datasets.shape import Shape

COHORT_VERSION = f"5-{generator.GENERATOR_VERSION}"
# group -> (split, kind, number of hearts); a group's ids are f"{group}-{index}"
GROUPS: dict[str, tuple[str, str, int]] = {
    "train": ("train", "healthy", 60),
    "val": ("val", "healthy", 8),
    "test": ("test", "healthy", 12),
    "dcm": ("test-ood", "dcm", 2),
    "hcm": ("test-ood", "hcm", 2),
    "rv-dilated": ("test-ood", "rv-dilated", 2),
}
SPLITS = ("train", "val", "test", "test-ood", "all")
_GROUP_CODE = {"train": 1, "test": 2, "val": 3, "dcm": 4, "hcm": 5, "rv-dilated": 6}
_ID_RE = re.compile(r"^(train|val|test|dcm|hcm|rv-dilated)-(\d+)$")
_PATHOLOGY_TRIES = 8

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


def _group_ids(group: str) -> list[str]:
    width = 2 if group == "train" else 1
    return [f"{group}-{i:0{width}d}" for i in range(GROUPS[group][2])]


def shape_ids(split: str = "test", seed: int = 0) -> list[str]:
    """Ids of a split: "train", "val", "test" (healthy), "test-ood" (pathological) or "all"."""
    if split == "all":
        return [i for g in GROUPS for i in _group_ids(g)]
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    return [i for g, (sp, _, _) in GROUPS.items() if sp == split for i in _group_ids(g)]


def _parse(shape_id: str) -> tuple[str, int]:
    m = _ID_RE.match(shape_id)
    if not m or shape_id not in _group_ids(m.group(1)):
        ranges = ", ".join(f"{ids[0]}..{ids[-1]}" for ids in map(_group_ids, GROUPS))
        raise ValueError(f"unknown synthetic shape id {shape_id!r}; ids are {ranges}")
    return m.group(1), int(m.group(2))


def kind_of(shape_id: str) -> str:
    """The heart's kind: healthy, dcm, hcm or rv-dilated."""
    return GROUPS[_parse(shape_id)[0]][1]


def split_of(shape_id: str) -> str:
    """The heart's split: train, val, test or test-ood."""
    return GROUPS[_parse(shape_id)[0]][0]


def _seed_sequence(shape_id: str, seed: int, *salt: int) -> np.random.SeedSequence:
    group, idx = _parse(shape_id)
    return np.random.SeedSequence([int(seed), _GROUP_CODE[group], idx, *salt])


def _sex_and_size(shape_id: str, seed: int, rng: np.random.Generator) -> tuple[str, float]:
    """Sexes alternate within a group; a healthy group's sizes are stratified over the quantiles.

    Heart j of a sex gets the midpoint of quantile stratum perm[j] of that sex's size
    distribution (perm a seeded permutation of the group), so each split's size spread is the
    population's; pathological hearts take a size near the median.
    """
    group, idx = _parse(shape_id)
    sex_code = idx % 2
    sex = generator.SEXES[sex_code]
    if GROUPS[group][1] != "healthy":
        return sex, generator.size_factor(sex, float(rng.uniform(0.35, 0.65)))
    n = GROUPS[group][2]
    count = (n - sex_code + 1) // 2
    perm = np.random.default_rng(np.random.SeedSequence([int(seed), _GROUP_CODE[group], salts.COHORT_SIZE_STRATA, sex_code])).permutation(count)
    return sex, generator.size_factor(sex, (perm[idx // 2] + 0.5) / count)


def atomic_savez(path: Path, **arrays: Any) -> None:
    """Write arrays to a compressed .npz through a temporary file and a rename, so that a reader
    (another worker, a later run) never sees half a cache file."""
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
    """Generate one heart from scratch (no cache): sample parameters, mesh the four surfaces.

    A pathological heart is redrawn until its measured mesh meets its kind's definition
    (`stats.PATHOLOGY_DEFINITIONS`).
    """
    rng = np.random.default_rng(_seed_sequence(shape_id, seed))
    kind = kind_of(shape_id)
    sex, size = _sex_and_size(shape_id, seed, rng)
    for attempt in range(_PATHOLOGY_TRIES):
        params = generator.sample_accepted_params(rng, kind, sex, size)
        verts, faces, info = generator.generate_heart(params)
        params = dict(params, **info, cohort_version=COHORT_VERSION, seed=int(seed))
        shape = Shape(shape_id, verts, faces, params)
        if kind == "healthy" or not stats.definition_failures(kind, stats.measure(shape)):
            return shape
    raise RuntimeError(f"{shape_id}: no {kind} heart met its definition in {_PATHOLOGY_TRIES} draws; "
                       "the remodelling ranges in generator.PATHOLOGIES do not match stats.PATHOLOGY_DEFINITIONS")


def _shape_path(shape_id: str, seed: int) -> Path:
    return _cohort_dir(seed) / f"{shape_id}.npz"


def _save_shape(shape: Shape, path: Path) -> None:
    arrays: dict[str, Any] = {"params": np.array(json.dumps(shape.params))}
    for s in range(len(SURFACES)):
        arrays[f"v{s}"] = shape.vertices[s]
        arrays[f"f{s}"] = shape.faces[s].astype(np.int32)
    atomic_savez(path, **arrays)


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


def build_cohort(seed: int = 0, jobs: int = 2, progress: bool = True, split: str = "all") -> list[str]:
    """Build (or find in the cache) every heart of a split (default all); returns the ids."""
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    ids = shape_ids(split, seed)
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
    atomic_savez(path, points=points, sdf=sdf)
    return {"points": points, "sdf": sdf}


class SyntheticDataset:
    """The synthetic cohort as a registered dataset: `ids(split)`, `load(shape_id)`, `description`."""

    split_names = SPLITS

    version = COHORT_VERSION  # part of every cell key: a new generator recomputes the cells

    def __init__(self, seed: int = 0):
        self.seed = seed

    def ids(self, split: str = "test") -> list[str]:
        return shape_ids(split, self.seed)

    def load(self, shape_id: str) -> Shape:
        return get_shape(shape_id, self.seed)

    @property
    def description(self) -> str:
        """One line for `shapeuq list datasets`: what the hearts are, the splits and the kinds."""
        parts = []
        for split in SPLITS[:-1]:
            groups = [(g, k, n) for g, (sp, k, n) in GROUPS.items() if sp == split]
            kinds = ", ".join(f"{n} {k}" for _, k, n in groups)
            parts.append(f"{split}: {kinds}")
        return (f"synthetic biventricular hearts (LV/RV endocardium and epicardium, mm), cohort "
                f"{COHORT_VERSION}, seed {self.seed}; " + "; ".join(parts) +
                " (healthy hearts from a UK Biobank-like population; see docs/cohort.md)")


SYNTHETIC = dataset("synthetic")(SyntheticDataset())


def main(argv: list[str] | None = None) -> int:
    """`shapeuq build-cohort`: build the synthetic cohort's hearts (meshes and exact SDF data) into the cache."""
    import argparse
    import time

    ap = argparse.ArgumentParser(
        prog="shapeuq build-cohort",
        description="Build the synthetic cohort's hearts (their meshes and SDF samples) into the cache, so that "
                    "training and runs do not build them on first use. Hearts already cached are kept.")
    ap.add_argument("--seed", type=int, default=0,
                    help="cohort seed: another seed draws another cohort (default 0, the one the suites use)")
    ap.add_argument("--jobs", type=int, default=2, help="processes that build hearts in parallel (default 2)")
    ap.add_argument("--split", default="all", choices=SPLITS,
                    help="build only this split's hearts (default: all)")
    a = ap.parse_args(argv)
    if a.jobs < 1:
        ap.error("--jobs must be >= 1")
    t0 = time.monotonic()
    ids = build_cohort(a.seed, a.jobs, split=a.split)
    print(f"cohort {COHORT_VERSION} seed {a.seed}: {len(ids)} hearts in {_cohort_dir(a.seed)} "
          f"({time.monotonic() - t0:.0f} s)")
    return 0
