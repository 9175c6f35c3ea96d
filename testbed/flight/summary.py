"""What a flight did: the ``testbed fly`` summary (dict for --json, text for people)."""

from __future__ import annotations

import numpy as np

from testbed.earth import G0_MPS2
from testbed.io.schema import MODES, RATE_COLS


def flight_summary(truth, meta: dict) -> dict:
    """Figures of a flown truth table and its run metadata (JSON-ready, SI / deg)."""
    t = truth["t_s"].to_numpy()
    dt = np.diff(t, prepend=t[0])
    mode = truth["mode"].astype(str).to_numpy()
    durations = {m: float(dt[mode == m].sum()) for m in MODES if np.any(mode == m)}
    rate = np.linalg.norm(truth[RATE_COLS].to_numpy(), axis=1)
    nz = -truth["fz_mps2"].to_numpy() / G0_MPS2
    return {
        "mission": meta["mission"],
        "aircraft": meta["aircraft"],
        "imu_rate_hz": float(meta["imu_rate_hz"]),
        "seed": int(meta.get("seed", 0)),
        "duration_s": float(t[-1] - t[0]),
        "mode_durations_s": durations,
        "max_bank_deg": float(np.degrees(np.max(np.abs(truth["roll_rad"].to_numpy())))),
        "max_load_factor": float(np.max(nz)),
        "min_load_factor": float(np.min(nz)),
        "max_rate_dps": float(np.degrees(np.max(rate))),
        "max_tas_mps": float(truth["tas_mps"].max()),
        "tracking": meta.get("tracking", []),
    }


def format_summary(s: dict, extra_lines: list[str] = ()) -> str:
    """Readable multi-line summary of :func:`flight_summary`."""
    lines = [
        f"mission {s['mission']} on {s['aircraft']}: {s['duration_s']:.1f} s at {s['imu_rate_hz']:.0f} Hz"
        f" (seed {s['seed']})",
        "modes: " + ", ".join(f"{m} {v:.1f} s" for m, v in s["mode_durations_s"].items()),
        f"max bank {s['max_bank_deg']:.1f} deg, load factor {s['min_load_factor']:.2f}"
        f" .. {s['max_load_factor']:.2f} g, max rate {s['max_rate_dps']:.1f} deg/s,"
        f" max TAS {s['max_tas_mps']:.1f} m/s",
        "",
        f"{'segment':<16}{'alt err m':>10}{'hdg err deg':>12}{'bank err deg':>13}"
        f"{'TAS err m/s':>12}{'n err g':>9}",
    ]
    def f(x, w):
        return f"{'-':>{w}}" if x is None else f"{x:>{w}.2f}"
    for r in s["tracking"]:
        lines.append(f"{r['segment']:<16}" + f(r["max_alt_err_m"], 10) + f(r["max_heading_err_deg"], 12)
                     + f(r["max_bank_err_deg"], 13) + f(r["max_airspeed_err_mps"], 12)
                     + f(r.get("max_load_factor_err"), 9))
    lines.extend(extra_lines)
    return "\n".join(lines)
