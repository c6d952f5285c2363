"""Writing a report's sections as one self-contained HTML file and as Markdown with PNG files.

Every piece of text in a section is plain text: it is escaped here, once, for each output, so
method names, options and messages from plugins can never inject markup.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import pandas as pd


@dataclass
class Text:
    text: str


@dataclass
class Pre:
    """Preformatted text (e.g. the config as JSON)."""

    text: str


@dataclass
class Table:
    name: str  # file stem of its CSV
    data: pd.DataFrame  # raw values, written to CSV
    formats: Mapping[str, Callable[[object], str]] = field(default_factory=dict)
    headers: Mapping[str, str] = field(default_factory=dict)

    def cells(self) -> tuple[list[str], list[list[str]]]:
        columns = list(self.data.columns)
        header = [self.headers.get(c, c) for c in columns]
        rows = [
            [self.formats.get(c, format_value)(value) for c, value in zip(columns, row, strict=True)]
            for row in self.data.itertuples(index=False, name=None)
        ]
        return header, rows


@dataclass
class Figure:
    name: str  # file stem of its PNG
    png: bytes
    caption: str


Block = Text | Pre | Table | Figure


@dataclass
class Section:
    anchor: str
    title: str
    blocks: list[Block] = field(default_factory=list)

    def add(self, *blocks: Block) -> Section:
        self.blocks.extend(blocks)
        return self


def format_value(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        if math.isinf(value):
            return "inf"
        if value.is_integer() and abs(value) < 1e9:
            return str(int(value))
        return f"{value:.3g}"
    try:
        if pd.isna(value):  # pandas NA, NaT
            return ""
    except (TypeError, ValueError):
        pass
    return str(value)


def escape_html(text: object) -> str:
    return html.escape(str(text), quote=True)


_MD_SPECIAL = re.compile(r"([\\`*_\[\]{}|~#!])")


def escape_md(text: object) -> str:
    """Plain text safe in Markdown (and in GitHub's HTML-passing Markdown): markup characters
    backslash-escaped, <, > and & as entities, one line."""
    s = " ".join(str(text).splitlines())
    s = _MD_SPECIAL.sub(r"\\\1", s)
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


# ---------------------------------------------------------------- HTML

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;max-width:1320px;
padding:0 1.2rem 3rem;color:#1d1d1f;line-height:1.45}
h1{font-size:1.6rem;margin:1.2rem 0 .3rem}h2{font-size:1.25rem;margin-top:2.2rem;border-bottom:1px solid #ddd}
nav ul{columns:3;font-size:.9rem;list-style:none;padding-left:0}
table{border-collapse:collapse;font-size:.82rem;margin:.6rem 0;
display:block;overflow-x:auto}th,td{border:1px solid #ddd;padding:.2rem .45rem;text-align:left;
white-space:nowrap}th{background:#f3f3f3;white-space:normal;vertical-align:bottom}td.num{text-align:right}
figure{margin:.8rem 0}figure img{max-width:100%;height:auto}figcaption{font-size:.85rem;color:#555}
pre{background:#f6f6f6;padding:.6rem;overflow-x:auto;font-size:.8rem}p.note{color:#555}
td.flag-bad{background:#fde2e1;font-weight:600}
"""


def _html_block(block: Block) -> str:
    if isinstance(block, Text):
        return f"<p>{escape_html(block.text)}</p>"
    if isinstance(block, Pre):
        return f"<pre>{escape_html(block.text)}</pre>"
    if isinstance(block, Figure):
        data = base64.b64encode(block.png).decode("ascii")
        return (f'<figure><img src="data:image/png;base64,{data}" alt="{escape_html(block.caption)}">'
                f"<figcaption>{escape_html(block.caption)}</figcaption></figure>")
    header, rows = block.cells()
    numeric = [block.data[c].dtype.kind in "iufb" for c in block.data.columns]
    out = ["<table><thead><tr>", *(f"<th>{escape_html(h)}</th>" for h in header), "</tr></thead><tbody>"]
    for row in rows:
        out.append("<tr>")
        for cell, is_number in zip(row, numeric, strict=True):
            css = "flag-bad" if "REGRESSION" in cell else "num" if is_number else ""
            out.append(f'<td class="{css}">{escape_html(cell)}</td>' if css else f"<td>{escape_html(cell)}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def to_html(title: str, intro: list[str], sections: list[Section]) -> str:
    nav = "".join(f'<li><a href="#{escape_html(s.anchor)}">{escape_html(s.title)}</a></li>' for s in sections)
    body = []
    for s in sections:
        body.append(f'<section id="{escape_html(s.anchor)}"><h2>{escape_html(s.title)}</h2>')
        body.extend(_html_block(b) for b in s.blocks)
        body.append("</section>")
    lines = "".join(f"<p>{escape_html(t)}</p>" for t in intro)
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{escape_html(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{escape_html(title)}</h1>{lines}<nav><ul>{nav}</ul></nav>{''.join(body)}</body></html>\n"
    )


# ---------------------------------------------------------------- Markdown


def _md_table(block: Table) -> str:
    header, rows = block.cells()
    if not rows:
        return "_(empty table)_"
    lines = ["| " + " | ".join(escape_md(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(escape_md(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _md_block(block: Block, figure_dir: str) -> str:
    if isinstance(block, Text):
        return escape_md(block.text)
    if isinstance(block, Pre):
        longest = max((len(m) for m in re.findall(r"`+", block.text)), default=0)
        fence = "`" * max(3, longest + 1)
        return f"{fence}\n{block.text}\n{fence}"
    if isinstance(block, Figure):
        return f"![{escape_md(block.caption)}]({figure_dir}/{block.name}.png)"
    return _md_table(block)


def to_markdown(title: str, intro: list[str], sections: list[Section], figure_dir: str = "figures") -> str:
    parts = [f"# {escape_md(title)}", *(escape_md(t) for t in intro)]
    parts.append("\n".join(f"- [{escape_md(s.title)}](#{s.anchor})" for s in sections))
    for s in sections:
        parts.append(f'<a id="{escape_html(s.anchor)}"></a>\n\n## {escape_md(s.title)}')
        parts.extend(_md_block(b, figure_dir) for b in s.blocks)
    return "\n\n".join(parts) + "\n"
