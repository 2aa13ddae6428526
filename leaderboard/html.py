"""The leaderboard as one self-contained HTML page: sortable tables, embedded figures, provenance.

No network requests: styles and the sorting script are inline, figures are data URIs, so the
page opens from the file system.
"""

from __future__ import annotations

import base64
import html
import json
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


_STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2rem auto;max-width:1200px;
     color:#1d2330;padding:0 1rem}
h1{font-size:1.6rem}h2{font-size:1.25rem;margin-top:2.2rem;border-bottom:1px solid #dde;padding-bottom:.2rem}
table{border-collapse:collapse;font-size:.86rem;margin:.6rem 0}
th,td{border:1px solid #d7dbe5;padding:.25rem .5rem;text-align:right;white-space:nowrap}
th{background:#eef1f7;cursor:pointer;user-select:none;position:sticky;top:0}
th:hover{background:#dfe5f2}th.asc::after{content:" \\25B2"}th.desc::after{content:" \\25BC"}
td:first-child,th:first-child,td:nth-child(2),th:nth-child(2){text-align:left}
td:last-child{white-space:normal;text-align:left;min-width:16em;max-width:30em;font-size:.75rem;color:#5b6275}
.findings li{margin:.2rem 0}
tr.reference td{color:#5b6275;font-style:italic}
.notes{font-size:.8rem;color:#4a5163}.prov{font-size:.8rem;background:#f6f7fa;padding:.6rem;border-radius:4px}
img{max-width:100%;height:auto;border:1px solid #e4e6ee;margin:.4rem 0}
.figs{display:flex;flex-wrap:wrap;gap:.6rem;align-items:flex-start}.figs img{max-width:48%;height:auto}
"""

_SCRIPT = """
document.querySelectorAll('table.sortable').forEach(function(t){
  var keys = JSON.parse(t.getAttribute('data-keys'));
  t.querySelectorAll('th').forEach(function(th, col){
    th.addEventListener('click', function(){
      var body = t.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      var asc = !th.classList.contains('asc');
      t.querySelectorAll('th').forEach(function(h){h.classList.remove('asc','desc');});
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
});
"""


def _img(path: Path) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(Path(path).stem)}" src="data:image/png;base64,{data}">'


def _table(sec: Section, index: int) -> str:
    keys = sec.sort_keys if sec.sort_keys is not None else [list(r) for r in sec.rows]
    keys = [[k if isinstance(k, (int, float, str)) or k is None else str(k) for k in row] for row in keys]
    keys = [[None if isinstance(k, float) and k != k else k for k in row] for row in keys]  # NaN -> None
    head = "".join(f"<th>{html.escape(h)}</th>" for h in sec.headers)
    body = []
    for i, row in enumerate(sec.rows):
        cls = ' class="reference"' if any("(reference)" in str(c) for c in row[:2]) else ""
        tds = "".join(f"<td>{html.escape(str(c))}</td>" for c in row)
        body.append(f'<tr data-i="{i}"{cls}>{tds}</tr>')
    data_keys = html.escape(json.dumps(keys), quote=True)
    return (f'<table class="sortable" id="table-{index}" data-keys="{data_keys}">'
            f"<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>")


def render_html(title: str, sections: list[Section], provenance: list[str], intro: str = "",
                findings: list[str] = ()) -> str:
    """The whole page as a string (write it to leaderboard/index.html)."""
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>"]
    if intro:
        parts.append(f"<p>{html.escape(intro)}</p>")
    if findings:
        parts.append("<h2>The paper's claims, checked</h2><ul class='findings'>"
                     + "".join(f"<li>{html.escape(f)}</li>" for f in findings) + "</ul>")
    parts.append("<nav>" + " · ".join(
        f"<a href='#{html.escape(s.anchor or f'sec-{i}')}'>{html.escape(s.title)}</a>" for i, s in enumerate(sections)
    ) + "</nav>")
    for i, sec in enumerate(sections):
        parts.append(f"<h2 id='{html.escape(sec.anchor or f'sec-{i}')}'>{html.escape(sec.title)}</h2>")
        parts.append(_table(sec, i))
        if sec.notes:
            parts.append("<div class='notes'>" + "".join(f"<p>{html.escape(n)}</p>" for n in sec.notes) + "</div>")
        if sec.figures:
            parts.append("<div class='figs'>" + "".join(_img(f) for f in sec.figures if Path(f).exists()) + "</div>")
    prov = "".join(f"<div>{html.escape(line)}</div>" for line in provenance)
    parts.append(f"<h2 id='provenance'>Provenance</h2><div class='prov'>{prov}</div>")
    parts.append(f"<script>{_SCRIPT}</script></body></html>")
    return "\n".join(parts)
