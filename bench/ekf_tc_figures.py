"""Figures of the tightly coupled platform ``ekf_tc`` against the loosely coupled ``ekf`` on the
satellite receiver's solution (issue 15, point 6), printed as a table.

    python bench/ekf_tc_figures.py [--seeds 1-5] [--imu industrial-mems,book-mems] [--keep 2,3]
                                   [--plots DIR]

Per mission and seed, open sky: the satellites tracked and the receiver's HDOP in level flight
(|bank| < 5 deg) and in the steepest-bank decile of the epochs, and ``DIR/satellites-<mission>-
s<seed>.png`` (the plot ``testbed run --gnss satellites`` writes: tracked and HDOP against
bank angle; default DIR runs/ekf_tc_figures).

Per IMU grade and seed (c172x, ``--gnss satellites``):

* maneuvering, open sky: horizontal position RMS of ekf and ekf_tc, ekf_tc's ANEES (dof 9)
  and its chi-square 95 % band, the clock-bias error RMS against the drawn clock, and the
  real-time factor of the navigator running the two filters (flight time / wall time; a
  figure of this machine at its load, not a check);
* smooth-cruise, first 620 s, a scripted partial outage on the second straight (only the
  ``keep`` highest satellites tracked for 60 s from t = 500 s): each filter's horizontal drift
  at 60 s (``testbed.scoring.outage_drift``) and their ratio.

Only ekf and ekf_tc run (no master), so the figures cost the two filters' time.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("TESTBED_CACHE_DIR", str(REPO / ".testbed-cache"))

from testbed.flight.missions import load_mission  # noqa: E402
from testbed.nav.alignment import ImuPrior  # noqa: E402
from testbed.nav.navigator import NavConfig, navigate  # noqa: E402
from testbed.pipeline import _gnss_context, _tight_platform, fly_truth  # noqa: E402
from testbed.satellite_plot import plot_satellites, satellites_by_epoch  # noqa: E402
from testbed.scoring import covariance_nees, outage_drift, run_errors  # noqa: E402
from testbed.sensors.gnss_sat import SAT_SPECS  # noqa: E402
from testbed.sensors.grades import load_grade  # noqa: E402
from testbed.sensors.sense import SensorSuite, sense  # noqa: E402


def _seeds(s: str) -> list[int]:
    if "-" in s:
        a, b = s.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in s.split(",")]


def sensed(mission_name, imu, seed, t_end_s=None, partial=()):
    """(truth, streams) of the mission (c172x) with the satellite-level receiver."""
    m = load_mission(REPO / "missions" / f"{mission_name}.toml")
    truth, _, _ = fly_truth(m)
    if t_end_s is not None:
        truth = truth[truth["t_s"] <= t_end_s].reset_index(drop=True)
    spec = dataclasses.replace(SAT_SPECS["satellites"], partial_outages=tuple(partial))
    streams, _ = sense(truth, SensorSuite(imu=load_grade(imu), gnss=spec, **_gnss_context(spec, m)),
                       seed=seed)
    return truth, streams


def one(mission_name, imu, seed, t_end_s=None, partial=()):
    truth, streams = sensed(mission_name, imu, seed, t_end_s, partial)
    grade = load_grade(imu)
    spec = dataclasses.replace(SAT_SPECS["satellites"], partial_outages=tuple(partial))
    g = streams["gnss"]
    tight = _tight_platform(spec, streams)
    cfg = NavConfig(prior=ImuPrior.from_grade(grade), grade=grade,
                    gnss_lever_arm_b_m=tuple(g.attrs["lever_arm_b_m"]), platforms=("ekf", "ekf_tc"),
                    master=False, params=tight)
    t0 = time.perf_counter()
    run = navigate(streams["imu"], g, streams["baro"], cfg)
    run.info["wall_s"] = time.perf_counter() - t0
    _, err = run_errors(truth, run)
    return truth, streams, run, err


def rms(x) -> float:
    return float(np.sqrt(np.nanmean(np.square(x))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--imu", default="industrial-mems,book-mems")
    ap.add_argument("--keep", default="2,3")
    ap.add_argument("--plots", default=str(REPO / "runs" / "ekf_tc_figures"),
                    help="directory of the satellites-against-bank plots")
    a = ap.parse_args(argv)
    seeds = _seeds(a.seeds)
    imus = a.imu.split(",")
    print("satellites against bank, open sky: tracked (mean) and HDOP (median), level (|bank| < 5 deg) "
          "and steepest-bank decile")
    print(f"{'mission':14} {'seed':>4} {'decile':>7} {'trk lvl':>8} {'trk steep':>9} {'hdop lvl':>8} "
          f"{'hdop steep':>10} {'no fix':>6}")
    for mission in ("maneuvering", "smooth-cruise"):
        for s in seeds:
            truth, streams = sensed(mission, imus[0], s)
            tab = satellites_by_epoch(truth, streams["gnss"], streams["gnss_obs"])
            b = tab["abs_bank_deg"]
            q = float(b.quantile(0.9))
            lvl, steep = tab[b < 5.0], tab[b >= q]
            print(f"{mission:14} {s:4d} {q:6.1f}° {lvl['tracked'].mean():8.1f} {steep['tracked'].mean():9.1f} "
                  f"{lvl['hdop'].median():8.2f} {steep['hdop'].median():10.2f} "
                  f"{int((tab['fix_type'] == 0).sum()):6d}")
            p = plot_satellites(tab, Path(a.plots) / f"satellites-{mission}-s{s}.png",
                                title=f"{mission} | c172x | GNSS satellites | seed {s}")
            print(f"{'':14} wrote {p}")
    print()
    print("maneuvering, open sky")
    print(f"{'imu':16} {'seed':>4} {'ekf h rms':>10} {'tc h rms':>10} {'tc ANEES':>9} {'band':>13} "
          f"{'clock rms':>10} {'nav rtf':>8}")
    for imu in imus:
        for s in seeds:
            truth, streams, run, err = one("maneuvering", imu, s)
            nz = covariance_nees(truth, run, "ekf_tc")
            inf = run.info["filters"]["ekf_tc"]
            clk = streams["gnss_obs"].drop_duplicates("t_s")
            t = np.asarray(inf["clock_t_s"])
            ce = np.asarray(inf["clock_bias_m"]) - np.interp(t, clk["t_s"], clk["true_rx_clock_m"])
            print(f"{imu:16} {s:4d} {rms(err['ekf'].pos_h_m):10.2f} {rms(err['ekf_tc'].pos_h_m):10.2f} "
                  f"{nz['anees']:9.2f} {nz['lo']:6.2f}-{nz['hi']:<6.2f} {rms(ce[t > 60.0]):10.2f} "
                  f"{float(truth['t_s'].iloc[-1]) / run.info['wall_s']:8.0f}")
    start, dur = 500.0, 60.0
    for keep in [int(k) for k in a.keep.split(",")]:
        print(f"\nsmooth-cruise (first 620 s), {keep} satellites kept for {dur:.0f} s from {start:.0f} s: "
              "horizontal drift at 60 s [m]")
        print(f"{'imu':16} {'seed':>4} {'ekf':>9} {'ekf_tc':>9} {'ratio':>7}")
        for imu in imus:
            ratios = []
            for s in seeds:
                _, _, run, err = one("smooth-cruise", imu, s, 620.0, [(start, dur, keep)])
                d = {p: float(outage_drift(err[p], [(start, dur)], after_s=(dur,))["drift_h_m"].iloc[0])
                     for p in ("ekf", "ekf_tc")}
                ratios.append(d["ekf_tc"] / d["ekf"])
                print(f"{imu:16} {s:4d} {d['ekf']:9.2f} {d['ekf_tc']:9.2f} {ratios[-1]:7.3f}")
            print(f"{imu:16} {'max':>4} {'':9} {'':9} {max(ratios):7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
