"""Shape descriptors of a heart in the atlas frame (LV axis +y, RV towards -x), to set real
frames beside the cohort's hearts: does the cohort cover real hearts?

Beside `stats.measure` (volumes, LV length and diameter, sphericity, wall thickness):

- `rv_reach`: the share of the LV epicardial long axis, from the top down, that the RV cavity
  spans: (top of the LV epicardium - lowest RV-endocardial point) / LV epicardial length;
- `rv_wrap_deg`: the angle around the LV axis that the RV cavity covers on the short-axis section
  halfway between the LV epicardial apex and top (the widest arc of RV-endocardial section points
  seen from that section's LV-endocardial centre);
- `base_tilt_deg`: the angle between the long axis (y) and the normal of the plane fitted to the
  LV endocardium's basal cap (vertices in the top 20 mm whose normals lie within 45 degrees of +y:
  the generator's basal plane, the real model's mitral and aortic caps).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shapeuq.datasets import stats
from shapeuq.datasets.meshcheck import vertex_normals
from shapeuq.datasets.shape import Shape
from shapeuq.datasets.slices import plane_section

DESCRIPTORS = ("lv_volume_ml", "rv_volume_ml", "lv_myocardium_ml", "lv_length_mm", "lv_diameter_mm",
               "lv_sphericity", "lv_wall_mm", "rv_wall_mm", "rv_reach", "rv_wrap_deg", "base_tilt_deg")


def rv_reach(shape: Shape) -> float:
    epi_y = shape.vertices[1][:, 1]
    return float((epi_y.max() - shape.vertices[2][:, 1].min()) / (epi_y.max() - epi_y.min()))


def widest_arc_deg(angles: np.ndarray) -> float:
    """The arc (degrees) that angles (radians) cover: 360 minus the largest gap between neighbours."""
    a = np.sort(np.mod(angles, 2 * np.pi))
    gaps = np.diff(np.concatenate([a, a[:1] + 2 * np.pi]))
    return float(np.degrees(2 * np.pi - gaps.max()))


def rv_wrap_deg(shape: Shape) -> float:
    epi_y = shape.vertices[1][:, 1]
    origin = np.array([0.0, 0.5 * (epi_y.min() + epi_y.max()), 0.0])
    normal = np.array([0.0, 1.0, 0.0])
    lv = plane_section(*shape.mesh(0), origin, normal)
    rv = plane_section(*shape.mesh(2), origin, normal)
    if not lv or not rv:
        return 0.0
    centre = np.concatenate(lv).mean(axis=0)
    p = np.concatenate(rv) - centre
    return widest_arc_deg(np.arctan2(p[:, 2], p[:, 0]))


def base_tilt_deg(shape: Shape) -> float:
    v, f = shape.mesh(0)
    n = vertex_normals(v, f)
    cap = v[(n[:, 1] > np.cos(np.radians(45))) & (v[:, 1] > v[:, 1].max() - 20.0)]
    if len(cap) < 3:
        return float("nan")
    _, _, vt = np.linalg.svd(cap - cap.mean(axis=0), full_matrices=False)
    return float(np.degrees(np.arccos(min(1.0, abs(vt[2, 1])))))


def describe(shape: Shape) -> dict[str, float]:
    """Every descriptor of `DESCRIPTORS` for one heart in the atlas frame."""
    out = stats.measure(shape)
    out.update(rv_reach=rv_reach(shape), rv_wrap_deg=rv_wrap_deg(shape), base_tilt_deg=base_tilt_deg(shape))
    return {k: float(out[k]) for k in DESCRIPTORS}


def beside_cohort(real: dict[str, dict[str, float]], cohort: dict[str, dict[str, float]]) -> list[dict]:
    """Per descriptor: the cohort's min / median / max and each real frame's value, flagged when
    it lies outside the cohort's range."""
    rows = []
    for name in DESCRIPTORS:
        values = np.array([d[name] for d in cohort.values()])
        lo, hi = float(np.nanmin(values)), float(np.nanmax(values))
        row = {"descriptor": name, "cohort_min": lo, "cohort_median": float(np.nanmedian(values)), "cohort_max": hi}
        for frame, d in real.items():
            row[frame] = d[name]
            row[f"{frame}_outside"] = bool(not lo <= d[name] <= hi)
        rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    """The `beside_cohort` rows as a Markdown table (a real value outside the cohort's range in bold)."""
    frames = [k for k in rows[0] if k not in ("descriptor", "cohort_min", "cohort_median", "cohort_max")
              and not k.endswith("_outside")]
    head = "| descriptor | cohort min | median | max | " + " | ".join(frames) + " |"
    lines = [head, "|" + "---|" * (4 + len(frames))]
    for r in rows:
        cells = [f"**{r[f]:.3g}**" if r[f"{f}_outside"] else f"{r[f]:.3g}" for f in frames]
        lines.append(f"| {r['descriptor']} | {r['cohort_min']:.3g} | {r['cohort_median']:.3g} | {r['cohort_max']:.3g} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


def coverage(seed: int = 0, splits: tuple[str, ...] = ("train", "val", "test")) -> str:
    """The real frames' descriptors beside the range of the cohort's hearts of `splits` (Markdown);
    builds any heart not yet in the cache."""
    from shapeuq.datasets import cohort, real

    frames = {i: describe(real.load_frame(i).shape) for i in real.shape_ids()}
    hearts = {i: describe(cohort.get_shape(i, seed)) for split in splits for i in cohort.shape_ids(split, seed)}
    return markdown(beside_cohort(frames, hearts))


# ---- the block of docs/cohort.md -------------------------------------------------------------------
DOC = "docs/cohort.md"
COMMAND = "python -m shapeuq.datasets.descriptors --markdown"
BEGIN, END = "<!-- descriptors:begin -->", "<!-- descriptors:end -->"
# the code whose output the block is: a change to any of these makes the block stale
CODE = ("datasets/descriptors.py", "datasets/stats.py", "datasets/real.py", "datasets/bivme.py",
        "datasets/alignment.py", "datasets/closing.py", "datasets/slices.py", "datasets/generator.py",
        "datasets/cohort.py", "datasets/shape.py", "datasets/meshcheck.py")
ROOT = Path(__file__).resolve().parents[1]  # the package root (the repository)


def code_sha() -> str:
    """The first 12 hex digits of the digest of `CODE` (`core.digest.code_digest`)."""
    from shapeuq.core.digest import code_digest

    return code_digest(ROOT, CODE)[:12]


def doc_block(seed: int = 0) -> str:
    """The descriptors section of docs/cohort.md, between `BEGIN` and `END`, stamped with `code_sha`."""
    from shapeuq.datasets.cohort import COHORT_VERSION

    return "\n".join([
        BEGIN,
        "## Real frames beside the cohort",
        "",
        f"Shape descriptors (`shapeuq/datasets/descriptors.py`) of the shipped real frames (biv-me, aligned to the "
        f"atlas frame) beside the range of the cohort's `train`, `val` and `test` hearts (cohort `{COHORT_VERSION}`, "
        f"seed {seed}); a real value outside the cohort's range is bold. Written by `{COMMAND}` "
        f"(descriptors code sha256 {code_sha()}).",
        "",
        coverage(seed),
        END])


def splice(text: str, block: str) -> str:
    """`text` with its descriptors block replaced by `block` (appended when it has none)."""
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        return head + block + rest.split(END, 1)[1]
    return text.rstrip("\n") + "\n\n" + block + "\n"


def block_of(text: str) -> str | None:
    """The descriptors block of a page's text, markers included, or None."""
    if BEGIN not in text or END not in text:
        return None
    return BEGIN + text.split(BEGIN, 1)[1].split(END, 1)[0] + END


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="The real frames' shape descriptors beside the cohort's ranges.")
    ap.add_argument("--markdown", action="store_true", help=f"write the table into {DOC} between its markers")
    ap.add_argument("--out", default=str(ROOT / DOC))
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if not a.markdown:
        print(coverage(a.seed))
        return 0
    out = Path(a.out)
    out.write_text(splice(out.read_text() if out.is_file() else "", doc_block(a.seed)))
    print(f"wrote the descriptors block of {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
