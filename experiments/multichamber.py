"""`multichamber` (the paper's Fig. 3): 200 LV points only; how well is the unobserved RV inferred?"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from shapeuq.experiments.base import MESH, Experiment, Presentation, register
from shapeuq.publisher.figures import pyplot, row_label
from shapeuq.publisher.layout import GEOMETRY_NOTE
from shapeuq.publisher.volumes import volume_extras

POINT_ESTIMATE = "deepsdf-map"  # drawn once beside the samplers, for contrast


def certainty_slices(rows: list[dict], out: Path, load: Callable[[str], dict], max_panels: int = 4) -> Path | None:
    """The paper's Fig. 3: RV certainty map on a slice, with the true RV contour."""
    with_map = [r for r in rows if "rv_certainty_slice" in r.get("artifacts", {})]
    # sample-based methods first (their maps are graded); one point estimate for contrast
    sampled = [r for r in with_map if r["method"] != POINT_ESTIMATE]
    point = [r for r in with_map if r["method"] == POINT_ESTIMATE]
    panels = (sampled[: max_panels - 1] + point[:1]) if sampled else point[:max_panels]
    if not panels:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(3.4 * len(panels), 3.9), squeeze=False)
    for ax, r in zip(axes[0], panels):
        cert = load(r["artifacts"]["rv_certainty_slice"])
        truth = load(r["artifacts"]["rv_true_sdf_slice"]) if "rv_true_sdf_slice" in r["artifacts"] else None
        ext_y = (load(r["artifacts"]["rv_slice_extent_mm"]) if "rv_slice_extent_mm" in r["artifacts"]
                 else np.array([0, cert.shape[1], 0, cert.shape[0], np.nan]))
        ext = [float(v) for v in ext_y[:4]]
        im = ax.imshow(cert, origin="lower", extent=ext, cmap="magma", vmin=0, vmax=1)
        if truth is not None:
            ax.contour(truth, levels=[0], origin="lower", extent=ext, colors="cyan", linewidths=1)
        ax.set(title=f"{row_label(r)}, {r['shape']}\nshort-axis slice y = {ext_y[4]:.0f} mm", xlabel="x [mm]",
               ylabel="z [mm]")
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="fraction of samples with |SDF_RV| < h")
    fig.suptitle("RV certainty from LV points only (cyan: true RV endocardium)", y=1.02)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def rv_certainty(rows: list[dict], out_dir: Path, experiment: str, load) -> Path | None:
    """`<experiment>_certainty.png`: RV certainty slices against the true RV (Fig. 3)."""
    return certainty_slices(rows, out_dir / f"{experiment}_certainty.png", load)


MULTICHAMBER = register(Experiment(
    name="multichamber",
    description="Fig. 3: 200 LV points only; CD/HD of the inferred RV, RV certainty map against the true RV",
    metrics=("geometry", "rv_certainty", "cost", "volumes"),
    metric_options={"geometry": MESH},
    show=Presentation(
        "Multichamber (the paper's Fig. 3)",
        ("cd_rv_endo_mm", "hd_rv_endo_mm", "cd_rv_epi_mm", "hd_rv_epi_mm", "rv_cert_precision",
         "rv_cert_recall", "rv_cert_f1", "cd_lv_endo_mm", "runtime_s"),
        "cd_rv_endo_mm",
        (GEOMETRY_NOTE, "RV certainty: on a grid of spacing h around the true RV, voxels where |SDF_RV| < h in "
                        "at least half of the posterior samples; precision = their fraction within 2h of the "
                        "true RV endocardium, recall = the fraction of true-surface voxels placed within 2h."),
        "200 LV points only: how well is the unobserved RV inferred?",
        figures=(rv_certainty,),
        compare_to="nuts-numpyro", extras=(volume_extras("multichamber"),)),
))
