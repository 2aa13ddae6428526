"""Rigid alignment of a heart to the atlas frame from its landmarks (apex, mitral valve, RV inserts).

The atlas frame is the cohort generator's (`generator.py`): the LV long axis is +y from the apex
to the base, the RV lies towards -x, z = x cross y, and y = 0 is the LV equator. From landmarks:

- y: the unit vector from the apex to the centre of the mitral valve points;
- x: minus the direction, perpendicular to y, from the axis to the centre of the RV inserts
  (they bound the septum, which faces the RV);
- origin: the point of the axis that divides apex-to-mitral in the cohort's mean proportion,
  (lv_half_length + lv_wall_apex) : base_height (the generator's means), so that a heart of the
  mean shape has its equator at y = 0; optionally moved across the axis onto the LV cavity's
  centre (`cavity_centres`).

The map is rigid (no scaling: sizes stay the person's). It is built only from the landmarks, so
moving the heart by a rigid motion M moves its landmarks and the alignment of the moved heart is
the alignment of the original composed with M^-1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapeuq.datasets import generator


@dataclass(frozen=True)
class Landmarks:
    """Anatomical landmarks in mm: the (epicardial) apex, points of the mitral annulus and RV inserts."""

    apex: np.ndarray  # (3,)
    mitral: np.ndarray  # (M, 3)
    rv_insert: np.ndarray  # (R, 3)

    def moved(self, transform: RigidTransform) -> Landmarks:
        return Landmarks(transform.apply(self.apex[None])[0], transform.apply(self.mitral),
                         transform.apply(self.rv_insert))


@dataclass(frozen=True)
class RigidTransform:
    """p -> R p + t with R a rotation (det +1)."""

    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    def inverse(self) -> RigidTransform:
        return RigidTransform(self.rotation.T, -self.rotation.T @ self.translation)

    def compose(self, first: RigidTransform) -> RigidTransform:
        """The map `self(first(p))`."""
        return RigidTransform(self.rotation @ first.rotation, self.rotation @ first.translation + self.translation)

    @property
    def angle_deg(self) -> float:
        """Rotation angle (degrees)."""
        return float(np.degrees(np.arccos(np.clip((np.trace(self.rotation) - 1) / 2, -1.0, 1.0))))


def equator_fraction() -> float:
    """Where the atlas frame's origin lies on the apex-to-mitral axis (0 = apex, 1 = mitral centre)."""
    mean = {k: v[0] for k, v in generator.PARAM_DISTRIBUTIONS.items()}
    below = mean["lv_half_length"] + mean["lv_wall_apex"]
    return below / (below + mean["base_height"])


def to_atlas_frame(landmarks: Landmarks, cavity_centres: np.ndarray | None = None) -> RigidTransform:
    """The rigid map of a heart's coordinates into the atlas frame, from its landmarks.

    `cavity_centres` (C, 3), e.g. the centroids of the short-axis LV-endocardial contours, moves the
    frame across the long axis (not along it, and without turning it) so that their mean lies on
    the axis, as the cohort's LV cavity does: the mitral valve sits off the cavity's centre line."""
    apex = np.asarray(landmarks.apex, dtype=np.float64).reshape(3)
    mitral = np.asarray(landmarks.mitral, dtype=np.float64).reshape(-1, 3).mean(axis=0)
    inserts = np.asarray(landmarks.rv_insert, dtype=np.float64).reshape(-1, 3).mean(axis=0)
    axis = mitral - apex
    length = np.linalg.norm(axis)
    if not length > 1.0:
        raise ValueError(f"apex and mitral valve centre are {length:.2f} mm apart; the landmarks cannot "
                         "define a long axis (check their units and labels)")
    y = axis / length
    r = inserts - apex
    r = r - (r @ y) * y
    if not np.linalg.norm(r) > 1e-3 * length:
        raise ValueError("the RV inserts lie on the LV long axis; they cannot say where the RV is")
    x = -r / np.linalg.norm(r)
    z = np.cross(x, y)
    rotation = np.stack([x, y, z])
    origin = apex + equator_fraction() * length * y
    if cavity_centres is not None and len(cavity_centres):
        offset = np.asarray(cavity_centres, dtype=np.float64).reshape(-1, 3).mean(axis=0) - origin
        origin = origin + offset - (offset @ y) * y
    return RigidTransform(rotation, -rotation @ origin)


def synthetic_landmarks(shape) -> Landmarks:
    """Landmarks of a generated heart, in the pose it was generated in, from its meshes: the lowest LV-epicardial vertex (apex), the
    LV-endocardial basal cap (vertices whose normal is within 30 degrees of +y in the top 15 mm: the
    mitral opening) and the RV-endocardial vertices lying on the LV epicardium (the septum, whose
    centre is where the RV inserts point)."""
    from shapeuq.datasets.meshcheck import vertex_normals

    epi = shape.vertices[1]
    apex = epi[np.argmin(epi[:, 1])]
    v, f = shape.mesh(0)
    n = vertex_normals(v, f)
    cap = (n[:, 1] > np.cos(np.radians(30))) & (v[:, 1] > v[:, 1].max() - 15.0)
    rv = shape.vertices[2]
    septum = rv[np.abs(shape.sdf(rv, 1)) < 0.5]
    if not cap.any() or not len(septum):
        raise ValueError(f"{shape.id}: no basal cap or septum found; is it a generated biventricular heart?")
    return Landmarks(apex, v[cap], septum)
