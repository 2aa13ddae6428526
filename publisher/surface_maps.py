"""Surface uncertainty maps: a refitted cell's mean surfaces coloured by predictive std and by |error|.

`draw_cell` draws one cell of the store (`shapeuq show cell KEY --out`); `leaderboard_surface_maps`
draws, for each experiment whose `Presentation.surface_maps` asks for it, one row per method on a
healthy and a pathological heart (`shapeuq publish`). The store keeps no reconstructions, so every
map comes from a refit (`runners.cellview.rebuild`).
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shapeuq.core import registry as core
from shapeuq.core.status import Status
from shapeuq.core.types import SURFACES
from shapeuq.publisher.layout import presentation
from shapeuq.runners.cellview import cell_from_row, rebuild


@dataclass
class SurfaceMap:
    """A reconstruction's mean surfaces with, per vertex, the predictive std and the |true SDF| (mm)."""

    label: str
    heart: str
    vertices: list[np.ndarray]
    faces: list[np.ndarray]
    std: list[np.ndarray]
    error: list[np.ndarray]
    surfaces: list[str]
    points: np.ndarray | None = None
    rv_azimuth: float | None = None  # degrees, in the short-axis plane: from the true LV axis towards the RV
    std_unit: str = "mm"  # "implicit units" for a method whose std is not a distance (its own colour scale)


def rv_azimuth(shape: Any) -> float | None:
    """The azimuth (degrees, matplotlib's, in `plot_coords`) of the direction from the true LV cavity's
    centre to the RV cavity's, or None for a shape without those surfaces."""
    try:
        d = np.asarray(shape.vertices[2], float).mean(axis=0) - np.asarray(shape.vertices[0], float).mean(axis=0)
    except (AttributeError, IndexError, TypeError, ValueError):
        return None
    return float(np.degrees(np.arctan2(d[2], d[0]))) if np.hypot(d[0], d[2]) > 1e-9 else None


def surface_map(shape: Any, observation: Any, reconstruction: Any, label: str, resolution: int = 40) -> SurfaceMap:
    """Mesh every covered surface at `resolution`, and evaluate std and |error| at its nodes."""
    verts, faces, std, err, names = [], [], [], [], []
    for s in reconstruction.covers:
        try:
            v, f = reconstruction.mesh(s, resolution)
        except Exception as exc:  # noqa: BLE001 - e.g. an empty level set: draw the other surfaces
            names.append(f"{SURFACES[s]} (no mesh: {str(exc)[:60]})")
            continue
        if len(v) == 0:
            continue
        v = np.asarray(v, float)
        verts.append(v)
        faces.append(np.asarray(f, int))
        std.append(np.asarray(reconstruction.predictive(v, s).std, float))
        err.append(np.abs(np.asarray(shape.sdf(v, s), float)))
        names.append(SURFACES[s])
    return SurfaceMap(label, shape.id, verts, faces, std, err, names, np.asarray(observation.points, float),
                      rv_azimuth(shape))


def draw_cell(row: dict[str, Any], out: Path, shape_id: str | None = None, resolution: int = 40) -> Path:
    """Refit the cell and draw its observed points and mean surfaces coloured by std and by |error|."""
    if row["status"] != Status.OK:
        reason = ([ln for ln in (row["error"] or "").splitlines() if ln.strip()] or ["no reason stored"])[-1].strip()
        raise ValueError(f"cell {row['key'][:12]} is {row['status']} ({reason}); it has no reconstruction to "
                         "draw; the report above (shapeuq show cell KEY without --out) says why")
    shape, obs, rec, info = rebuild(cell_from_row(row), shape_id)
    view = surface_map(shape, obs, rec, row["method_label"], resolution)
    view.std_unit = std_unit(row)
    title = (f"{row['experiment']}: {row['method_label']} on {shape.id}, {row['scenario_label']}, "
             f"rep {row['repetition']} (refit in {info['fit_s']:.1f} s)")
    return surface_maps([[view]], out, title, with_points=True)


def _faces_values(v: np.ndarray, f: np.ndarray, val: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (F, 3, 3) and their values (the mean of their vertices' values)."""
    return v[f], val[f].mean(axis=1)


def std_unit(row: dict[str, Any]) -> str:
    """The unit of a stored cell's predictive std: mm, or implicit units (a method run with units=implicit)."""
    return "implicit units" if (row.get("params") or {}).get("units") == "implicit" else "mm"


def scale_key(view: SurfaceMap, kind: str) -> tuple[str, ...]:
    """The colour scale a view's kind is drawn on: (heart, kind), and a scale of its own for a std
    that is not in mm (an implicit function's std beside the others' mm would read as certainty)."""
    return (view.heart, kind) if kind == "error" or view.std_unit == "mm" else (view.heart, kind, view.std_unit)


def colour_scales(views: list[SurfaceMap]) -> dict[tuple[str, ...], float]:
    """`scale_key` -> the top of its colour scale: the 95th percentile of the values of every view
    on it (all methods of the heart in that unit), so that each heart is coloured on its own range."""
    scale = {}
    for key in dict.fromkeys(scale_key(v, k) for v in views for k in ("std", "error")):
        vals = np.concatenate([a for v in views for k in ("std", "error") if scale_key(v, k) == key
                               for a in getattr(v, k)] or [np.zeros(1)])
        scale[key] = max(float(np.percentile(vals, 95)), 1e-6)
    return scale


# (name, azimuth from the heart's RV direction): two opposite sides, turned OBLIQUE degrees for depth
VIEWS = (("RV side", 0.0), ("LV free-wall side", 180.0))
OBLIQUE, DEFAULT_RV_AZIMUTH, ELEVATION = -35.0, 180.0, 15.0


def plot_coords(a: np.ndarray) -> np.ndarray:
    """(x, y, z) mm -> matplotlib's (x, y, z) with the heart's long axis (y) vertical, as `datasets.render` draws."""
    return np.asarray(a, float)[:, [0, 2, 1]]


def facing(points: np.ndarray, centre: np.ndarray, azim: float, elev: float = ELEVATION) -> np.ndarray:
    """Mask of the points (plot coordinates) on the camera's half of the heart for a view (azim, elev) in
    degrees: matplotlib draws scattered points over every surface, so the far side's points are left out."""
    a, e = np.radians(azim), np.radians(elev)
    towards = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    return (np.asarray(points, float) - centre) @ towards > 0


def surface_maps(grid: list[list[SurfaceMap]], out: Path, title: str, *, with_points: bool = False) -> Path:
    """One row of views per entry of `grid` (e.g. a method on two hearts) and per side of the heart
    (`VIEWS`, long axis up); each view is drawn as [observed points,] mean surfaces coloured by
    predictive std, and by |error| (the true SDF at the mean mesh's nodes), with the observed points
    of the near half drawn on them. Each heart has its own colour scale per kind (the 95th percentile
    of its views), shared by the methods and sides, so colours compare across methods on one heart,
    and a healthy heart's 1 mm errors are not drowned by the 14 mm of a pathological one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    kinds = (["points"] if with_points else []) + ["std", "error"]
    views = [v for row in grid for v in row]
    scale = colour_scales(views)
    ncols = len(kinds) * max(len(row) for row in grid)
    nrows = len(grid) * len(VIEWS)
    fig = plt.figure(figsize=(3.1 * ncols + 0.4, 3.0 * nrows + 1.1))
    mappables = {}
    for i, row in enumerate(grid):
        for jv, view in enumerate(row):
            verts = [plot_coords(v) for v in view.vertices]
            pts = plot_coords(view.points) if view.points is not None and len(view.points) else np.zeros((0, 3))
            allv = np.concatenate(verts) if verts else (pts if len(pts) else np.zeros((1, 3)))
            lo, hi = allv.min(axis=0), allv.max(axis=0)
            centre = (lo + hi) / 2
            for iv, (side, turn) in enumerate(VIEWS):
                azim = (DEFAULT_RV_AZIMUTH if view.rv_azimuth is None else view.rv_azimuth) + turn + OBLIQUE
                near = pts[facing(pts, centre, azim)] if len(pts) else pts
                for jk, kind in enumerate(kinds):
                    col = jv * len(kinds) + jk
                    ax = fig.add_subplot(nrows, ncols, (i * len(VIEWS) + iv) * ncols + col + 1, projection="3d")
                    head = f"{view.label}, {view.heart}" if iv == 0 else side
                    ax.computed_zorder = False  # the near side's points over the surfaces, which sort their triangles
                    if kind == "points":
                        if verts:
                            ax.add_collection3d(Poly3DCollection(np.concatenate([v[f] for v, f in zip(verts, view.faces)]),
                                                                 facecolors=(0.8, 0.8, 0.8, 0.12), edgecolors="none",
                                                                 zorder=1))
                        if len(near):
                            ax.scatter(*near.T, s=5, c="k", depthshade=False, zorder=2)
                        ax.set_title(f"{head}\n{len(near)} of {len(pts)} observed points ({side})", fontsize=8)
                    else:
                        cmap = plt.get_cmap("viridis" if kind == "std" else "magma")
                        own = kind == "std" and view.std_unit != "mm"
                        norm = matplotlib.colors.Normalize(0, scale[scale_key(view, kind)])
                        parts = [_faces_values(v, f, val) for v, f, val in zip(verts, view.faces, getattr(view, kind))]
                        if parts:  # one collection: matplotlib orders triangles by depth within a collection only
                            ax.add_collection3d(Poly3DCollection(np.concatenate([tr for tr, _ in parts]),
                                                                 facecolors=cmap(norm(np.concatenate([fv for _, fv in parts]))),
                                                                 edgecolors="none", zorder=1))
                        if len(near):
                            ax.scatter(*near.T, s=4, c="w", edgecolors="k", linewidths=0.4, depthshade=False, zorder=2)
                        if not own:  # the column's colour bar is the heart's mm scale
                            mappables[col] = (kind, view.heart, matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap))
                        vals = getattr(view, kind)
                        mean = float(np.concatenate(vals).mean()) if vals else float("nan")
                        what = "predictive std" if kind == "std" else "|error|"
                        unit = f" {view.std_unit})\n(own scale 0-{norm.vmax:.2g}" if own else " mm"
                        sub = f"{what}, {side} (mean {mean:.2f}{unit})" if iv == 0 else f"{what}, {side}"
                        missing = "" if view.vertices else ("\nno surface: " + "; ".join(view.surfaces))[:90]
                        ax.set_title((f"{head}\n{sub}" if iv == 0 else sub) + missing, fontsize=8)
                    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
                    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-6)), zoom=1.25)  # the heart fills its panel
                    ax.view_init(elev=ELEVATION, azim=azim)
                    ax.set_axis_off()
    h = fig.get_figheight()
    for column, (kind, heart, m) in mappables.items():  # one scale per heart and kind, under its column
        cax = fig.add_axes([(column + 0.15) / ncols, 0.5 / h, 0.7 / ncols, 0.06 / h])
        fig.colorbar(m, cax=cax, orientation="horizontal",
                     label=("std" if kind == "std" else "|true SDF| at mean mesh") + f" [mm], {heart.split(' ')[0]}")
    legend = (f"rows: each method seen from the {VIEWS[0][0]} and from the {VIEWS[1][0]} (long axis up); "
              "white dots: observed points on the near side; one colour scale per heart and kind")
    width = max(int(fig.get_figwidth() * 15), 40)  # characters of 9 pt text across the figure
    fig.suptitle("\n".join(textwrap.wrap(title, width) + textwrap.wrap(legend, width)), fontsize=9, y=0.998)
    lines = len(textwrap.wrap(title, width) + textwrap.wrap(legend, width))
    fig.subplots_adjust(left=0.01, right=0.99, top=1 - (0.65 + 0.16 * lines) / h, bottom=0.8 / h, wspace=0.02, hspace=0.18)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def _kind(shape_id: str) -> str:
    """'healthy', 'dcm', ... for a cohort heart; the id's split otherwise."""
    try:
        from shapeuq.datasets.cohort import kind_of

        return kind_of(shape_id)
    except (ImportError, ValueError, KeyError):
        return "heart"


def pathological_heart(dataset_name: str) -> str | None:
    """The first heart of the dataset's pathological split (`test-ood`), or None without one."""
    ds = core.DATASETS.get(dataset_name)
    if "test-ood" not in getattr(ds, "split_names", ()):
        return None
    ids = ds.ids("test-ood")
    return ids[0] if ids else None


def leaderboard_surface_maps(rows: list[dict[str, Any]], fig_dir: Path, *, max_methods: int = 5,
                             resolution: int = 40, log: Any = None) -> dict[str, list[Path]]:
    """Surface uncertainty maps for the leaderboard: per experiment of the rows whose presentation
    names a condition in `surface_maps`, one row per method (its first ok cell of the condition, one
    label per method, reference rows left out), refitted on that cell's healthy heart and, with the
    same definition, on the dataset's first pathological heart. Returns experiment -> [PNG]."""
    out: dict[str, list[Path]] = {}
    for exp in dict.fromkeys(r["experiment"] for r in rows):
        show = presentation(exp)
        cond = show.surface_maps if show is not None else None
        if cond is None:
            continue
        ok = [r for r in rows if r["experiment"] == exp and r["status"] == Status.OK and not r["reference"]
              and r["repetition"] == 0 and cond in r["scenario_label"]]
        if not ok:
            continue
        scenario = ok[0]["scenario_label"]
        heart = ok[0]["shape"]
        picked: dict[str, dict] = {}
        for r in ok:  # the plain label of each method when there is one (e.g. laplace, not laplace (noise model))
            if r["scenario_label"] == scenario and r["shape"] == heart:
                if r["method"] not in picked or r["method_label"] == r["method"]:
                    picked[r["method"]] = r
        picked_rows = list(picked.values())[:max_methods]
        patho = pathological_heart(ok[0]["dataset"])
        grid = []
        for r in picked_rows:
            row_views = []
            for shape_id in [heart] + ([patho] if patho else []):
                if log:
                    log(f"surface map: refitting {exp}/{r['method_label']} on {shape_id}...")
                try:
                    shape, obs, rec, _ = rebuild(cell_from_row(r), shape_id)
                    view = surface_map(shape, obs, rec, r["method_label"], resolution)
                    view.std_unit = std_unit(r)
                except Exception as exc:  # noqa: BLE001 - one method that cannot be refitted leaves a blank view
                    view = SurfaceMap(r["method_label"], shape_id, [], [], [], [], [f"refit failed: {exc}"[:80]])
                view.heart = f"{shape_id} ({_kind(shape_id)})"
                row_views.append(view)
            grid.append(row_views)
        path = fig_dir / f"{exp}_surface_maps.png"
        title = (f"{exp}, {scenario}: mean surfaces coloured by predictive std and by |error| "
                 f"(refit of each method's cell on {heart}" + (f" and, same definition, on {patho}" if patho else "")
                 + ")")
        out[exp] = [surface_maps(grid, path, title)]
    return out
