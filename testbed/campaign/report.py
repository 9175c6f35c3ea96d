"""``report.html`` of a campaign summary: one self-contained file.

It opens on a one-screen summary (:func:`testbed.campaign.summary_tables.glance`: per mode the best
platform and the master's ratio to it, the cell's ANEES and outage drift, the overview chart),
then the tables of :func:`testbed.campaign.summary_tables.sections` (the same as
``summary.md``), as HTML tables; the figures (:mod:`.summary_plots`) are embedded as base64
PNG data URIs; the style sheet is inline.  Nothing is loaded from elsewhere, so the file can
be mailed or archived on its own.  It fits an 800 px wide window without sideways scrolling
(wide tables scroll inside their own box), and every statistic from fewer than
:data:`~testbed.campaign.summary_tables.FEW_RUNS` runs carries a dagger and a note.
"""

from __future__ import annotations

import base64
import html

from testbed.campaign.summary_tables import FEW_RUNS, Section, Table, glance, num, sections

_STYLE = """
body { font-family: sans-serif; margin: 1em; color: #222; max-width: 1200px; overflow-wrap: anywhere; }
.scroll { overflow-x: auto; max-width: 100%; }
.glance { border: 1px solid #bbb; background: #fafafa; padding: 0.2em 0.8em 0.6em; margin-bottom: 1.5em; }
.glance h3 { margin: 0.6em 0 0.2em; font-size: 1em; }
.glance p { margin: 0.2em 0; font-size: 0.9em; }
td.few, span.few { color: #a60; }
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


#: the mark of a statistic from fewer than FEW_RUNS runs, and its note
FEW = "†"
FEW_NOTE = (f"{FEW} fewer than {FEW_RUNS} runs: the intervals, percentiles and ANEES band of such a "
            "group are indicative only.")


def _few(n) -> bool:
    try:
        return 0 < int(n) < FEW_RUNS
    except (TypeError, ValueError):
        return False


def _table(t: Table) -> str:
    e = html.escape
    left = [h in _TEXT_HEADS for h in t.head]
    head = "".join(f"<th>{e(h)}</th>" for h in t.head)
    runs = t.head.index("runs") if "runs" in t.head else None
    rows = []
    for r in t.rows:
        cells = []
        for k, (c, is_text) in enumerate(zip(r, left)):
            cls = "t" if is_text else ("bad" if c == "NO" else "")
            text = e(str(c))
            if k == runs and _few(c):
                cls, text = "few", f"{text}{FEW}"
            cells.append(f'<td class="{cls}">{text}</td>' if cls else f"<td>{text}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return (f'<div class="scroll"><table><caption>{e(t.title)}</caption><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(rows)}</tbody></table></div>")


def _glance(summary: dict, chart) -> str:
    """The opening summary: per cell a small table (mode, runs, best platform and its mean
    horizontal RMS, the master's, the ratio), a line of ANEES and drift, then the chart."""
    e = html.escape
    parts = ['<section class="glance" id="summary"><h2>Summary</h2>',
             "<p>Per truth mode: the platform with the smallest mean horizontal position RMS over "
             "the runs, and the master's ratio to it (below 1: the master is better).</p>"]
    few = False
    for c in glance(summary):
        rows = []
        for r in c["modes"]:
            n = f"{r['runs']}{FEW}" if _few(r["runs"]) else str(r["runs"])
            few |= _few(r["runs"])
            rows.append([r["mode"], n, r["best"] or "-", num(r["best_m"]), num(r["master_m"]),
                         "-" if r["ratio"] is None else f"{r['ratio']:.2f}"])
        parts.append(f"<h3>{e(c['cell'])}</h3>")
        parts.append(_table(Table("", ["mode", "runs", "best platform", "best [m]", "master [m]",
                                       "master ÷ best"], rows)).replace("<caption></caption>", ""))
        bits = []
        for p, (a, inside, n) in c["anees"].items():
            few |= _few(n)
            bits.append(f"{p} {num(a)}{FEW if _few(n) else ''} ({'inside' if inside else 'outside'} its band)")
        if bits:
            parts.append(f"<p>ANEES (9 if consistent): {e(', '.join(bits))}</p>")
        bits = []
        for p, (after, p50, p95, n) in c["drift"].items():
            few |= _few(n)
            bits.append(f"{p} {num(p50)} m / {num(p95)} m{FEW if _few(n) else ''}")
        if bits:
            after = next(iter(c["drift"].values()))[0]
            parts.append(f"<p>Outage drift after {after} s, median / p95: {e(', '.join(bits))}</p>")
    if few:
        parts.append(f'<p><span class="few">{e(FEW_NOTE)}</span></p>')
    if chart is not None:
        parts.append(_figure(chart))
    parts.append("</section>")
    return "\n".join(parts)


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
    if any(_few(g["n_runs"]) for g in summary["groups"]):
        body.append(f'<p><span class="few">{e(FEW_NOTE)}</span></p>')
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{e(title)}</title><style>{_STYLE}</style></head>\n<body>\n"
            + "\n".join(body) + "\n</body></html>\n")


__all__ = ["render_html"]
