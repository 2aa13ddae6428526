"""The page as a reader meets it (headless Chromium): the title names the suite, the provenance and
the CSV links come first, long notes are one line per row with the full text on a click, and the
filter finds the rows with any of its words."""

from shapeuq.publisher.html import NOTE_CHARS, Section, note_summary, page_title, render_html

LONG = "; ".join([f"2x geometry not scored: could not extract the reconstruction's lv_endo mesh ({i})" for i in range(4)])


def page_file(tmp_path):
    rows = [["1", "nuts-numpyro (oracle normals)", "0.1", ""], ["2", "spsr", "0.2", LONG],
            ["ref", "oracle (reference)", "0.0", "short note"]]
    sec = Section(title="Samplers", headers=["rank", "method", "ece ↓", "notes"], rows=rows, anchor="samplers",
                  csv="samplers.csv")
    text = render_html(page_title("default"), [sec], ["suite: default, 3 cells", "git revision: abc"])
    path = tmp_path / "index.html"
    path.write_text(text)
    return path


def test_title_provenance_csv_and_notes_in_headless_chromium(tmp_path, browser_page):
    page = browser_page
    page.goto(page_file(tmp_path).as_uri())
    assert page.title() == "shapeuq leaderboard: suite default"
    # the provenance comes before the first table, with the CSV files linked
    order = page.evaluate("() => Array.from(document.querySelectorAll('#provenance, table.sortable')).map(e => e.tagName)")
    assert order == ["DETAILS", "TABLE"]
    assert page.eval_on_selector_all("#provenance a", "as => as.map(a => a.getAttribute('href'))") == ["samplers.csv"]
    assert page.get_attribute("h2#samplers a.csv", "href") == "samplers.csv"
    # a long note is one summary line; its full text shows on a click
    note = "#table-0 tbody tr[data-i='1'] td:last-child"
    summary = page.inner_text(f"{note} summary")
    assert summary.endswith("(+3 more)") and len(summary) <= NOTE_CHARS
    height = page.eval_on_selector("#table-0 tbody tr[data-i='1']", "r => r.getBoundingClientRect().height")
    assert height < 40  # one line, not a wall of text
    page.click(f"{note} summary")
    full = page.eval_on_selector_all(f"{note} details div", "ds => ds.map(d => d.offsetHeight > 0 && d.textContent)")
    assert full == LONG.split("; ")
    assert page.inner_text("#table-0 tbody tr[data-i='2'] td:last-child") == "short note"
    # the placeholder's own example finds rows: any of its words
    visible = lambda: page.eval_on_selector_all(  # noqa: E731
        "#table-0 tbody tr", "rs => rs.filter(r => r.offsetParent !== null).map(r => r.cells[1].textContent)")
    example = page.get_attribute("#table-0-filter", "placeholder").split("e.g. ")[1]
    page.fill("#table-0-filter", example)
    assert visible() == ["nuts-numpyro (oracle normals)", "oracle (reference)"]
    page.fill("#table-0-filter", "lv_endo")  # the notes' full text is searched too
    assert visible() == ["spsr"]


def test_a_smoke_run_says_so_in_its_title():
    assert "smoke run" in page_title("smoke") and "not the methods" in page_title("smoke")
    assert page_title("paper") == "shapeuq leaderboard: suite paper"


def test_note_summary_keeps_short_notes_and_escapes():
    assert note_summary("1x failed: <boom>") == "1x failed: &lt;boom&gt;"
    assert note_summary(LONG).startswith("<details class='note'><summary>2x geometry not scored")


def test_a_wide_table_shows_its_headline_columns_and_the_rest_on_a_click(tmp_path, browser_page):
    from shapeuq.publisher.html import HEADLINE

    headers = ["rank", "method", "cells ok"] + [f"cd_{j} [mm] ↓" for j in range(30)] + ["notes"]
    rows = [[str(i + 1), f"method-{i}", "4/4"] + [f"{10 * i + j:.3f}" for j in range(30)] + [LONG if i else ""]
            for i in range(3)]
    keys = [[i + 1, f"method-{i}", 4] + [float(10 * i + j) for j in range(30)] + [0] for i in range(3)]
    sec = Section(title="Wide", headers=headers, rows=rows, sort_keys=keys, anchor="wide")
    path = tmp_path / "wide.html"
    path.write_text(render_html(page_title("default"), [sec], ["suite: default"]))
    page = browser_page
    page.goto(path.as_uri())
    shown = lambda: page.eval_on_selector_all(  # noqa: E731
        "#table-0 thead th", "hs => hs.filter(h => h.offsetParent !== null).map(h => h.textContent)")
    assert shown() == headers[:HEADLINE] + ["notes"]  # the headline first, the notes last
    width = lambda: page.eval_on_selector("#table-0", "t => t.getBoundingClientRect().width")  # noqa: E731
    assert width() <= page.eval_on_selector("body", "b => b.clientWidth")  # fits the page
    page.click("#table-0-columns")
    assert shown() == headers and page.get_attribute("#table-0-columns", "aria-pressed") == "true"
    assert width() > page.eval_on_selector("body", "b => b.clientWidth")  # all 34 columns do not
    page.click("#table-0 thead th:nth-child(20)")  # a column behind the button sorts by its own keys
    page.click("#table-0 thead th:nth-child(20)")
    assert page.eval_on_selector_all("#table-0 tbody tr", "rs => rs.map(r => r.cells[1].textContent)") == [
        "method-2", "method-1", "method-0"]
    page.click("#table-0-columns")
    assert shown() == headers[:HEADLINE] + ["notes"]


def test_a_headline_of_real_intervals_fits_a_1280_px_window(tmp_path, browser_page):
    """Eight headline columns of 'mean [lo, hi]' values under long column names fit the page: the
    interval goes under its mean, headers wrap after underscores, notes wrap in their own cell."""
    from shapeuq.publisher.html import HEADLINE

    names = ["ece_truth ↓", "crps_truth_mm [mm] ↓", "ece_band ↓", "ece ↓", "sharpness90_truth_mm [mm] ↓"]
    headers = ["rank", "method", "cells ok"] + names + [f"extra_column_{j}" for j in range(6)] + ["notes"]
    rows = [[f"={i + 1}", f"laplace-evidence (noise model) {i}", "4/4 (2 converged)"]
            + ["0.0412 [0.00998, 0.0713]", "0.912 [0.868, 0.937]", "0.0394 [0.0133, 0.0639]",
               "0.0391 [0.0153, 0.0621]", "5.28 [5.05, 5.58]"] + ["1.0 [0.9, 1.1]"] * 6 + [LONG] for i in range(4)]
    sec = Section(title="Samplers", headers=headers, rows=rows, anchor="samplers")
    path = tmp_path / "real.html"
    path.write_text(render_html(page_title("default"), [sec], ["suite: default"]))
    page = browser_page
    page.set_viewport_size({"width": 1280, "height": 900})
    page.goto(path.as_uri())
    assert HEADLINE == 8
    assert page.evaluate("() => document.documentElement.scrollWidth") <= 1280  # no sideways scrolling
    width = page.eval_on_selector("#table-0", "t => t.getBoundingClientRect().width")
    assert width <= page.eval_on_selector("body", "b => b.clientWidth")
    cell = "#table-0 tbody tr[data-i='0'] td:nth-child(4)"
    assert page.inner_text(f"{cell} .ci") == "[0.00998, 0.0713]"  # the interval on its own line
    assert page.eval_on_selector(cell, "c => c.textContent") == "0.0412[0.00998, 0.0713]"
    assert page.inner_text("#table-0 tbody tr[data-i='0'] td:nth-child(3) .ci") == "(2 converged)"
    assert page.eval_on_selector("#table-0 thead th:nth-child(5)", "h => h.textContent") == "crps_truth_mm [mm] ↓"


def test_cells_headers_provenance_and_findings_markup():
    from shapeuq.publisher.html import cell_html, finding_html, header_html, provenance_html

    assert cell_html("0.041 [0.013, 0.071]") == "0.041<br><span class='ci'>[0.013, 0.071]</span>"
    assert cell_html("0.0155 [-0.00649, 0.0381]; p = 1.0 (n = 4)").endswith("[-0.00649, 0.0381]; p = 1.0 (n = 4)</span>")
    assert cell_html("4/4 (2 converged)") == "4/4<br><span class='ci'>(2 converged)</span>"
    assert cell_html("surface_points[normals=estimated]") == "surface_points<wbr>[normals=estimated]"
    for plain in ("laplace (noise model) 0.046; nuts 0.05", "0.39", "—", "a <b>"):
        assert cell_html(plain) == plain.replace("<", "&lt;").replace(">", "&gt;")
    assert header_html("crps_truth_mm [mm] <") == "crps_<wbr>truth_<wbr>mm [mm] &lt;"
    long = "cell time by phase (summed over cells): " + "fit 1 s (1 %), " * 30
    out = provenance_html(["date: today", long, "versions: " + "x " * 120])
    assert out.startswith("<div>date: today</div><details class='more-prov'><summary>"
                          "cell time by phase (summed over cells); versions</summary>")
    assert finding_html("**noise** — claim: **not enough hearts (n=2)**. a < b") == (
        "<strong>noise</strong> — claim: <strong>not enough hearts (n=2)</strong>. a &lt; b")
