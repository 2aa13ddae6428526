"""The experiments' own figures draw what their rows hold, and nothing when there is nothing to draw."""

from PIL import Image

from shapeuq.experiments.cost import cost_figure


def test_cost_figure(tmp_path):
    rows = [{"method": m, "method_label": f"{m}[samples={s}]", "params": {"samples": s}, "runtime_s": s / 50,
             "metrics": {"ess_per_s": 10.0 * s / 50, "grad_evals": 20 * s}} for m in ("nuts", "hmc")
            for s in (50, 100, 500)]
    rows.append({"method": "laplace", "method_label": "laplace", "params": {}, "runtime_s": 1.0,
                 "metrics": {"ess_per_s": 300.0, "grad_evals": 900}})
    out = cost_figure(rows, tmp_path / "cost.png")
    assert out is not None and Image.open(out).size[0] > 600
    assert cost_figure([{**r, "metrics": {}} for r in rows], tmp_path / "none.png") is None
