"""Anatomical measurements of a heart, computed from its meshes (not from its parameters)."""

from __future__ import annotations

import numpy as np

from shapeuq.datasets.shape import Shape

# measurement -> (label, unit, range a healthy heart should lie in, or None)
MEASURES = {
    "lv_volume_ml": ("LV cavity volume", "mL", (70.0, 240.0)),
    "rv_volume_ml": ("RV cavity volume", "mL", (70.0, 270.0)),
    "lv_myocardium_ml": ("LV myocardial volume", "mL", (40.0, 150.0)),
    "lv_length_mm": ("LV long axis (epicardial apex to highest basal point, along y)", "mm", (65.0, 110.0)),
    "lv_cavity_length_mm": ("LV cavity long axis (endocardial apex to highest basal point)", "mm", None),
    "lv_diameter_mm": ("LV cavity diameter (largest short-axis slice)", "mm", (40.0, 70.0)),
    "lv_sphericity": ("LV sphericity (cavity diameter / cavity long axis)", "-", None),
    "lv_wall_mm": ("LV wall thickness (mean)", "mm", (4.5, 10.0)),  # per heart; the population mean: 6-10
    "lv_wall_apex_mm": ("LV wall thickness at the apex", "mm", None),
    "rv_wall_mm": ("RV free-wall thickness (mean)", "mm", (2.0, 5.0)),
}

# Healthy population targets: measurement -> (mean, SD, source). Sex-pooled 1:1 from the
# per-sex values: mean = (m1 + m2) / 2, SD^2 = (s1^2 + s2^2) / 2 + ((m1 - m2) / 2)^2.
TARGETS = {
    "lv_volume_ml": (145.0, 34.3, "UK Biobank (Petersen et al. 2017, JCMR 19:18): 166 ± 32 mL men, 124 ± 21 mL women"),
    "rv_volume_ml": (156.0, 40.1, "UK Biobank (Petersen et al. 2017): 182 ± 36 mL men, 130 ± 24 mL women"),
    "lv_myocardium_ml": (84.3, 21.9, "UK Biobank LV mass (Petersen et al. 2017) 103 ± 21 g men, 74 ± 14 g women, at 1.05 g/mL"),
}
WALL_TARGETS = {
    "lv_wall_mm": ((6.0, 10.0), "healthy LV wall 6-10 mm; UK Digital Heart population-mean heart about 6 mm (Bai et al. 2015)"),
    "rv_wall_mm": ((2.0, 5.0), "healthy RV free wall 2-5 mm"),
}
TARGET_TOLERANCE = 0.15  # each healthy split's mean and SD within 15 % of the target's

# Pathological kinds: measurement -> (low, high) that every heart of the kind must meet, checked
# on its measured mesh (None = unbounded).
PATHOLOGY_DEFINITIONS: dict[str, dict[str, tuple[float | None, float | None]]] = {
    "dcm": {"lv_volume_ml": (220.0, None), "lv_wall_mm": (5.0, 7.0), "lv_sphericity": (0.85, None)},
    "hcm": {"lv_wall_mm": (14.0, 20.0), "lv_volume_ml": (None, 145.0)},
    "rv-dilated": {"rv_volume_ml": (250.0, None), "lv_volume_ml": (None, 220.0)},
}
PATHOLOGY_TEXT = {
    "dcm": "dilated cardiomyopathy: LV cavity > 220 mL, mean LV wall 5-7 mm, a more spherical LV "
           "(cavity diameter / long axis > 0.85)",
    "hcm": "hypertrophic cardiomyopathy: mean LV wall 14-20 mm, LV cavity normal or small (<= 145 mL, "
           "the healthy mean)",
    "rv-dilated": "RV dilation: RV cavity > 250 mL, LV cavity normal (<= 220 mL)",
}


def definition_failures(kind: str, m: dict[str, float]) -> list[str]:
    """The parts of a pathological kind's definition that the measurements `m` miss (empty: it holds)."""
    out = []
    for key, (lo, hi) in PATHOLOGY_DEFINITIONS.get(kind, {}).items():
        if (lo is not None and not m[key] > lo) or (hi is not None and not m[key] <= hi):
            out.append(f"{key} = {m[key]:.2f} outside ({lo}, {hi}]")
    return out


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
    out["lv_cavity_length_mm"] = float(y.max() - y.min())
    out["lv_sphericity"] = out["lv_diameter_mm"] / out["lv_cavity_length_mm"]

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
    """One row of `measure` per heart of the cohort, indexed by id, with its split, kind and sex."""
    import pandas as pd

    from shapeuq.datasets.cohort import get_shape, shape_ids, split_of

    rows = {}
    for i in shape_ids("all", seed):
        shape = get_shape(i, seed)
        rows[i] = dict(measure(shape), split=split_of(i), kind=shape.params["kind"],
                       sex=shape.params["sex"], size=shape.params["size"])
    return pd.DataFrame.from_dict(rows, orient="index")


def markdown_table(df) -> str:
    """Mean and SD (and min-max) per measurement, next to the range a healthy heart should lie in."""
    lines = ["| measurement | unit | mean | SD | min | max | healthy range |", "|---|---|---:|---:|---:|---:|---|"]
    for key, (label, unit, rng) in MEASURES.items():
        col = df[key]
        target = f"{rng[0]:g}-{rng[1]:g}" if rng else "-"
        lines.append(f"| {label} | {unit} | {col.mean():.2f} | {col.std(ddof=1):.2f} | {col.min():.2f} | "
                     f"{col.max():.2f} | {target} |")
    return "\n".join(lines)


def target_check(df) -> list[dict]:
    """Per healthy split and target: measured mean and SD, their relative errors and a pass flag."""
    out = []
    for split in ("train", "val", "test"):
        sub = df[(df["split"] == split) & (df["kind"] == "healthy")]
        for key, (mean, sd, _) in TARGETS.items():
            m, s = float(sub[key].mean()), float(sub[key].std(ddof=1))
            err_m, err_s = m / mean - 1.0, s / sd - 1.0
            out.append({"split": split, "measure": key, "n": len(sub), "mean": m, "sd": s,
                        "mean_error": err_m, "sd_error": err_s,
                        "ok": abs(err_m) <= TARGET_TOLERANCE and abs(err_s) <= TARGET_TOLERANCE})
        for key, ((lo, hi), _) in WALL_TARGETS.items():
            m = float(sub[key].mean())
            out.append({"split": split, "measure": key, "n": len(sub), "mean": m, "sd": float(sub[key].std(ddof=1)),
                        "mean_error": float("nan"), "sd_error": float("nan"), "ok": lo <= m <= hi})
    return out


def target_table(df) -> str:
    """"measure | target (with its source) | measured on the cohort" for the healthy splits."""
    checks = target_check(df)
    lines = ["| measure | target (source) | train | val | test |", "|---|---|---|---|---|"]
    for key, (mean, sd, source) in TARGETS.items():
        cells = []
        for split in ("train", "val", "test"):
            c = next(c for c in checks if c["split"] == split and c["measure"] == key)
            cells.append(f"{c['mean']:.1f} ± {c['sd']:.1f} ({c['mean_error']:+.0%} / {c['sd_error']:+.0%})"
                         f"{'' if c['ok'] else ' **miss**'}")
        lines.append(f"| {MEASURES[key][0]} (mL) | {mean:.1f} ± {sd:.1f}: {source} | " + " | ".join(cells) + " |")
    for key, ((lo, hi), source) in WALL_TARGETS.items():
        cells = []
        for split in ("train", "val", "test"):
            c = next(c for c in checks if c["split"] == split and c["measure"] == key)
            cells.append(f"{c['mean']:.1f} ± {c['sd']:.1f}{'' if c['ok'] else ' **miss**'}")
        lines.append(f"| {MEASURES[key][0]} (mm) | {lo:g}-{hi:g}: {source} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def pathology_table(df) -> str:
    """One row per pathological heart: its kind's defining measurements and whether they hold."""
    lines = ["| heart | kind | LV cavity (mL) | RV cavity (mL) | LV myocardium (mL) | LV wall (mm) | LV sphericity | definition |",
             "|---|---|---:|---:|---:|---:|---:|---|"]
    for sid, row in df[df["kind"] != "healthy"].iterrows():
        fails = definition_failures(row["kind"], row.to_dict())
        lines.append(f"| {sid} | {row['kind']} | {row['lv_volume_ml']:.0f} | {row['rv_volume_ml']:.0f} | "
                     f"{row['lv_myocardium_ml']:.0f} | {row['lv_wall_mm']:.1f} | {row['lv_sphericity']:.2f} | "
                     f"{'met' if not fails else 'MISSED: ' + '; '.join(fails)} |")
    return "\n".join(lines)


def cohort_doc(seed: int = 0, gallery: str | None = None) -> str:
    """The text of docs/cohort.md: how the cohort is made, targets against measurements, the kinds."""
    from shapeuq.datasets import generator
    from shapeuq.datasets.cohort import COHORT_VERSION, GROUPS

    df = cohort_statistics(seed)
    healthy = df[df["kind"] == "healthy"]
    sizes = ", ".join(f"`{split}` {sum(n for sp, _, n in GROUPS.values() if sp == split)}"
                      for split in ("train", "val", "test", "test-ood"))
    parts = [
        "# The synthetic cohort",
        "",
        f"Cohort version `{COHORT_VERSION}`, seed {seed}: {len(df)} biventricular hearts in four splits: {sizes}. "
        "`train` (`train-00`..) is what the shape atlas learns; `val` (`val-0`..) is held out from both "
        "training and testing, for model checks; `test` (`test-0`..`test-11`) are healthy test hearts; "
        "`test-ood` are pathological test hearts that never enter training (`dcm-0`, `dcm-1`, `hcm-0`, "
        "`hcm-1`, `rv-dilated-0`, `rv-dilated-1`). Each heart carries its kind (`healthy`, `dcm`, `hcm`, "
        "`rv-dilated`), sex and size factor in its parameters; suites select `shapes = \"test\"`, "
        "`\"test-ood\"` or a list of ids.",
        "",
        "Each heart is four closed, watertight, non-self-intersecting triangle meshes in mm (LV endocardium, "
        "LV epicardium, RV endocardium, RV epicardium), the zero sets of smooth implicit functions "
        "(`shapeuq/datasets/generator.py`) extracted by marching cubes on a "
        f"{generator.GRID_MM} mm grid and simplified by quadric decimation with a two-sided error below "
        f"{generator.MAX_SIMPLIFY_ERROR_MM} mm. The LV long axis is y (apex at low y). The RV endocardium's "
        "septal side lies on the LV epicardium; the basal caps of all four surfaces lie on one tilted "
        "(slightly domed) basal plane.",
        "",
        "## The healthy population",
        "",
        "A heart's sex is male or female (1:1) and its size factor is log-normal per sex "
        f"({', '.join(f'{sex}: median {m:g}, log-SD {s:g}' for sex, (m, s) in generator.SIZE_DISTRIBUTIONS.items())}). "
        "Every length of the heart is a size-1 shape parameter times the size factor, so a bigger heart is "
        "bigger all over and size is the population's dominant mode of variation; the "
        f"{len(generator.PARAM_DISTRIBUTIONS)} shape parameters (clipped normals) and random low-frequency "
        "surface perturbations add the rest. Within each split sexes alternate and the size factors are "
        "stratified over their quantiles, so each split follows the population without sampling luck.",
        "",
        f"Targets against the measured meshes (mean ± SD; in brackets the relative error of the mean and "
        f"of the SD; each must be within {TARGET_TOLERANCE:.0%}). Targets pool men and women 1:1: "
        "mean = (m1 + m2) / 2, SD² = (s1² + s2²) / 2 + ((m1 - m2) / 2)².",
        "",
        target_table(df),
        "",
        "## Pathological test hearts",
        "",
        "Each is a heart drawn from the healthy population (size near the median) and then remodelled "
        "(`generator.PATHOLOGIES`); it is redrawn until its measured mesh meets its kind's definition:",
        "",
        *[f"- `{kind}`: {text}." for kind, text in PATHOLOGY_TEXT.items()],
        "",
        pathology_table(df),
        "",
        "## Measured statistics (from the meshes, not from the parameters)",
        "",
        f"All {len(healthy)} healthy hearts:",
        "",
        markdown_table(healthy),
        "",
        f"The {int((df['split'] == 'test').sum())} healthy test hearts:",
        "",
        markdown_table(df[df["split"] == "test"]),
        "",
        "Volumes by the divergence theorem on the closed meshes; wall thicknesses are mean exact "
        "distances from area-uniform endocardial samples to the epicardium, leaving out the basal caps "
        "and, for the RV, the septum; the LV cavity diameter is twice the mean radius of the widest "
        "2 mm short-axis slab of endocardial vertices; the sphericity is that diameter over the cavity's "
        "long axis.",
        "",
        "Regenerate this page with `python -m shapeuq.datasets.stats --out docs/cohort.md "
        "--gallery docs/img/gallery_test.png` (builds the cohort first if it is not cached; `shapeuq "
        "build-cohort` builds it with a progress bar).",
    ]
    if gallery:
        parts += ["", "## The test hearts", "",
                  f"![test hearts: 3D views and mid short-axis cuts]({gallery})", "",
                  "The 12 healthy test hearts and the 6 pathological ones (labelled by kind). Top of each "
                  "panel: endocardia solid, epicardia translucent (LV red, RV blue), long axis vertical. "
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

    render_gallery([get_shape(i, a.seed) for i in shape_ids("test", a.seed) + shape_ids("test-ood", a.seed)],
                   a.gallery)
    rel = os.path.relpath(a.gallery, os.path.dirname(os.path.abspath(a.out)))
    with open(a.out, "w") as fh:
        fh.write(cohort_doc(a.seed, gallery=rel))
