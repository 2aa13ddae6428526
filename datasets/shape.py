"""Shape: one biventricular heart as four closed triangle meshes in mm, with exact signed distance."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shapeuq.core.types import SURFACES, surface_index


@dataclass
class Shape:
    """Four closed meshes (lv_endo, lv_epi, rv_endo, rv_epi) in mm and their generating parameters.

    `sdf(points, surface)` is the exact signed distance (negative inside) to one surface.
    """

    id: str
    vertices: list[np.ndarray]
    faces: list[np.ndarray]
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.vertices) != len(SURFACES) or len(self.faces) != len(SURFACES):
            raise ValueError(f"a Shape needs {len(SURFACES)} surfaces ({', '.join(SURFACES)})")
        self.vertices = [np.asarray(v, dtype=np.float64) for v in self.vertices]
        self.faces = [np.asarray(f, dtype=np.int64) for f in self.faces]
        self._scenes: dict[int, Any] = {}

    def mesh(self, surface: int | str) -> tuple[np.ndarray, np.ndarray]:
        s = surface_index(surface)
        return self.vertices[s], self.faces[s]

    def _scene(self, s: int):
        if s not in self._scenes:
            import open3d as o3d

            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(
                o3d.core.Tensor(self.vertices[s].astype(np.float32)),
                o3d.core.Tensor(self.faces[s].astype(np.uint32)),
            )
            self._scenes[s] = scene
        return self._scenes[s]

    def sdf(self, points: np.ndarray, surface: int | str) -> np.ndarray:
        """Exact signed distance (mm, negative inside) of points (K, 3) to one surface."""
        import open3d as o3d

        s = surface_index(surface)
        pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        out = self._scene(s).compute_signed_distance(o3d.core.Tensor(pts))
        return out.numpy().astype(np.float64)

    def sdf_all(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (K, 4) to all four surfaces."""
        return np.stack([self.sdf(points, s) for s in range(len(SURFACES))], axis=1)

    def __getstate__(self) -> dict:  # raycasting scenes do not pickle; rebuild them lazily
        state = self.__dict__.copy()
        state["_scenes"] = {}
        return state
