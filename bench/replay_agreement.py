"""Agreement of the multiplatform INS with the autopilots' own estimators on public logs (issue 14).

    python bench/replay_agreement.py [--json] [LOG ...]

For every log of :data:`tests.real_logs.REAL_LOGS` found locally (``tests/real_logs.py``
says where it looks; default: all of them), ``testbed replay`` with its defaults, and one
row per log: airframe, duration, the reference, and the master's and ``ekf``'s roll, pitch
and heading RMS differences against the autopilot's attitude after alignment (issue goal:
<= 1 deg roll/pitch, <= 5 deg heading on a flight with GPS).  Agreement with an estimator,
not accuracy.  A log the replay refuses is listed with its message.  A report, not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from testbed.errors import InputError  # noqa: E402
from testbed.replay import replay_log  # noqa: E402
from tests.real_logs import REAL_LOGS, find_real_log  # noqa: E402

KEYS = ("roll_rms_deg", "pitch_rms_deg", "heading_rms_deg")


def row(name: str) -> dict:
    """The agreement of one log (a dict of what the table prints)."""
    log = REAL_LOGS[name]
    p = find_real_log(name)
    out = {"log": name, "airframe": log.airframe, "licence": log.licence}
    if p is None:
        return {**out, "status": "not found"}
    try:
        r = replay_log(p)
    except InputError as e:
        return {**out, "status": f"refused: {e}"}
    t = r.recording.imu["t_s"].to_numpy(float)
    o = r.score["overall"]
    return {**out, "status": "replayed", "duration_s": float(t[-1] - t[0]),
            "gnss_fixes": int(r.replay["streams"].get("gnss", {}).get("fixes", 0) or 0),
            "reference": r.score["reference"]["kind"], "alignment": r.replay["config"]["alignment"]["mode"],
            **{f"{pl}.{k}": o[pl][k] for pl in ("master", "ekf") for k in (*KEYS, "pos_h_rms_m")}}


def _f(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="*", metavar="LOG", help=f"log names (default: all: {', '.join(REAL_LOGS)})")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    a = ap.parse_args(argv)
    rows = [row(n) for n in (a.logs or REAL_LOGS)]
    if a.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'log':30s} {'airframe':52s} {'dur s':>6s} {'fixes':>5s}  {'master roll/pitch/hdg deg':>26s}"
          f"  {'ekf roll/pitch/hdg deg':>24s}")
    for r in rows:
        if r["status"] != "replayed":
            print(f"{r['log']:30s} {r['airframe']:52s} {r['status']}")
            continue
        m = "/".join(_f(r[f"master.{k}"]) for k in KEYS)
        e = "/".join(_f(r[f"ekf.{k}"]) for k in KEYS)
        print(f"{r['log']:30s} {r['airframe']:52s} {r['duration_s']:6.1f} {r['gnss_fixes']:5d}  {m:>26s}  {e:>24s}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
