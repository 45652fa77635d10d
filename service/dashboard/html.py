"""HTML pieces of the dashboard: the page shell (inline CSS and the sorting script), tables, cells."""

from __future__ import annotations

import html
import math
from typing import Iterable

__all__ = ["esc", "fmt", "page", "table", "delta_cell", "num_cell", "CSS", "SORT_JS"]

CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1d1d1f;background:#fafafa}
header{background:#1f2937;color:#f9fafb;padding:.8em 1.5em}header h1{margin:0;font-size:1.35em}
header p{margin:.2em 0 0;color:#d1d5db;font-size:.92em}nav{margin-top:.4em}nav a{color:#93c5fd;margin-right:1em}
main{padding:.5em 1.5em 3em;max-width:1500px}h2{margin:1.6em 0 .4em;border-bottom:2px solid #e5e7eb;padding-bottom:.2em}
h3{margin:1.1em 0 .3em;font-size:1.05em}
table{border-collapse:collapse;margin:.3em 0 1em;background:#fff;font-variant-numeric:tabular-nums}
td,th{border:1px solid #d1d5db;padding:.22em .55em;text-align:right;white-space:nowrap}
td.l,th.l{text-align:left}td.w{white-space:normal;text-align:left;min-width:20em}th{background:#f3f4f6;font-weight:600}
.scroll{overflow-x:auto;max-width:100%}
.note{color:#4b5563;font-size:.88em;max-width:60em}
.better{background:#dcfce7;color:#166534}.worse{background:#fee2e2;color:#991b1b}.same{color:#6b7280}
.bad{background:#fee2e2}.muted{color:#9ca3af}
table.sortable th{cursor:pointer;user-select:none}table.sortable th:after{content:" ⇅";color:#9ca3af;font-size:.8em}
table.sortable th[aria-sort=ascending]:after{content:" ▲";color:#111}
table.sortable th[aria-sort=descending]:after{content:" ▼";color:#111}
.tables{display:flex;flex-wrap:wrap;gap:0 2em;align-items:flex-start}
.grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(330px,1fr));gap:.8em}
figure{margin:0;background:#fff;border:1px solid #e5e7eb;padding:.4em}
figure img{display:block;width:100%;height:auto;image-rendering:pixelated}
figcaption{font-size:.85em;color:#374151;margin-top:.25em}
.plot{max-width:100%;height:auto;background:#fff;border:1px solid #e5e7eb}
img.confusion{width:min(100%,900px);image-rendering:pixelated}
.missing{display:flex;align-items:center;justify-content:center;aspect-ratio:4/3;background:#f3f4f6;
 color:#6b7280;font-size:.9em;text-align:center;padding:.5em}
.legend span{display:inline-block;margin-right:1em}.sw{display:inline-block;width:.9em;height:.9em;
 vertical-align:-.1em;border:1px solid #555;margin-right:.3em}
.bar img{vertical-align:middle;height:12px;width:180px}
dl.methods{display:grid;grid-template-columns:max-content 1fr;gap:.1em 1em;font-size:.9em}
dl.methods dt{font-weight:600;font-family:ui-monospace,monospace}dl.methods dd{margin:0}
code{font-size:.92em}
"""

#: click a header of a ``table.sortable`` to sort its body rows by that column
#: (numbers by ``data-v``, empty / NaN last; a second click reverses)
SORT_JS = """
document.querySelectorAll('table.sortable').forEach(function(t){
  t.querySelectorAll('thead th').forEach(function(th, col){
    th.addEventListener('click', function(){
      var asc = th.getAttribute('aria-sort') !== 'ascending';
      t.querySelectorAll('thead th').forEach(function(o){ o.removeAttribute('aria-sort'); });
      th.setAttribute('aria-sort', asc ? 'ascending' : 'descending');
      var body = t.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      function key(r){ var c = r.cells[col], v = c.getAttribute('data-v');
        if (v === null) return c.textContent.trim();
        var x = parseFloat(v); return isNaN(x) ? null : x; }
      rows.sort(function(a, b){
        var x = key(a), y = key(b);
        if (x === null && y === null) return 0; if (x === null) return 1; if (y === null) return -1;
        var c = (typeof x === 'number' && typeof y === 'number') ? x - y : String(x).localeCompare(String(y));
        return asc ? c : -c; });
      rows.forEach(function(r){ body.appendChild(r); });
    });
  });
});
"""


def esc(s: object) -> str:
    return html.escape(str(s), quote=True)


def fmt(v: float | None, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{digits}f}"


def num_cell(v: float | None, digits: int = 3, cls: str = "") -> str:
    """A numeric cell carrying its value for sorting."""
    ok = v is not None and not (isinstance(v, float) and math.isnan(v))
    c = f" class='{cls}'" if cls else ""
    return f"<td{c} data-v='{repr(float(v)) if ok else ''}'>{fmt(v, digits)}</td>"


def delta_cell(a: float, b: float, higher_better: bool, digits: int = 3) -> str:
    """``a − b`` coloured: green when ``a`` is better than ``b``, red when worse."""
    if any(x is None or math.isnan(x) for x in (a, b)):
        return "<td class='same'>–</td>"
    d = a - b
    if abs(d) < 0.5 * 10 ** -digits:
        return f"<td class='same' data-v='{d!r}'>±0</td>"
    better = (d > 0) == higher_better
    return (f"<td class='{'better' if better else 'worse'}' data-v='{d!r}' "
            f"title='{'better' if better else 'worse'}'>{d:+.{digits}f}</td>")


def table(header: Iterable[str], rows: Iterable[str], *, cls: str = "", left: int = 1, ident: str = "",
          titles: Iterable[str] | None = None) -> str:
    """A table; ``rows`` are ready ``<tr>`` strings; the first ``left`` columns are left-aligned."""
    header = list(header)
    titles = list(titles) if titles is not None else [""] * len(header)
    ths = "".join(f"<th class='{'l' if i < left else ''}'" + (f" title='{esc(t)}'" if t else "")
                  + f">{esc(h)}</th>" for i, (h, t) in enumerate(zip(header, titles)))
    a = (f" class='{cls}'" if cls else "") + (f" id='{ident}'" if ident else "")
    return f"<div class='scroll'><table{a}><thead><tr>{ths}</tr></thead><tbody>{''.join(rows)}</tbody></table></div>"


def page(title: str, subtitle: str, nav: list[tuple[str, str]], body: str) -> str:
    links = "".join(f"<a href='{esc(h)}'>{esc(t)}</a>" for t, h in nav)
    return ("<!doctype html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width,initial-scale=1'>"
            f"<title>{esc(title)}</title><style>{CSS}</style></head><body>"
            f"<header><h1>{esc(title)}</h1><p>{subtitle}</p><nav>{links}</nav></header>"
            f"<main>{body}</main><script>{SORT_JS}</script></body></html>")
