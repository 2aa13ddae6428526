"""docs/cohort.md: the cohort's measurements against the population targets, and its kinds of heart.

`python -m shapeuq.datasets.cohort_report` writes the page and the test-heart gallery; the
measurements themselves are `datasets.stats` (which the cohort uses to check its pathological hearts).
"""

from __future__ import annotations

from pathlib import Path

from shapeuq.core.digest import code_digest
from shapeuq.datasets import generator
from shapeuq.datasets.cohort import COHORT_VERSION, GROUPS, get_shape, shape_ids, split_of
from shapeuq.datasets.stats import (MEASURES, PATHOLOGY_TEXT, TARGET_TOLERANCE, TARGETS, WALL_TARGETS,
                                    definition_failures, measure)

ROOT = Path(__file__).resolve().parents[1]
WRITER = ("datasets/cohort_report.py", "datasets/stats.py")  # the code that writes docs/cohort.md


def cohort_statistics(seed: int = 0) -> "pandas.DataFrame":  # noqa: F821
    """One row of `measure` per heart of the cohort, indexed by id, with its split, kind and sex."""
    import pandas as pd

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
        "Regenerate this page with `python -m shapeuq.datasets.cohort_report --out docs/cohort.md "
        "--gallery docs/img/gallery_test.png` (builds the cohort first if it is not cached; `shapeuq "
        "build-cohort` builds it with a progress bar). Written by code sha256 "
        f"{code_digest(ROOT, WRITER)[:12]} ({', '.join(WRITER)}) for cohort {COHORT_VERSION}.",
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
    from shapeuq.datasets.render import render_gallery

    render_gallery([get_shape(i, a.seed) for i in shape_ids("test", a.seed) + shape_ids("test-ood", a.seed)],
                   a.gallery)
    rel = os.path.relpath(a.gallery, os.path.dirname(os.path.abspath(a.out)))
    from shapeuq.datasets.descriptors import block_of, splice

    old = block_of(open(a.out).read()) if os.path.isfile(a.out) else None  # the real frames' block: its own command
    text = cohort_doc(a.seed, gallery=rel)
    with open(a.out, "w") as fh:
        fh.write(text if old is None else splice(text, old))
