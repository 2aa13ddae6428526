"""SliceObservation: an Observation whose points lie on image slices, each point with its slice id.

Shared by the synthetic slice scenario (`slices.cmr_slices`) and the real contours
(`real.real_contours`), so that a held-out-slice split works the same on both.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from shapeuq.core.types import Observation

VIEWS = ("sax", "lax")
HOLD_OUT = ("none", "alternate")


@dataclass
class SliceObservation(Observation):
    """An Observation whose points lie on image slices: `slice_id` (K,) per point and the view of
    each slice (`slice_view`: id -> "sax" or "lax"). `held_out`, when set, holds the points of the
    slices left out of this observation (a method fits this one; a score checks the held-out one)."""

    slice_id: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    slice_view: dict[int, str] = field(default_factory=dict)
    held_out: SliceObservation | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        self.slice_id = np.asarray(self.slice_id, dtype=np.int64).reshape(-1)
        if len(self.slice_id) != len(self.points):
            raise ValueError(f"SliceObservation has {len(self.points)} points but {len(self.slice_id)} slice ids")
        unknown = sorted(set(self.slice_id.tolist()) - set(self.slice_view))
        if unknown:
            raise ValueError(f"slice ids {unknown} have no view in slice_view")
        bad = sorted(v for v in self.slice_view.values() if v not in VIEWS)
        if bad:
            raise ValueError(f"slice views must be {' or '.join(VIEWS)}, got {bad[0]!r}")

    def slices(self, view: str | None = None) -> list[int]:
        """The slice ids that hold points (of one view, when given), in increasing order."""
        present = sorted(set(self.slice_id.tolist()))
        return [s for s in present if view is None or self.slice_view[s] == view]

    def select(self, slice_ids) -> SliceObservation:
        """The points of the slices `slice_ids` only (e.g. the fitted or the held-out slices)."""
        keep = np.isin(self.slice_id, np.asarray(list(slice_ids), dtype=np.int64))

        def cut(a):
            return None if a is None else a[keep]
        views = {s: v for s, v in self.slice_view.items() if s in set(self.slice_id[keep].tolist())}
        return replace(self, points=self.points[keep], surface=self.surface[keep], sdf=self.sdf[keep],
                       normals=cut(self.normals), true_points=cut(self.true_points), slice_id=self.slice_id[keep],
                       slice_view=views, params=dict(self.params, slices=sorted(views)), held_out=None)

    def hold_out(self, slice_ids) -> SliceObservation:
        """This observation without the slices `slice_ids`, which it keeps in `held_out`."""
        left_out = set(int(s) for s in slice_ids)
        fit = self.select([s for s in self.slices() if s not in left_out])
        fit.held_out = self.select(sorted(left_out))
        return fit

    def split(self, how: str) -> SliceObservation:
        """`hold_out` by a named rule: "none" (this observation) or "alternate": every other short-axis
        slice (the second, fourth, ... from the base) and the last long-axis view are held out, so a
        method fits every other short-axis slice and the other long-axis views."""
        if how not in HOLD_OUT:
            raise ValueError(f"hold_out must be one of {', '.join(HOLD_OUT)}, got {how!r}")
        if how == "none":
            return self
        lax = self.slices("lax")
        left = self.slices("sax")[1::2] + lax[-1:]
        if not left or len(left) == len(self.slices()):
            raise ValueError(f"{self.shape_id}: {len(self.slices())} slices cannot be split into fitted and held-out "
                             "ones; use hold_out='none'")
        return self.hold_out(left)
