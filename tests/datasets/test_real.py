"""The real dataset: biv-me readers (shipped and broken files), reference surfaces, volumes,
end-diastole/end-systole, alignment to the atlas frame and the contour observation."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shapeuq.core.registry import DATASETS
from shapeuq.core.types import Observation
from shapeuq.datasets import alignment, bivme, meshcheck, real
from shapeuq.datasets.slice_observation import SliceObservation

P1 = real.DATA_DIR / "patient1"
P2 = real.DATA_DIR / "patient2"
GP_ED1 = P1 / "guidepoints" / "GPFile_024.txt"


def _raw_rows(path):
    return [line.split("\t") for line in path.read_text().splitlines()[1:] if line.strip()]


def test_contour_reader_matches_the_file_row_by_row():
    cf = bivme.read_contours(GP_ED1)
    rows = _raw_rows(GP_ED1)
    assert len(cf.points) == len(rows)
    np.testing.assert_allclose(cf.points, np.array([[float(c) for c in r[:3]] for r in rows]))
    assert list(cf.types) == [r[3] for r in rows]
    assert list(cf.slice_id) == [int(r[4]) for r in rows]  # the fifth column is the slice
    assert cf.line[0] == 2 and cf.line[-1] == len(rows) + 1


def test_one_frame_per_file_despite_a_mislabelled_slice():
    """biv-me labels long-axis slice 8 with time frame 1 in every file of patient1: still one frame."""
    cf = bivme.read_contours(GP_ED1)
    assert set(cf.time_frame[cf.slice_id == 8].tolist()) == {1}
    assert cf.frames() == [24]
    assert cf.frame() is cf and cf.frame(24) is cf
    assert bivme.read_contours(P2 / "guidepoints" / "GPFile_000.txt").frames() == [1]  # numbering from 1
    assert bivme.read_contours(P2 / "guidepoints" / "GPFile_012.txt").frames() == [12]  # no header line


def test_a_file_with_two_frames_is_filtered_on_the_time_frame_column(tmp_path):
    es, ed = (P1 / "guidepoints" / "GPFile_009.txt"), GP_ED1
    both = tmp_path / "two.txt"
    both.write_text(ed.read_text().rstrip("\n") + "\n" + "\n".join(es.read_text().splitlines()[1:]) + "\n")
    cf = bivme.read_contours(both)
    assert {9, 24} <= set(cf.frames())
    with pytest.raises(bivme.RealDataError, match=r"two.txt: holds .* frames .*time_frame="):
        cf.frame()
    only = cf.frame(24)
    expected = [r for r in _raw_rows(ed) if int(float(r[6])) == 24]
    assert len(only.points) == len(expected)
    np.testing.assert_allclose(only.points, np.array([[float(c) for c in r[:3]] for r in expected]))


@pytest.mark.parametrize("line, bad, message", [
    (5, "1.0\t2.0\tSAX_LV_ENDOCARDIAL\t3\t1.0\t24", "has 6 tab-separated columns"),
    (7, "1.0\tabc\t3.0\tSAX_LV_ENDOCARDIAL\t3\t1.0\t24", "y 'abc' is not a number"),
    (9, "1.0\t2.0\t3.0\tSAX_LV_MIDWALL\t3\t1.0\t24", "unknown contour type 'SAX_LV_MIDWALL'"),
    (11, "1.0\t2.0\t3.0\tSAX_LV_ENDOCARDIAL\t3.5\t1.0\t24", "slice '3.5' is not an integer"),
    (13, "1.0\tnan\t3.0\tSAX_LV_ENDOCARDIAL\t3\t1.0\t24", "is not finite"),
])
def test_broken_contour_file_names_file_and_line(tmp_path, line, bad, message):
    lines = GP_ED1.read_text().splitlines()
    lines[line - 1] = bad
    path = tmp_path / "GPFile_broken.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(bivme.RealDataError, match=rf"GPFile_broken.txt:{line}: .*{message}"):
        bivme.read_contours(path)


def test_broken_slice_control_point_and_model_files(tmp_path):
    info = (P1 / "guidepoints" / "SliceInfoFile.txt").read_text().splitlines()
    geo = bivme.read_slice_info(P1 / "guidepoints" / "SliceInfoFile.txt")
    assert sorted(geo) == list(range(1, 12))
    assert np.isclose(geo[1].pixel_mm[0], 1.40625)
    assert np.allclose([g.normal @ geo[1].normal for g in map(geo.get, range(1, 7))], 1.0, atol=1e-5)  # the SAX stack
    bad = tmp_path / "SliceInfoFile.txt"
    bad.write_text("\n".join(info[:3] + [info[3].replace("PixelSpacing", "Spacing")]) + "\n")
    with pytest.raises(bivme.RealDataError, match=r"SliceInfoFile.txt:4: needs the fields"):
        bivme.read_slice_info(bad)
    cp = P1 / "fitted-control-points" / "patient1_model_frame_024.txt"
    assert bivme.read_control_points(cp).shape == (388, 3)
    short = tmp_path / "cp.txt"
    short.write_text("\n".join(cp.read_text().splitlines()[:100]) + "\n")
    with pytest.raises(bivme.RealDataError, match=r"cp.txt: holds 99 control points, the biv-me model has 388"):
        bivme.read_control_points(short)
    model = tmp_path / "model"
    shutil.copytree(real.DATA_DIR / "model", model)
    faces = (model / "ETIndicesSorted.txt").read_text().splitlines()
    faces[41] = "0\t1\t2"  # a 0-based row in the 1-based file
    (model / "ETIndicesSorted.txt").write_text("\n".join(faces) + "\n")
    with pytest.raises(bivme.RealDataError, match=r"ETIndicesSorted.txt:42: vertex index outside 1..5810 \(the file is 1-based\)"):
        bivme.read_model(model)


def test_model_faces_are_read_one_based():
    biv = real.model()
    assert biv.faces.min() == 0 and biv.faces.max() == biv.subdivision.shape[0] - 1
    first = [int(t) for t in (real.DATA_DIR / "model" / "ETIndicesSorted.txt").read_text().split()[:3]]
    assert list(biv.faces[0]) == [t - 1 for t in first]


def _monte_carlo_volume_ml(shape, s, rng, n=60_000):
    """Volume by the inside fraction of uniform points in the bounding box (ray-parity sign)."""
    v = shape.vertices[s]
    lo, hi = v.min(axis=0), v.max(axis=0)
    p = lo + (hi - lo) * rng.random((n, 3))
    inside = shape.sdf(p, s) < 0
    return float(inside.mean() * np.prod(hi - lo) / 1000.0)


def test_reference_surfaces_are_closed_and_their_volumes_agree_with_monte_carlo():
    shape = real.load_frame("patient1-ed").shape
    rng = np.random.default_rng(0)
    for s in range(4):
        assert meshcheck.is_watertight(shape.faces[s])
        assert shape.volume(s) > 0
        mc = _monte_carlo_volume_ml(shape, s, rng)
        assert abs(mc - shape.volume(s)) < 0.04 * shape.volume(s), (s, mc, shape.volume(s))
    # LV cavity inside the LV epicardium, RV cavity inside the RV epicardium
    assert np.quantile(shape.sdf(shape.vertices[0], 1), 0.99) < 0.1
    assert np.quantile(shape.sdf(shape.vertices[2], 3), 0.99) < 0.1
    assert shape.volume(1) > shape.volume(0) + 50.0  # the LV myocardium (with the septum)


def test_end_diastole_is_the_largest_lv_volume_and_the_ejection_fraction_follows():
    vols = real.lv_volumes("patient1")
    assert len(vols) == 25
    frames = real.phase_frames("patient1")
    assert frames == {"ed": max(vols, key=vols.get), "es": min(vols, key=vols.get)}
    assert frames["ed"] != 0  # frame 0 is not end-diastole here
    ed, es = real.load_frame("patient1-ed").shape, real.load_frame("patient1-es").shape
    assert ed.params["frame"] == frames["ed"] and es.params["frame"] == frames["es"]
    assert np.isclose(ed.params["lv_ef"], (ed.volume(0) - es.volume(0)) / ed.volume(0))
    assert np.isclose(ed.params["rv_ef"], (ed.volume(2) - es.volume(2)) / ed.volume(2))
    assert 0.45 < ed.params["lv_ef"] < 0.75 and 0.40 < ed.params["rv_ef"] < 0.75


def _random_motion(seed):
    rng = np.random.default_rng(seed)
    return alignment.RigidTransform(Rotation.random(random_state=seed).as_matrix(), rng.uniform(-80, 80, 3))


def test_alignment_recovers_a_known_rigid_motion_of_a_synthetic_heart(heart):
    """The landmarks are picked on the heart as generated and move with it (they are anatomical points)."""
    landmarks = alignment.synthetic_landmarks(heart)
    centres = np.array([[3.0, -20.0, 1.0], [2.0, 0.0, -1.0]])
    base = alignment.to_atlas_frame(landmarks)
    centred = alignment.to_atlas_frame(landmarks, centres)
    for seed in range(3):
        motion = _random_motion(seed)
        for frame, found in ((base, alignment.to_atlas_frame(landmarks.moved(motion))),
                             (centred, alignment.to_atlas_frame(landmarks.moved(motion), motion.apply(centres)))):
            recovered = found.inverse().compose(frame)  # the motion the alignment infers: original -> moved
            np.testing.assert_allclose(recovered.rotation, motion.rotation, atol=1e-8)
            np.testing.assert_allclose(recovered.translation, motion.translation, atol=1e-6)
    # the cavity centres move the frame across the axis only, onto their mean
    np.testing.assert_allclose(centred.rotation, base.rotation)
    shift = centred.translation - base.translation
    assert abs(shift[1]) < 1e-9 and np.allclose(centred.apply(centres).mean(axis=0)[[0, 2]], 0.0)
    # a generated heart is already in the atlas frame: its long axis stays y, its origin near 0
    assert np.degrees(np.arccos(base.rotation[1] @ [0.0, 1.0, 0.0])) < 3.0
    assert np.linalg.norm(base.translation) < 4.0


def test_alignment_needs_a_long_axis_and_an_rv():
    lm = alignment.Landmarks(np.zeros(3), np.zeros((2, 3)), np.ones((2, 3)))
    with pytest.raises(ValueError, match="cannot define a long axis"):
        alignment.to_atlas_frame(lm)
    lm = alignment.Landmarks(np.zeros(3), np.array([[0.0, 90.0, 0.0]]), np.array([[0.0, 30.0, 0.0]]))
    with pytest.raises(ValueError, match="RV inserts lie on the LV long axis"):
        alignment.to_atlas_frame(lm)


def test_real_frames_in_the_atlas_frame():
    frame = real.load_frame("patient1-ed")
    lm = real.landmarks(frame.contours).moved(frame.to_atlas)
    mitral = lm.mitral.mean(axis=0)
    length = np.linalg.norm(mitral - lm.apex)
    np.testing.assert_allclose(mitral - lm.apex, [0.0, length, 0.0], atol=1e-9)  # the long axis is +y
    assert lm.apex[1] == pytest.approx(-alignment.equator_fraction() * length)
    assert lm.rv_insert.mean(axis=0)[0] < 0  # the RV towards -x
    obs = frame.observation()
    centres = real.sax_cavity_centres(obs.points, obs.surface, obs.slice_id, obs.slice_view)
    np.testing.assert_allclose(centres.mean(axis=0)[[0, 2]], 0.0, atol=1e-9)  # the LV cavity on the axis
    assert obs.points[obs.surface == 2].mean(axis=0)[0] < obs.points[obs.surface == 0].mean(axis=0)[0] - 20
    residual = frame.shape.params["alignment_residual_mm"]
    assert residual == pytest.approx(np.sqrt(np.mean(centres[:, 0] ** 2 + centres[:, 2] ** 2))) and 0 < residual < 5
    # the contours and the reference moved together: contour points lie near the fitted surfaces
    for s in obs.surfaces_present:
        assert np.abs(frame.shape.sdf(obs.points[obs.on(s)], s)).mean() < 2.5


def test_contour_observation_maps_types_to_surfaces_and_keeps_slices():
    frame = real.load_frame("patient1-ed")
    cf = frame.contours
    obs = real.contour_observation(frame.shape)
    assert isinstance(obs, SliceObservation) and isinstance(obs, Observation)
    rv_rows = np.isin(cf.types, ["SAX_RV_FREEWALL", "SAX_RV_SEPTUM", "LAX_RV_FREEWALL", "LAX_RV_SEPTUM"])
    assert int(obs.on(2).sum()) == int(rv_rows.sum())  # free wall + septum = RV endocardium
    assert int(obs.on(0).sum()) == int(np.char.endswith(cf.types.astype(str), "LV_ENDOCARDIAL").sum())
    assert len(obs) == sum(t[:4] in ("SAX_", "LAX_") for t in cf.types)  # the landmarks are not contour points
    assert obs.slices("sax") == [2, 3, 4, 5, 6] and obs.slices("lax") == [7, 8, 9, 11]
    fit, held = obs.select(obs.slices("sax")[::2] + [7, 8]), obs.select([3, 5, 9, 11])
    assert len(fit) + len(held) == len(obs) and set(fit.slice_id.tolist()).isdisjoint(held.slice_id.tolist())
    lv = real.contour_observation(frame.shape, surfaces=["lv_endo", "lv_epi"], normals="estimated")
    assert lv.surfaces_present == (0, 1) and lv.normals.shape == lv.points.shape
    with pytest.raises(ValueError, match="not 'x'.*use dataset 'real'"):
        real.contour_observation(type(frame.shape)("x", frame.shape.vertices, frame.shape.faces, {}))


def test_second_person_has_no_rv_epicardium_contours():
    obs = real.load_frame("patient2-es").observation()
    assert obs.surfaces_present == (0, 1, 2)  # rv_epi is simply unobserved
    assert real.phase_frames("patient2") == {"ed": 1, "es": 12}


def test_registered_dataset():
    ds = DATASETS.get("real")
    assert ds.ids() == ["patient1-ed", "patient1-es", "patient2-ed", "patient2-es"]
    assert ds.ids("ed") == ["patient1-ed", "patient2-ed"] and ds.ids("patient2") == ["patient2-ed", "patient2-es"]
    assert ds.load("patient1-es").id == "patient1-es"
    with pytest.raises(ValueError, match="unknown real frame 'patient3-ed'"):
        ds.load("patient3-ed")
    with pytest.raises(ValueError, match="choose one of all, ed, es"):
        ds.ids("test")


def test_real_contours_hold_out_alternate_slices():
    shape = real.load_frame("patient1-ed").shape
    obs = real.contour_observation(shape)
    split = real.contour_observation(shape, hold_out="alternate")
    assert split.slices() == [2, 4, 6, 7, 8, 9] and split.held_out.slices() == [3, 5, 11]
    assert len(split) + len(split.held_out) == len(obs)
    with pytest.raises(ValueError, match="hold_out must be one of none, alternate"):
        real.contour_observation(shape, hold_out="random")
