"""The `real` experiment's carry-over findings (computed from rows), its convergence gate and its figure."""

from __future__ import annotations

import numpy as np

from shapeuq.experiments.real import (CARRIES, REAL, calibration_carries_over, noise_model_carries_over,
                                      volumes_carry_over)


def _row(experiment, shape, label, **metrics):
    return {"experiment": experiment, "status": "ok", "reference": False, "shape": shape, "method_label": label,
            "metrics": metrics}


def _rows(real_ece, synth_ece, real_cover=0.8, synth_cover=0.8):
    out = []
    for (label, re, se) in (("laplace", real_ece[0], synth_ece[0]), ("laplace (noise model)", real_ece[1], synth_ece[1])):
        out += [_row("real", f"patient{i}", label, heldout_ece=re, vol_lv_cavity_cover90=real_cover,
                     vol_lv_cavity_ml=110.0, vol_lv_cavity_true_ml=100.0) for i in range(3)]
        out += [_row("heldout-check", f"test-{i}", label, heldout_ece=se, vol_lv_cavity_cover90=synth_cover,
                     vol_lv_cavity_ml=101.0, vol_lv_cavity_true_ml=100.0) for i in range(3)]
    return out


def test_calibration_carries_over_by_the_gap_of_each_method():
    assert calibration_carries_over(_rows((0.2, 0.1), (0.15, 0.08))).verdict == "agrees"
    f = calibration_carries_over(_rows((0.2 + 2 * CARRIES, 0.1), (0.2, 0.1)))
    assert f.verdict == "partly agrees" and "+0.200" in f.evidence
    assert calibration_carries_over([]).verdict == "not enough cells"


def test_noise_model_finding_compares_the_sign_on_both():
    assert noise_model_carries_over(_rows((0.4, 0.1), (0.2, 0.1))).verdict == "agrees"
    assert noise_model_carries_over(_rows((0.1, 0.4), (0.2, 0.1))).verdict == "partly agrees"
    assert noise_model_carries_over(_rows((0.1, 0.4), (0.1, 0.2))).verdict == "disagrees"


def test_volume_finding_reports_coverage_and_bias():
    f = volumes_carry_over(_rows((0.1, 0.1), (0.1, 0.1), real_cover=0.0, synth_cover=0.75))
    assert f.verdict == "disagrees" and "+10 mL real vs +1 mL synthetic" in f.evidence
    assert volumes_carry_over(_rows((0.1, 0.1), (0.1, 0.1))).verdict == "agrees"


def test_real_rows_carry_the_convergence_gate():
    assert "sampling" in REAL.metric_names()


def test_frames_figure_marks_fitted_and_held_out_points(tmp_path):
    from shapeuq.experiments.real_figure import draw_frames
    from shapeuq.publisher.surface_maps import SurfaceMap

    rng = np.random.default_rng(0)
    v = rng.normal(size=(30, 3)) * 20
    f = np.array([[0, 1, 2], [2, 3, 4], [5, 6, 7]])
    view = SurfaceMap("m", "patient1-ed", [v], [f], [np.abs(v[:, 0])], [np.zeros(30)], ["lv_endo"],
                      points=v[:10], rv_azimuth=None)
    out = draw_frames([(view, v[10:15]), (view, np.zeros((0, 3)))], tmp_path / "real_frames.png", "title")
    assert out.is_file() and out.stat().st_size > 10_000
