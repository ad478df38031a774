"""The board as one static HTML page (`leaderboard/index.html`): inline CSS and a few lines of inline script, no
external assets, readable on a laptop and a phone.

At 1280 px every column fits (headers and the description and status columns wrap, an interval goes on a second
line); on a narrow screen a table scrolls sideways with its name column held in place, and each section's long
explanation folds away under its title so that the first table is near the top. A click on a header sorts its
table by the key `sort_key` wrote into each cell (units understood: "9.7 ms" < "1.22 s"; "–" last either way),
an arrow showing the direction. The submitter's words (description, authors) are escaped plain text: the only
links are the board's own (an entry's file, the Table-2 results) and the entry's validated `method.url`.
"""

from __future__ import annotations

import html
import re
from collections.abc import Sequence

import pandas as pd

NAME_COLUMNS = ("Generator", "Policy")
TEXT_COLUMNS = {"Description": "desc", "Status": "status"}
"""Columns of words, left-aligned and wrapping (class names)."""

LINK = re.compile(r"\[([^\]]+)\]\(((?:submissions/|results/)[^)\s\"'<>]+)\)")
"""The board's own Markdown links (an entry's file, the Table-2 results), made anchors in names and section texts."""

_RANK = re.compile(r"^(\d+)=?$")
_OF = re.compile(r"^(\d+) (?:of|×) (\d+)$")
_FIGURE = re.compile(r"^(-?\d+(?:\.\d+)?)(?:\s*(ms|s|%))?")
_SCALE = {"ms": 1e-3, "s": 1.0, "%": 1.0, None: 1.0}


def sort_key(text: str) -> float | str | None:
    """The number a cell sorts by: a rank ("2=" -> 2), a count ("3 of 10" -> 30 per cent, "2 × 98" seeds ×
    scenes -> 196), a figure in its unit ("9.7 ms" -> 0.0097 s, "93.9 % [87, 97]" -> 93.9, "77.2 ± 2.7 %" ->
    77.2); None for no value ("–", empty), which sorts last; the text itself for words."""
    text = text.strip()
    if text in ("", "–"):
        return None
    if rank := _RANK.match(text):
        return float(rank[1])
    if count := _OF.match(text):
        k, n = float(count[1]), float(count[2])
        return 100 * k / n if " of " in text else k * n
    if figure := _FIGURE.match(text):
        return float(figure[1]) * _SCALE[figure[2]]
    return text


def _links(escaped: str) -> str:
    return LINK.sub(lambda m: f'<a href="{m[2]}">{m[1]}</a>', escaped)


def _figure(text: str) -> str:
    """A figure's interval ("93.9 % [87, 97]") goes on a second, smaller line: the tables then fit a page's width."""
    value, sep, interval = text.partition(" [")
    if not sep or not interval.endswith("]") or not interval[0].isdigit():
        return html.escape(text, quote=False)
    return f'{html.escape(value)}<br><span class="ci">[{html.escape(interval)}</span>'


def _cell(column: str, text: str, url: str) -> str:
    """One `<td>`: a name (its link to the entry file), the submitter's words (escaped, the entry's url beside
    them), or a figure with its sort key."""
    if column in NAME_COLUMNS:
        return f'<td class="name">{_links(html.escape(text, quote=False))}</td>'
    if column in TEXT_COLUMNS:
        words = html.escape(text, quote=False)
        if column == "Description" and url:
            words += f' <a href="{html.escape(url)}" rel="nofollow noopener">link</a>'
        return f'<td class="{TEXT_COLUMNS[column]}">{words}</td>'
    key = sort_key(text)
    attr = "" if isinstance(key, str) else f' data-sort="{"" if key is None else f"{key:.6g}"}"'
    return f"<td{attr}>{_figure(text)}</td>"


def html_table(frame: pd.DataFrame) -> str:
    """A board table (hidden columns "_*" left out; "_url" puts the entry's link beside its description)."""
    columns = [c for c in frame.columns if not c.startswith("_")]
    urls: Sequence[str] = list(frame["_url"]) if "_url" in frame else [""] * len(frame)
    named = ' class="name"'
    head = "".join(f'<th{named if c in NAME_COLUMNS else ""} tabindex="0">{html.escape(c)}</th>' for c in columns)
    rows = []
    for url, (_, row) in zip(urls, frame[columns].iterrows(), strict=True):
        rows.append("<tr>" + "".join(_cell(c, str(row[c]), url) for c in columns) + "</tr>")
    body = "\n".join(rows)
    return f'<div class="scroll"><table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table></div>\n'


STYLE = """body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:1em;color:#1b1f24;
line-height:1.35;}
h1{font-size:1.5em;margin:.2em 0 .3em;}h2{font-size:1.25em;margin:1.4em 0 .3em;border-bottom:1px solid #d0d7de;
padding-bottom:.15em;}
p{margin:.3em 0;max-width:80em;}p.bank{font-weight:600;margin:.6em 0 0;}
details{margin:.2em 0 .4em;max-width:80em;color:#3d444d;}summary{cursor:pointer;color:#0969da;}
div.scroll{overflow-x:auto;max-width:100%;}
table{border-collapse:separate;border-spacing:0;margin:.3em 0 1em;font-size:.75em;}
th,td{border-right:1px solid #d0d7de;border-bottom:1px solid #d0d7de;padding:.25em .28em;text-align:right;
white-space:nowrap;background:#fff;}
tr>:first-child{border-left:1px solid #d0d7de;}thead th{border-top:1px solid #d0d7de;}
th{background:#f6f8fa;white-space:normal;vertical-align:bottom;min-width:2.5em;cursor:pointer;
user-select:none;}
th[aria-sort=ascending]::after{content:" \\25B2";}th[aria-sort=descending]::after{content:" \\25BC";}
td.name,td.desc,td.status{text-align:left;}td.desc{white-space:normal;min-width:5em;max-width:7.5em;}
td.status{white-space:normal;min-width:6em;max-width:10em;}
th.name,td.name{position:sticky;left:0;z-index:1;text-align:left;box-shadow:inset 1px 0 0 #d0d7de;}th.name{z-index:2;}
tbody tr:nth-child(even) td{background:#f6f8fa;}
span.ci{font-size:.85em;color:#57606a;}
@media (max-width:600px){body{margin:.6em;}h1{font-size:1.3em;}}"""
"""Headers and words wrap so that a 20-column table fits 1280 px; the name column sticks when a table scrolls."""


SORT_SCRIPT = """function cellKey(row, i) {
  var cell = row.children[i], key = cell.getAttribute("data-sort");
  if (key === null) { return cell.textContent.trim().toLowerCase(); }
  return key === "" ? null : parseFloat(key);
}
function sortBy(th) {
  var body = th.closest("table").tBodies[0], i = Array.prototype.indexOf.call(th.parentNode.children, th);
  var up = th.getAttribute("aria-sort") !== "ascending";
  th.parentNode.querySelectorAll("th").forEach(function (h) { h.removeAttribute("aria-sort"); });
  th.setAttribute("aria-sort", up ? "ascending" : "descending");
  Array.prototype.slice.call(body.rows).sort(function (a, b) {
    var x = cellKey(a, i), y = cellKey(b, i);
    if (x === null || y === null) { return (x === null) - (y === null); }
    if (typeof x !== typeof y) { return typeof x === "number" ? -1 : 1; }
    return (x > y ? 1 : x < y ? -1 : 0) * (up ? 1 : -1);
  }).forEach(function (r) { body.appendChild(r); });
}
document.querySelectorAll("th").forEach(function (th) {
  th.addEventListener("click", function () { sortBy(th); });
  th.addEventListener("keydown", function (e) { if (e.key === "Enter") { sortBy(th); } });
});"""
"""Sort a table by a clicked header (the cells' `data-sort` keys; no value last in either direction)."""


def _prose(text: str) -> str:
    """Section text: escaped, the board's own links made anchors, code quotes dropped."""
    return _links(html.escape(text, quote=False)).replace("`", "")


def render_page(lead: str, intro: str, sections) -> str:
    """The page: the title and a one-line `lead`, then per section its title, its explanation folded away (the
    `intro` too), and its tables."""
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             "<title>catbench leaderboard</title>", f"<style>\n{STYLE}\n</style>", "</head>", "<body>",
             "<h1>catbench leaderboard</h1>", f"<p>{_prose(lead)}</p>",
             f"<details><summary>About the board</summary><p>{_prose(intro)}</p></details>"]  # fmt: skip
    for title, text, groups in sections:
        parts.append(f"<h2>{html.escape(title)}</h2>")
        parts.append(f"<details><summary>How to read it</summary><p>{_prose(text[0].upper() + text[1:])}</p>"
                     "</details>")  # fmt: skip
        if not groups:
            parts.append("<p>No submissions yet.</p>")
        for label, frame in groups:
            parts.append(f'<p class="bank">{html.escape(label)}</p>')
            parts.append(html_table(frame))
    parts += [f"<script>\n{SORT_SCRIPT}\n</script>", "</body>", "</html>", ""]
    return "\n".join(parts)
