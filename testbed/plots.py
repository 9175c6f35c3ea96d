"""Overview plot of a flight's truth table.

:func:`plot_flight` draws the ground track (north/east from the start, in m,
coloured by motion mode, segment starts annotated) next to altitude, true
airspeed and bank angle against time, with the motion-mode intervals shaded
in one colour per mode (:data:`MODE_COLORS`).  It uses matplotlib's Agg
canvas directly (no pyplot, no display, no global backend switch).
"""

from __future__ import annotations

import os
from pathlib import Path

from typing import TYPE_CHECKING

import numpy as np

from testbed.io.schema import MODES

# matplotlib and pandas are imported where a figure is drawn: importing this module (for
# FIGURE_FORMATS, the colours) costs neither, so `testbed --help` and the tests' collection
# do not load them
if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

#: One colour per motion mode (order of MODES), shared by bands, track and legend.
MODE_COLORS: dict[str, str] = dict(zip(MODES, (
    "#7f7f7f",  # ground
    "#ff7f0e",  # takeoff
    "#2ca02c",  # climb
    "#1f77b4",  # cruise
    "#9467bd",  # turn
    "#d62728",  # maneuver
    "#17becf",  # descent
    "#8c564b",  # landing
)))

MAX_POINTS = 5000          # per line
_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def new_figure(width_px: int, height_px: int, dpi: int = 100) -> Figure:
    """A matplotlib Figure of ``width_px`` x ``height_px`` pixels at ``dpi`` on its own Agg
    canvas (no pyplot, no global backend), with the constrained layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _stride(n: int, max_points: int = MAX_POINTS) -> int:
    return max(1, -(-n // max_points))


def _decimate(n: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of at most ``max_points`` samples out of ``n`` (always keeps the last)."""
    idx = np.arange(0, n, _stride(n, max_points - 1))
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def _north_east_m(lat_rad: np.ndarray, lon_rad: np.ndarray, alt_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """North/east [m] of each point from the first, local WGS-84 radii at the start (plot accuracy)."""
    lat0, lon0, h0 = lat_rad[0], lon_rad[0], alt_m[0]
    s2 = np.sin(lat0) ** 2
    rn = _WGS84_A / np.sqrt(1.0 - _WGS84_E2 * s2)             # prime vertical
    rm = rn * (1.0 - _WGS84_E2) / (1.0 - _WGS84_E2 * s2)      # meridian
    dlon = np.angle(np.exp(1j * (lon_rad - lon0)))            # wrap +-pi
    return (lat_rad - lat0) * (rm + h0), dlon * (rn + h0) * np.cos(lat0)


def _runs(labels: np.ndarray) -> list[tuple[int, int, object]]:
    """(first, last, label) of each run of equal consecutive labels."""
    if labels.size == 0:
        return []
    change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change - 1, [labels.size - 1]])
    return [(int(s), int(e), labels[s]) for s, e in zip(starts, ends)]


def _segment_names(meta: dict) -> dict[int, str]:
    names = {}
    for s in meta.get("segments", []) or []:
        try:
            names[int(s["index"])] = str(s.get("name", s["index"]))
        except (KeyError, TypeError, ValueError):
            continue
    return names


def plot_flight(df: pd.DataFrame, meta: dict, path: str | os.PathLike,
                width_px: int = 1600, height_px: int = 1000) -> Path:
    """Write an overview figure of a flight (laid out at 1600 x 1000 px by default; PNG at
    :data:`PNG_DPI`, PDF or SVG by the suffix of ``path``) and return its path: see
    :func:`flight_figure`."""
    path = Path(path)
    figure_format(path)                 # a bad suffix is refused before the work
    return save_figure(flight_figure(df, meta, width_px, height_px), path)


def flight_figure(df: pd.DataFrame, meta: dict, width_px: int = 1600, height_px: int = 1000) -> Figure:
    """The overview figure of a flight (matplotlib Figure on an Agg canvas, layout final):
    the ground track coloured by motion mode with the segment starts labelled (no two labels
    overlap: :func:`_place_labels`), altitude, true airspeed and bank against time.

    ``df``: truth table (:data:`testbed.io.schema.TRUTH_COLS`, SI units; uses
    t_s, lat_rad, lon_rad, alt_m, agl_m, tas_mps, roll_rad, segment, mode);
    ``meta``: run.json dict (mission, aircraft, seed and segment names are
    shown when present).  At most :data:`MAX_POINTS` points per line.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Patch

    n = len(df)
    if n == 0:
        raise ValueError("plot_flight: empty truth table")
    t = df["t_s"].to_numpy(dtype=np.float64)
    mode = df["mode"].astype(str).to_numpy()
    seg = df["segment"].to_numpy()
    north, east = _north_east_m(df["lat_rad"].to_numpy(dtype=np.float64),
                                df["lon_rad"].to_numpy(dtype=np.float64),
                                df["alt_m"].to_numpy(dtype=np.float64))
    idx = _decimate(n)
    td = t[idx]
    mode_runs = _runs(mode)
    seg_runs = _runs(seg)
    seg_names = _segment_names(meta)

    fig = new_figure(width_px, height_px)
    gs = fig.add_gridspec(3, 2, width_ratios=[1.0, 1.35])
    ax_trk = fig.add_subplot(gs[:, 0])
    ax_alt = fig.add_subplot(gs[0, 1])
    ax_tas = fig.add_subplot(gs[1, 1], sharex=ax_alt)
    ax_bank = fig.add_subplot(gs[2, 1], sharex=ax_alt)

    # --- ground track: coloured by mode, segment starts annotated -------------
    span_m = max(np.ptp(east), np.ptp(north), 1.0)
    scale, unit = (1000.0, "km") if span_m > 20_000.0 else (1.0, "m")
    ee, nn = east / scale, north / scale
    x, y = ee[idx], nn[idx]
    md = mode[idx]
    pts = np.column_stack([x, y])
    segs = np.stack([pts[:-1], pts[1:]], axis=1) if len(pts) > 1 else np.empty((0, 2, 2))
    lc = LineCollection(segs, colors=[MODE_COLORS.get(m, "k") for m in md[1:]], linewidths=2.2)
    ax_trk.add_collection(lc)
    ax_trk.plot(x[0], y[0], marker="o", ms=10, color="k", zorder=5, ls="none", label="start")
    ax_trk.plot(x[-1], y[-1], marker="s", ms=9, mfc="white", mec="k", mew=2, zorder=5, ls="none",
                label="end")
    ax_trk.legend(loc="best", fontsize=10, framealpha=0.85)
    # one label per cluster of segment starts closer than 6 % of the track span
    near = 0.06 * span_m / scale
    clusters: list[tuple[int, list[str]]] = []
    for s, _, k in seg_runs:
        name = seg_names.get(int(k))
        if name is None:
            text = f"segment {k}"
        else:   # default names already start with the index ("3:turn")
            text = name if name.startswith(f"{int(k)}:") else f"{k}: {name}"
        ax_trk.plot(ee[s], nn[s], marker="o", ms=5, mfc="white", mec="k", zorder=4, ls="none")
        if clusters and np.hypot(ee[s] - ee[clusters[-1][0]], nn[s] - nn[clusters[-1][0]]) < near:
            clusters[-1][1].append(text)
        else:
            clusters.append((s, [text]))
    ax_trk.set_aspect("equal", adjustable="datalim")
    ax_trk.autoscale_view()
    ax_trk.margins(0.08)
    ax_trk.set_xlabel(f"east from start [{unit}]")
    ax_trk.set_ylabel(f"north from start [{unit}]")
    ax_trk.set_title("ground track (segment starts labelled)")
    ax_trk.grid(True, alpha=0.35)

    # --- time series with mode bands -----------------------------------------
    alt = df["alt_m"].to_numpy(dtype=np.float64)[idx]
    ax_alt.plot(td, alt, color="k", lw=1.4, label="alt (ellipsoid)")
    if "agl_m" in df:
        ax_alt.plot(td, df["agl_m"].to_numpy(dtype=np.float64)[idx], color="0.35", lw=1.0,
                    ls="--", label="AGL")
        ax_alt.legend(loc="upper right", fontsize=9, framealpha=0.85)
    ax_alt.set_ylabel("altitude [m]")
    ax_tas.plot(td, df["tas_mps"].to_numpy(dtype=np.float64)[idx], color="k", lw=1.4)
    ax_tas.set_ylabel("true airspeed [m/s]")
    ax_bank.plot(td, np.degrees(df["roll_rad"].to_numpy(dtype=np.float64)[idx]), color="k", lw=1.4)
    ax_bank.axhline(0.0, color="0.5", lw=0.8)
    ax_bank.set_ylabel("bank (roll) [deg]")
    ax_bank.set_xlabel("time since mission start [s]")
    for ax in (ax_alt, ax_tas, ax_bank):
        for s, e, m in mode_runs:
            t1 = t[e + 1] if e + 1 < n else t[e]     # band up to the next run's start
            ax.axvspan(t[s], t1, color=MODE_COLORS.get(m, "k"), alpha=0.22, lw=0)
        for s, _, _ in seg_runs[1:]:
            ax.axvline(t[s], color="0.4", lw=0.6, ls=":")
        ax.grid(True, alpha=0.35)
    ax_alt.set_xlim(t[0], t[-1])
    for ax in (ax_alt, ax_tas):
        ax.tick_params(labelbottom=False)

    # --- legend and title -----------------------------------------------------
    present = [m for m in MODES if m in set(mode)]
    handles = [Patch(facecolor=MODE_COLORS[m], alpha=0.6, label=m) for m in present]
    fig.legend(handles=handles, loc="outside lower center", ncol=max(1, len(handles)),
               fontsize=11, title="motion mode", title_fontsize=11, frameon=False)
    title = " | ".join(str(v) for v in (meta.get("mission"), meta.get("aircraft")) if v)
    extra = f"{t[-1] - t[0]:.0f} s, {n} samples"
    if "imu_rate_hz" in meta:
        extra += f" at {float(meta['imu_rate_hz']):g} Hz"
    if "seed" in meta:
        extra += f", seed {meta['seed']}"
    fig.suptitle(f"{title}  ({extra})" if title else extra, fontsize=14)
    for ax in fig.axes:
        ax.tick_params(labelsize=10)
    # the segment labels last, on the final layout, each placed where it overlaps nothing
    fig.canvas.draw()
    fig.set_layout_engine("none")
    _place_labels(ax_trk, [("\n".join(texts), (ee[s], nn[s])) for s, texts in clusters])
    return fig


def _label_offsets(max_pt: float = 400.0):
    """Candidate (dx, dy) offsets [points] of a label from its point, nearest first: the four
    diagonal neighbours, then a grid (16 pt apart vertically, 24 pt sideways) out to
    ``max_pt``."""
    steps = [(dx, dy) for dx in np.arange(-max_pt, max_pt + 1, 24.0) for dy in np.arange(-max_pt, max_pt + 1, 16.0)]
    steps = [(7.0 if dx >= 0 else -7.0) + dx for dx, _ in steps], [(7.0 if dy >= 0 else -7.0) + dy for _, dy in steps]
    dx, dy = np.asarray(steps[0]), np.asarray(steps[1])
    order = np.lexsort((dx < 0, np.abs(dy), np.hypot(dx, 1.5 * dy)))
    return list(zip(dx[order], dy[order]))


def label_box(ann, renderer):
    """The display box [px] of an annotation's label, its rounded frame included (the leader
    line is not: ``Annotation.get_window_extent`` would span it to the point)."""
    from matplotlib.text import Text
    ann.update_positions(renderer)               # a new annotation is placed at draw time
    box = Text.get_window_extent(ann, renderer)
    pad = 0.25 * ann.get_fontsize() * renderer.points_to_pixels(1.0)     # boxstyle pad
    return box.expanded((box.width + 2 * pad) / max(box.width, 1e-9), (box.height + 2 * pad) / max(box.height, 1e-9))


def _place_labels(ax, labels) -> list:
    """Annotate ``ax`` with ``labels`` [(text, (x, y) data)] so that no two label boxes
    overlap, nor the axes' legend, each inside the axes where it fits (else the figure): a
    label takes the nearest offset of :func:`_label_offsets` whose box is free (the
    figure's layout is final by then); one moved beyond its neighbourhood gets a leader line."""
    from matplotlib.transforms import Bbox
    renderer = ax.figure.canvas.get_renderer()
    px = renderer.points_to_pixels(1.0)
    taken = []
    leg = ax.get_legend()
    if leg is not None:
        taken.append(leg.get_window_extent(renderer))
    offsets = _label_offsets()
    out = []
    style = dict(textcoords="offset points", fontsize=9, zorder=6,
                 bbox=dict(boxstyle="round,pad=0.25", fc="white", ec="0.6", alpha=0.85))
    pad = 0.25 * 9 * px                          # the frame's pad (boxstyle pad x fontsize)

    def fits(box, region):
        return (region.x0 <= box.x0 and box.x1 <= region.x1 and region.y0 <= box.y0 and box.y1 <= region.y1
                and not any(box.overlaps(t) for t in taken))

    for text, xy in labels:
        probe = ax.annotate(text, xy, xytext=(7, 7), ha="left", va="bottom", **style)
        b0 = label_box(probe, renderer)          # its size
        probe.remove()
        w, h = b0.width, b0.height
        x, y = ax.transData.transform(xy)        # the point [px]
        ann = None
        for region in (ax.bbox, ax.figure.bbox):
            for dx, dy in offsets:
                x0 = x + dx * px - pad if dx > 0 else x + dx * px + pad - w
                y0 = y + dy * px - pad if dy > 0 else y + dy * px + pad - h
                if not fits(Bbox.from_bounds(x0, y0, w, h), region):
                    continue
                far = abs(dy) > 7 or abs(dx) > 7
                ann = ax.annotate(text, xy, xytext=(dx, dy), ha="left" if dx > 0 else "right",
                                  va="bottom" if dy > 0 else "top",
                                  arrowprops=dict(arrowstyle="-", color="0.45", lw=0.7) if far else None, **style)
                if fits(label_box(ann, renderer), region):     # as drawn, not only as computed
                    break
                ann.remove()
                ann = None
            if ann is not None:
                break
        if ann is None:                          # nowhere free: where it was always put
            ann = ax.annotate(text, xy, xytext=(7, 7), ha="left", va="bottom", **style)
        taken.append(label_box(ann, renderer))
        out.append(ann)
    return out


# ---------------------------------------------------------------------------
# testbed run: navigation errors and mode detection
# ---------------------------------------------------------------------------

#: One colour per platform, shared by errors.png and any later comparison plot.
PLATFORM_COLORS: dict[str, str] = {
    "schuler": "#7f7f7f", "self_damped": "#2ca02c", "gnss_damped": "#1f77b4",
    "ekf": "#d62728", "scalar": "#ff7f0e", "master": "#000000",
}

#: (panel title, unit, series of an error set, 3-sigma of a (n, 9) sigma array or None); an
#: error set is a NavErrors or a dict of the |error| series of
#: :data:`testbed.scoring.MAGNITUDES` (the panels in that order)
_ERROR_PANELS = (
    ("roll", "deg", lambda e: np.degrees(np.abs(np.angle(np.exp(1j * e.rpy_rad[:, 0])))),
     lambda s: 3.0 * np.degrees(s[:, 0])),
    ("pitch", "deg", lambda e: np.degrees(np.abs(e.rpy_rad[:, 1])), lambda s: 3.0 * np.degrees(s[:, 1])),
    ("heading", "deg", lambda e: np.degrees(np.abs(np.angle(np.exp(1j * e.rpy_rad[:, 2])))),
     lambda s: 3.0 * np.degrees(s[:, 2])),
    ("velocity (NED norm)", "m/s", lambda e: e.vel_mps, lambda s: 3.0 * np.linalg.norm(s[:, 3:6], axis=1)),
    ("horizontal position", "m", lambda e: e.pos_h_m, lambda s: 3.0 * np.hypot(s[:, 6], s[:, 7])),
    ("vertical position", "m", lambda e: e.pos_v_m, lambda s: 3.0 * np.abs(s[:, 8])),
)


def _bin_max(t: np.ndarray, x: np.ndarray, max_points: int = MAX_POINTS):
    """(t, x) reduced to at most ``max_points`` bins, each the bin's largest finite value
    (peaks survive the decimation; an all-NaN bin stays NaN, a gap in the line)."""
    n = len(x)
    k = _stride(n, max_points)
    if k == 1:
        return t, x
    m = n // k
    xb = x[: m * k].reshape(m, k)
    with np.errstate(invalid="ignore"):
        fin = np.isfinite(xb)
        top = np.where(fin, xb, -np.inf).max(axis=1)
    top = np.where(fin.any(axis=1), top, np.nan)
    tb = t[: m * k].reshape(m, k)[:, k // 2]
    if m * k < n:
        rest = x[m * k:]
        tb = np.append(tb, t[-1])
        top = np.append(top, np.nanmax(rest) if np.isfinite(rest).any() else np.nan)
    return tb, top


def _mode_bands(ax, t: np.ndarray, labels: np.ndarray, alpha: float = 0.18) -> None:
    n = len(t)
    for s, e, m in _runs(labels):
        t1 = t[e + 1] if e + 1 < n else t[e]
        ax.axvspan(t[s], t1, color=MODE_COLORS.get(m, "w"), alpha=alpha, lw=0, zorder=0)


#: Figure file formats, chosen by the file's suffix: raster PNG, vector PDF and SVG.
FIGURE_FORMATS = ("png", "pdf", "svg")


def figure_format(path) -> str:
    """The format of a figure file from its suffix (``.png``, ``.pdf``, ``.svg``, any case);
    InputError for another suffix, naming the file and what is allowed."""
    from testbed.errors import InputError
    fmt = Path(path).suffix.lower().lstrip(".")
    if fmt not in FIGURE_FORMATS:
        raise InputError(f"{path}: figure format {fmt or '(no suffix)'!r} not supported "
                         f"(allowed: {', '.join('.' + f for f in FIGURE_FORMATS)})")
    return fmt


#: Resolution of a PNG figure [dots per inch]: print quality.  The figures are laid out at
#: 100 dpi (their ``width_px`` x ``height_px`` arguments), so a PNG has twice those pixels on
#: each side; PDF and SVG are vector.
PNG_DPI = 200


def save_figure(fig, path, dpi: float = PNG_DPI) -> Path:
    """Write ``fig`` to ``path`` atomically, in the format its suffix names (a ``.pdf`` path
    gets PDF, ``.svg`` SVG, ``.png`` PNG at ``dpi``, default :data:`PNG_DPI`)."""
    from testbed.io.rundir import atomic_output
    path = Path(path)
    fmt = figure_format(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path, "wb") as f:
        fig.savefig(f, dpi=dpi, format=fmt)
    return path


def _labels(x) -> np.ndarray:
    """Mode labels as an array of str objects; a categorical's without a string per row (its
    categories indexed by its codes)."""
    import pandas as pd

    if isinstance(getattr(x, "dtype", None), pd.CategoricalDtype):
        cat = pd.Categorical(x)
        names = np.asarray([str(c) for c in cat.categories] + [""], dtype=object)
        return names[cat.codes]          # code -1 (missing) -> ""
    return np.asarray(x).astype(str)


#: log-axis decision (:func:`plot_errors`): at most this many values of a line enter the
#: percentiles (a long run's lines are subsampled evenly for it; shorter ones are whole)
_LOG_SAMPLE = 200_000


def plot_errors(t_s, errors: dict, sigmas: dict, truth_modes, path, title: str = "",
                outages=(), width_px: int = 1800, height_px: int = 1150, band_colors: dict | None = None) -> Path:
    """Write :func:`errors_figure` to ``path`` (PNG at :data:`PNG_DPI`, PDF or SVG by its
    suffix) and return the path."""
    figure_format(path)
    return save_figure(errors_figure(t_s, errors, sigmas, truth_modes, title, outages, width_px, height_px,
                                     band_colors), path)


def errors_figure(t_s, errors: dict, sigmas: dict, truth_modes, title: str = "", outages=(),
                  width_px: int = 1800, height_px: int = 1150, band_colors: dict | None = None) -> Figure:
    """errors.png: |error| against time of every platform, six panels (roll, pitch,
    heading [deg], NED velocity norm [m/s], horizontal and vertical position [m]), the truth
    motion modes shaded, GNSS outages hatched, and each platform's predicted 3-sigma
    (dashed, same colour) where its sigma is finite, clipped to the panel's range, which the
    errors alone set.  A panel whose errors span more than two decades gets a log y axis.  Lines are reduced to at most :data:`MAX_POINTS` bins,
    each the bin's maximum, so no peak is lost.

    ``t_s`` (n,) the scored rows' times [s]; ``errors`` {platform: NavErrors on those rows
    or the dict of |error| series of :func:`testbed.scoring.error_magnitudes`, or a callable
    returning either: called once, its errors dropped once binned, so a long run holds one
    platform's errors at a time}; ``sigmas`` {platform: (n, 9) 1-sigma,
    SIGMA_COLS order} (missing or NaN: no band); ``truth_modes`` (n,) truth labels (strings
    or a categorical); ``outages`` (start_s, duration_s) pairs;
    ``band_colors`` {label: truth mode whose colour shades it} for labels that are not
    truth modes (a replay's detected classes), named as themselves in the legend.
    """
    import pandas as pd
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from testbed.scoring import MAGNITUDES

    t = np.asarray(t_s, dtype=float)
    shown = _labels(truth_modes)
    if band_colors:
        # a few distinct labels: map each once, not each row
        codes, uniq = pd.factorize(shown)
        labels = np.asarray([band_colors.get(m, m) for m in uniq], dtype=object)[codes]
    else:
        labels = shown
    fig = new_figure(width_px, height_px)
    axes = fig.subplots(3, 2, sharex=True).T.ravel()     # attitude left, velocity/position right
    for ax in axes:
        _mode_bands(ax, t, labels)
        for s, d in outages:
            ax.axvspan(s, s + d, facecolor="none", edgecolor="0.35", hatch="//", lw=0, zorder=0.5)
    step = max(1, -(-len(t) // _LOG_SAMPLE))
    pos_vals = [[] for _ in axes]
    for p, e in errors.items():
        if callable(e):
            e = e()
        c = PLATFORM_COLORS.get(p, None)
        sg = sigmas.get(p)
        have_sg = sg is not None and np.isfinite(sg).any()
        for ax, vals, key, (_, _, series, band) in zip(axes, pos_vals, MAGNITUDES, _ERROR_PANELS):
            x = np.asarray(e[key] if isinstance(e, dict) else series(e), dtype=float)
            tb, xb = _bin_max(t, x)
            ax.plot(tb, xb, color=c, lw=1.6 if p == "master" else 1.0, label=p, zorder=3)
            xs = x[::step]
            vals.append(xs[np.isfinite(xs) & (xs > 0)])
            if have_sg:
                with np.errstate(invalid="ignore"):
                    b = np.asarray(band(np.asarray(sg, float)), dtype=float)
                if np.isfinite(b).any():
                    tb, bb = _bin_max(t, b)
                    # clipped to the errors' range (set below): a damped platform's 3-sigma
                    # of tens of degrees would otherwise hide errors of one or two
                    ax.plot(tb, bb, color=c, lw=0.9, ls="--", alpha=0.8, zorder=2, scalex=False, scaley=False)
        del e
    for ax, vals, (name, unit, _, _) in zip(axes, pos_vals, _ERROR_PANELS):
        v = np.concatenate(vals) if vals else np.zeros(0)
        top = float(v.max()) if v.size else None
        if v.size and np.percentile(v, 99) > 100.0 * max(np.percentile(v, 5), 1e-12):
            ax.set_yscale("log")
            ax.set_ylim(max(np.percentile(v, 1) / 2.0, 1e-6), top * 1.5)
        else:
            ax.set_ylim(0.0, top * 1.05 if top else None)
        ax.set_title(f"{name} error")
        ax.set_ylabel(f"|error| [{unit}]")
        ax.grid(True, alpha=0.35, which="both")
    for ax in (axes[2], axes[5]):
        ax.set_xlabel("time since mission start [s]")
    if t.size:
        axes[0].set_xlim(t[0], t[-1])
    handles = [Line2D([], [], color=PLATFORM_COLORS.get(p), lw=1.6 if p == "master" else 1.2, label=p)
               for p in errors]
    handles.append(Line2D([], [], color="0.3", ls="--", lw=1.0, label="predicted 3σ"))
    if band_colors:
        handles += [Patch(facecolor=MODE_COLORS.get(band_colors.get(m, m), "w"), alpha=0.5, label=m)
                    for m in pd.unique(shown)]
    else:
        handles += [Patch(facecolor=MODE_COLORS[m], alpha=0.5, label=m) for m in MODES if m in set(labels)]
    if len(outages):
        handles.append(Patch(facecolor="none", edgecolor="0.35", hatch="//", label="GNSS outage"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 12), fontsize=10,
               frameon=False)
    fig.suptitle(f"navigation errors: {title}" if title else "navigation errors", fontsize=14)
    return fig


def plot_modes(t_s, truth_modes, detected, path, title: str = "", accuracy=None,
               mapping: dict | None = None, width_px: int = 1600, height_px: int = 600) -> Path:
    """modes.png: the master's detected class against the truth's class (the truth label
    mapped by ``mapping``, default :data:`testbed.scoring.MASTER_MODE_MAPPING`) over time,
    the raw truth labels shaded, disagreement marked in red along the bottom.  ``detected``
    None (no master): the truth classes only, said so in the title."""
    import pandas as pd
    from matplotlib.patches import Patch

    from testbed.scoring import MASTER_MODE_MAPPING

    mapping = MASTER_MODE_MAPPING if mapping is None else mapping
    t = np.asarray(t_s, dtype=float)
    labels = _labels(truth_modes)
    codes, uniq = pd.factorize(labels)          # map each distinct label once, not each row
    truth_cls = np.asarray([mapping.get(m, m) for m in uniq], dtype=object)[codes]
    classes = list(dict.fromkeys(mapping.values()))
    if detected is not None:
        det = _labels(detected)
        classes += sorted(set(det) - set(classes))
    y = {c: i for i, c in enumerate(classes)}
    fig = new_figure(width_px, height_px)
    ax = fig.add_subplot(1, 1, 1)
    _mode_bands(ax, t, labels, alpha=0.25)
    idx = _decimate(len(t)) if len(t) else np.zeros(0, int)
    ax.step(t[idx], [y[c] for c in truth_cls[idx]], where="post", color="0.3", lw=6, alpha=0.45,
            label="truth class (mapped label)")
    if detected is not None:
        ax.step(t[idx], [y[c] for c in det[idx]], where="post", color="k", lw=1.4,
                label="detected (master)")
        wrong = det != truth_cls
        for s, e, w in _runs(wrong):
            if w:
                t1 = t[e + 1] if e + 1 < len(t) else t[e]
                ax.axvspan(t[s], t1, ymin=0.0, ymax=0.04, color="#d62728", lw=0)
    ax.set_yticks(range(len(classes)), classes)
    ax.set_ylim(-0.5, len(classes) - 0.5)
    if t.size:
        ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("time since mission start [s]")
    ax.grid(True, axis="x", alpha=0.35)
    handles, _ = ax.get_legend_handles_labels()
    if detected is not None:
        handles.append(Patch(color="#d62728", label="disagreement"))
    handles += [Patch(facecolor=MODE_COLORS[m], alpha=0.5, label=m) for m in MODES if m in set(labels)]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 12), fontsize=10,
               frameon=False)
    what = ("no mode detection (no master)" if detected is None else
            "mode detection" + (f", accuracy {100.0 * accuracy:.1f} %" if accuracy is not None else ""))
    fig.suptitle(f"{what}: {title}" if title else what, fontsize=13)
    return save_figure(fig, path)


def plot_detected_modes(t_s, detected, path, title: str = "", gnss_t_s=None,
                        width_px: int = 1600, height_px: int = 500) -> Path:
    """modes.png of a replay: the master's detected class over time (a recorded log has no
    truth modes to set it against), the GNSS fixes it had as ticks along the bottom."""
    from testbed.nav.master import CLASSES

    t = np.asarray(t_s, dtype=float)
    det = np.asarray(detected).astype(str)
    classes = list(CLASSES) + sorted(set(det) - set(CLASSES))
    y = {c: i for i, c in enumerate(classes)}
    fig = new_figure(width_px, height_px)
    ax = fig.add_subplot(1, 1, 1)
    idx = _decimate(len(t)) if len(t) else np.zeros(0, int)
    ax.step(t[idx], [y[c] for c in det[idx]], where="post", color="k", lw=1.6, label="detected (master)")
    if gnss_t_s is not None and len(gnss_t_s):
        g = np.asarray(gnss_t_s, float)
        ax.plot(g, np.full(len(g), -0.4), "|", color="#1f77b4", ms=6, label="GNSS fix")
    ax.set_yticks(range(len(classes)), classes)
    ax.set_ylim(-0.5, len(classes) - 0.5)
    if t.size:
        ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("time since the log's first IMU sample [s]")
    ax.grid(True, axis="x", alpha=0.35)
    shares = {c: float(np.mean(det == c)) for c in classes if np.any(det == c)}
    ax.legend(loc="upper right", fontsize=9)
    what = "detected class (no truth modes in a log): " + ", ".join(f"{c} {100 * v:.0f} %" for c, v in shares.items())
    fig.suptitle(f"{what}\n{title}" if title else what, fontsize=12)
    return save_figure(fig, path)


# ---------------------------------------------------------------------------
# which platforms a figure shows; the per-mode summary of a run
# ---------------------------------------------------------------------------

#: the figure of merit that ranks platforms for errors.png (overall horizontal position RMS)
RANK_KEY = "pos_h_rms_m"


def shown_platforms(overall: dict, names, best: int = 2, all_platforms: bool = False) -> list[str]:
    """The platforms an errors figure shows, in ``names`` order: every one with
    ``all_platforms``, else the master and the ``best`` others with the smallest
    :data:`RANK_KEY` in ``overall`` ({platform: score row}; a missing or NaN figure ranks
    last).  Without a master, the ``best + 1`` best."""
    names = list(names)
    if all_platforms:
        return names

    def rank(p):
        v = (overall.get(p) or {}).get(RANK_KEY)
        return float(v) if v is not None and np.isfinite(v) else np.inf
    others = sorted((p for p in names if p != "master"), key=lambda p: (rank(p), names.index(p)))
    keep = set(others[: best + (0 if "master" in names else 1)]) | ({"master"} & set(names))
    return [p for p in names if p in keep]


#: (score key, panel title, unit) of the per-mode summary chart
_SUMMARY_PANELS = (("pos_h_rms_m", "horizontal position RMS", "m"), ("heading_rms_deg", "heading RMS", "deg"),
                   ("vel_rms_mps", "velocity RMS", "m/s"))


def plot_mode_summary(score: dict, path, title: str = "", width_px: int = 1600, height_px: int = 700) -> Path:
    """summary.png of a run: per truth motion mode (and overall), one bar per platform of its
    horizontal position, heading and velocity RMS (score.json's ``modes`` and ``overall``),
    log axes (the free-inertial platforms' kilometres beside the aided ones' metres), the
    master's bar outlined.  A figure that does not exist (NaN, null) leaves a gap."""
    from matplotlib.patches import Patch

    modes = dict(score.get("modes") or {})
    groups = list(modes) + ["overall"]
    rows = {**modes, "overall": score.get("overall") or {}}
    platforms = list(score.get("platforms") or [])
    fig = new_figure(width_px, height_px)
    axes = fig.subplots(1, len(_SUMMARY_PANELS))
    w = 0.8 / max(1, len(platforms))
    x0 = np.arange(len(groups))
    for ax, (key, name, unit) in zip(axes, _SUMMARY_PANELS):
        for k, p in enumerate(platforms):
            v = np.array([float((rows[g].get(p) or {}).get(key) or np.nan) for g in groups])
            v = np.where(np.isfinite(v) & (v > 0), v, np.nan)
            ax.bar(x0 + (k - (len(platforms) - 1) / 2) * w, v, w, color=PLATFORM_COLORS.get(p), label=p,
                   edgecolor="k" if p == "master" else "none", lw=1.2)
        ax.set_yscale("log")
        ax.set_xticks(x0, groups, rotation=30, ha="right")
        ax.set_title(name)
        ax.set_ylabel(f"RMS [{unit}]")
        ax.grid(True, axis="y", alpha=0.35, which="both")
    handles = [Patch(facecolor=PLATFORM_COLORS.get(p, "0.5"), edgecolor="k" if p == "master" else "none", label=p)
               for p in platforms]
    fig.legend(handles=handles, loc="outside lower center", ncol=max(1, len(handles)), fontsize=10, frameon=False)
    what = "errors per motion mode"
    fig.suptitle(f"{what}: {title}" if title else what, fontsize=13)
    return save_figure(fig, path)
