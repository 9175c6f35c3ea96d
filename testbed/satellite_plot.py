"""satellites.png of a satellite-level GNSS run (``--gnss satellites``, issue 15): the satellites
the receiver tracks and its HDOP against the aircraft's bank angle.

The airframe masks the raised wing's side of the sky in a banked turn
(:mod:`testbed.sensors.gnss_sat.masking`), so the tracked count falls and the HDOP rises with
|bank|: the figure shows by how much, per receiver epoch, from the run's own streams.
:func:`satellites_by_epoch` is the table it draws (also what a test checks); the figure follows
:mod:`testbed.plots` (Agg canvas, :func:`testbed.plots.save_figure`: PNG at 200 dpi, or PDF /
SVG by the suffix).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from testbed.plots import save_figure

#: width of the |bank| bins of the figure's per-bin statistics [deg]
BANK_BIN_DEG = 5.0


def satellites_by_epoch(truth: pd.DataFrame, gnss: pd.DataFrame, gnss_obs: pd.DataFrame) -> pd.DataFrame:
    """One row per receiver epoch of ``gnss_obs`` (:mod:`testbed.io.gnss_obs`): ``t_s`` [s];
    ``bank_deg``, the truth's roll at the epoch (the nearest truth row) [deg], and
    ``abs_bank_deg``; ``visible``, ``masked``, ``tracked``, ``used`` the satellite counts (above
    the horizon, blocked by the airframe, with lock, in the receiver's solution); from the PV
    stream ``gnss`` at the same epoch: ``hdop`` (NaN without a fix), ``fix_type``."""
    per = gnss_obs.groupby("t_s", observed=True)[["visible", "masked", "tracked", "used"]].sum()
    t_ep = per.index.to_numpy(float)
    t = truth["t_s"].to_numpy(float)
    k = np.clip(np.searchsorted(t, t_ep), 1, len(t) - 1)
    k -= ((t_ep - t[k - 1]) < (t[k] - t_ep)).astype(int)      # the nearer row
    bank = np.degrees(truth["roll_rad"].to_numpy(float)[k])
    pv = gnss.set_index("t_s").reindex(t_ep)
    return pd.DataFrame({"t_s": t_ep, "bank_deg": bank, "abs_bank_deg": np.abs(bank),
                         **{c: per[c].to_numpy(int) for c in per.columns},
                         "hdop": pv["hdop"].to_numpy(float),
                         "fix_type": pv["fix_type"].fillna(0).to_numpy(int)})


def _binned(x, y, width):
    """(bin centres, mean, median, 90th percentile, count) of the finite y per bin of x."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if not x.size:
        return (np.zeros(0),) * 4 + (np.zeros(0, int),)
    b = np.floor(x / width).astype(int)
    rows = []
    for i in np.unique(b):
        v = y[b == i]
        rows.append(((i + 0.5) * width, v.mean(), np.median(v), np.percentile(v, 90), v.size))
    c, mean, med, p90, n = (np.array(a) for a in zip(*rows))
    return c, mean, med, p90, n


def satellites_figure(table: pd.DataFrame, title: str = "", width_px: int = 1600,
                      height_px: int = 650) -> Figure:
    """Two panels against |bank| [deg]: the satellites tracked per epoch (dots) with the per-bin
    means of the visible, tracked and used counts (and the epochs per bin along the bottom);
    the HDOP per epoch with its per-bin median and 90th percentile (:data:`BANK_BIN_DEG` bins)."""
    x = table["abs_bank_deg"].to_numpy(float)
    fig = Figure(figsize=(width_px / 100, height_px / 100), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax_n, ax_h = fig.subplots(1, 2, sharex=True)
    rng = np.random.default_rng(0)                    # fixed jitter: the counts are integers
    jit = rng.uniform(-0.18, 0.18, len(x))
    ax_n.scatter(x, table["tracked"].to_numpy(float) + jit, s=6, color="#1f77b4", alpha=0.35, lw=0,
                 label="tracked, per epoch")
    for col, color in (("visible", "0.45"), ("tracked", "#1f77b4"), ("used", "#2ca02c")):
        c, mean, _, _, cnt = _binned(x, table[col].to_numpy(float), BANK_BIN_DEG)
        ax_n.plot(c, mean, "o-", color=color, lw=1.6, ms=4, label=f"{col}, mean per {BANK_BIN_DEG:g}° bin")
    for ci, ni in zip(c, cnt):                        # epochs per bin: how much each mean holds
        ax_n.annotate(f"{ni}", (ci, 0.0), xytext=(0, 3), textcoords="offset points", ha="center",
                      va="bottom", fontsize=7, color="0.35")
    ax_n.set_ylabel("satellites")
    ax_n.set_title("satellites against bank angle")
    ax_n.set_ylim(bottom=0)
    h = table["hdop"].to_numpy(float)
    ax_h.scatter(x, h, s=6, color="#d62728", alpha=0.35, lw=0, label="HDOP, per epoch")
    c, _, med, p90, _ = _binned(x, h, BANK_BIN_DEG)
    ax_h.plot(c, med, "o-", color="#d62728", lw=1.6, ms=4, label=f"median per {BANK_BIN_DEG:g}° bin")
    ax_h.plot(c, p90, "s--", color="#7f2020", lw=1.0, ms=3, label="90th percentile")
    ax_h.set_ylabel("HDOP")
    ax_h.set_title("HDOP against bank angle")
    if np.isfinite(h).any():
        ax_h.set_ylim(0.0, float(np.nanpercentile(h, 99.5)) * 1.15)
    nofix = int(np.sum(table["fix_type"].to_numpy() == 0))
    for ax in (ax_n, ax_h):
        ax.set_xlabel("|bank| [deg]")
        ax.set_xlim(left=0)
        ax.grid(True, alpha=0.35)
        ax.legend(loc="best", fontsize=9)
    what = f"satellite-level GNSS: {len(table)} epochs" + (f", {nofix} without a fix" if nofix else "")
    fig.suptitle(f"{what}: {title}" if title else what, fontsize=13)
    return fig


def plot_satellites(table: pd.DataFrame, path, title: str = "", width_px: int = 1600,
                    height_px: int = 650):
    """Write :func:`satellites_figure` of ``table`` (:func:`satellites_by_epoch`) to ``path``
    (PNG at :data:`testbed.plots.PNG_DPI`, PDF or SVG by its suffix); returns the path."""
    return save_figure(satellites_figure(table, title, width_px, height_px), path)
