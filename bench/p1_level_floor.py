"""P1's smooth-flight level floor against the raw part's horizontal accelerometer bias
(issue 13, point 4), measured: not a test, a report.

    python bench/p1_level_floor.py [--seeds 100-109] [--mission M ...] [--imu G ...]
                                   [--json OUT] [--param KEY=JSON ...]

Tune on seeds 100-199 only; 1-5 are the reporting seeds.  Per run (standalone GNSS
``single``, the mission's outages), the navigator runs with only the platforms P1 depends on
(``ekf``, which publishes the shared compensation P1 integrates on, and ``self_damped``; no
platform reads P1, so its solution is a full run's; no master).  Printed per run, in mrad:

* ``Braw/g``: the drawn horizontal accelerometer bias (the sensor model's realized total bias,
  repeatable + turn-on + in-run, ``streams["imu_bias"]``), RMS of |(b_x, b_y)| over the smooth
  rows, over g;
* ``Beff/g``: the same with the accelerometer's scale-factor/misalignment matrix times the true
  specific force added (``errors.json`` ``error_matrix``): what a level loop actually sees in
  level flight (S_xz g reads as a bias);
* ``Bres/g``: what the shared compensation (the ekf's published estimate) leaves of Beff;
* ``ekf_lvl``, ``P1_lvl``: sqrt(mean(droll^2 + dpitch^2)) against truth over the truth modes
  cruise, climb, descent; ``in3σ``: share of those rows inside P1's predicted 3-sigma (roll,
  pitch); ``P1σ``: RMS of P1's predicted level sigma there.

``--param KEY=JSON`` passes keyword arguments to ``self_damped`` (``learn_accel_bias=true``).
"""

import argparse
import collections
import json
import math
import time

import numpy as np
from testbed import pipeline as PL
from testbed.flight.missions import load_mission
from testbed.resources import mission_file
from testbed.nav.alignment import ImuPrior
from testbed.nav.navigator import NavConfig, navigate
from testbed.scoring.reference import run_errors
from testbed.scoring.errors import component_errors
from testbed.sensors.grades import load_grade
from testbed.sensors.sense import SensorSuite, gnss_spec, sense
from testbed.io.schema import DV_COLS

SMOOTH = ("cruise", "climb", "descent")


def parse_seeds(s):
    out = []
    for part in s.split(","):
        if "-" in part:
            a, b = part.split("-"); out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def one(mname, gname, seed, params, plats):
    mission = load_mission(mission_file(mname))
    truth, meta, _ = PL.fly_truth(mission, None, 0)
    grade = load_grade(gname)
    spec = gnss_spec("single")
    suite = SensorSuite(imu=grade, gnss=spec, imu_unit_seed=seed, **PL._gnss_context(spec, mission))
    streams, errs = sense(truth, suite, seed=seed, outages=list(mission.gnss_outages))
    cfg = NavConfig(prior=ImuPrior.from_grade(grade), grade=grade,
                    gnss_lever_arm_b_m=PL._gnss_lever_arm(spec, streams["gnss"]),
                    platforms=plats, master=False, params={"self_damped": params} if params else {},
                    air_data=True)
    t0 = time.perf_counter()
    run = navigate(streams["imu"], streams["gnss"], streams["baro"], cfg,
                   airspeed=streams.get("airspeed"), mag=streams.get("mag"))
    wall = time.perf_counter() - t0
    T, E = run_errors(truth, run)
    rows = slice(int(run.row0), None)
    mode = T["mode"].to_numpy()
    sm = np.isin(mode, SMOOTH)
    # the drawn bias (sensor truth) on the nav rows
    bias = streams["imu_bias"]
    bt = bias["t_s"].to_numpy(float)
    ba = bias[["accel_bias_x_mps2", "accel_bias_y_mps2", "accel_bias_z_mps2"]].to_numpy(float)
    tn = T["t_s"].to_numpy(float)
    k = np.clip(np.searchsorted(bt, tn), 0, len(bt) - 1)
    B = ba[k]
    # effective: bias + error matrix @ true specific force (misalignment x g in level flight)
    S = np.asarray(errs["imu"]["accel"]["error_matrix"], float)
    tt = truth["t_s"].to_numpy(float)
    f = truth[DV_COLS].to_numpy(float) / np.maximum(np.diff(tt, prepend=tt[0] - (tt[1] - tt[0])), 1e-9)[:, None]
    kt = np.clip(np.searchsorted(tt, tn), 1, len(tt) - 1)
    Beff = B + f[kt] @ S.T
    g = 9.81
    out = {"mission": mname, "grade": gname, "seed": seed, "wall_s": wall,
           "smooth_s": float(sm.sum() * np.median(np.diff(tn)))}
    bh = math.sqrt(np.mean(np.sum(B[sm, :2] ** 2, axis=1)))
    beh = math.sqrt(np.mean(np.sum(Beff[sm, :2] ** 2, axis=1)))
    out["B_raw_over_g_rad"] = bh / g
    out["B_eff_over_g_rad"] = beh / g
    # residual after the shared compensation (history: t, b_g, b_a)
    hist = run.compensation.history
    if hist:
        ht = np.array([h[0] for h in hist]); hb = np.array([h[2] for h in hist])
        j = np.searchsorted(ht, tn, side="right") - 1
        est = np.where(j[:, None] >= 0, hb[np.maximum(j, 0)], 0.0)
    else:
        est = np.zeros_like(B)
    res = Beff - est
    out["B_res_over_g_rad"] = math.sqrt(np.mean(np.sum(res[sm, :2] ** 2, axis=1))) / g
    for p in plats:
        if p not in E:
            continue
        ce = component_errors(E[p])
        sig = np.asarray(run.sigmas[p], float)[rows]
        rp = ce[:, :2]
        ok = sm & np.isfinite(rp).all(axis=1)
        out[f"{p}.level_rms_rad"] = math.sqrt(np.mean(np.sum(rp[ok] ** 2, axis=1)))
        out[f"{p}.roll_rms_rad"] = math.sqrt(np.mean(rp[ok, 0] ** 2))
        out[f"{p}.pitch_rms_rad"] = math.sqrt(np.mean(rp[ok, 1] ** 2))
        s = sig[:, :2]
        okk = ok & np.isfinite(s).all(axis=1)
        if okk.any():
            inside = np.abs(rp[okk]) <= 3 * s[okk]
            out[f"{p}.inside3_roll"] = float(inside[:, 0].mean())
            out[f"{p}.inside3_pitch"] = float(inside[:, 1].mean())
            out[f"{p}.sigma_level_rms_rad"] = math.sqrt(np.mean(np.sum(s[okk] ** 2, axis=1)))
    return out

def print_table(rs):
    """The per-run table and, per mission and grade, how often P1 is below B_raw/g."""
    print(f"{'mission':14s} {'grade':16s} seed  Braw/g   Beff/g   Bres/g   ekf_lvl  P1_lvl   "
          f"P1<Braw  in3σ(r,p)    P1σ")
    agg = collections.defaultdict(list)
    for r in rs:
        p1 = r["self_damped.level_rms_rad"]
        below = p1 < r["B_raw_over_g_rad"]
        agg[(r["mission"], r["grade"])].append((below, p1 / r["B_raw_over_g_rad"], min(r["self_damped.inside3_roll"], r["self_damped.inside3_pitch"])))
        print(f"{r['mission']:14s} {r['grade']:16s} {r['seed']:4d}  {r['B_raw_over_g_rad']*1e3:6.2f}  {r['B_eff_over_g_rad']*1e3:6.2f}  {r['B_res_over_g_rad']*1e3:6.2f}  "
              f"{r['ekf.level_rms_rad']*1e3:6.2f}  {p1*1e3:6.2f}   {'yes' if below else 'no ':3s}   {r['self_damped.inside3_roll']:.3f},{r['self_damped.inside3_pitch']:.3f}  {r['self_damped.sigma_level_rms_rad']*1e3:6.1f}")
    print("\n(mrad; level = sqrt(mean(droll^2 + dpitch^2)) over cruise/climb/descent truth rows)")
    for k, v in agg.items():
        n = len(v); nb = sum(x[0] for x in v)
        ratios = sorted(x[1] for x in v)
        print(f"{k[0]:14s} {k[1]:16s} P1 < B_raw/g in {nb}/{n} runs; P1/(B_raw/g) median {ratios[n//2]:.2f}; min share inside 3σ {min(x[2] for x in v):.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="100-109")
    ap.add_argument("--mission", nargs="+", default=["smooth-cruise", "full-flight", "maneuvering"])
    ap.add_argument("--imu", nargs="+", default=["book-mems", "industrial-mems"])
    ap.add_argument("--json", default=None, help="write the per-run figures here")
    ap.add_argument("--param", nargs="*", default=[], help="self_damped keyword KEY=JSON")
    ap.add_argument("--table", default=None, help="print the table of a --json file, run nothing")
    a = ap.parse_args()
    if a.table:
        with open(a.table) as f:
            return print_table(json.load(f))
    params = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in a.param)}
    res = []
    for m in a.mission:
        for gname in a.imu:
            for s in parse_seeds(a.seeds):
                res.append(one(m, gname, s, params, ("ekf", "self_damped")))
                if a.json:
                    with open(a.json, "w") as f:
                        json.dump(res, f, indent=1)
    print_table(res)


if __name__ == "__main__":
    main()
