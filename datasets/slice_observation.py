"""SliceObservation: an Observation whose points lie on image slices, each point with its slice id.

Shared by the synthetic slice scenario (`slices.cmr_slices`) and the real contours
(`real.real_contours`), so that a held-out-slice split works the same on both.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from shapeuq.core.types import Observation

VIEWS = ("sax", "lax")


@dataclass
class SliceObservation(Observation):
    """An Observation whose points lie on image slices: `slice_id` (K,) per point and the view of
    each slice (`slice_view`: id -> "sax" or "lax")."""

    slice_id: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    slice_view: dict[int, str] = field(default_factory=dict)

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
                       slice_view=views, params=dict(self.params, slices=sorted(views)))
