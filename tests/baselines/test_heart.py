"""Both baselines on a test heart: LV observed, RV not; oracle and estimated normals; the metrics."""

import numpy as np
import pytest

from shapeuq.core.types import Context, Observation
from shapeuq.methods.baselines.bssd import BSSD, BSSDDistance
from shapeuq.methods.baselines.spsr import SPSR, SPSRDistance

cohort = pytest.importorskip("shapeuq.datasets.cohort")


def _estimated_normals(pts: np.ndarray) -> np.ndarray:
    """PCA normals (open3d), oriented consistently and then outward from the centroid."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=12))
    pcd.orient_normals_consistent_tangent_plane(8)
    nrm = np.asarray(pcd.normals)
    return nrm if np.mean(np.sum(nrm * (pts - pts.mean(0)), axis=1)) > 0 else -nrm


def _observation(shape, normals: str, n: int = 150) -> Observation:
    """n area-uniform points on each LV surface (no RV points), with oracle or estimated normals."""
    from shapeuq.metrics.geometry import face_normals, sample_surface

    rng = np.random.default_rng(0)
    pts, nrm, lab = [], [], []
    for s in (0, 1):
        v, f = shape.mesh(s)
        p, tri = sample_surface(v, f, n, rng, return_faces=True)
        pts.append(p)
        nrm.append(face_normals(v, f)[tri] if normals == "oracle" else _estimated_normals(p))
        lab.append(np.full(n, s))
    pts = np.concatenate(pts)
    return Observation(points=pts, surface=np.concatenate(lab), sdf=np.zeros(len(pts)),
                       normals=np.concatenate(nrm), normals_source=normals)


@pytest.fixture(scope="module")
def heart():
    return cohort.get_shape("test-0")


@pytest.mark.parametrize("normals", ["oracle", "estimated"])
@pytest.mark.parametrize("cls", [SPSR, BSSD])
def test_heart_lv_only(heart, cls, normals):
    from shapeuq.metrics.calibration import calibration
    from shapeuq.metrics.geometry import geometry

    obs = _observation(heart, normals)
    rec = cls(cls.make_params({"grid": 20})).run(obs, Context())
    assert rec.covers == (0, 1)  # the RV has no points: not covered, never zeros
    geo = geometry(heart, obs, rec, n_points=2000)
    h = max(rec.fields[s].grid.h for s in rec.covers)
    assert geo["cd_mm"] < h, geo
    assert "cd_rv_endo_mm" not in geo
    for variant in (rec, rec.in_units("distance")):
        cal = calibration(heart, obs, variant, max_points=500)
        assert 0 <= cal["ece"] <= 1 and np.isfinite(cal["crps_mm"])


def test_registered_distance_variants_share_the_fit(heart):
    obs = _observation(heart, "oracle", n=60)
    q = heart.vertices[1][::50]
    for raw_cls, dist_cls in ((SPSR, SPSRDistance), (BSSD, BSSDDistance)):
        raw = raw_cls(raw_cls.make_params({"grid": 12})).run(obs, Context())
        dist = dist_cls(dist_cls.make_params({"grid": 12})).run(obs, Context())
        np.testing.assert_allclose(dist.predictive(q, 1).std, raw.in_units("distance").predictive(q, 1).std)
