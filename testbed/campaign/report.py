"""``report.html`` of a campaign summary: one self-contained file.

The tables are those of :func:`testbed.campaign.summary.sections` (the same as
``summary.md``), as HTML tables; the figures (:mod:`.summary_plots`) are embedded as base64
PNG data URIs; the style sheet is inline.  Nothing is loaded from elsewhere, so the file can
be mailed or archived on its own.
"""

from __future__ import annotations

import base64
import html

from testbed.campaign.summary import Section, Table, sections

_STYLE = """
body { font-family: sans-serif; margin: 1.5em 2em; color: #222; }
h1 { margin-bottom: 0.2em; }
h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.4em 0 1.2em; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.15em 0.5em; text-align: right; white-space: nowrap; }
th { background: #f0f0f0; }
td.t { text-align: left; }
caption { text-align: left; font-weight: bold; padding: 0.2em 0; }
td.bad { color: #b00; font-weight: bold; }
figure { margin: 1em 0; }
figure img { max-width: 100%; border: 1px solid #ddd; }
"""

#: Leading columns shown left-aligned (names rather than numbers).
_TEXT_HEADS = {"mode", "platform", "statistic", "cell"}


def _table(t: Table) -> str:
    e = html.escape
    left = [h in _TEXT_HEADS for h in t.head]
    head = "".join(f"<th>{e(h)}</th>" for h in t.head)
    rows = []
    for r in t.rows:
        cells = []
        for c, is_text in zip(r, left):
            cls = "t" if is_text else ("bad" if c == "NO" else "")
            cells.append(f'<td class="{cls}">{e(str(c))}</td>' if cls else f"<td>{e(str(c))}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return (f"<table><caption>{e(t.title)}</caption><thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(rows)}</tbody></table>")


def _section(s: Section) -> str:
    e = html.escape
    parts = [f"<h2>{e(s.title)}</h2>"]
    bullets = [x[2:] for x in s.lines if x.startswith("- ")]
    parts += [f"<p>{e(x)}</p>" for x in s.lines if not x.startswith("- ")]
    if bullets:
        parts.append("<ul>" + "".join(f"<li>{e(b)}</li>" for b in bullets) + "</ul>")
    parts += [_table(t) for t in s.tables]
    return "\n".join(parts)


def _figure(f) -> str:
    data = base64.b64encode(f.png).decode("ascii")
    return (f'<figure><img alt="{html.escape(f.title)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(f.title)} ({html.escape(f.file)})</figcaption></figure>")


def render_html(summary: dict, figures=()) -> str:
    """The report page: title and description from the manifest, run counts and failed runs,
    every table of the summary, then the figures (``SummaryFigure`` objects)."""
    e = html.escape
    c = summary["campaign"]
    title = f"Campaign {c.get('name') or ''}".strip()
    body = [f"<h1>{e(title)}</h1>"]
    if c.get("description"):
        body.append(f"<p>{e(str(c['description']))}</p>")
    if c.get("path"):
        body.append(f"<p>Campaign file: <code>{e(str(c['path']))}</code></p>")
    body += [_section(s) for s in sections(summary)]
    if figures:
        body.append("<h2>Plots</h2>")
        body += [_figure(f) for f in figures]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{e(title)}</title><style>{_STYLE}</style></head>\n<body>\n"
            + "\n".join(body) + "\n</body></html>\n")


__all__ = ["render_html"]
