"""Text tables of a score for the terminal: :func:`score_table` of :func:`per_mode_metrics`
frames, and :func:`format_score`, the per-mode table ``testbed run`` prints."""

from __future__ import annotations

import numpy as np
import pandas as pd

from testbed.scoring.errors import METRICS
from testbed.scoring.modes import _ordered_modes


#: (metric, statistic) pairs shown by :func:`score_table`.
HEADLINE = (("att_deg", "rms"), ("heading_deg", "rms"), ("vel_mps", "rms"),
            ("pos_h_m", "rms"), ("pos_v_m", "rms"))


def score_table(frames, metrics=HEADLINE, width: int = 10) -> str:
    """Fixed-width text table for the CLI: one block per headline metric, mode rows ×
    platform columns, from one or more :func:`per_mode_metrics` frames.  Values are
    printed with 4 significant digits in the metric's unit; "-" where absent."""
    df = frames if isinstance(frames, pd.DataFrame) else pd.concat(list(frames), ignore_index=True)
    platforms = list(dict.fromkeys(df["platform"]))
    modes = [m for m in _ordered_modes(df["mode"]) if m != "all"] + ["all"]
    mw = max(len(m) for m in modes + ["mode"])
    w = max([width] + [len(str(p)) + 1 for p in platforms])
    out = []
    for metric, stat in metrics:
        piv = (df[df["metric"] == metric]
               .pivot_table(index="mode", columns="platform", values=stat, aggfunc="first",
                            dropna=False)
               .reindex(index=modes, columns=platforms))
        out.append(f"{metric} {stat.upper()} [{METRICS[metric]}]")
        out.append(f"{'mode':<{mw}}" + "".join(f"{str(p):>{w}}" for p in platforms))
        for m in modes:
            cells = (f"{v:>{w}.4g}" if np.isfinite(v) else f"{'-':>{w}}"
                     for v in piv.loc[m].to_numpy(dtype=float))
            out.append(f"{m:<{mw}}" + "".join(cells))
        out.append("")
    return "\n".join(out).rstrip() + "\n"


#: (column head, score key) of :func:`format_score`.
RUN_TABLE_COLUMNS = (("roll°", "roll_rms_deg"), ("pitch°", "pitch_rms_deg"),
                     ("heading°", "heading_rms_deg"), ("vel m/s", "vel_rms_mps"),
                     ("pos_h m", "pos_h_rms_m"), ("pos_v m", "pos_v_rms_m"))


def _cell(v, w: int) -> str:
    """A table cell: 4 significant digits, "-" where absent (as :func:`score_table`)."""
    return f"{v:>{w}.4g}" if v is not None and np.isfinite(v) else f"{'-':>{w}}"


def format_score(score: dict, width: int = 10) -> str:
    """The per-mode table of a :func:`score_run` object: rows mode x platform (then
    ``all``), columns the RMS of roll, pitch, heading [deg], velocity [m/s], horizontal and
    vertical position [m]; below it the mode-detection accuracy, the mean NEES and the
    outage drift."""
    platforms = score["platforms"]
    blocks = list(score["modes"].items()) + [("all", score["overall"])]
    mw = max([len("mode")] + [len(m) for m, _ in blocks])
    pw = max([len("platform")] + [len(p) for p in platforms])
    head = (f"{'mode':<{mw}}  {'duration':>8}  {'platform':<{pw}}"
            + "".join(f"{h:>{width}}" for h, _ in RUN_TABLE_COLUMNS))
    out = [f"{score['mission']} on {score['aircraft']}, IMU {score['imu']}, seed {score['seed']}: "
           "RMS errors per truth motion mode", head, "-" * len(head)]
    for m, per in blocks:
        for i, p in enumerate(platforms):
            e = per.get(p, {})
            dur = f"{e.get('duration_s') or 0.0:>7.0f}s" if i == 0 else " " * 8
            out.append(f"{m if i == 0 else '':<{mw}}  {dur}  {p:<{pw}}"
                       + "".join(_cell(e.get(k), width) for _, k in RUN_TABLE_COLUMNS))
    md = score.get("mode_detection")
    out.append("")
    out.append("mode detection: " + ("none (no master)" if md is None else
                                     f"accuracy {100.0 * (md['accuracy'] or 0.0):.1f} % of the time"))
    if score.get("nees"):
        out.append("mean NEES (9 dof, 9 if consistent): "
                   + ", ".join(f"{p} {_cell(v, 0).strip()}" for p, v in score["nees"].items()))
    for o in score.get("outages", []):
        out.append(f"GNSS outage {o['start_s']:g} s + {o['duration_s']:g} s, horizontal drift "
                   f"after {', '.join(f'{k} s' for k in next(iter(o['drift_h_m'].values()), {}))} [m]:")
        for p, d in o["drift_h_m"].items():
            out.append(f"  {p:<{pw}}" + "".join(_cell(v, width) for v in d.values()))
    return "\n".join(out) + "\n"
