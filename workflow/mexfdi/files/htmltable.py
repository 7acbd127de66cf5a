"""Tables as small self-contained HTML pages, for people: Snakemake's HTML report shows an
``.html`` result inline (in a frame) where it offers any other text file as a download, so the
tables the report carries are written in this form beside their TSV (for programs) and
Markdown (for a text viewer).

One page per table: a title, optional lines under it, the table (sticky header, numbers
right-aligned, a header's ``title`` attribute its definition), notes, and a glossary of the
columns. No script, no external resource: the page renders the same in the report's frame, in
a browser opened on the file, and offline.
"""

from __future__ import annotations

import html
import re
from collections.abc import Mapping, Sequence

__all__ = ["page"]

#: Text that reads as a number, or the dash that stands for none: right-aligned.
_NUMERIC = re.compile(r"^(—|[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?)( / .*)?$")
#: Markdown code spans in notes (``timing/cpu_time.md``), shown as code.
_CODE = re.compile(r"`([^`]+)`")

_STYLE = """
body { font: 13px/1.4 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       color: #1e293b; margin: 12px; }
h1 { font-size: 16px; margin: 0 0 6px; }
p { margin: 4px 0; max-width: 110ch; }
.wrap { overflow: auto; max-height: 75vh; border: 1px solid #cbd5e1; margin: 8px 0; }
table { border-collapse: collapse; }
th, td { padding: 3px 8px; border-bottom: 1px solid #e2e8f0; white-space: nowrap; }
th { position: sticky; top: 0; background: #f1f5f9; text-align: left; vertical-align: bottom;
     white-space: normal; min-width: 5em; max-width: 12em; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tbody tr:nth-child(even) { background: #f8fafc; }
tbody tr:hover { background: #e0f2fe; }
code { font-size: 12px; background: #f1f5f9; padding: 0 2px; }
dl { display: grid; grid-template-columns: max-content 1fr; gap: 2px 12px; max-width: 120ch; }
dt { font-weight: 600; }
dd { margin: 0; }
"""


def _inline(text: str) -> str:
    """``text`` escaped, its Markdown code spans as ``<code>``."""
    return _CODE.sub(r"<code>\1</code>", html.escape(text, quote=False))


def page(
    title: str,
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    *,
    intro: Sequence[str] = (),
    notes: Sequence[str] = (),
    glossary: Mapping[str, str] | None = None,
) -> str:
    """One table as a self-contained HTML page.

    Parameters
    ----------
    title : str
        The page's heading and ``<title>``.
    header : sequence of str
        The column headers as a reader sees them (with their units).
    rows : sequence of sequence of str
        The cells, already formatted; each row as long as ``header``.
    intro, notes : sequence of str
        Paragraphs above and below the table (Markdown code spans shown as code).
    glossary : mapping of str to str, optional
        Header → its definition: each header cell's tooltip, and a list under the table.

    Returns
    -------
    str
        The page, ending in a newline.

    Raises
    ------
    ValueError
        A row of another length than ``header``.
    """
    for k, r in enumerate(rows):
        if len(r) != len(header):
            raise ValueError(f"table {title!r}: row {k} has {len(r)} cells, the header "
                             f"{len(header)}")
    glossary = dict(glossary or {})

    def th(h: str) -> str:
        tip = glossary.get(h)
        attr = f' title="{html.escape(tip)}"' if tip else ""
        return f"<th scope=\"col\"{attr}>{html.escape(h)}</th>"

    def td(c: str) -> str:
        cls = ' class="num"' if _NUMERIC.match(c) else ""
        return f"<td{cls}>{html.escape(c)}</td>"

    body = ["<tr>" + "".join(td(c) for c in r) + "</tr>" for r in rows]
    out = [
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>", f"<style>{_STYLE}</style>", "</head>", "<body>",
        f"<h1>{html.escape(title)}</h1>", *(f"<p>{_inline(p)}</p>" for p in intro),
        '<div class="wrap"><table>',
        "<thead><tr>" + "".join(th(h) for h in header) + "</tr></thead>",
        "<tbody>", *body, "</tbody>", "</table></div>",
        *(f"<p>{_inline(p)}</p>" for p in notes),
    ]
    shown = [(h, glossary[h]) for h in dict.fromkeys(header) if h in glossary]
    if shown:
        out += ["<h2 style=\"font-size:14px\">Columns</h2>", "<dl>",
                *(f"<dt>{html.escape(h)}</dt><dd>{_inline(d)}</dd>" for h, d in shown), "</dl>"]
    out += ["</body>", "</html>"]
    return "\n".join(out) + "\n"
