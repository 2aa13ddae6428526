"""The HTML leaderboard in a real headless browser: one row per method, sorting reorders rows."""

from pathlib import Path

from PIL import Image

from shapeuq.publisher.html import Section, render_html


def _page(tmp_path: Path) -> Path:
    sec = Section(title="samplers", headers=["method", "kind", "ECE ↓"],
                  rows=[["nuts", "", "0.05"], ["oracle (reference)", "reference", "0.01"], ["laplace", "", "—"]],
                  sort_keys=[["nuts", "", 0.05], ["oracle (reference)", "reference", 0.01], ["laplace", "", None]],
                  notes=["ECE: eq. (13)"], anchor="samplers")
    sec2 = Section(title="cost", headers=["method", "runtime [s] ↓"], rows=[["a", "3"], ["b", "1"]],
                   sort_keys=[["a", 3.0], ["b", 1.0]])
    figures = []
    for name, size in (("wide", (900, 300)), ("tall", (300, 700)), ("square", (400, 400))):
        figures.append(tmp_path / f"{name}.png")
        Image.new("RGB", size, (200, 60, 60)).save(figures[-1])
    sec3 = Section(title="figures", headers=["x"], rows=[["1"]], figures=figures)
    out = tmp_path / "index.html"
    out.write_text(render_html("shapeuq leaderboard", [sec, sec2, sec3], ["suite: test", "git revision: abc"]))
    return out


def test_page_is_self_contained(tmp_path):
    text = _page(tmp_path).read_text()
    assert "http://" not in text and "https://" not in text and "<link" not in text


def test_sorting_in_headless_chromium(tmp_path, browser_page):
    page = browser_page
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(_page(tmp_path).as_uri())
    first_col = lambda i: page.eval_on_selector_all(  # noqa: E731
        f"#table-{i} tbody tr", "rows => rows.map(r => r.cells[0].textContent)")
    assert first_col(0) == ["nuts", "oracle (reference)", "laplace"]
    assert len(first_col(1)) == 2
    page.click("#table-0 th:nth-child(3)")  # ECE ascending; missing last
    assert first_col(0) == ["oracle (reference)", "nuts", "laplace"]
    page.click("#table-0 th:nth-child(3)")  # descending; missing still last
    assert first_col(0) == ["nuts", "oracle (reference)", "laplace"]
    page.click("#table-1 th:nth-child(2)")
    assert first_col(1) == ["b", "a"]
    assert all(u.startswith("file://") for u in requests), requests
    page.screenshot(path=str(tmp_path / "leaderboard.png"), full_page=True)
    assert (tmp_path / "leaderboard.png").stat().st_size > 1000


def test_figures_keep_their_aspect_ratio_in_headless_chromium(tmp_path, browser_page):
    page = browser_page
    for width in (1300, 700):  # side by side, and narrow enough that the figures shrink
        page.set_viewport_size({"width": width, "height": 900})
        page.goto(_page(tmp_path).as_uri())
        page.wait_for_function("Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)")
        sizes = page.eval_on_selector_all("img", "imgs => imgs.map(i => [i.alt, i.naturalWidth, i.naturalHeight, "
                                                 "i.clientWidth, i.clientHeight])")
        assert sorted(s[0] for s in sizes) == ["square", "tall", "wide"]
        for alt, nw, nh, cw, ch in sizes:
            assert cw > 0 and ch > 0, (alt, cw, ch)
            assert abs((cw / ch) / (nw / nh) - 1) < 0.02, f"{alt}: natural {nw}x{nh}, shown {cw}x{ch} at width {width}"


def _detail_page(tmp_path: Path) -> Path:
    hearts_a = {"h0": [0.10, 1.0], "h1": [0.20, 2.0], "h2": [0.30, None]}
    hearts_b = {"h0": [0.05, 1.5], "h1": [0.25, 2.5], "h2": [0.10, 3.0], "h3": [0.5, 0.5]}
    details = [{"name": n, "columns": ["ECE ↓", "CD [mm] ↓"], "directions": ["lower", "lower"], "hearts": h}
               for n, h in (("nuts · 20 pts", hearts_a), ("spsr · 20 pts", hearts_b), ("laplace · 100 pts", {}))]
    sec = Section(title="sparsity", headers=["rank", "method", "scenario", "ECE ↓", "CD [mm] ↓", "notes"],
                  rows=[["1", "nuts", "20 pts", "0.2", "1.5", ""], ["2", "spsr", "20 pts", "0.225", "1.88", ""],
                        ["—", "laplace", "100 pts", "—", "—", "1x failed: boom"]],
                  sort_keys=[[1, "nuts", "20 pts", 0.2, 1.5, 0], [2, "spsr", "20 pts", 0.225, 1.88, 0],
                             [None, "laplace", "100 pts", None, None, 1]], details=details, anchor="sparsity")
    wide = tmp_path / "wide_grid.png"
    Image.new("RGB", (1600, 700), (60, 60, 200)).save(wide)
    sec.figures = [wide]
    out = tmp_path / "detail.html"
    out.write_text(render_html("board", [sec], ["suite: t"]))
    return out


def test_filter_expand_and_paired_comparison_in_headless_chromium(tmp_path, browser_page):
    page = browser_page
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(_detail_page(tmp_path).as_uri())
    visible = lambda: page.eval_on_selector_all(  # noqa: E731
        "#table-0 tbody tr:not(.detail)", "rs => rs.filter(r => r.offsetParent !== null).map(r => r.cells[1].textContent)")
    assert visible() == ["nuts", "spsr", "laplace"]
    page.fill("#table-0-filter", "NUTS laplace")  # rows with any of the words
    assert visible() == ["nuts", "laplace"]
    page.fill("#table-0-filter", "boom")
    assert visible() == ["laplace"]
    page.fill("#table-0-filter", "")
    assert visible() == ["nuts", "spsr", "laplace"]
    # expand: the per-heart values of the row, once; a second click closes them
    page.click("#table-0 tbody tr[data-i='0'] button.expand")
    detail = page.eval_on_selector_all("#table-0 tr.detail table.hearts tbody tr",
                                       "rs => rs.map(r => Array.from(r.cells).map(c => c.textContent))")
    assert detail == [["h0", "0.100", "1.00"], ["h1", "0.200", "2.00"], ["h2", "0.300", "—"]]
    assert page.eval_on_selector("#table-0 tr.detail", "d => d.previousElementSibling.getAttribute('data-i')") == "0"
    page.click("#table-0 tbody tr[data-i='0'] button.expand")
    assert page.eval_on_selector_all("#table-0 tr.detail", "d => d.length") == 0
    page.click("#table-0 tbody tr[data-i='2'] button.expand")
    assert "no heart with status ok" in page.inner_text("#table-0 tr.detail")
    page.click("#table-0 th:nth-child(4)")  # sorting closes the details and keeps one row per method
    assert page.eval_on_selector_all("#table-0 tr.detail", "d => d.length") == 0
    assert visible() == ["nuts", "spsr", "laplace"]
    # paired comparison: nuts - spsr on ECE over the 3 shared hearts
    page.click("#table-0-compare summary")
    page.click("#table-0-compare button")
    summary = page.inner_text("#table-0-compare .compare-summary")
    diffs = [0.10 - 0.05, 0.20 - 0.25, 0.30 - 0.10]
    assert page.inner_text("#table-0-compare .compare-mean") == f"{sum(diffs) / 3:.3g}"
    lo, hi = (float(x) for x in page.inner_text("#table-0-compare .compare-ci").split(","))
    assert min(diffs) - 1e-9 <= lo < sum(diffs) / 3 < hi <= max(diffs) + 1e-9
    assert "3 paired hearts" in summary and "nuts · 20 pts better on 1/3 hearts" in summary
    rows = page.eval_on_selector_all("#table-0-compare .compare-out tbody tr", "rs => rs.map(r => r.cells[0].textContent)")
    assert rows == ["h0", "h1", "h2"]
    page.select_option("#table-0-compare select[aria-label='column']", "1")  # CD: h2 is missing in nuts
    page.click("#table-0-compare button")
    assert "2 paired hearts" in page.inner_text("#table-0-compare .compare-summary")
    page.select_option("#table-0-compare select[aria-label='row B']", "2")
    page.click("#table-0-compare button")
    assert "no heart has a value" in page.inner_text("#table-0-compare .compare-out")
    # a many-panel figure takes the full width, still at its natural aspect
    nw, nh, cw, ch = page.eval_on_selector("img", "i => [i.naturalWidth, i.naturalHeight, i.clientWidth, i.clientHeight]")
    assert abs((cw / ch) / (nw / nh) - 1) < 0.02 and cw > 900
    assert errors == []


def test_published_figures_keep_their_aspect_in_headless_chromium(tmp_path, browser_page):
    """The leaderboard's own figures (reliability panels, AC grids, cost) shown at natural aspect."""
    import numpy as np

    from shapeuq.experiments.cost import cost_figure
    from shapeuq.publisher import figures as figs

    rows = []
    for k, method in enumerate(("laplace", "nuts", "hmc", "spsr", "bssd", "oracle")):
        for cond in ("surface_points[normals=oracle]", "surface_points[normals=estimated]"):
            for heart in ("h0", "h1", "h2"):
                ac = np.clip(figs.LEVELS ** (1 + 0.1 * k), 0, 1)
                rows.append({"method": method, "method_label": method, "scenario": "surface_points",
                             "scenario_label": cond, "shape": heart, "reference": method == "oracle",
                             "params": {"samples": 50 * (k + 1)}, "runtime_s": 1.0 + k, "artifacts": {},
                             "metrics": {**dict(zip(figs.AC_COLUMNS, ac)), "ece": 0.05 * k, "ess_per_s": 10.0 + k,
                                         "grad_evals": 100 * (k + 1)}})
    made = [figs.calibration_curves(rows, tmp_path / "calibration.png", "baselines")]
    made += figs.per_condition(rows, tmp_path, "ac", lambda rs, p, c: figs.ac_boxplots(rs, p, c))
    made.append(cost_figure(rows, tmp_path / "cost.png"))
    sec = Section(title="baselines", headers=["method"], rows=[["x"]], figures=made)
    page_path = tmp_path / "figs.html"
    page_path.write_text(render_html("board", [sec], []))
    page = browser_page
    for width in (1300, 800):
        page.set_viewport_size({"width": width, "height": 900})
        page.goto(page_path.as_uri())
        page.wait_for_function("Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)")
        sizes = page.eval_on_selector_all("img", "imgs => imgs.map(i => [i.alt, i.naturalWidth, i.naturalHeight, "
                                                 "i.clientWidth, i.clientHeight])")
        assert len(sizes) == 4
        for alt, nw, nh, cw, ch in sizes:
            assert abs((cw / ch) / (nw / nh) - 1) < 0.02, f"{alt}: natural {nw}x{nh}, shown {cw}x{ch} at {width}"


def test_embedded_figures_are_compacted_without_changing_their_size(tmp_path):
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from PIL import Image

    from shapeuq.publisher.html import compact_png

    fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
    ax.imshow(np.random.default_rng(0).random((60, 90)), cmap="viridis")
    fig.savefig(tmp_path / "f.png")
    plt.close(fig)
    raw = (tmp_path / "f.png").read_bytes()
    small = compact_png(raw)
    assert len(small) < len(raw)
    with Image.open(io.BytesIO(raw)) as a, Image.open(io.BytesIO(small)) as b:
        assert a.size == b.size
        diff = np.abs(np.asarray(a.convert("RGB"), float) - np.asarray(b.convert("RGB"), float))
        assert diff.mean() < 3.0  # 256 colours: close to the original everywhere
