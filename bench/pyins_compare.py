"""The project's loosely coupled ``ekf`` (and its ``master``) against pyins's feedback filter
on the same sensed data (issue 13, point 6).

For every (mission, IMU grade, seed) the project's ``testbed run`` pipeline flies (from the
truth cache), senses and navigates the mission (:func:`testbed.pipeline.run_mission`); then
pyins 1.0.1 (PyPI ``python-ins``, the ``bench`` extra) runs its feedback (extended) Kalman
filter, :func:`pyins.filters.run_feedback_filter`, on exactly that run's IMU increments and
GNSS position and velocity fixes, started from the project's own alignment state at
``run.row0``.  Printed per run and as a table: the whole-run RMS errors against truth of
roll, pitch, heading [deg], the velocity norm [m/s] and the horizontal position [m] of
``ekf``, ``master`` and ``pyins``; then in how many runs the ekf's level (roll and pitch) and
velocity RMS are at most pyins's.

    python bench/pyins_compare.py                          # maneuvering, book-mems, seed 1
    python bench/pyins_compare.py --missions maneuvering,smooth-cruise \\
        --imu book-mems,industrial-mems --seeds 1,2,3,4,5 --json runs/pyins_compare.json
    python bench/pyins_compare.py --imu perfect            # the conventions check

What pyins is given (conventions of pyins 1.0.1, read from its source):

* increments: the IMU stream's ``dth*_rad``/``dv*_mps`` from row0 on (body FRD, rad and m/s
  over (t_{k-1}, t_k]: pyins's body frame is FRD too, ``mat_nb`` = C_b^n), through
  ``strapdown.compute_increments_from_imu(imu, "increment")``, which adds coning and sculling
  from the previous row: row0 is its "before" sample (the row that ends at the start time).
* initial PVA at t_s[row0]: lat/lon in degrees, alt [m above the ellipsoid], VN/VE/VD [m/s],
  roll/pitch/heading [deg] of the ekf's own q_nb at row0 (every platform starts there):
  pyins's ``mat_from_rph`` is scipy's extrinsic "xyz", i.e. C_nb = Rz(heading) Ry(pitch)
  Rx(roll), the project's Euler 3-2-1.  Its initial sigmas are the alignment's (position and
  velocity the largest NED axis, level the larger of roll and pitch).
* sensor models (``inertial_sensor.EstimationModel``, SI): bias_sd the grade's total bias
  (repeatable + turn-on + in-run, :meth:`ImuPrior.from_grade`, as the ekf's initial P), noise
  the grade's ARW/VRW, bias_walk the in-run bias's driving noise as the ekf models it
  (Gauss-Markov: sqrt(2 sigma^2 / tau); random walk: B / sqrt(tau); plus any rate random
  walk); the ekf's floors for a perfect grade (a filter with no process noise at all is
  singular).  ``--sensor-model full`` adds pyins's scale-factor/misalignment states
  (``scale_misal_sd``: the grade's scale factor on the diagonal, its misalignment off it), as
  the ekf carries them; the default ("bias") is the issue's model: biases, noise and walk.
* measurements: ``measurements.Position`` (lat/lon deg, alt) and ``NedVelocity`` at each valid
  fix's validity time ``t_s`` (pyins predicts to the fix's time inside the IMU step, so it
  needs no IMU-time alignment); the position sigma per fix from the stream's
  ``sigma_n/e/d_m`` (a subclass sets R per fix: pyins's own takes one sd for all), the
  velocity sigma the navigator's (:func:`gnss_velocity_noise`, at least 0.01 m/s), the
  antenna lever arm the navigator's.  NaN rows (outages) and fix_type 0 are dropped.  pyins
  is a post-processor here: it uses each fix at its validity time with no latency, where the
  project's real-time filters get it t_avail_s - t_s later (0.11 s for "single").
* no baro, airspeed or magnetometer (pyins has no such measurement in this use); pyins's
  gravity is Somigliana normal gravity (the truth flies with J2: ~2e-5 m/s^2 apart).

Errors: pyins's trajectory interpolated to the truth rows from row0 on
(:func:`testbed.scoring.errors._interp_solution`, as scoring does), then the project's
:func:`nav_errors` / :func:`error_series` and the score's RMS (sqrt of the mean square of the
finite rows, the ``overall`` figures of score.json).  The same computation on the ekf's own
solution must give score.json's figures: each run checks it (``score_check``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

#: the compared figures: score.json's "overall" keys, deg, deg, deg, m/s, m
METRICS = ("roll_rms_deg", "pitch_rms_deg", "heading_rms_deg", "vel_rms_mps", "pos_h_rms_m")
#: error_series name of each metric
_SERIES = {"roll_rms_deg": "roll_deg", "pitch_rms_deg": "pitch_deg",
           "heading_rms_deg": "heading_deg", "vel_rms_mps": "vel_mps", "pos_h_rms_m": "pos_h_m"}
#: the project's platforms beside pyins, from score.json
PROJECT = ("ekf", "master")
SENSOR_MODELS = ("bias", "full")
#: pyins's covariance propagation step [s]: the longest its docstring advises ("typically should
#: not exceed 1 second"; its default is 0.1).  With 1 Hz fixes P is propagated once per fix
#: interval; its per-step pandas work makes 0.1 s ~7x slower in CPU (10-15 against 1.3-2.1 CPU s
#: for 30 s of maneuvering), and the figures moved by < 0.3 % (first 30 s, perfect grade)
TIME_STEP_S = 1.0
#: largest relative difference between score.json's ekf figures and this script's computation
#: of them (the same arithmetic: rounding only)
SCORE_CHECK_REL = 1e-9


# ---------------------------------------------------------------------------
# pyins's inputs
# ---------------------------------------------------------------------------

def _inrun_walk(s) -> float:
    """Driving noise of a sensor's in-run bias [unit/s/sqrt(s)], as the ekf's process noise
    models it (testbed.nav.platforms.ekf: Gauss-Markov 2 sigma^2 / tau, random walk B^2 / tau),
    plus the rate random walk."""
    if s.bias_model == "gauss-markov":
        q = 2.0 * s.gm_sigma ** 2 / s.bias_tau_s
    else:
        q = s.bias_instability ** 2 / s.bias_tau_s
    return math.sqrt(q + s.rate_random_walk ** 2)


def sensor_models(grade, kind: str = "bias"):
    """(gyro, accel) :class:`pyins.inertial_sensor.EstimationModel` of an IMU grade (SI):
    bias_sd the total bias (:meth:`ImuPrior.from_grade`), noise ARW [rad/sqrt(s)] / VRW
    [m/s/sqrt(s)], bias_walk the in-run bias's driving noise; ``kind`` "full" adds the
    scale-factor (diagonal) and misalignment (off-diagonal) states."""
    from pyins.inertial_sensor import EstimationModel

    from testbed.nav.alignment import ImuPrior
    from testbed.nav.platforms.ekf import BIAS_FLOOR_MPS2, BIAS_FLOOR_RADPS

    if kind not in SENSOR_MODELS:
        raise ValueError(f"sensor model {kind!r} (allowed: {', '.join(SENSOR_MODELS)})")
    prior = ImuPrior.from_grade(grade)
    # the ekf's floors (testbed.nav.platforms.ekf._noise_model): a perfect grade must not give
    # a filter without process noise
    out = []
    for s, bias, floor_b, floor_n, floor_w in (
            (grade.gyro, prior.gyro_bias_radps, BIAS_FLOOR_RADPS, 1e-6, 1e-8),
            (grade.accel, prior.accel_bias_mps2, BIAS_FLOOR_MPS2, 1e-5, 1e-6)):
        sm = None
        if kind == "full":
            sm = np.full((3, 3), max(s.misalignment, 1e-6))
            np.fill_diagonal(sm, max(s.scale_factor, 1e-6))
        out.append(EstimationModel(bias_sd=max(bias, floor_b), noise=max(s.random_walk, floor_n),
                                   bias_walk=max(_inrun_walk(s), floor_w), scale_misal_sd=sm))
    return tuple(out)


def _position_class():
    """pyins's Position measurement with a 1-sigma per fix and axis (its own takes one)."""
    from pyins.measurements import Position

    class PositionPerFix(Position):
        def __init__(self, data, sd_ned_m, imu_to_antenna_b=None):
            super().__init__(data, 1.0, imu_to_antenna_b)
            self.sd_ned_m = sd_ned_m          # DataFrame on the same index, N, E, D [m]

        def compute_matrices(self, time, pva, error_model):
            ret = super().compute_matrices(time, pva, error_model)
            if ret is None:
                return None
            z, H, _ = ret
            var = self.sd_ned_m.loc[time].to_numpy(float) ** 2
            return z, H, np.diag(var[:len(z)])
    return PositionPerFix


def gnss_measurements(gnss, t0_s: float, vel_sigma_mps, lever_arm_b_m=(0.0, 0.0, 0.0)) -> list:
    """[position, NED velocity] pyins measurements of the valid fixes at or after ``t0_s``,
    indexed by validity time t_s [s]; lat/lon converted to degrees."""
    import pandas as pd
    from pyins.measurements import NedVelocity

    cols = ["t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps",
            "sigma_n_m", "sigma_e_m", "sigma_d_m"]
    g = gnss[cols].to_numpy(float)
    ok = np.isfinite(g).all(axis=1) & (g[:, 0] >= t0_s)
    if "fix_type" in gnss:
        ok &= gnss["fix_type"].to_numpy() > 0
    g = g[ok]
    _, first = np.unique(g[:, 0], return_index=True)        # one fix per time (pyins's index)
    g = g[first]
    idx = pd.Index(g[:, 0], name="time")
    pos = pd.DataFrame({"lat": np.degrees(g[:, 1]), "lon": np.degrees(g[:, 2]), "alt": g[:, 3]},
                       index=idx)
    vel = pd.DataFrame(g[:, 4:7], index=idx, columns=["VN", "VE", "VD"])
    sd = pd.DataFrame(g[:, 7:10], index=idx, columns=["north", "east", "down"])
    arm = np.asarray(lever_arm_b_m, float)
    arm = arm if np.any(arm != 0.0) else None
    return [_position_class()(pos, sd, arm),
            NedVelocity(vel, np.asarray(vel_sigma_mps, float), arm)]


def initial_pva(run, platform: str = "ekf"):
    """(pyins Pva Series at t_s[row0], sigmas dict) from ``platform``'s solution at row0 (the
    alignment state every platform starts from) and the alignment's sigmas."""
    import pandas as pd
    from pyins.util import TRAJECTORY_COLS

    from testbed.rotations import euler_from_quat

    k = int(run.row0)
    sol = run.solutions[platform]
    q = np.asarray(sol.q_nb, float)[k]
    rpy = np.degrees(np.array(euler_from_quat(q), float))
    pva = pd.Series(np.r_[np.degrees(sol.lat_rad[k]), np.degrees(sol.lon_rad[k]), sol.alt_m[k],
                          np.asarray(sol.v_n_mps, float)[k], rpy],
                    index=TRAJECTORY_COLS, name=float(run.t_s[k]))
    al = run.alignment
    s_rpy = np.degrees(np.asarray(al.sigma_rpy_rad, float))
    sds = dict(position_sd=float(np.max(al.sigma_pos_ned_m)),
               velocity_sd=float(np.max(al.sigma_v_n_mps)),
               level_sd=float(max(s_rpy[0], s_rpy[1])), azimuth_sd=float(s_rpy[2]))
    return pva, sds


@contextlib.contextmanager
def object_strings():
    """A context in which pandas keeps column labels as Python strings (pandas 3 makes them
    Arrow strings, whose label look-ups are what pyins's per-step loop spends most of its time
    in: ~35 % less CPU, bit-identical trajectories measured).  Only pyins runs in it: the
    testbed's own stages and tables keep the default.  A deprecated option: where it is gone,
    nothing changes."""
    import warnings

    import pandas as pd

    def put(value):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pd.set_option("future.infer_string", value)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            old = pd.get_option("future.infer_string")
        put(False)
    except (KeyError, ValueError, pd.errors.OptionError):
        old = None
    try:
        yield
    finally:
        if old is not None:
            put(old)


def run_pyins(result, t_end_s: float | None = None, sensor_model: str = "bias",
              time_step_s: float = TIME_STEP_S):
    """pyins's feedback filter on a :class:`testbed.pipeline.RunResult`'s IMU and GNSS
    streams from row0 to ``t_end_s`` [s] (None: the end): its trajectory DataFrame (index
    time [s]; lat, lon [deg], alt [m], VN, VE, VD [m/s], roll, pitch, heading [deg])."""
    import pandas as pd
    from pyins.filters import run_feedback_filter
    from pyins.strapdown import compute_increments_from_imu
    from pyins.util import ACCEL_COLS, GYRO_COLS

    from testbed.io.schema import DTHETA_COLS, DV_COLS
    from testbed.nav.alignment import gnss_velocity_noise
    from testbed.sensors.grades import load_grade

    run, imu, gnss = result.run, result.streams["imu"], result.streams["gnss"]
    k0 = int(run.row0)
    t = imu["t_s"].to_numpy(float)
    if not np.array_equal(t, np.asarray(run.t_s, float)):
        raise RuntimeError("the navigator's rows are not the IMU stream's")
    k1 = len(t) if t_end_s is None else int(np.searchsorted(t, t_end_s, side="right"))
    inc = np.hstack((imu[DTHETA_COLS].to_numpy(float), imu[DV_COLS].to_numpy(float)))[k0:k1]
    frame = pd.DataFrame(inc, index=pd.Index(t[k0:k1], name="time"), columns=GYRO_COLS + ACCEL_COLS)
    increments = compute_increments_from_imu(frame, "increment")
    pva0, sds = initial_pva(run)
    gyro, accel = sensor_models(load_grade(result.imu), sensor_model)
    vel_sigma = np.maximum(gnss_velocity_noise(gnss), 0.01)      # as the navigator's
    meas = gnss_measurements(gnss[gnss["t_s"] <= t[k1 - 1]], t[k0], vel_sigma,
                             result.config.gnss_lever_arm_b_m)
    out = run_feedback_filter(pva0, sds["position_sd"], sds["velocity_sd"], sds["level_sd"],
                              sds["azimuth_sd"], increments, gyro_model=gyro, accel_model=accel,
                              measurements=meas, time_step=time_step_s)
    return out.trajectory


def trajectory_arrays(traj):
    """(t_s, lat_rad, lon_rad, alt_m, v_n (n, 3), q_nb (n, 4)) of a pyins trajectory: roll,
    pitch, heading [deg] as the project's Euler 3-2-1 (scalar-first q_nb)."""
    from testbed.rotations import quat_from_euler
    rph = np.radians(traj[["roll", "pitch", "heading"]].to_numpy(float))
    return (traj.index.to_numpy(float), np.radians(traj["lat"].to_numpy(float)),
            np.radians(traj["lon"].to_numpy(float)), traj["alt"].to_numpy(float),
            traj[["VN", "VE", "VD"]].to_numpy(float), quat_from_euler(rph[:, 0], rph[:, 1], rph[:, 2]))


# ---------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------

def solution_rms(truth, t_s, lat, lon, alt, v_n, q_nb, t0_s: float, t1_s: float | None = None) -> dict:
    """{METRICS: whole-stretch RMS} of a solution (rows at times ``t_s`` [s]; rad, m, m/s,
    scalar-first q_nb) against the truth rows in [t0_s, t1_s], the solution interpolated to
    them as scoring does; the RMS of each error series over its finite rows (score.json's)."""
    from testbed.scoring.errors import _interp_solution, error_series, nav_errors

    tt = truth["t_s"].to_numpy(float)
    rows = (tt >= t0_s) & (tt <= (tt[-1] if t1_s is None else t1_s))
    tr = truth[rows].reset_index(drop=True)
    sol = _interp_solution(np.asarray(t_s, float), lat, lon, alt, np.asarray(v_n, float),
                           np.asarray(q_nb, float), tr["t_s"].to_numpy(float))
    series = error_series(nav_errors(tr, *sol))
    out = {}
    for m in METRICS:
        x = series[_SERIES[m]]
        x = x[np.isfinite(x)]
        out[m] = float(np.sqrt(np.mean(x ** 2))) if x.size else math.nan
    return out


def platform_rms(result, platform: str, t1_s: float | None = None) -> dict:
    """:func:`solution_rms` of one of the project's platforms from row0 on."""
    run = result.run
    s = run.solutions[platform]
    return solution_rms(result.truth, run.t_s, s.lat_rad, s.lon_rad, s.alt_m, s.v_n_mps, s.q_nb,
                        float(run.t_s[int(run.row0)]), t1_s)


def pyins_rms(result, traj, t1_s: float | None = None) -> dict:
    """:func:`solution_rms` of a pyins trajectory (from row0 on)."""
    return solution_rms(result.truth, *trajectory_arrays(traj), float(traj.index[0]), t1_s)


# ---------------------------------------------------------------------------
# one run, many runs
# ---------------------------------------------------------------------------

def compare_run(mission: str, imu: str, seed: int, outages=(), sensor_model: str = "bias",
                time_step_s: float = TIME_STEP_S) -> dict:
    """One run's record: {"mission", "imu", "seed", "outages", "status" ("ok"/"failed"),
    "stage" (what failed: None, "testbed" or "pyins"), "error", "wall_s": {"testbed",
    "pyins"}, "rms": {platform: {METRICS}}, "score_check"}.  A run whose pyins filter fails
    (diverged to NaN, say) keeps the ekf's and master's figures."""
    from testbed.pipeline import run_mission

    rec = {"mission": mission, "imu": imu, "seed": int(seed), "outages": list(outages),
           "sensor_model": sensor_model, "status": "failed", "stage": "testbed", "error": None,
           "wall_s": {}, "rms": {}, "score_check": None}
    try:
        t0 = time.perf_counter()
        r = run_mission(mission, imu=imu, seed=int(seed), outages=list(outages))
        rec["wall_s"]["testbed"] = round(time.perf_counter() - t0, 2)
        for p in PROJECT:
            rec["rms"][p] = {m: r.score["overall"][p][m] for m in METRICS}
        # the script's own error computation against score.json's, on the ekf
        mine = platform_rms(r, "ekf")
        rel = max(abs(mine[m] - rec["rms"]["ekf"][m]) / max(abs(rec["rms"]["ekf"][m]), 1e-300)
                  for m in METRICS)
        rec["score_check"] = rel
        if not rel <= SCORE_CHECK_REL:
            raise RuntimeError(f"error computation differs from score.json's by {rel:.2g} (relative)")
        rec["stage"] = "pyins"
        t0 = time.perf_counter()
        with object_strings():
            traj = run_pyins(r, sensor_model=sensor_model, time_step_s=time_step_s)
        rec["wall_s"]["pyins"] = round(time.perf_counter() - t0, 2)
        rec["rms"]["pyins"] = pyins_rms(r, traj)
        rec["status"], rec["stage"] = "ok", None
    except Exception as e:           # recorded; the bench goes on
        rec["error"] = f"{type(e).__name__}: {e}"
        rec["traceback"] = traceback.format_exc(limit=6)
    return rec


def ekf_at_most_pyins(rec: dict) -> dict:
    """{"level", "velocity"}: whether the ekf's roll and pitch RMS, and its velocity RMS, are at
    most pyins's in a run (None when it failed)."""
    if rec["status"] != "ok":
        return {"level": None, "velocity": None}
    e, p = rec["rms"]["ekf"], rec["rms"]["pyins"]
    return {"level": bool(e["roll_rms_deg"] <= p["roll_rms_deg"] and e["pitch_rms_deg"] <= p["pitch_rms_deg"]),
            "velocity": bool(e["vel_rms_mps"] <= p["vel_rms_mps"])}


def pyins_failed(rec: dict) -> bool:
    """The project's platforms ran and scored, pyins's filter did not (records of an older
    bench without "stage" told by their figures)."""
    return rec["status"] != "ok" and "ekf" in rec["rms"] and "pyins" not in rec["rms"]


def summarize(records: list[dict]) -> dict:
    """Counts over the runs: ok (both ran), failed, of which pyins alone failed; the ekf's
    level and velocity at most pyins's over the runs where both ran (``ekf_*_le_pyins``) and
    with pyins's failures counted as the ekf's (``..._or_pyins_failed``)."""
    ok = [r for r in records if r["status"] == "ok"]
    w = [ekf_at_most_pyins(r) for r in ok]
    n_pf = sum(pyins_failed(r) for r in records)
    walls = [r["wall_s"].get("testbed", 0.0) + r["wall_s"].get("pyins", 0.0) for r in ok]
    level, vel = sum(x["level"] for x in w), sum(x["velocity"] for x in w)
    return {"runs": len(records), "ok": len(ok), "failed": len(records) - len(ok),
            "pyins_failed": n_pf,
            "ekf_level_le_pyins": level, "ekf_vel_le_pyins": vel,
            "ekf_level_and_vel_le_pyins": sum(x["level"] and x["velocity"] for x in w),
            "ekf_level_le_pyins_or_pyins_failed": level + n_pf,
            "ekf_vel_le_pyins_or_pyins_failed": vel + n_pf,
            "mean_wall_s_per_run": (round(float(np.mean(walls)), 1) if walls else None),
            "mean_pyins_wall_s": (round(float(np.mean([r["wall_s"]["pyins"] for r in ok])), 1)
                                  if ok else None)}


_HEAD = ("platform", "roll deg", "pitch deg", "heading deg", "vel m/s", "pos_h m")


def format_run(rec: dict) -> str:
    """One run: its header line and a row per platform (or the error)."""
    out = (f"{rec['mission']} {rec['imu']} seed {rec['seed']}"
           + (f" outages {','.join(rec['outages'])}" if rec["outages"] else ""))
    if rec["status"] != "ok":
        out += f": {'pyins ' if pyins_failed(rec) else ''}FAILED {rec['error']}"
        if pyins_failed(rec):
            out += "\n" + "\n".join("  " + f"{p:>11}" + " ".join(f"{rec['rms'][p][m]:>12.4g}"
                                                                for m in METRICS) for p in PROJECT)
        return out
    w = rec["wall_s"]
    lines = [out + f" (testbed {w['testbed']:.1f} s, pyins {w['pyins']:.1f} s)"]
    lines.append("  " + " ".join(f"{h:>11}" for h in _HEAD))
    for p in PROJECT + ("pyins",):
        lines.append("  " + f"{p:>11}" + " ".join(f"{rec['rms'][p][m]:>12.4g}" for m in METRICS))
    return "\n".join(lines)


def format_table(records: list[dict]) -> str:
    """All runs, a row each: the ekf / master / pyins figures side by side."""
    short = {"roll_rms_deg": "roll", "pitch_rms_deg": "pitch", "heading_rms_deg": "hdg",
             "vel_rms_mps": "vel", "pos_h_rms_m": "pos_h"}
    head = f"{'mission':<14} {'imu':<16} {'seed':>4}  " + "  ".join(
        f"{short[m] + ' e/m/p':>22}" for m in METRICS) + "  level vel"
    lines = ["whole-run RMS, e = ekf, m = master, p = pyins (deg, deg, deg, m/s, m); "
             "level/vel: ekf <= pyins", head]
    for r in records:
        row = f"{r['mission']:<14} {r['imu']:<16} {r['seed']:>4}  "
        if r["status"] != "ok":
            what = "pyins FAILED" if pyins_failed(r) else "FAILED"
            lines.append(row + f"{what} {r['error'][:80]}")
            continue
        row += "  ".join(f"{'/'.join(_fmt(r['rms'][p][m]) for p in ('ekf', 'master', 'pyins')):>22}"
                         for m in METRICS)
        w = ekf_at_most_pyins(r)
        lines.append(row + f"  {'yes' if w['level'] else 'no':>5} {'yes' if w['velocity'] else 'no':>3}")
    return "\n".join(lines)


def _fmt(x: float) -> str:
    return f"{x:.3g}" if math.isfinite(x) else "nan"


def format_summary(s: dict) -> str:
    n, m = s["ok"], s["ok"] + s["pyins_failed"]
    return (f"runs {s['runs']}: ok {s['ok']}, failed {s['failed']} (pyins alone: {s['pyins_failed']})\n"
            f"ekf level (roll and pitch RMS) at most pyins's: {s['ekf_level_le_pyins']} of {n} "
            f"({s['ekf_level_le_pyins_or_pyins_failed']} of {m} counting pyins's failures)\n"
            f"ekf velocity RMS at most pyins's: {s['ekf_vel_le_pyins']} of {n} "
            f"({s['ekf_vel_le_pyins_or_pyins_failed']} of {m})\n"
            f"both: {s['ekf_level_and_vel_le_pyins']} of {n}\n"
            f"wall time per run: {s['mean_wall_s_per_run']} s (pyins {s['mean_pyins_wall_s']} s)")


def _csv(s: str) -> list[str]:
    return [x.strip() for x in s.split(",") if x.strip()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", default="maneuvering", help="comma-separated missions (maneuvering)")
    ap.add_argument("--imu", default="book-mems", help="comma-separated IMU grades (book-mems)")
    ap.add_argument("--seeds", default="1", help="comma-separated sensor seeds (1)")
    ap.add_argument("--outage", action="append", default=[], metavar="START:DUR",
                    help="an extra GNSS outage [s] (repeatable), for every run")
    ap.add_argument("--sensor-model", choices=SENSOR_MODELS, default="bias",
                    help="pyins's IMU error states: bias (biases; default) or full (+ scale "
                         "factors and misalignments)")
    ap.add_argument("--time-step", type=float, default=TIME_STEP_S,
                    help=f"pyins's covariance step [s] ({TIME_STEP_S})")
    ap.add_argument("--workers", type=int, default=2, help="process pool size (2)")
    ap.add_argument("--json", metavar="OUT", default=None, help="write the records and summary")
    a = ap.parse_args(argv)
    try:
        import pyins  # noqa: F401
    except ImportError as e:
        print(f"pyins_compare: pyins not installed (pip install -e '.[bench]'): {e}", file=sys.stderr)
        return 2
    from testbed.errors import InputError
    from testbed.sensors.gnss import parse_outages
    try:
        seeds = [int(s) for s in _csv(a.seeds)]
        parse_outages(list(a.outage), source="--outage")
    except (ValueError, InputError) as e:
        print(f"pyins_compare: {e}", file=sys.stderr)
        return 2
    if a.workers < 1 or not a.time_step > 0:
        print("pyins_compare: --workers must be >= 1 and --time-step > 0", file=sys.stderr)
        return 2
    jobs = [(m, g, s, tuple(a.outage), a.sensor_model, a.time_step)
            for m in _csv(a.missions) for g in _csv(a.imu) for s in seeds]
    t0 = time.perf_counter()
    records = {}
    if a.workers == 1:
        for j in jobs:
            records[j] = compare_run(*j)
            print(format_run(records[j]), flush=True)
    else:
        from testbed.procs import worker_init
        with ProcessPoolExecutor(max_workers=a.workers, initializer=worker_init,
                                 initargs=(os.getpid(),)) as pool:
            futs = {pool.submit(compare_run, *j): j for j in jobs}
            for f in as_completed(futs):
                j = futs[f]
                try:
                    records[j] = f.result()
                except Exception as e:      # the worker itself died
                    records[j] = {"mission": j[0], "imu": j[1], "seed": j[2], "outages": list(j[3]),
                                  "sensor_model": j[4], "status": "failed", "stage": "worker",
                                  "error": f"{type(e).__name__}: {e}", "wall_s": {}, "rms": {},
                                  "score_check": None}
                print(format_run(records[j]), flush=True)
    ordered = [records[j] for j in jobs]
    summary = summarize(ordered)
    summary["elapsed_s"] = round(time.perf_counter() - t0, 1)
    summary["workers"] = a.workers
    print()
    print(format_table(ordered))
    print()
    print(format_summary(summary))
    print(f"elapsed {summary['elapsed_s']} s on {a.workers} workers")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({"summary": summary, "runs": ordered}, indent=1,
                                           default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
