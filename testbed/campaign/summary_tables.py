"""Campaign summary tables: the ``summary.json`` object (:mod:`.summary_stats`) as sections of
text and tables, shared by the markdown (:func:`format_summary`: ``summary.md`` and what
``testbed summarize`` prints) and the HTML report (:mod:`.report`), and the report's opening
summary (:func:`glance`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from testbed.campaign.summary_stats import CELL_KEYS, FEW_RUNS, mission_name
from testbed.io.schema import MODES

#: (column head, metric) of the RMS tables.
RMS_HEADS = (("roll°", "roll_rms_deg"), ("pitch°", "pitch_rms_deg"), ("heading°", "heading_rms_deg"),
             ("vel m/s", "vel_rms_mps"), ("pos_h m", "pos_h_rms_m"), ("pos_v m", "pos_v_rms_m"))


@dataclass
class Table:
    title: str
    head: list[str]
    rows: list[list[str]]


@dataclass
class Section:
    title: str
    lines: list[str] = field(default_factory=list)     # paragraphs (a leading "- " is a bullet)
    tables: list[Table] = field(default_factory=list)


def num(v) -> str:
    """A table number: 3 significant digits, integers from 1000 on, "-" when absent."""
    if v is None or not np.isfinite(v):
        return "-"
    return f"{v:.0f}" if abs(v) >= 1000.0 else f"{v:.3g}"


#: A statistic over fewer runs than :data:`~.summary_stats.FEW_RUNS` is marked as indicative:
#: this after its runs count in every table of ``summary.md`` and ``report.html``.
FEW = "†"
FEW_NOTE = (f"{FEW} fewer than {FEW_RUNS} runs: the intervals, percentiles and ANEES band of such a "
            "group are indicative only.")


def few(n) -> bool:
    """Whether a statistic over ``n`` runs is marked: 0 < n < :data:`FEW_RUNS`."""
    try:
        return 0 < int(n) < FEW_RUNS
    except (TypeError, ValueError):
        return False


def mark(text: str, n) -> str:
    """``text`` (a statistic over ``n`` runs) with :data:`FEW` after it when :func:`few`."""
    return f"{text}{FEW}" if few(n) else text


def runs_cell(n) -> str:
    """A table's runs count: ``"8†"`` when :func:`few`, else ``"12"``."""
    return mark(str(n), n)


def any_few(summary: dict) -> bool:
    """Whether any statistic of the summary is from fewer than :data:`FEW_RUNS` runs."""
    return (any(few(g["n_runs"]) for g in summary["groups"])
            or any(few(e["n"]) for e in summary["nees"] + summary["mode_detection"])
            or any(few(n) for e in summary["drift"] for n in e["n"]))


def with_ci(v, ci) -> str:
    """``"value [lo, hi]"`` (``num`` formatting)."""
    if v is None:
        return "-"
    return f"{num(v)} [{num(ci[0])}, {num(ci[1])}]" if ci else num(v)


def cell_title(d: dict) -> str:
    """"maneuvering · book-mems · single · mid-60" of an entry with the cell keys (a
    calibrated cell: "maneuvering · book-mems calibrated full · single · mid-60")."""
    imu = str(d["imu"]) + (f" calibrated {d['calibration']}" if d.get("calibration", "none") != "none" else "")
    rest = [str(d[k]) for k in CELL_KEYS if k not in ("mission", "imu", "calibration")]
    return " · ".join([mission_name(d["mission"]), imu] + rest)


def _cell_of(d: dict) -> tuple:
    return tuple(d[k] for k in CELL_KEYS)


def sections(summary: dict) -> list[Section]:
    """The summary as sections of text and tables, shared by the markdown and the HTML."""
    r, s = summary["runs"], summary["settings"]
    head = Section("Runs", [
        f"{r['planned']} runs planned, {r['stored']} stored: {r['ok']} ok, {r['failed']} failed, "
        f"{r['pending']} pending.",
        "Statistics over the ok runs: mean, median and 95th percentile (p95) of each run's RMS "
        f"error; [lo, hi] = {100 * s['ci_level']:g} % percentile-bootstrap interval "
        f"({s['n_boot']} resamples of the runs, seed {s['seed']}). Mode 'all' is the whole run."])
    if any_few(summary):
        head.lines.append(FEW_NOTE)
    head.lines += [f"- failed {f['run_id']} ({cell_title(f)}, draw {f['draw']}): {f['error']}"
                   for f in summary["failed"]]
    out = [head]
    cells: dict[tuple, list[dict]] = {}
    for g in summary["groups"]:
        cells.setdefault(_cell_of(g), []).append(g)
    for groups in cells.values():
        n = max(g["n_runs"] for g in groups)
        sec = Section(f"{cell_title(groups[0])} ({n} runs)")
        sec.tables.append(Table(
            "RMS error per run: mean over runs [95 % CI]",
            ["mode", "platform", "runs"] + [h for h, _ in RMS_HEADS],
            [[g["mode"], g["platform"], runs_cell(g["n_runs"])]
             + [with_ci(g["metrics"][m]["mean"], g["metrics"][m]["mean_ci"]) for _, m in RMS_HEADS]
             for g in groups]))
        rows = []
        for g in (g for g in groups if g["mode"] == "all"):
            for stat in ("median", "p95"):
                rows.append([g["platform"], stat, runs_cell(g["n_runs"])]
                            + [with_ci(g["metrics"][m][stat], g["metrics"][m][f"{stat}_ci"]) for _, m in RMS_HEADS])
        sec.tables.append(Table("Whole run: median and p95 over runs of the RMS error [95 % CI]",
                                ["platform", "statistic", "runs"] + [h for h, _ in RMS_HEADS], rows))
        out.append(sec)
    out += [_nees_section(summary), _drift_section(summary), _detection_section(summary)]
    return out


#: the figure of merit that names a mode's best platform (mean over runs)
GLANCE_METRIC = "pos_h_rms_m"


def glance(summary: dict) -> list[dict]:
    """The report's opening summary, per campaign cell: ``{"cell": title, "modes": [{"mode",
    "runs", "best", "best_m", "master_m", "ratio"}], "anees": {platform: (anees, inside, n)},
    "drift": {platform: (after_s, p50, p95, n)}}``: per truth mode (and "all") the platform
    other than the master with the smallest mean :data:`GLANCE_METRIC` over runs, that mean
    and the master's [m], and the master's ratio to it (None without a master or a finite
    best); the ANEES of the cell's platforms; the first outage's drift at the latest time
    every run with it reaches."""
    cells: dict[tuple, dict] = {}
    for g in summary["groups"]:
        c = cells.setdefault(_cell_of(g), {"cell": cell_title(g), "modes": {}, "anees": {}, "drift": {}})
        c["modes"].setdefault(g["mode"], {})[g["platform"]] = (g["metrics"][GLANCE_METRIC]["mean"], g["n_runs"])
    out = []
    for key, c in cells.items():
        rows = []
        for mode, per in c["modes"].items():
            others = {p: v for p, v in per.items() if p != "master" and v[0] is not None and math.isfinite(v[0])}
            best = min(others, key=lambda p: others[p][0]) if others else None
            master = per.get("master", (None, 0))[0]
            bm = others[best][0] if best else None
            ratio = master / bm if best and master is not None and bm > 0 else None
            rows.append({"mode": mode, "runs": max(v[1] for v in per.values()), "best": best, "best_m": bm,
                         "master_m": master, "ratio": ratio})
        rows.sort(key=lambda r: r["mode"] == "all")
        for e in summary["nees"]:
            if _cell_of(e) == key:
                c["anees"][e["platform"]] = (e["anees"], e["inside"], e["n"])
        for e in summary["drift"]:
            if _cell_of(e) == key:
                k = [i for i, n in enumerate(e["n"]) if n and n == max(e["n"])]
                if k:
                    i = k[-1]
                    c["drift"][e["platform"]] = (e["after_s"][i], e["p50"][i], e["p95"][i], e["n"][i])
        out.append({"cell": c["cell"], "modes": rows, "anees": c["anees"], "drift": c["drift"]})
    return out


def glance_modes(cells: list[dict]) -> list[str]:
    """The truth modes of :func:`glance` cells, in :data:`MODES` order, then "all"."""
    order = [*MODES, "all"]
    return sorted({r["mode"] for c in cells for r in c["modes"]},
                  key=lambda m: (order.index(m) if m in order else len(order), m))


def _nees_section(summary: dict) -> Section:
    sec = Section("Filter consistency (ANEES over runs)", [
        f"A run's NEES is its time mean of e'P⁻¹e over {summary['settings']['nees_dof']} error "
        "states (9 if consistent); ANEES is the mean over runs, tested against the two-sided "
        "95 % chi-square band of the mean of N runs, each taken as one chi2(9) draw (sd 4.2); "
        "where the runs spread less (run sd) the band is conservative, and the bootstrap "
        "interval of the ANEES is the sharper check."])
    if not summary["nees"]:
        sec.lines.append("No platform with a covariance.")
        return sec
    sec.tables.append(Table("ANEES", ["cell", "platform", "runs", "ANEES [95 % CI]", "χ² band",
                                      "inside", "run sd", "run min–max"],
                            [[cell_title(e), e["platform"], runs_cell(e["n"]),
                              with_ci(e["anees"], e["mean_ci"]),
                              f"{num(e['lo'])} – {num(e['hi'])}", "yes" if e["inside"] else "NO",
                              num(e["sd"]), f"{num(e['min'])} – {num(e['max'])}"]
                             for e in summary["nees"]]))
    return sec


def _drift_section(summary: dict) -> Section:
    sec = Section("GNSS outage drift", [
        "Horizontal position drift after the first outage's start, m: median [p5, p95] over runs "
        "(mean, p25 and p75 in summary.json and the plots); '-' where no run reaches that time "
        "inside its outage."])
    if not summary["drift"]:
        sec.lines.append("No run with an outage.")
        return sec
    times = [i for i, a in enumerate(summary["drift"][0]["after_s"])
             if any(e["n"][i] for e in summary["drift"])]
    sec.tables.append(Table(
        "Drift [m]", ["cell", "platform", "runs"]
        + [f"{summary['drift'][0]['after_s'][i]} s" for i in times],
        [[cell_title(e), e["platform"], runs_cell(max(e["n"]))]
         + [f"{num(e['p50'][i])} [{num(e['p5'][i])}, {num(e['p95'][i])}]" if e["n"][i] else "-"
            for i in times] for e in summary["drift"]]))
    return sec


def _detection_section(summary: dict) -> Section:
    sec = Section("Mode detection", [
        "Share of the time the master's detected class equals the truth label's class "
        "(testbed.scoring.MASTER_MODE_MAPPING), per run, in %."])
    if not summary["mode_detection"]:
        sec.lines.append("No run with a mode detector.")
        return sec

    def pct(x):          # two decimals: runs of one flight differ by hundredths of a percent
        return f"{100.0 * x:.2f}"
    sec.tables.append(Table("Detection accuracy [%]", ["cell", "runs", "mean [95 % CI]", "min", "max"],
                            [[cell_title(e), runs_cell(e["n"]),
                              f"{pct(e['mean'])} [{pct(e['mean_ci'][0])}, {pct(e['mean_ci'][1])}]",
                              pct(e["min"]), pct(e["max"])]
                             for e in summary["mode_detection"]]))
    return sec


def _md_table(t: Table) -> list[str]:
    def row(cells):
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"
    return [f"**{t.title}**", "", row(t.head), "|" + "|".join("---" for _ in t.head) + "|",
            *(row(r) for r in t.rows), ""]


def format_summary(summary: dict) -> str:
    """The summary as markdown (``summary.md`` and what ``testbed summarize`` prints): run
    counts and failed runs, per campaign cell the mean RMS per mode and platform and the
    whole-run median and p95 (each with its interval), then ANEES, outage drift and mode
    detection; every table's runs count carries :data:`FEW` when fewer than :data:`FEW_RUNS`."""
    c = summary["campaign"]
    out = [f"# Campaign {c.get('name') or ''}".rstrip(), ""]
    if c.get("description"):
        out += [str(c["description"]), ""]
    for sec in sections(summary):
        out += [f"## {sec.title}", ""]
        for line in sec.lines:
            out += [line] if line.startswith("- ") else [line, ""]
        if sec.lines and sec.lines[-1].startswith("- "):
            out.append("")
        for t in sec.tables:
            out += _md_table(t)
    return "\n".join(out).rstrip("\n") + "\n"
