"""``report.html`` of a campaign summary: one self-contained file.

It opens on a one-screen summary (:func:`testbed.campaign.summary_tables.glance`, a row per campaign
cell: per truth mode the master's ratio to the best other platform and which that is, the
cell's ANEES and outage drift; the overview chart): a campaign of four cells fits an 800 x 900
px window with it (tested on the regression campaign), then the tables of
:func:`testbed.campaign.summary_tables.sections` (the same as ``summary.md``), as HTML tables; the
figures (:mod:`.summary_plots`) are embedded as base64 PNG data URIs; the style sheet is
inline.  Nothing is loaded from elsewhere, so the file can be mailed or archived on its own.
It fits an 800 px wide window without sideways scrolling (wide tables scroll inside their own
box), and every statistic from fewer than :data:`~testbed.campaign.summary_stats.FEW_RUNS` runs is
marked with a dagger (its runs count in every table, its figure's caption, the summary's
ratios, ANEES and drift figures) and explained by a note.
"""

from __future__ import annotations

import base64
import html

from testbed.campaign.summary_tables import (FEW, FEW_NOTE, Section, Table, any_few, few, glance, glance_modes,
                                             mark, num, runs_cell, sections)

_STYLE = """
body { font-family: sans-serif; margin: 1em; color: #222; max-width: 1200px; overflow-wrap: anywhere; }
.scroll { overflow-x: auto; max-width: 100%; }
.glance { border: 1px solid #bbb; background: #fafafa; padding: 0.2em 0.8em 0.6em; margin-bottom: 1.5em; }
.glance p { margin: 0.2em 0; font-size: 0.9em; }
.glance h2 { margin: 0.4em 0 0.3em; }
.glance figure { margin: 0.5em 0 0.2em; }
.glance table { margin: 0.3em 0 0.6em; }
.glance caption { font-weight: normal; font-size: 0.95em; }
.glance td.t { white-space: normal; min-width: 9em; }
.glance td small { display: block; color: #666; font-size: 0.85em; }
td.few, span.few { color: #a60; }
h1 { margin-bottom: 0.2em; }
h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.4em 0 1.2em; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.15em 0.5em; text-align: right; white-space: nowrap; }
th { background: #f0f0f0; }
th:first-child { text-align: left; }
td.t { text-align: left; }
caption { text-align: left; font-weight: bold; padding: 0.2em 0; }
td.bad { color: #b00; font-weight: bold; }
figure { margin: 1em 0; }
figure img { max-width: 100%; border: 1px solid #ddd; }
"""

#: Leading columns shown left-aligned (names rather than numbers).
_TEXT_HEADS = {"mode", "platform", "statistic", "cell"}


def _html_table(caption: str, head: list[str], rows: list[list[tuple[str, str]]]) -> str:
    """A table in its scroll box; ``rows`` of (class, HTML) cells."""
    e = html.escape
    cap = f"<caption>{e(caption)}</caption>" if caption else ""
    body = "".join("<tr>" + "".join(f'<td class="{c}">{h}</td>' if c else f"<td>{h}</td>" for c, h in r)
                   + "</tr>" for r in rows)
    return (f'<div class="scroll"><table>{cap}<thead><tr>{"".join(f"<th>{e(h)}</th>" for h in head)}'
            f"</tr></thead><tbody>{body}</tbody></table></div>")


def _table(t: Table) -> str:
    left = [h in _TEXT_HEADS for h in t.head]
    runs = t.head.index("runs") if "runs" in t.head else None
    rows = []
    for r in t.rows:
        cells = []
        for k, (c, is_text) in enumerate(zip(r, left)):
            cls = "t" if is_text else ("bad" if c == "NO" else "")
            if k == runs and str(c).endswith(FEW):         # summary.runs_cell marked it
                cls = "few"
            cells.append((cls, html.escape(str(c))))
        rows.append(cells)
    return _html_table(t.title, t.head, rows)


def _runs(n) -> tuple[str, str]:
    return ("few" if few(n) else "", html.escape(runs_cell(n)))


def _glance(summary: dict, chart) -> str:
    """The opening summary, one screen for a campaign of a few cells: per campaign cell (a
    row) and truth mode (a column) the master's ratio to the best other platform, that
    platform's name under it; per cell the ANEES and the first outage's drift (the master's
    and the best other platform's median / p95); the note; then the overview chart.  Every
    figure from fewer than FEW_RUNS runs carries the mark, the runs counts too."""
    e = html.escape
    cells = glance(summary)
    modes = glance_modes(cells)
    parts = ['<section class="glance" id="summary"><h2>Summary</h2>']
    rows = []
    for c in cells:
        by = {r["mode"]: r for r in c["modes"]}
        n = max(r["runs"] for r in c["modes"])
        row = [("t", e(c["cell"])), _runs(n)]
        for m in modes:
            r = by.get(m)
            if r is None or r["ratio"] is None:
                row.append(("", "-"))
            else:
                ratio = mark(f"{r['ratio']:.2f}", r["runs"])
                row.append(("", f"{e(ratio)}<small>{e(r['best'])}</small>"))
        rows.append(row)
    parts.append(_html_table("Master ÷ best other platform, horizontal position RMS per truth mode "
                             "(means over runs; below 1 the master is better)",
                             ["cell", "runs", *modes], rows))
    rows = []
    for c in cells:
        n = max(r["runs"] for r in c["modes"])
        anees = ", ".join(f"{p} {mark(num(a), k)} ({'inside' if inside else 'outside'})"
                          for p, (a, inside, k) in c["anees"].items()) or "-"
        row = [("t", e(c["cell"])), _runs(n), ("", e(anees))]
        d = c["drift"]
        others = {p: v for p, v in d.items() if p != "master" and v[1] is not None}
        best = min(others, key=lambda p: others[p][1]) if others else None
        if d:
            after = next(iter(d.values()))[0]
            row.append(("", f"{after} s"))
            for p in ("master", best):
                v = d.get(p)
                text = "-" if v is None else mark(f"{num(v[1])} / {num(v[2])}", v[3])
                row.append(("", e(text) + (f"<small>{e(p)}</small>" if p and p != "master" else "")))
        else:
            row += [("", "-")] * 3
        rows.append(row)
    parts.append(_html_table("ANEES (9 if consistent; its χ² band) and drift after the first outage's "
                             "start, median / p95 [m]",
                             ["cell", "runs", "ANEES", "after", "master", "best other"], rows))
    if any_few(summary):
        parts.append(_note())
    if chart is not None:
        parts.append(_figure(chart))
    parts.append("</section>")
    return "\n".join(parts)


def _note() -> str:
    return f'<p><span class="few">{html.escape(FEW_NOTE)}</span></p>'


def _section(s: Section) -> str:
    e = html.escape
    parts = [f"<h2>{e(s.title)}</h2>"]
    bullets = [x[2:] for x in s.lines if x.startswith("- ")]
    parts += [_note() if x == FEW_NOTE else f"<p>{e(x)}</p>" for x in s.lines if not x.startswith("- ")]
    if bullets:
        parts.append("<ul>" + "".join(f"<li>{e(b)}</li>" for b in bullets) + "</ul>")
    parts += [_table(t) for t in s.tables]
    return "\n".join(parts)


def _figure(f) -> str:
    """A figure, its caption marked when it draws statistics from few runs (``f.runs``)."""
    data = base64.b64encode(f.png).decode("ascii")
    mark = FEW if few(f.runs) else ""
    return (f'<figure><img alt="{html.escape(f.title)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(f.title)}{mark} ({html.escape(f.file)})</figcaption></figure>")


def render_html(summary: dict, figures=()) -> str:
    """The report page: title and description from the manifest, the opening summary (with
    the ``overview.png`` figure when given), run counts and failed runs, every table of the
    summary, then the other figures (``SummaryFigure`` objects)."""
    e = html.escape
    c = summary["campaign"]
    title = f"Campaign {c.get('name') or ''}".strip()
    body = [f"<h1>{e(title)}</h1>"]
    if c.get("description"):
        body.append(f"<p>{e(str(c['description']))}</p>")
    if c.get("path"):
        body.append(f"<p>Campaign file: <code>{e(str(c['path']))}</code></p>")
    chart = next((f for f in figures if f.file == "overview.png"), None)
    if summary["groups"]:
        body.append(_glance(summary, chart))
    body += [_section(s) for s in sections(summary)]
    rest = [f for f in figures if f is not chart]
    if rest:
        body.append("<h2>Plots</h2>")
        body += [_figure(f) for f in rest]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{e(title)}</title><style>{_STYLE}</style></head>\n<body>\n"
            + "\n".join(body) + "\n</body></html>\n")


__all__ = ["render_html"]
