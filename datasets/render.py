"""Pictures of a heart: a 3D view plus long- and short-axis cuts, drawn with matplotlib (Agg).

The cuts are zero contours of the exact signed distances on a 2D grid, with the myocardium
filled (LV red, RV blue) the way a cardiac MR slice shows it: the long-axis cut is the plane
through the LV axis and the RV centre (a four-chamber-like view, base up), the short-axis cut
is the mid-ventricular slice seen from the apex (RV on the image's left).
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from shapeuq.core.types import SURFACES, Observation
from shapeuq.datasets.shape import Shape

COLORS = {"lv_endo": "#b2182b", "lv_epi": "#ef8a62", "rv_endo": "#2166ac", "rv_epi": "#67a9cf"}
_DISPLAY_FACES = 2500


def _display_mesh(shape: Shape, s: int) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d

    v, f = shape.mesh(s)
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    m = m.simplify_quadric_decimation(_DISPLAY_FACES)
    return np.asarray(m.vertices), np.asarray(m.triangles)


def _rv_direction(shape: Shape) -> np.ndarray:
    """Unit vector in the short-axis plane from the LV axis towards the RV cavity centre."""
    lv = shape.vertices[0].mean(axis=0)
    rv = shape.vertices[2].mean(axis=0)
    d = rv - lv
    d[1] = 0.0
    return d / max(np.linalg.norm(d), 1e-9)


def _cut(ax, shape: Shape, origin: np.ndarray, e1: np.ndarray, e2: np.ndarray, half: float,
         obs: Observation | None, res: int = 220, labels: tuple[str, str] = ("", "")) -> None:
    u = np.linspace(-half, half, res)
    uu, vv = np.meshgrid(u, u)
    pts = origin + uu[..., None] * e1 + vv[..., None] * e2
    d = shape.sdf_all(pts.reshape(-1, 3)).reshape(res, res, 4)
    lv_myo = (d[..., 1] < 0) & (d[..., 0] > 0)
    rv_myo = (d[..., 3] < 0) & (d[..., 2] > 0) & (d[..., 1] > 0)
    img = np.ones((res, res, 3))
    img[lv_myo] = (0.80, 0.35, 0.35)
    img[rv_myo] = (0.40, 0.55, 0.85)
    img[(d[..., 0] < 0) | (d[..., 2] < 0)] = (0.97, 0.93, 0.90)  # blood pools
    ax.imshow(img, origin="lower", extent=(-half, half, -half, half), interpolation="bilinear")
    for s, name in enumerate(SURFACES):
        ax.contour(uu, vv, d[..., s], levels=[0.0], colors=[COLORS[name]], linewidths=1.2)
    if obs is not None and len(obs):
        rel = obs.points - origin
        n = np.cross(e1, e2)
        near = np.abs(rel @ n) < 3.0
        ax.scatter(rel[near] @ e1, rel[near] @ e2, s=8, c="k", marker="o", zorder=5,
                   label=f"observed points within 3 mm ({int(near.sum())})")
        if near.any():
            ax.legend(loc="lower right", fontsize=7, frameon=False)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_aspect("equal")


def _frame(shape: Shape):
    allv = np.concatenate(shape.vertices)
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    centre = (lo + hi) / 2
    half = float((hi - lo).max() / 2 + 5.0)
    r = _rv_direction(shape)
    ey = np.array([0.0, 1.0, 0.0])
    return lo, hi, centre, half, r, ey


def _plane_origin(shape: Shape, centre: np.ndarray, r: np.ndarray, y: float) -> np.ndarray:
    """Point at height y on the plane through the LV axis and `r`, centred on the heart along `r`."""
    lv_axis = shape.vertices[0].mean(axis=0)
    o = lv_axis + float((centre - lv_axis) @ r) * r
    o[1] = y
    return o


def _mid_level(shape: Shape) -> float:
    y = shape.vertices[1][:, 1]
    return float(y.min() + 0.55 * (y.max() - y.min()))


def _panel_3d(ax, shape: Shape, obs: Observation | None, centre: np.ndarray, half: float) -> None:
    for s, name in enumerate(SURFACES):
        v, f = _display_mesh(shape, s)
        # matplotlib's vertical axis is its z: show the heart's long axis (y) vertically
        ax.plot_trisurf(v[:, 0], v[:, 2], v[:, 1], triangles=f, color=COLORS[name],
                        alpha=0.9 if name.endswith("endo") else 0.25, linewidth=0, shade=True)
    if obs is not None and len(obs):
        p = obs.points
        ax.scatter(p[:, 0], p[:, 2], p[:, 1], s=5, c="k", depthshade=False)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[2] - half, centre[2] + half)
    ax.set_zlim(centre[1] - half, centre[1] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=15, azim=-60)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("z [mm]")
    ax.set_zlabel("y [mm] (long axis)")


def render_shape(shape: Shape, out_png: str | os.PathLike, observation: Observation | None = None,
                 title: str | None = None, dpi: int = 110, resolution: int = 220) -> str:
    """Write a PNG of the heart: 3D surfaces, a long-axis cut and a mid short-axis cut.

    `observation`, when given, is drawn as points (all of them in 3D; those within 3 mm of a
    cut plane in the cuts). `resolution` is the grid size of the cuts. Returns the path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    lo, hi, centre, half, r, ey = _frame(shape)
    fig = plt.figure(figsize=(14, 4.8))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    _panel_3d(ax3, shape, observation, centre, half)
    ax3.set_title("surfaces (endocardium solid, epicardium translucent)", fontsize=9)

    ax = fig.add_subplot(1, 3, 2)
    _cut(ax, shape, _plane_origin(shape, centre, r, centre[1]), -r, ey, half, observation, res=resolution,
         labels=("RV (left) to LV lateral wall [mm]", "long axis y [mm]"))
    ax.set_title("long-axis cut (LV axis and RV centre; base up)", fontsize=9)

    ax = fig.add_subplot(1, 3, 3)
    mid = _plane_origin(shape, centre, r, _mid_level(shape))
    _cut(ax, shape, mid, -r, np.cross(ey, r), half * 0.95, observation, res=resolution,
         labels=("RV (left) to LV lateral wall [mm]", "anterior-posterior [mm]"))
    ax.set_title(f"short-axis cut at y = {mid[1]:.0f} mm (RV on the left)", fontsize=9)
    fig.legend(handles=[Patch(color=COLORS[n], label=n) for n in SURFACES], loc="lower center", ncol=4,
               bbox_to_anchor=(0.5, 0.0), frameon=False, fontsize=9)
    fig.suptitle(title or f"{shape.id}", fontsize=11)
    fig.tight_layout(rect=(0, 0.07, 1, 0.95))
    out = os.fspath(out_png)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def render_gallery(shapes: Sequence[Shape], out_png: str | os.PathLike, dpi: int = 100, columns: int = 6) -> str:
    """Hearts in rows of `columns`: each a 3D view above its mid short-axis cut (for the docs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(shapes)
    cols = min(n, columns)
    rows = -(-n // cols)
    fig = plt.figure(figsize=(3.6 * cols, 7.0 * rows))
    for i, shape in enumerate(shapes):
        row, col = divmod(i, cols)
        lo, hi, centre, half, r, ey = _frame(shape)
        ax3 = fig.add_subplot(2 * rows, cols, 2 * row * cols + col + 1, projection="3d")
        _panel_3d(ax3, shape, None, centre, half)
        kind = shape.params.get("kind", "healthy")
        ax3.set_title(shape.id if kind == "healthy" or kind in shape.id else f"{shape.id} ({kind})", fontsize=10)
        mid = _plane_origin(shape, centre, r, _mid_level(shape))
        ax = fig.add_subplot(2 * rows, cols, (2 * row + 1) * cols + col + 1)
        _cut(ax, shape, mid, -r, np.cross(ey, r), half * 0.95, None, res=160,
             labels=("RV (left) to LV lateral [mm]", ""))
        ax.set_title("mid short-axis cut", fontsize=9)
    fig.tight_layout()
    out = os.fspath(out_png)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
