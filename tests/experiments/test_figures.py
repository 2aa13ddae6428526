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


def test_cost_points_are_means_of_heart_means_with_the_tables_interval():
    import numpy as np

    from shapeuq.experiments.cost import cost_points
    from shapeuq.metrics.comparison import hierarchical_bootstrap

    ess = {("h0", 0): 10.0, ("h0", 1): 14.0, ("h1", 0): 20.0, ("h2", 0): 30.0}
    rows = [{"method": "nuts", "shape": h, "params": {"samples": 100}, "runtime_s": 2.0,
             "metrics": {"ess_per_s": v, "grad_evals": 500}} for (h, _), v in ess.items()]
    rows.append({"method": "nuts", "shape": "h0", "params": {"samples": 50}, "runtime_s": 1.0,
                 "metrics": {"ess_per_s": 5.0, "grad_evals": float("nan")}})
    pts = cost_points(rows)["nuts"]
    (s50, one), (s100, many) = pts["ess_per_s"]
    assert (s50, s100) == (50, 100)
    assert np.isclose(many.mean, np.mean([12.0, 20.0, 30.0]))  # the heart means' mean, not the cells'
    ref = hierarchical_bootstrap(list(ess.values()), [h for h, _ in ess], seed=0)
    assert (many.lo, many.hi) == (ref.lo, ref.hi) and many.lo < many.mean < many.hi
    assert one.mean == 5.0 and np.isnan(one.lo)  # one cell: no interval
    assert [s for s, _ in pts["grad_evals"]] == [100]  # a non-finite value is left out, not drawn


def test_cost_axes_are_labelled_in_plain_numbers():
    from shapeuq.experiments.cost import _log_axis
    from shapeuq.publisher.figures import pyplot

    plt = pyplot()
    fig, ax = plt.subplots()
    ax.plot([50, 100, 500], [3.5, 900.0, 6400.0])
    ax.set(xscale="log", yscale="log")
    _log_axis(ax.xaxis, [50, 100, 500])
    _log_axis(ax.yaxis, None)
    fig.canvas.draw()
    xs = [t.get_text() for t in ax.get_xticklabels()]
    ys = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    assert xs == ["50", "100", "500"]
    assert "5" in ys and "1,000" in ys and all("$" not in t and "e" not in t for t in ys)
    assert not [t.get_text() for t in ax.get_yminorticklabels() if t.get_text()]
    plt.close(fig)
