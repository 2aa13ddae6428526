"""The volume table and figure of the publisher, from hand-made store rows."""

from __future__ import annotations

from shapeuq.core.status import Status
from shapeuq.metrics.comparison import hierarchical_bootstrap
from shapeuq.publisher.volumes import volume_extras, volume_markdown


def _row(method, heart, rep, *, err, cover=None, point=False):
    m = {"vol_lv_cavity_ml": 140.0 + err, "vol_lv_cavity_true_ml": 140.0, "vol_lv_cavity_err_ml": err,
         "vol_lv_cavity_abs_err_ml": abs(err)}
    if not point:
        m.update(vol_lv_cavity_lo90_ml=130.0 + err, vol_lv_cavity_hi90_ml=150.0 + err, vol_lv_cavity_cover90=cover,
                 vol_lv_cavity_crps_ml=3.0, vol_lv_cavity_width90_ml=20.0, vol_lv_cavity_std_ml=6.0)
    return {"experiment": "samplers", "method": method, "method_label": method, "scenario": "surface_points",
            "scenario_label": "surface_points", "shape": heart, "repetition": rep, "status": Status.OK,
            "reference": False, "metrics": m}


def _rows():
    rows = [_row("nuts", f"test-{h}", r, err=float(h - r), cover=float(h != 2)) for h in range(4) for r in range(2)]
    rows += [_row("map", f"test-{h}", 0, err=5.0 + h, point=True) for h in range(4)]
    return rows


def test_volume_table_summarises_over_hearts_with_the_hierarchical_interval():
    lines = volume_markdown(_rows(), "samplers")
    nuts = next(ln for ln in lines if ln.startswith("| nuts"))
    cells = [c.strip() for c in nuts.strip("|").split("|")]
    assert cells[:3] == ["nuts", "LV cavity", "4"]
    cover = hierarchical_bootstrap([float(h != 2) for h in range(4) for _ in range(2)],
                                   [h for h in range(4) for _ in range(2)])
    assert cells[4].startswith(f"{cover.estimate:.3g}")  # 3 of 4 hearts covered
    mapped = [c.strip() for c in next(ln for ln in lines if ln.startswith("| map")).strip("|").split("|")]
    assert mapped[3] != "—" and mapped[4:] == ["—", "—", "—"]  # a point estimate: the error only
    assert volume_markdown([{**r, "metrics": {}} for r in _rows()], "samplers") == []


def test_volume_extras_adds_the_table_and_draws_the_interval_figure(tmp_path):
    class Table:
        extra: list

    table = Table()
    table.extra = []
    made = volume_extras("samplers")(_rows(), {"samplers": table, "other": Table()}, tmp_path)
    assert [p.name for p in made] == ["samplers_volumes.png"] and made[0].stat().st_size > 1000
    assert any("clinical volumes" in ln for ln in table.extra)
    assert volume_extras("samplers")(_rows(), {"cost": table}, tmp_path) == []
