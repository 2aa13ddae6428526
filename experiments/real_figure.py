"""The `real` experiment's figure: real contour points over a refitted posterior's mean surfaces,
coloured by predictive std, the fitted slices' points apart from the held-out slices' points.

One column per real frame, two views (the RV side and the LV free-wall side, long axis up), for one
representative method (`REPRESENTATIVE`, or the first method label of the rows). The store keeps no
reconstructions: each panel refits its cell (`runners.cellview.rebuild`), as the surface maps do.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shapeuq.publisher.figures import pyplot
from shapeuq.publisher.surface_maps import (DEFAULT_RV_AZIMUTH, ELEVATION, OBLIQUE, VIEWS, SurfaceMap, _faces_values,
                                            colour_scales, facing, plot_coords, surface_map)
from shapeuq.runners.cellview import cell_from_row, rebuild

REPRESENTATIVE = "laplace-evidence (noise model)"
RESOLUTION = 40


def frame_view(row: dict, resolution: int = RESOLUTION) -> tuple[SurfaceMap, np.ndarray]:
    """(the refitted cell's mean surfaces with their predictive std, its held-out slices' points (H, 3))."""
    shape, obs, rec, _ = rebuild(cell_from_row(row))
    view = surface_map(shape, obs, rec, row["method_label"], resolution)
    held = getattr(obs, "held_out", None)
    return view, (np.zeros((0, 3)) if held is None else np.asarray(held.points, float))


def draw_frames(views: list[tuple[SurfaceMap, np.ndarray]], out: Path, title: str) -> Path:
    """One column per frame and one row per side (`VIEWS`): mean surfaces coloured by predictive std
    (one scale per frame: the 95th percentile of its nodes), fitted points black, held-out points red
    (the near half of each, as the surface maps draw them)."""
    plt = pyplot()
    import matplotlib
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    scale = colour_scales([v for v, _ in views])
    cmap = plt.get_cmap("viridis")
    fig = plt.figure(figsize=(3.4 * len(views), 3.2 * len(VIEWS) + 1.2))
    for j, (view, held) in enumerate(views):
        verts = [plot_coords(v) for v in view.vertices]
        fitted, held_p = plot_coords(view.points), plot_coords(held) if len(held) else np.zeros((0, 3))
        allv = np.concatenate(verts + [fitted, held_p])
        lo, hi = allv.min(axis=0), allv.max(axis=0)
        centre = (lo + hi) / 2
        norm = matplotlib.colors.Normalize(0, scale[view.heart, "std"])
        for i, (side, turn) in enumerate(VIEWS):
            azim = (DEFAULT_RV_AZIMUTH if view.rv_azimuth is None else view.rv_azimuth) + turn + OBLIQUE
            ax = fig.add_subplot(len(VIEWS), len(views), i * len(views) + j + 1, projection="3d")
            ax.computed_zorder = False
            parts = [_faces_values(v, f, s) for v, f, s in zip(verts, view.faces, view.std)]
            if parts:
                ax.add_collection3d(Poly3DCollection(np.concatenate([t for t, _ in parts]),
                                                     facecolors=cmap(norm(np.concatenate([c for _, c in parts]))),
                                                     edgecolors="none", zorder=1, alpha=0.85))
            for pts, colour, size in ((fitted, "k", 3), (held_p, "red", 5)):
                near = pts[facing(pts, centre, azim)] if len(pts) else pts
                if len(near):
                    ax.scatter(*near.T, s=size, c=colour, depthshade=False, zorder=2)
            mean_std = float(np.concatenate(view.std).mean()) if view.std else float("nan")
            ax.set_title(f"{view.heart}: mean std {mean_std:.2f} mm\n{side}" if i == 0 else side, fontsize=8)
            ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
            ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-6)))
            ax.view_init(elev=ELEVATION, azim=azim)
            ax.set_axis_off()
        cax = fig.add_axes([(j + 0.15) / len(views), 0.08, 0.7 / len(views), 0.02])
        fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax, orientation="horizontal",
                     label="predictive std [mm]")
    fig.suptitle(title + "\nblack: the fitted slices' points, red: the held-out slices' points (near side of each view)",
                 fontsize=9)
    fig.subplots_adjust(left=0.01, right=0.99, top=0.86, bottom=0.14, wspace=0.02, hspace=0.12)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def real_frames_figure(rows: list[dict], out_dir: Path, experiment: str, load_array=None) -> Path | None:
    """The published figure (a `Presentation.figures` entry): the representative method on every real frame."""
    del load_array
    labels = list(dict.fromkeys(r["method_label"] for r in rows))
    if not labels:
        return None
    label = REPRESENTATIVE if REPRESENTATIVE in labels else labels[0]
    chosen = {}
    for r in rows:
        if r["method_label"] == label and r["repetition"] == 0:
            chosen.setdefault(r["shape"], r)
    if not chosen:
        return None
    views = [frame_view(chosen[s]) for s in sorted(chosen)]
    return draw_frames(views, Path(out_dir) / f"{experiment}_frames.png",
                       f"{experiment}: {label}, mean surfaces coloured by predictive std over the real contours")
