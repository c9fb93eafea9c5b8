"""The report written out: one self-contained HTML page and its Markdown twin.

The HTML page needs nothing but itself: the figures are embedded as base64 PNG, the
style is inline, there is no script and no external resource (a reader offline, or
on a cluster's login node, sees all of it). The Markdown version links the figures
as files (``figures/<id>.png``) and writes the same tables.
"""
from __future__ import annotations

import base64
import html
import math
import re

from agridem.report.content import Report

__all__ = ["to_html", "to_markdown", "format_cell"]

_STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;max-width:1180px;
margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.7em}h2{margin-top:2em;border-bottom:1px solid #ccc;padding-bottom:.2em}
table{border-collapse:collapse;margin:1em 0;font-size:.88em}
th,td{border:1px solid #bbb;padding:.25em .55em;text-align:right}
th{background:#eef2f6}td:first-child,th:first-child{text-align:left}
caption{caption-side:bottom;text-align:left;font-size:.88em;color:#555;padding:.4em 0}
figure{margin:1.2em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.88em;color:#555}
pre{background:#f6f8fa;padding:.8em;overflow-x:auto;font-size:.85em}
.warn{background:#fff6e0;border-left:4px solid #e0a000;padding:.3em .8em;margin:.3em 0}
code{background:#f2f2f2;padding:0 .2em}.wide{overflow-x:auto}
"""


def format_cell(v, column: str = "") -> str:
    """A table cell: empty for a missing number; angles (``_deg``) to 0.01 deg, errors
    (``_pct``) to 0.01 %, stiffnesses and stresses to 4 significant digits."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(x):
        return ""
    if column.endswith("_deg") or column.endswith("_pct"):
        return f"{x:.2f}"
    if column.endswith("_n_per_m") or column.endswith("_pa"):
        return f"{x:.4g}"
    if x == int(x) and abs(x) < 1e6:
        return f"{x:.0f}"
    if abs(x) >= 1e4 or abs(x) < 1e-3:
        return f"{x:.4g}"
    return f"{x:.4g}"


def _inline_html(text: str) -> str:
    out = html.escape(text, quote=False)
    out = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", out)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)",
                  lambda m: f'<a href="{html.escape(m.group(2))}">{m.group(1)}</a>', out)


def _table_html(t) -> str:
    df = t.frame
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    cols = [str(c) for c in df.columns]
    body = "".join("<tr>" + "".join(f"<td>{html.escape(format_cell(v, c))}</td>"
                                    for v, c in zip(row, cols))
                   + "</tr>" for row in df.itertuples(index=False))
    if not len(df):
        body = f'<tr><td colspan="{max(len(df.columns), 1)}">(no rows in this run)</td></tr>'
    return (f'<h3 id="{t.id}">{html.escape(t.title)}</h3>\n<div class="wide">'
            f'<table data-id="{t.id}">'
            f"<caption>{_inline_html(t.caption)} (CSV: tables/{t.id}.csv)</caption>"
            f"<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>")


def _figure_html(f) -> str:
    data = base64.b64encode(f.png).decode("ascii")
    return (f'<figure id="{f.id}"><img alt="{html.escape(f.title)}" '
            f'src="data:image/png;base64,{data}"><figcaption>{_inline_html(f.caption)}'
            "</figcaption></figure>")


def to_html(report: Report) -> str:
    """The self-contained page."""
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(report.title)}</title>", f"<style>{_STYLE}</style>",
             "</head><body>", f"<h1>{html.escape(report.title)}</h1>"]
    parts += [f"<p>{_inline_html(p)}</p>" for p in report.intro]
    parts.append("<nav><p>" + " | ".join(
        f'<a href="#{s.id}">{html.escape(s.title)}</a>' for s in report.sections) + "</p></nav>")
    parts.append(_table_html(report.headline))
    for s in report.sections:
        parts.append(f'<h2 id="{s.id}">{html.escape(s.title)}</h2>')
        cls = ' class="warn"' if s.id == "warnings" and s.paragraphs and \
            not s.paragraphs[0].startswith("None") else ""
        parts += [f"<p{cls}>{_inline_html(p)}</p>" for p in s.paragraphs]
        parts += [_table_html(t) for t in s.tables]
        parts += [_figure_html(f) for f in s.figures]
        for title, text in s.blocks:
            parts.append(f"<details open><summary>{html.escape(title)}</summary>"
                         f"<pre>{html.escape(text)}</pre></details>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _table_md(t) -> list[str]:
    df = t.frame
    cols = [str(c) for c in df.columns]
    lines = [f"### {t.title}", "", "| " + " | ".join(cols) + " |",
             "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(format_cell(v, c) for v, c in zip(row, cols)) + " |")
    if not len(df):
        lines.append("| (no rows in this run) |" + " |" * (len(cols) - 1))
    return lines + ["", f"{t.caption} (CSV: `tables/{t.id}.csv`)", ""]


def to_markdown(report: Report) -> str:
    """The Markdown twin of the page (figures as ``figures/<id>.png``)."""
    lines = [f"# {report.title}", ""]
    for p in report.intro:
        lines += [p, ""]
    lines += _table_md(report.headline)
    for s in report.sections:
        lines += [f"## {s.title}", ""]
        for p in s.paragraphs:
            lines += [("> " if s.id == "warnings" else "") + p, ""]
        for t in s.tables:
            lines += _table_md(t)
        for f in s.figures:
            lines += [f"![{f.title}](figures/{f.id}.png)", "", f.caption, ""]
        for title, text in s.blocks:
            lines += [f"**{title}**", "", "```", text.rstrip(), "```", ""]
    return "\n".join(lines)
