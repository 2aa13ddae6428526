"""The HTML leaderboard in a real headless browser: one row per method, sorting reorders rows."""

from pathlib import Path

from PIL import Image

from shapeuq.leaderboard.html import Section, render_html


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
