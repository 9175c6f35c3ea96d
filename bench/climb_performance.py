"""The airframes' climb performance against the envelope the missions are checked with.

For each airframe and start altitude: JSBSim trimmed level at ``climb_mps`` (ISA, no wind),
then full throttle while an outer loop holds the airspeed by commanding the climb rate (the
project's autopilot in its climb-rate mode); the steady climb rate over the last 50 s of a
150 s climb is printed beside :func:`testbed.flight.airframes.climb_limit_mps` at the mean
altitude of those 50 s (the line from ``max_climb_rate_mps`` at ``climb_rate_alt_m`` to
``ceiling_climb_rate_mps`` at ``ceiling_m``).

    python bench/climb_performance.py                       # every airframe, ~2 min
    python bench/climb_performance.py --aircraft c172x --alt 100,1500,3300

Measured (JSBSim 1.3.3): c172x 4.45 / 3.88 / 2.96 / 2.50 m/s at 677 / 1502 / 2883 / 3622 m
(envelope 4.40 / 4.40 / 2.21 / 1.05: the bundled model out-climbs its POH above 2 km, and at
1500 m max_climb_rate_mps is the 46 m/s figure, 13 % above the climb at climb_mps); tb-uav
5.64 / 4.34 / 3.09 / 1.98 / 1.32 at 842 / 2067 / 3400 / 4754 / 5669 m (envelope 4.90 / 4.43 /
3.32 / 2.19 / 1.43); tb-aero 12.64 / 10.40 / 8.18 / 6.14 / 4.87 at 1825 / 2919 / 4108 / 5324 /
6149 m (envelope 12.71 / 10.71 / 8.55 / 6.33 / 5.10, held above the 6000 m ceiling).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: start altitudes per airframe, m (the climb ends 300-1700 m higher)
ALTITUDES_M = {"c172x": (100.0, 1000.0, 2500.0, 3300.0),
               "tb-uav": (100.0, 1500.0, 3000.0, 4500.0, 5500.0),
               "tb-aero": (100.0, 1500.0, 3000.0, 4500.0, 5500.0)}


def measure(name: str, alt_m: float, dur_s: float = 150.0, sim_rate_hz: float = 1000.0):
    """(mean altitude m, climb rate m/s, TAS m/s) over the last 50 s of a full-throttle climb
    at ``climb_mps`` from ``alt_m``."""
    from testbed.flight.airframes import load_airframe
    from testbed.flight.autopilot import AP_RATE_HZ, GAINS, Autopilot, Gains, Setpoint
    from testbed.flight.jsbsim_fdm import JSBSimFDM
    af = load_airframe(name)
    v = af.climb_mps
    fdm = JSBSimFDM(af.name, af.jsbsim_xml_dir, sim_rate_hz)
    fdm.initialize(lat_rad=0.7, lon_rad=0.1, alt_m=alt_m, ground_alt_m=-400.0, heading_rad=0.0,
                   tas_mps=v, on_ground=False, gear_agl_m=af.gear_agl_m,
                   throttle=af.cruise_throttle, wind_ned_mps=(0.0, 0.0, 0.0))
    div = int(sim_rate_hz / AP_RATE_HZ)
    dt = div / sim_rate_hz
    ap = Autopilot(GAINS.get(af.name, Gains()), elevator_trim=fdm.elevator_cmd(),
                   throttle_trim=fdm.throttle_cmd(), aileron_trim=fdm.aileron_cmd(),
                   rudder_trim=fdm.rudder_cmd(), dt_s=dt)
    vs_i, t, log = 0.0, 0.0, []
    while t < dur_s:
        s = fdm.read_ap()
        e = s["tas_mps"] - v            # too fast: climb more
        vs_i = min(max(vs_i + 0.08 * e * dt, -3.0), 20.0)
        sp = Setpoint(lateral="heading", heading_rad=0.0, bank_rad=math.radians(20),
                      longitudinal="vspeed", vs_mps=vs_i + 0.4 * e, speed="throttle",
                      throttle=min(1.0, af.cruise_throttle + t / 3.0))
        fdm.set_controls(*ap.update(s, sp))
        for _ in range(div):
            fdm.fdm.run()
        t += dt
        log.append((t, s["alt_m"], s["hdot_mps"], s["tas_mps"]))
    a = np.array(log)
    late = a[:, 0] > dur_s - 50.0
    return float(a[late, 1].mean()), float(a[late, 2].mean()), float(a[late, 3].mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--aircraft", default=",".join(ALTITUDES_M), help="comma-separated airframes")
    ap.add_argument("--alt", default=None, help="comma-separated start altitudes, m")
    a = ap.parse_args(argv)
    from testbed.flight.airframes import climb_limit_mps, load_airframe
    print(f"{'aircraft':<8} {'alt m':>6} {'TAS m/s':>7} {'climb m/s':>9} {'envelope m/s':>12} {'ratio':>6}")
    for name in a.aircraft.split(","):
        alts = ([float(x) for x in a.alt.split(",")] if a.alt else ALTITUDES_M.get(name, (1500.0,)))
        for alt in alts:
            h, rate, tas = measure(name, alt)
            env = climb_limit_mps(load_airframe(name), h)
            print(f"{name:<8} {h:>6.0f} {tas:>7.1f} {rate:>9.2f} {env:>12.2f} {env / rate:>6.2f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
