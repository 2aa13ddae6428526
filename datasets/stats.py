"""Anatomical measurements of a heart, computed from its meshes (not from its parameters)."""

from __future__ import annotations

import numpy as np

from shapeuq.datasets.shape import Shape

# measurement -> (label, unit, anatomical range quoted by the issue / literature)
MEASURES = {
    "lv_volume_ml": ("LV cavity volume", "mL", (100.0, 220.0)),
    "rv_volume_ml": ("RV cavity volume", "mL", (100.0, 220.0)),
    "lv_myocardium_ml": ("LV myocardial volume", "mL", None),
    "lv_length_mm": ("LV long axis (epicardial apex to highest basal point, along y)", "mm", (80.0, 100.0)),
    "lv_diameter_mm": ("LV cavity diameter (largest short-axis slice)", "mm", (45.0, 55.0)),
    "lv_wall_mm": ("LV wall thickness (mean)", "mm", (7.0, 12.0)),
    "lv_wall_apex_mm": ("LV wall thickness at the apex", "mm", None),
    "rv_wall_mm": ("RV free-wall thickness (mean)", "mm", (2.0, 5.0)),
}

_SAMPLES = 4000


def measure(shape: Shape, seed: int = 0) -> dict[str, float]:
    """Volumes, lengths and wall thicknesses of one heart (mm, mL), from its four meshes.

    Wall thicknesses are means over area-uniform surface samples of the distance to the
    opposite wall, leaving out the basal caps (where endo- and epicardium meet) and, for the
    RV, the septum (RV endocardium lying on the LV epicardium).
    """
    rng = np.random.default_rng(seed)
    out = {
        "lv_volume_ml": shape.volume(0),
        "rv_volume_ml": shape.volume(2),
        "lv_myocardium_ml": shape.volume(1) - shape.volume(0),
    }
    epi_y = shape.vertices[1][:, 1]
    out["lv_length_mm"] = float(epi_y.max() - epi_y.min())

    endo = shape.vertices[0]
    y = endo[:, 1]
    diam = []
    for lo in np.arange(y.min() + 2.0, y.max() - 8.0, 2.0):
        band = endo[(y >= lo) & (y < lo + 2.0)][:, [0, 2]]
        if len(band) >= 12:
            diam.append(2.0 * np.linalg.norm(band - band.mean(axis=0), axis=1).mean())
    out["lv_diameter_mm"] = float(max(diam))

    p, _ = shape.sample_surface(_SAMPLES, 0, rng)
    d = np.abs(shape.sdf(p, 1))
    out["lv_wall_mm"] = float(d[d > 1.0].mean())
    apex = endo[np.argmin(y)][None]
    out["lv_wall_apex_mm"] = float(np.abs(shape.sdf(apex, 1))[0])

    p, _ = shape.sample_surface(_SAMPLES, 2, rng)
    free = (shape.sdf(p, 1) > 1.0)
    d = np.abs(shape.sdf(p[free], 3))
    out["rv_wall_mm"] = float(d[d > 0.5].mean())
    return {k: float(v) for k, v in out.items()}


def cohort_statistics(seed: int = 0) -> "pandas.DataFrame":  # noqa: F821
    """One row of `measure` per heart of the cohort (train and test), indexed by id."""
    import pandas as pd

    from shapeuq.datasets.cohort import get_shape, shape_ids

    rows = {i: measure(get_shape(i, seed)) for i in shape_ids("all", seed)}
    return pd.DataFrame.from_dict(rows, orient="index")


def markdown_table(df) -> str:
    """Mean and SD (and min-max) per measurement, next to the anatomical range it should match."""
    lines = ["| measurement | unit | mean | SD | min | max | target range |", "|---|---|---:|---:|---:|---:|---|"]
    for key, (label, unit, rng) in MEASURES.items():
        col = df[key]
        target = f"{rng[0]:g}-{rng[1]:g}" if rng else "-"
        lines.append(f"| {label} | {unit} | {col.mean():.1f} | {col.std(ddof=1):.1f} | {col.min():.1f} | "
                     f"{col.max():.1f} | {target} |")
    return "\n".join(lines)


def cohort_doc(seed: int = 0, gallery: str | None = None) -> str:
    """The text of docs/cohort.md: how the cohort is made and its measured statistics."""
    from shapeuq.datasets import generator
    from shapeuq.datasets.cohort import COHORT_VERSION, shape_ids

    df = cohort_statistics(seed)
    test = df.loc[shape_ids("test", seed)]
    parts = [
        "# The synthetic cohort",
        "",
        f"Cohort version `{COHORT_VERSION}`, seed {seed}: {len(df)} biventricular hearts, "
        f"{len(df) - len(test)} for training (`train-00`..`train-39`) and {len(test)} held out for testing "
        "(`test-0`..`test-3`), the reference paper's split. Each heart is four closed, watertight, "
        "non-self-intersecting triangle meshes in mm (LV endocardium, LV epicardium, RV endocardium, "
        "RV epicardium), the zero sets of smooth implicit functions (`shapeuq/datasets/generator.py`) "
        f"extracted by marching cubes on a {generator.GRID_MM} mm grid and simplified by quadric decimation "
        f"with a two-sided error below {generator.MAX_SIMPLIFY_ERROR_MM} mm. The LV long axis is y "
        "(apex at low y). The RV endocardium's septal side lies on the LV epicardium; the basal caps "
        "of all four surfaces lie on one tilted (slightly domed) basal plane.",
        "",
        f"Shape parameters ({len(generator.PARAM_DISTRIBUTIONS)} continuous ones plus random low-frequency "
        "surface perturbations) are drawn from clipped normal population distributions and accepted when "
        "a coarse voxelisation gives volumes and length in the anatomical ranges.",
        "",
        "## Measured statistics (from the meshes, not from the parameters)",
        "",
        "All 44 hearts:",
        "",
        markdown_table(df),
        "",
        "The 4 test hearts:",
        "",
        markdown_table(test),
        "",
        "Volumes by the divergence theorem on the closed meshes; wall thicknesses are mean exact "
        "distances from area-uniform endocardial samples to the epicardium, leaving out the basal caps "
        "and, for the RV, the septum; the LV cavity diameter is twice the mean radius of the widest "
        "2 mm short-axis slab of endocardial vertices.",
        "",
        "Regenerate this page with `python -m shapeuq.datasets.stats --out docs/cohort.md "
        "--gallery docs/img/gallery_test.png` (builds the cohort first if it is not cached).",
    ]
    if gallery:
        parts += ["", "## The test hearts", "",
                  f"![test hearts: 3D views and mid short-axis cuts]({gallery})", "",
                  "Top: endocardia solid, epicardia translucent (LV red, RV blue), long axis vertical. "
                  "Bottom: the mid-ventricular short-axis cut, RV on the left, LV myocardium red, "
                  "RV myocardium blue. `shapeuq show shape ID --out FILE.png` draws one heart with a "
                  "long-axis cut as well."]
    return "\n".join(parts) + "\n"


if __name__ == "__main__":
    import argparse
    import os

    ap = argparse.ArgumentParser(description="Write the cohort statistics page (and the test-heart gallery).")
    ap.add_argument("--out", default="docs/cohort.md")
    ap.add_argument("--gallery", default="docs/img/gallery_test.png")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    from shapeuq.datasets.cohort import get_shape, shape_ids
    from shapeuq.datasets.render import render_gallery

    render_gallery([get_shape(i, a.seed) for i in shape_ids("test", a.seed)], a.gallery)
    rel = os.path.relpath(a.gallery, os.path.dirname(os.path.abspath(a.out)))
    with open(a.out, "w") as fh:
        fh.write(cohort_doc(a.seed, gallery=rel))
