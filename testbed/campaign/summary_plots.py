"""Figures of a campaign summary (:mod:`testbed.campaign.summary`), as PNG bytes.

Two kinds, few enough that a report of a hundred runs draws in seconds:

* ``box_<mission>_<imu>_<metric>.png``: per mission and IMU grade, for each metric of
  :data:`BOX_METRICS`, the runs' RMS values as box plots, one box per platform grouped by
  truth mode (and "all"), one panel per (GNSS spec, outage schedule);
* ``drift_<mission>_<imu>[_<calibration>]_<gnss>_<schedule>.png``: per campaign cell with an outage, the
  horizontal drift after the first outage's start against time (0 s by definition 0 m), the
  median per platform with its 25-75 and 5-95 percentile bands.

matplotlib's Agg canvas is used directly (no pyplot, no display), as :mod:`testbed.plots`.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from testbed.campaign.summary_stats import CELL_KEYS, mission_name
from testbed.campaign.summary_tables import cell_title, glance, glance_modes
from testbed.plots import PLATFORM_COLORS, new_figure

if TYPE_CHECKING:                      # matplotlib is imported where a figure is drawn
    from matplotlib.figure import Figure

#: (metric, axis label) of the box plots.
BOX_METRICS = (("pos_h_rms_m", "horizontal position RMS [m]"),
               ("heading_rms_deg", "heading RMS [deg]"))
#: File-name prefixes of the figures (an earlier summary's leftovers are recognized by them).
PREFIXES = ("box_", "drift_", "overview")
_DPI = 100


@dataclass
class SummaryFigure:
    file: str        # e.g. "box_maneuvering_book-mems_pos_h_rms_m.png"
    title: str
    png: bytes
    runs: int | None = None     # the fewest runs behind any statistic it draws (report.html marks few)


def _slug(s) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", str(s)).strip("-") or "x"


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    return buf.getvalue()


def _new_figure(width_px: int, height_px: int) -> Figure:
    return new_figure(width_px, height_px, _DPI)


def _log_if_wide(ax, values: np.ndarray) -> None:
    """Log y when the positive values span more than two decades (a free inertial's km next
    to an aided filter's m), else linear from 0."""
    v = values[np.isfinite(values) & (values > 0)]
    if v.size and v.max() > 100.0 * v.min():
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0.0)


def box_figures(ok: pd.DataFrame) -> list[SummaryFigure]:
    """Box plots of :data:`BOX_METRICS` from the ok rows (:func:`~testbed.campaign.summary_stats.ok_rows`, whose order
    gives the order of missions, grades, panels, modes and platforms)."""
    from matplotlib.patches import Patch

    out = []
    for (mission, imu), sub in ok.groupby(["mission", "imu"], sort=False, observed=True):
        panels = list(sub.groupby(["calibration", "gnss", "schedule"], sort=False, observed=True))
        modes = list(pd.unique(sub["mode"]))
        platforms = list(pd.unique(sub["platform"]))
        for metric, label in BOX_METRICS:
            fig = _new_figure(1500, 330 * len(panels) + 110)
            axes = np.atleast_1d(fig.subplots(len(panels), 1, squeeze=False).ravel())
            fewest = []
            for ax, ((cal, gnss, schedule), g) in zip(axes, panels):
                fewest.append(_box_panel(ax, g, metric, modes, platforms))
                ax.set_title((f"calibration {cal} · " if cal != "none" else "")
                             + f"GNSS {gnss} · outages {schedule} ({g['run_id'].nunique()} runs)",
                             fontsize=11)
                ax.set_ylabel(label)
            fig.legend(handles=[Patch(facecolor=PLATFORM_COLORS.get(p, "0.5"), alpha=0.6, label=p)
                                for p in platforms],
                       loc="outside lower center", ncol=len(platforms), frameon=False)
            title = f"{mission_name(mission)} · {imu}: {label} per run, by truth mode"
            fig.suptitle(title, fontsize=13)
            fewest = [n for n in fewest if n is not None]
            out.append(SummaryFigure(
                f"box_{_slug(mission_name(mission))}_{_slug(imu)}_{metric}.png", title, _png(fig),
                min(fewest) if fewest else None))
    return out


def _box_panel(ax, g: pd.DataFrame, metric: str, modes: list, platforms: list) -> int | None:
    """Draw one panel's boxes; returns the fewest runs behind a box (None: no box)."""
    slot = len(platforms) + 1                      # one empty slot between modes
    data, pos, colors = [], [], []
    for i, m in enumerate(modes):
        for j, p in enumerate(platforms):
            v = g.loc[(g["mode"] == m) & (g["platform"] == p), metric].to_numpy(float)
            v = v[np.isfinite(v)]
            if v.size:
                data.append(v)
                pos.append(i * slot + j)
                colors.append(PLATFORM_COLORS.get(p, "0.5"))
    if not data:
        return None
    bp = ax.boxplot(data, positions=pos, widths=0.75, patch_artist=True, whis=(5, 95),
                    medianprops={"color": "k", "lw": 1.2},
                    flierprops={"marker": ".", "markersize": 3, "alpha": 0.6})
    for box, c in zip(bp["boxes"], colors):
        box.set_facecolor(c)
        box.set_alpha(0.6)
    ax.set_xticks([i * slot + (len(platforms) - 1) / 2.0 for i in range(len(modes))], modes)
    for i in range(1, len(modes)):
        ax.axvline(i * slot - 1.0, color="0.8", lw=0.8)
    ax.set_xlim(-1.0, len(modes) * slot - 1.0)
    _log_if_wide(ax, np.concatenate(data))
    ax.grid(True, axis="y", alpha=0.35, which="both")
    return min(v.size for v in data)


def drift_figures(summary: dict) -> list[SummaryFigure]:
    """Outage drift against time, one figure per campaign cell of ``summary["drift"]``."""
    cells: dict[tuple, list[dict]] = {}
    for e in summary["drift"]:
        cells.setdefault(tuple(e[k] for k in CELL_KEYS), []).append(e)
    out = []
    for cell, entries in cells.items():
        fig = _new_figure(1300, 600)
        ax = fig.subplots()
        top, fewest = 0.0, []
        for e in entries:
            k = [i for i, n in enumerate(e["n"]) if n]
            fewest += [e["n"][i] for i in k]
            t = np.array([0.0] + [e["after_s"][i] for i in k])

            def q(name):
                return np.array([0.0] + [e[name][i] for i in k], dtype=float)
            c = PLATFORM_COLORS.get(e["platform"], "0.5")
            ax.fill_between(t, q("p5"), q("p95"), color=c, alpha=0.12, lw=0)
            ax.fill_between(t, q("p25"), q("p75"), color=c, alpha=0.3, lw=0)
            master = e["platform"] == "master"      # dashed: it often lies on the ekf's line
            ax.plot(t, q("p50"), color=c, marker="o", ms=4, lw=1.6 if master else 1.2,
                    ls="--" if master else "-", label=f"{e['platform']} (median, {max(e['n'])} runs)")
            top = max(top, float(np.nanmax(q("p95"))))
        # symlog: linear through 0 m at the outage start, logarithmic over the decades
        # between an aided filter's metres and a free inertial's kilometres
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_ylim(0.0, max(top * 1.5, 2.0))
        ax.set_xlabel("time since the outage start [s]")
        ax.set_ylabel("horizontal drift [m]")
        ax.grid(True, alpha=0.35, which="both")
        fig.legend(loc="outside right upper", fontsize=9, title="bands: 25–75 and 5–95 %",
                   title_fontsize=9, frameon=False)
        durations = sorted({d for e in entries for d in e.get("outage_duration_s", [])})
        dur = f", {'/'.join(f'{d:g}' for d in durations)} s outage" if durations else ""
        title = f"GNSS outage drift: {cell_title(entries[0])}{dur}"
        ax.set_title(title, fontsize=12)
        # an uncalibrated cell's name leaves the calibration out (the names before that axis)
        named = [x for k, x in zip(CELL_KEYS, cell) if not (k == "calibration" and x == "none")]
        out.append(SummaryFigure("drift_" + "_".join(_slug(mission_name(x)) for x in named) + ".png",
                                 title, _png(fig), min(fewest) if fewest else None))
    return out


def overview_figure(summary: dict) -> SummaryFigure | None:
    """``overview.png``, the chart of the report's opening summary: per truth mode, the
    master's horizontal RMS over the best other platform's (means over runs; below 1 the
    master is better), one bar per campaign cell, a line at 1.  None without a ratio."""
    cells = glance(summary)
    modes = glance_modes(cells)
    if not any(r["ratio"] for c in cells for r in c["modes"]):
        return None
    fig = _new_figure(760, 230)             # small: the report's first screen holds it too
    ax = fig.add_subplot(1, 1, 1)
    w = 0.8 / max(1, len(cells))
    for k, c in enumerate(cells):
        by = {r["mode"]: r["ratio"] for r in c["modes"]}
        v = [by.get(m) if by.get(m) is not None else np.nan for m in modes]
        ax.bar(np.arange(len(modes)) + (k - (len(cells) - 1) / 2) * w, v, w, label=c["cell"])
    ax.axhline(1.0, color="k", lw=1.0)
    ax.set_xticks(range(len(modes)), modes)
    ax.set_ylabel("master / best platform")
    ax.set_title("horizontal position RMS of the master against the best platform, per mode", fontsize=10)
    top = max(r["ratio"] for c in cells for r in c["modes"] if r["ratio"] is not None)
    ax.set_ylim(0.0, max(top, 1.0) * (1.0 + 0.12 * (1 + (len(cells) + 1) // 2)))   # room for the legend
    ax.grid(True, axis="y", alpha=0.35)
    if len(cells) > 1:
        ax.legend(fontsize=7, loc="upper center", ncol=2, frameon=False)
    runs = [r["runs"] for c in cells for r in c["modes"] if r["ratio"] is not None]
    return SummaryFigure("overview.png", "master against the best platform, per mode", _png(fig), min(runs))


def figures(ok: pd.DataFrame, summary: dict) -> list[SummaryFigure]:
    """Every figure of a summary: the overview chart, box plots, drift plots (file names made
    unique)."""
    ov = overview_figure(summary)
    figs = ([ov] if ov else []) + box_figures(ok) + drift_figures(summary)
    seen: set[str] = set()
    for f in figs:
        base, n = f.file[:-4], 2
        while f.file in seen:
            f.file, n = f"{base}-{n}.png", n + 1
        seen.add(f.file)
    return figs


__all__ = ["BOX_METRICS", "PREFIXES", "SummaryFigure", "box_figures", "drift_figures", "figures",
           "overview_figure"]
