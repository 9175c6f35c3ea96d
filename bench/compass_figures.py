"""What the shared compass gives the platforms without a heading aid (issue 13, point 3): per run,
``gnss_damped``'s and ``scalar``'s heading and level RMS [deg] with the compass and without
(the same sensed streams, magnetometer on, ``NavConfig.compass`` True / False), the
compass's hard-iron estimate against the drawn one, and the share of the run each platform's
heading lies beyond 3 of its sigmas.

    python bench/compass_figures.py [--missions maneuvering,smooth-cruise] [--imu book-mems,industrial-mems]
                                    [--seeds 1-5] [--aircraft A] [--fault KIND,key=value]

Reporting seeds 1-5 by default (the compass was tuned on 100-199).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

PLATFORMS = ("gnss_damped", "scalar")


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def one(mission: str, aircraft, imu: str, seed: int, faults=()) -> dict:
    """{platform: {"on"/"off": (heading RMS, level RMS [deg], share beyond 3 sigma)},
    "hard_iron": (drawn (3,), estimated (3,), sigma (3,)) [uT]} for one run."""
    from testbed.nav.navigator import navigate
    from testbed.pipeline import run_mission
    from testbed.scoring import nav_errors, truth_at
    r = run_mission(mission, aircraft=aircraft, imu=imu, seed=seed, mag=True, faults=faults)
    st = r.streams
    out = {p: {} for p in PLATFORMS}
    for on in (True, False):
        run = r.run if on else navigate(st["imu"], st["gnss"], st["baro"],
                                        dataclasses.replace(r.config, compass=False),
                                        airspeed=st.get("airspeed"), mag=st.get("mag"))
        k0 = run.row0
        tr = truth_at(r.truth, run.t_s[k0:])
        for p in PLATFORMS:
            s = run.solutions[p]
            e = nav_errors(tr, s.lat_rad[k0:], s.lon_rad[k0:], s.alt_m[k0:], s.v_n_mps[k0:],
                           s.q_nb[k0:]).rpy_rad
            sig = np.asarray(run.sigmas[p][k0:, 2], float)
            out[p]["on" if on else "off"] = (math.degrees(math.sqrt(np.mean(e[:, 2] ** 2))),
                                             math.degrees(math.sqrt(np.mean(e[:, :2] ** 2))),
                                             float(np.mean(np.abs(e[:, 2]) > 3.0 * sig)))
    c = r.run.compass
    out["hard_iron"] = (np.asarray(st["mag"].attrs["hard_iron_uT"]), c.hard_iron_uT,
                        c.hard_iron_sigma_uT)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", default="maneuvering,smooth-cruise")
    ap.add_argument("--imu", default="book-mems,industrial-mems")
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--aircraft", default=None)
    ap.add_argument("--fault", action="append", default=[], metavar="KIND,key=value")
    a = ap.parse_args(argv)
    print(f"{'mission':14s} {'imu':16s} seed | " + " | ".join(
        f"{p} heading off->on, level off->on, >3sig off->on" for p in PLATFORMS)
        + " | hard iron error [uT] (sigma)")
    ratios = {p: [] for p in PLATFORMS}
    for m in a.missions.split(","):
        for imu in a.imu.split(","):
            for seed in _seeds(a.seeds):
                o = one(m, a.aircraft, imu, seed, tuple(a.fault))
                cells = []
                for p in PLATFORMS:
                    (h0, l0, b0), (h1, l1, b1) = o[p]["off"], o[p]["on"]
                    ratios[p].append(h1 / h0)
                    cells.append(f"{h0:5.2f}->{h1:5.2f}  {l0:5.3f}->{l1:5.3f}  {b0:5.3f}->{b1:5.3f}")
                drawn, est, sig = o["hard_iron"]
                cells.append(" ".join(f"{x:+5.2f}" for x in est - drawn)
                             + " (" + " ".join(f"{x:4.2f}" for x in sig) + ")")
                print(f"{m:14s} {imu:16s} {seed:4d} | " + " | ".join(cells), flush=True)
    for p, v in ratios.items():
        v = np.asarray(v)
        print(f"{p}: heading RMS on/off geometric mean {math.exp(np.mean(np.log(v))):.3f}, "
              f"range {v.min():.2f}-{v.max():.2f}, better in {int(np.sum(v < 1))} of {len(v)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
