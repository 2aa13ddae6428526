"""The leaderboard as one self-contained HTML page: sortable, filterable tables whose rows expand
to per-heart values, a paired comparison of two rows per table, embedded figures, provenance.

No network requests: styles and the script are inline, figures are data URIs, so the page opens
from the file system. The comparison's bootstrap runs in the page with a fixed seed, so the same
page shows the same interval.
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Section:
    """One table of the page: headers, display strings and the values used for sorting."""

    title: str
    headers: list[str]
    rows: list[list[str]]
    sort_keys: list[list[float | str | None]] | None = None
    notes: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    anchor: str = ""
    csv: str = ""  # the table's CSV file, relative to the page (linked beside the title and in the provenance)
    # per row (optional): {"name", "columns": [header...], "directions": [...], "hearts": {heart: [value...]}}
    details: list[dict] | None = None


_STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2rem auto;max-width:1440px;
     color:#1d2330;padding:0 1rem}
p,.findings,.notes p,nav{max-width:1100px}
h1{font-size:1.6rem}h2{font-size:1.25rem;margin-top:2.2rem;border-bottom:1px solid #dde;padding-bottom:.2rem}
table{border-collapse:collapse;font-size:.86rem;margin:.6rem 0}
th,td{border:1px solid #d7dbe5;padding:.25rem .5rem;text-align:right;white-space:nowrap}
th{background:#eef1f7;cursor:pointer;user-select:none;position:sticky;top:0;white-space:normal;vertical-align:bottom;
   min-width:4.5em}
td:nth-child(2){white-space:normal;min-width:12em}
.ci{font-size:.72rem;color:#5b6275}
th:hover{background:#dfe5f2}th.asc::after{content:" \\25B2"}th.desc::after{content:" \\25BC"}
td:first-child,th:first-child,td:nth-child(2),th:nth-child(2){text-align:left}
td.note{white-space:normal;text-align:left;min-width:14em;max-width:30em;font-size:.75rem;color:#5b6275}
.findings li{margin:.25rem 0}.findings strong{color:#23304d}
details.more-prov summary{cursor:pointer;color:#4a5163}table.sortable:not(.all) .more{display:none}
button.columns{font-size:.78rem;cursor:pointer}details.note summary{cursor:pointer}details.note div{margin:.1rem 0}
a.csv{font-size:.75rem;font-weight:normal;margin-left:.4rem}details.prov summary{font-weight:600;cursor:pointer}
tr.reference td{color:#5b6275;font-style:italic}
.notes{font-size:.8rem;color:#4a5163}.prov{font-size:.8rem;background:#f6f7fa;padding:.6rem;border-radius:4px}
img{max-width:100%;height:auto;border:1px solid #e4e6ee;margin:.4rem 0}
.figs{display:flex;flex-wrap:wrap;gap:.6rem;align-items:flex-start}.figs img{max-width:48%;height:auto}
.figs img.wide{max-width:100%}
caption{text-align:left;caption-side:top}
.tools{font-size:.82rem;margin:.6rem 0 .2rem;display:flex;flex-wrap:wrap;gap:.5rem;align-items:center}
.tools input.filter{padding:.2rem .4rem;min-width:22em}
button.expand{border:1px solid #c5cad8;background:#fff;border-radius:3px;cursor:pointer;font-size:.75rem;
              padding:0 .3rem;margin-right:.3rem}
tr.detail td{background:#fafbfd;text-align:left;white-space:normal}
table.hearts{font-size:.78rem;margin:.2rem 0}table.hearts th{cursor:default;position:static}
details.compare{font-size:.82rem;margin:.3rem 0}details.compare select{max-width:22em}
.compare-out{margin:.4rem 0}.compare-out table th{cursor:default;position:static}
"""

_SCRIPT = """
function fmt(x){ if (x === null || x === undefined || isNaN(x)) return '—';
  var a = Math.abs(x); if (a !== 0 && (a >= 1e4 || a < 1e-3)) return x.toExponential(2);
  return a >= 100 ? x.toFixed(0) : x.toPrecision(3); }
function esc(t){ var d = document.createElement('span'); d.textContent = t; return d.innerHTML; }
function rng(seed){ return function(){ seed |= 0; seed = seed + 0x6D2B79F5 | 0;
  var t = Math.imul(seed ^ seed >>> 15, 1 | seed); t = t + Math.imul(t ^ t >>> 7, 61 | t) ^ t;
  return ((t ^ t >>> 14) >>> 0) / 4294967296; }; }
function bootstrap(d, n, seed){  // percentile-bootstrap 95% interval of the mean of d
  var r = rng(seed), means = [];
  for (var b = 0; b < n; b++){ var s = 0; for (var i = 0; i < d.length; i++) s += d[Math.floor(r() * d.length)];
    means.push(s / d.length); }
  means.sort(function(a, b){ return a - b; });
  return [means[Math.floor(0.025 * (n - 1))], means[Math.ceil(0.975 * (n - 1))]]; }
function closeDetails(t){ t.querySelectorAll('tr.detail').forEach(function(d){ d.remove(); });
  t.querySelectorAll('button.expand').forEach(function(b){ b.textContent = '+'; b.setAttribute('aria-expanded', 'false'); }); }
function heartTable(det){
  var hearts = Object.keys(det.hearts);
  if (!hearts.length) return '<em>no heart with status ok</em>';
  var h = '<table class="hearts"><thead><tr><th>heart</th>' + det.columns.map(function(c){ return '<th>' + esc(c) + '</th>'; }).join('')
        + '</tr></thead><tbody>';
  hearts.forEach(function(k){ h += '<tr><td>' + esc(k) + '</td>' + det.hearts[k].map(function(v){ return '<td>' + fmt(v) + '</td>'; }).join('') + '</tr>'; });
  return h + '</tbody></table>'; }
document.querySelectorAll('table.sortable').forEach(function(t){
  var keys = JSON.parse(t.getAttribute('data-keys'));
  var details = JSON.parse(t.getAttribute('data-details') || 'null');
  t.tHead.querySelectorAll('th').forEach(function(th, col){
    th.addEventListener('click', function(){
      closeDetails(t);
      var body = t.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      var asc = !th.classList.contains('asc');
      t.tHead.querySelectorAll('th').forEach(function(h){h.classList.remove('asc','desc');});
      th.classList.add(asc ? 'asc' : 'desc');
      rows.sort(function(a, b){
        var x = keys[+a.getAttribute('data-i')][col], y = keys[+b.getAttribute('data-i')][col];
        if (x === null && y === null) return 0;
        if (x === null) return 1;
        if (y === null) return -1;
        var c = (typeof x === 'number' && typeof y === 'number') ? x - y : String(x).localeCompare(String(y));
        return asc ? c : -c;
      });
      rows.forEach(function(r){body.appendChild(r);});
    });
  });
  t.querySelectorAll('button.expand').forEach(function(b){
    b.addEventListener('click', function(ev){
      ev.stopPropagation();
      var tr = b.closest('tr'), next = tr.nextElementSibling;
      if (next && next.classList.contains('detail')){ next.remove(); b.textContent = '+'; b.setAttribute('aria-expanded', 'false'); return; }
      var d = document.createElement('tr'); d.className = 'detail';
      d.innerHTML = '<td colspan="' + tr.cells.length + '">' + heartTable(details[+tr.getAttribute('data-i')]) + '</td>';
      tr.parentNode.insertBefore(d, tr.nextSibling); b.textContent = '−'; b.setAttribute('aria-expanded', 'true');
    });
  });
  var wide = document.getElementById(t.id + '-columns');
  if (wide) wide.addEventListener('click', function(){
    var all = t.classList.toggle('all'), n = t.tHead.querySelectorAll('th.more').length;
    wide.setAttribute('aria-pressed', String(all));
    wide.textContent = all ? 'show the headline columns only' : 'show ' + n + ' more columns';
  });
  var box = document.getElementById(t.id + '-filter');
  if (box) box.addEventListener('input', function(){
    closeDetails(t);
    var words = box.value.toLowerCase().split(/\\s+/).filter(Boolean);
    Array.prototype.forEach.call(t.tBodies[0].rows, function(r){
      var text = r.textContent.toLowerCase();
      r.style.display = !words.length || words.some(function(w){ return text.indexOf(w) >= 0; }) ? '' : 'none';
    });
  });
  var cmp = document.getElementById(t.id + '-compare');
  if (cmp) cmp.querySelector('button').addEventListener('click', function(){
    var sel = cmp.querySelectorAll('select'), a = +sel[0].value, b = +sel[1].value, c = +sel[2].value;
    var A = details[a], B = details[b], out = cmp.querySelector('.compare-out');
    var hearts = Object.keys(A.hearts).filter(function(h){ return h in B.hearts && A.hearts[h][c] !== null && B.hearts[h][c] !== null; });
    if (a === b){ out.innerHTML = '<p>pick two different rows</p>'; return; }
    if (!hearts.length){ out.innerHTML = '<p>no heart has a value of ' + esc(A.columns[c]) + ' in both rows</p>'; return; }
    var diff = hearts.map(function(h){ return A.hearts[h][c] - B.hearts[h][c]; });
    var mean = diff.reduce(function(s, x){ return s + x; }, 0) / diff.length;
    var ci = diff.length > 1 ? bootstrap(diff, 2000, 12345) : [NaN, NaN];
    var dir = A.directions[c], better = 0;
    diff.forEach(function(x){ if ((dir === 'lower' && x < 0) || (dir === 'higher' && x > 0)) better++; });
    var h = '<p class="compare-summary">' + esc(A.columns[c]) + ': ' + esc(A.name) + ' − ' + esc(B.name)
      + ' = <b class="compare-mean">' + fmt(mean) + '</b> [<span class="compare-ci">' + fmt(ci[0]) + ', ' + fmt(ci[1])
      + '</span>] (mean of per-heart differences, 95% percentile bootstrap over ' + diff.length + ' paired hearts)'
      + ((dir === 'lower' || dir === 'higher') ? '; ' + esc(A.name) + ' better on ' + better + '/' + diff.length + ' hearts' : '') + '</p>';
    h += '<table class="hearts"><thead><tr><th>heart</th><th>' + esc(A.name) + '</th><th>' + esc(B.name) + '</th><th>difference</th></tr></thead><tbody>';
    hearts.forEach(function(k, i){ h += '<tr><td>' + esc(k) + '</td><td>' + fmt(A.hearts[k][c]) + '</td><td>' + fmt(B.hearts[k][c]) + '</td><td>' + fmt(diff[i]) + '</td></tr>'; });
    out.innerHTML = h + '</tbody></table>';
  });
});
"""


WIDE_PX = 1000  # figures wider than this get the page's full width (many panels), the others half of it


def _png_width(raw: bytes) -> int:
    """The width in pixels from a PNG's IHDR chunk (0 when the file is not a PNG)."""
    return int.from_bytes(raw[16:20], "big") if raw[:8] == b"\x89PNG\r\n\x1a\n" else 0


def compact_png(raw: bytes) -> bytes:
    """The same picture (same size) as a 256-colour palette PNG: matplotlib's plots use few colours, and
    the page embeds every figure, so this keeps one self-contained file a few MB smaller."""
    import io

    from PIL import Image

    with Image.open(io.BytesIO(raw)) as im:
        small = im.convert("RGBA").quantize(colors=256, method=Image.Quantize.FASTOCTREE)
        out = io.BytesIO()
        small.save(out, format="PNG", optimize=True)
    return out.getvalue() if out.tell() < len(raw) else raw


def _img(path: Path) -> str:
    raw = Path(path).read_bytes()
    data = base64.b64encode(compact_png(raw) if _png_width(raw) else raw).decode("ascii")
    wide = ' class="wide"' if _png_width(raw) > WIDE_PX else ""
    return f'<img alt="{html.escape(Path(path).stem)}"{wide} src="data:image/png;base64,{data}">'


def _clean(v):
    return None if v is None or (isinstance(v, float) and v != v) else v


def _table(sec: Section, index: int) -> str:
    keys = sec.sort_keys if sec.sort_keys is not None else [list(r) for r in sec.rows]
    keys = [[k if isinstance(k, (int, float, str)) or k is None else str(k) for k in row] for row in keys]
    keys = [[_clean(k) for k in row] for row in keys]  # NaN -> None
    notes = bool(sec.headers) and sec.headers[-1].strip().lower() == "notes"
    more = hidden_columns(sec)
    mark = lambda j: ' class="more"' if j in more else ""  # noqa: E731
    head = "".join(f"<th{mark(j)}>{header_html(h)}</th>" for j, h in enumerate(sec.headers))
    body = []
    for i, row in enumerate(sec.rows):
        cls = ' class="reference"' if any("(reference)" in str(c) for c in row[:2]) else ""
        cells = [html.escape(str(c)) if j < 2 else cell_html(str(c)) for j, c in enumerate(row)]
        if notes and cells:
            cells[-1] = note_summary(str(row[-1]))
        if sec.details is not None and cells:
            cells[0] = (f'<button class="expand" type="button" aria-expanded="false" title="per-heart values">+</button>'
                        + cells[0])
        note = len(cells) - 1 if notes else None  # the notes cell: small, wrapping, left-aligned
        tds = "".join(f"<td{' class=note' if j == note else mark(j)}>{c}</td>" for j, c in enumerate(cells))
        body.append(f'<tr data-i="{i}"{cls}>{tds}</tr>')
    data_keys = html.escape(json.dumps(keys), quote=True)
    extra = ""
    if sec.details is not None:
        clean = [{**d, "hearts": {h: [_clean(v) for v in vals] for h, vals in d.get("hearts", {}).items()}}
                 for d in sec.details]
        extra = f' data-details="{html.escape(json.dumps(clean), quote=True)}"'
    return (f'<table class="sortable" id="table-{index}" data-keys="{data_keys}"{extra}>'
            f"<caption>{_tools(sec, index)}</caption>"
            f"<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>")


_INTERVAL = re.compile(r"^(\S+) (\[[^\]]*\].*|\([^()]*\))$")  # "0.041 [0.013, 0.071]...", "4/4 (2 converged)"


def cell_html(text: str) -> str:
    """A value cell: its first word on one line, an interval or a parenthesis after it on a second,
    smaller line, so that a column is as wide as its longest interval, not value and interval together."""
    m = _INTERVAL.match(text)
    if m is None:  # a label such as surface_points[normals=estimated] may wrap before its bracket
        return html.escape(text).replace("[", "<wbr>[") if " " not in text else html.escape(text)
    return f"{html.escape(m.group(1))}<br><span class='ci'>{html.escape(m.group(2))}</span>"


def header_html(text: str) -> str:
    """A header that may wrap at its spaces and after the underscores of a column name."""
    return html.escape(text).replace("_", "_<wbr>")


def provenance_html(lines: list[str], long: int = 200) -> str:
    """The provenance lines; those longer than `long` characters (timings per phase, versions) behind
    a click, named by what precedes their first colon."""
    short = [ln for ln in lines if len(ln) <= long]
    rest = [ln for ln in lines if len(ln) > long]
    out = "".join(f"<div>{html.escape(ln)}</div>" for ln in short)
    if rest:
        names = "; ".join(ln.split(":")[0][:60] for ln in rest)
        out += (f"<details class='more-prov'><summary>{html.escape(names)}</summary>"
                + "".join(f"<div>{html.escape(ln)}</div>" for ln in rest) + "</details>")
    return out


def finding_html(text: str) -> str:
    """One finding line, with its Markdown **bold** (the experiment and the verdict) kept bold."""
    return re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", html.escape(text))


def hidden_columns(sec: Section) -> set[int]:
    """The columns behind the table's "all columns" button: those after the first HEADLINE, except
    a last notes column."""
    last = len(sec.headers) - (1 if sec.headers and sec.headers[-1].strip().lower() == "notes" else 0)
    return set(range(HEADLINE, last)) if last > HEADLINE else set()


def _tools(sec: Section, index: int) -> str:
    """The filter box, the button that shows every column, and the paired comparison of two rows
    when the rows have per-heart values."""
    tid = f"table-{index}"
    n_more = len(hidden_columns(sec))
    parts = [f"<div class='tools'><label>filter <input class='filter' id='{tid}-filter' type='search' "
             f"placeholder='rows with any of these words, e.g. nuts oracle'></label>"
             + (f" <button class='columns' id='{tid}-columns' type='button' aria-pressed='false'>"
                f"show {n_more} more columns</button>" if n_more else "")
             + (" <span>+ in the first column: per-heart values</span>" if sec.details is not None else "")
             + "</div>"]
    if sec.details:
        names = [html.escape(d.get("name") or str(sec.rows[i][1])) for i, d in enumerate(sec.details)]
        opts = "".join(f"<option value='{i}'>{n}</option>" for i, n in enumerate(names))
        opts_b = "".join(f"<option value='{i}'{' selected' if i == min(1, len(names) - 1) else ''}>{n}</option>"
                         for i, n in enumerate(names))
        cols = "".join(f"<option value='{j}'>{html.escape(c)}</option>"
                       for j, c in enumerate(sec.details[0].get("columns", [])))
        parts.append(f"<details class='compare' id='{tid}-compare'><summary>compare two rows heart by heart</summary>"
                     f"<select aria-label='row A'>{opts}</select> − <select aria-label='row B'>{opts_b}</select> "
                     f"on <select aria-label='column'>{cols}</select> <button type='button'>compare</button>"
                     "<div class='compare-out'></div></details>")
    return "".join(parts)


HEADLINE = 8  # columns a table shows at first (its layout's order: the headline first); the rest on a click
NOTE_CHARS = 80  # a row's notes longer than this show their first reason, the rest on demand


def note_summary(text: str) -> str:
    """A row's notes as one short line: the first reason (cut) and how many more, with the full
    text, one reason a line, in a <details> that opens on a click. Short notes stay as they are."""
    if len(text) <= NOTE_CHARS:
        return html.escape(text)
    reasons = [r.strip() for r in text.split("; ") if r.strip()]
    first = reasons[0] if len(reasons[0]) <= NOTE_CHARS - 12 else reasons[0][: NOTE_CHARS - 13] + "…"
    more = f" (+{len(reasons) - 1} more)" if len(reasons) > 1 else ""
    return (f"<details class='note'><summary>{html.escape(first + more)}</summary>"
            + "".join(f"<div>{html.escape(r)}</div>" for r in reasons) + "</details>")


def page_title(suite: str) -> str:
    """The page's title: it names the suite, and a smoke run says that its numbers test the harness."""
    title = f"shapeuq leaderboard: suite {suite}"
    return title + (" (a smoke run: tiny budgets on one heart; the numbers test the harness, not the methods)"
                    if suite == "smoke" else "")


def render_html(title: str, sections: list[Section], provenance: list[str], intro: str = "",
                findings: list[str] = ()) -> str:
    """The whole page as a string (write it to leaderboard/index.html): title, provenance with the
    CSV files, findings, then one section per table."""
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>"]
    if intro:
        parts.append(f"<p>{html.escape(intro)}</p>")
    prov = provenance_html(provenance)
    csvs = " · ".join(f"<a href='{html.escape(s.csv, quote=True)}'>{html.escape(s.csv)}</a>" for s in sections if s.csv)
    parts.append(f"<details class='prov' id='provenance' open><summary>Provenance</summary>{prov}"
                 + (f"<div>tables as CSV: {csvs}</div>" if csvs else "") + "</details>")
    if findings:
        parts.append("<h2>The paper's claims, checked</h2><ul class='findings'>"
                     + "".join(f"<li>{finding_html(f)}</li>" for f in findings) + "</ul>")
    parts.append("<nav>" + " · ".join(
        f"<a href='#{html.escape(s.anchor or f'sec-{i}')}'>{html.escape(s.title)}</a>" for i, s in enumerate(sections)
    ) + "</nav>")
    for i, sec in enumerate(sections):
        link = f" <a class='csv' href='{html.escape(sec.csv, quote=True)}'>CSV</a>" if sec.csv else ""
        parts.append(f"<h2 id='{html.escape(sec.anchor or f'sec-{i}')}'>{html.escape(sec.title)}{link}</h2>")
        parts.append(_table(sec, i))
        if sec.notes:
            parts.append("<div class='notes'>" + "".join(f"<p>{html.escape(n)}</p>" for n in sec.notes) + "</div>")
        if sec.figures:
            parts.append("<div class='figs'>" + "".join(_img(f) for f in sec.figures if Path(f).exists()) + "</div>")
    parts.append(f"<script>{_SCRIPT}</script></body></html>")
    return "\n".join(parts)
