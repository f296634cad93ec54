"""The report's ``index.html``: the ablation table, the plots and the overlays, with captions.

One self-contained page (inline CSS, relative links): it links only files that
exist in the report folder, so a moved folder keeps working.
"""

from __future__ import annotations

import dataclasses
import html
import re
from collections.abc import Sequence
from pathlib import Path

import pandas as pd


@dataclasses.dataclass(frozen=True)
class Figure:
    """An image of the report folder (relative path), its caption and the file of its numbers."""

    file: str
    caption: str
    data_file: str | None = None


@dataclasses.dataclass(frozen=True)
class Section:
    title: str
    intro: str
    figures: tuple[Figure, ...]


_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1400px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; max-width: 100%; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }
td { overflow-wrap: anywhere; }
td.num { white-space: nowrap; }
td:not(.num) { text-align: left; }
th:first-child, td:first-child { text-align: left; }
figure { margin: 1em 0 2em; }
figure img { max-width: 100%; border: 1px solid #ccc; }
figcaption { font-size: 0.9em; color: #444; max-width: 70em; }
code { background: #f3f3f3; padding: 0 0.2em; overflow-wrap: anywhere; }
.note { color: #666; font-size: 0.9em; }
"""


def _esc(value: object) -> str:
    return html.escape(str(value), quote=True)


#: A cell that reads as a number or an interval (kept on one line; text cells may wrap, so
#: that a long path never widens the page past the window).
_NUMERIC = re.compile(r"^[\[\]0-9+\-−.,% e]*$")


def table_html(df: pd.DataFrame, floatfmt: str = "{:.3f}") -> str:
    """An HTML table of ``df`` (cells escaped; floats formatted; missing values blank)."""

    def text(v: object) -> str:
        if v is None or (isinstance(v, float) and v != v):
            return ""
        if isinstance(v, float):
            return floatfmt.format(v)
        return str(v)

    def cell(v: object) -> str:
        t = text(v)
        num = ' class="num"' if t and (isinstance(v, (int, float)) or _NUMERIC.match(t)) else ""
        return f"<td{num}>{_esc(t)}</td>"

    head = "".join(f"<th>{_esc(c)}</th>" for c in df.columns)
    body = "\n".join(
        "<tr>" + "".join(cell(v) for v in row) + "</tr>" for row in df.itertuples(index=False)
    )
    return f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>"


def _figure_html(root: Path, fig: Figure) -> str:
    if not (root / fig.file).is_file():
        return ""
    data = ""
    if fig.data_file and (root / fig.data_file).is_file():
        data = f' <a href="{_esc(fig.data_file)}">numbers</a>'
    return (
        f'<figure><a href="{_esc(fig.file)}"><img src="{_esc(fig.file)}" alt="{_esc(fig.caption)}"></a>'
        f"<figcaption>{_esc(fig.caption)}{data}</figcaption></figure>"
    )


def render_index(
    root: Path,
    *,
    title: str,
    inputs: dict[str, str],
    tables: Sequence[tuple[str, str, pd.DataFrame]],
    sections: Sequence[Section],
    notes: Sequence[str] = (),
    links: Sequence[tuple[str, str]] = (),
) -> str:
    """The page's HTML. ``tables``: (heading, caption, table); ``links``: (file, text) of extra files."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_esc(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_esc(title)}</h1>",
        "<ul>"
        + "".join(f"<li>{_esc(k)}: <code>{_esc(v)}</code></li>" for k, v in inputs.items())
        + "</ul>",
    ]
    for heading, caption, df in tables:
        parts += [f"<h2>{_esc(heading)}</h2>", f"<p>{_esc(caption)}</p>", table_html(df)]
    for sec in sections:
        figs = [h for h in (_figure_html(root, f) for f in sec.figures) if h]
        parts += [f"<h2>{_esc(sec.title)}</h2>", f"<p>{_esc(sec.intro)}</p>"]
        parts += figs or ['<p class="note">(none)</p>']
    extra = [(f, t) for f, t in links if (root / f).is_file()]
    if extra:
        parts.append("<h2>Files</h2><ul>")
        parts += [f'<li><a href="{_esc(f)}">{_esc(f)}</a>: {_esc(t)}</li>' for f, t in extra]
        parts.append("</ul>")
    if notes:
        parts.append("<h2>Notes</h2><ul>")
        parts += [f'<li class="note">{_esc(n)}</li>' for n in notes]
        parts.append("</ul>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
