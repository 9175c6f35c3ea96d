"""Speed benchmarks (not tests): print figures and ratios.

    python bench/bench.py [--json] [--mission missions/maneuvering.toml] [--only campaign|mavlink|allan|navigator]

Figures (this issue):
  flight_rtf               simulated s per wall s flying the mission at 200 Hz, truth recording
                           included (no cache)
  jsbsim_bare_rtf          the same airframe at the same JSBSim rate, trimmed and stepped with no
                           recording and no autopilot, in the same run
  flight_overhead          jsbsim_bare_rtf / flight_rtf      (goal <= 1.5)
  strapdown_samples_per_s  compiled strapdown on that flight's increments, one core (goal >= 1e6)
  pyins_strapdown_ratio    our strapdown's samples/s over pyins's (PyPI `python-ins`, optional
                           group `bench`) on the same truth increments, in the same run, best of
                           several repeats each after warm-up (numba compile excluded for both).
                           Both sides run Somigliana gravity (ours gravity="normal", whose rate
                           is printed as strapdown_normal_samples_per_s) so that they compute
                           the same thing; pyins is timed through its public pandas API
                           (pyins_strapdown_samples_per_s), see bench_pyins
  pyins_kernel_samples_per_s   pyins's bare numba kernel on pre-corrected increments (context)
  pyins_vs_testbed_pos_m   max 3-D position difference over the flight, pyins vs ours with the same
                           gravity model (also its horizontal and vertical parts, and pyins vs
                           truth); the ratio is null (pyins_error says why) when pyins cannot be
                           imported or run, or its trajectory is not ours
  navigator_rtf            the whole navigator (alignment, every platform incl. the EKF, the
                           master) over the flight at 200 Hz, book-mems IMU, 1 Hz GNSS, seed 1:
                           simulated s per wall s on one core, best of 3 after a warm-up run
                           (numba compile excluded; goal >= 2000, floor 500); the sensing is
                           outside the timing; navigator_platform_s gives each stage's share
  navigator_rtf_tc         the same with the satellite-level receiver (--gnss satellites): every
                           platform of navigator_rtf plus the tightly coupled ekf_tc on the
                           pseudoranges and Doppler, the master (issue 15: floor 500);
                           navigator_tc_platform_s gives each platform's share
  navigator_cpu_rtf(_tc)   the same per CPU second of this process (best of the repeats): on a
                           machine shared with other work the wall-clock figure measures the
                           load as much as the navigator
  campaign_runs_per_s      runs per wall second of a campaign on the mission (book-mems, single GNSS,
                           no outage, --campaign-draws draws), truth cached, local engine on all
                           of this machine's cores, pool start-up included (goal >= 2)
  campaign_run_s           one such run's wall time in this process (fly from cache, sense,
                           navigate, score), best of 3 after a warm-up; with its stages
  dask_runs_per_s_{1,2}w   the same campaign on a dask LocalCluster of 1 and 2 single-threaded
                           worker processes, timed once the workers are up and warm (a warm-up
                           campaign first), through --scheduler
  dask_scaling_2w          dask_runs_per_s_2w / dask_runs_per_s_1w (goal >= 1.6)
  mavlink_loss_250hz       share of MAVLink packets a plain pymavlink receiver misses at IMU
                           250 Hz real time (goal < 0.001), and mavlink_pacing_p99_ms, the 99th
                           percentile send lateness (goal < 2 ms): bench/mavlink_bench.py
  allan_adev_2h_200hz_3axes_s  overlapping Allan deviation of a 2 h, 200 Hz, 3-axis record (the
                           size `testbed allan` computes), best of 3: bench/allan_bench.py
Later issues add their figures here.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def bench_flight(mission_path: str, imu_rate_hz: float = 200.0):
    from testbed.flight.fly import fly, substeps_for
    from testbed.flight.jsbsim_fdm import JSBSimFDM
    from testbed.flight.missions import load_mission

    m = load_mission(mission_path)
    flight = fly(m, imu_rate_hz=imu_rate_hz)
    flight_rtf = flight.meta["duration_s"] / flight.wall_s

    af, st = m.aircraft, m.start
    sim_rate = imu_rate_hz * substeps_for(imu_rate_hz)
    fdm = JSBSimFDM(af.name, af.jsbsim_xml_dir, sim_rate)
    fdm.initialize(lat_rad=st.lat_rad, lon_rad=st.lon_rad, alt_m=st.alt_m, ground_alt_m=st.ground_alt_m,
                   heading_rad=st.heading_rad, tas_mps=st.airspeed_mps, on_ground=st.on_ground,
                   gear_agl_m=af.gear_agl_m, throttle=af.cruise_throttle)
    n = int(120 * sim_rate)
    run = fdm.fdm.run
    t0 = time.perf_counter()
    for _ in range(n):
        run()
    bare_rtf = (n / sim_rate) / (time.perf_counter() - t0)
    return flight, flight_rtf, bare_rtf


def bench_strapdown(truth, repeats: int = 5) -> float:
    from testbed.io.schema import DTHETA_COLS, DV_COLS, QUAT_COLS, VEL_COLS
    from testbed.nav.strapdown import integrate

    t = truth["t_s"].to_numpy()
    dth, dv = truth[DTHETA_COLS].to_numpy(), truth[DV_COLS].to_numpy()
    args = (truth["lat_rad"].iloc[0], truth["lon_rad"].iloc[0], truth["alt_m"].iloc[0],
            truth[VEL_COLS].to_numpy()[0], truth[QUAT_COLS].to_numpy()[0])
    integrate(t[:10], dth[:10], dv[:10], *args)       # compile / load from cache
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        integrate(t, dth, dv, *args)
        best = min(best, time.perf_counter() - t0)
    return len(t) / best


# Gross mapping errors (frames, axes, degrees vs radians) show as km.  Subtler ones stay under
# the gate: feeding the increments one row late moves the horizontal difference from 0.075 m
# to ~0.55 m on maneuvering.toml (checked by hand when this was written).
PYINS_AGREE_HORIZ_M = 5.0


def bench_pyins(truth, repeats: int = 5) -> dict:
    """Our strapdown vs pyins (PyPI `python-ins`) on the same truth increments, same run.

    Mapping onto pyins's conventions (pyins.strapdown, v1.0.1):

    * IMU frame with ``gyro_*``/``accel_*`` columns, index = time [s], read as an
      increment-type sensor: ``compute_increments_from_imu(imu, "increment")`` turns row k
      (interval (t_{k-1}, t_k], body FRD, rad and m/s: our convention too) into a rotation
      vector and velocity increment with coning/sculling from rows k-1 and k, as our kernel
      does inside its loop.  pyins uses row 0 as the "before" sample; our row 0 increments
      are unused (no coning/sculling on the first step), so row 0 is fed as zeros.
    * Initial PVA: lat/lon in DEGREES, alt above the ellipsoid [m], VN/VE/VD [m/s],
      roll/pitch/heading in degrees from pyins's own ``transform.mat_to_rph`` of our q_nb
      (so its Euler convention is its own), time of the series = t_s[0].
    * Output: ``Integrator(pva).integrate(increments)`` returns one row per sample, the
      initial one included, as ours does.

    Gravity: pyins has Somigliana normal gravity with a linear free-air term; our default
    ("j2", JSBSim's model, the one truth flies with) has a north component, so over an
    11-minute flight the two drift ~10 m apart (almost all of it gravity).  Against ours with
    gravity="normal" (Somigliana, full height series) horizontal agreement is centimetres;
    the vertical part left (~3 m) is mostly pyins's free-air term (linear in height only:
    ~1.3e-5 m/s^2 at 1500 m, ~3 m over the flight), through the open vertical channel.
    So the ratio is taken against that configuration: the same computation.

    Timing: best of ``repeats`` per navigator, interleaved, after one full warm-up run each
    (pyins's kernels are numba-compiled on first use, uncached; ours load from the cache).
    pyins's fastest public API is pandas-facing: a DataFrame in, a DataFrame out, with its
    increments preprocessing, the DCM -> roll/pitch/heading conversion of every row (scipy)
    and a pd.concat onto the stored trajectory.  That is part of using it, so it is timed,
    building its input frame from our arrays included.  Its bare kernel
    (``pyins._numba_integrate.integrate``, private, on increments already corrected) is timed
    too, as pyins_kernel_samples_per_s, for context only.
    """
    out = {"strapdown_normal_samples_per_s": None, "pyins_strapdown_samples_per_s": None,
           "pyins_kernel_samples_per_s": None, "pyins_strapdown_ratio": None,
           "pyins_vs_testbed_pos_m": None, "pyins_vs_testbed_horiz_m": None,
           "pyins_vs_testbed_vert_m": None, "pyins_vs_truth_pos_m": None, "pyins_version": None,
           "pyins_error": None}
    try:
        import numpy as np
        import pandas as pd
        import pyins
        from pyins import strapdown as ps, transform as pt
        from pyins.util import ACCEL_COLS, GYRO_COLS, LLA_COLS, RPH_COLS, THETA_COLS, TRAJECTORY_COLS
        from pyins.util import DV_COLS as P_DV_COLS, VEL_COLS as P_VEL_COLS
        from scipy.spatial.transform import Rotation
    except Exception as e:       # not installed (pip install -e .[bench]) or broken
        out["pyins_error"] = f"python-ins unavailable: {type(e).__name__}: {e}"
        return out
    try:
        from testbed.earth import C_en, geodetic_to_ecef
        from testbed.io.schema import DTHETA_COLS, DV_COLS, QUAT_COLS, VEL_COLS
        from testbed.nav.strapdown import integrate

        t = truth["t_s"].to_numpy()
        dth, dv = truth[DTHETA_COLS].to_numpy(), truth[DV_COLS].to_numpy()
        lat, lon, alt = (truth[c].to_numpy() for c in ("lat_rad", "lon_rad", "alt_m"))
        v0, q0 = truth[VEL_COLS].to_numpy()[0], truth[QUAT_COLS].to_numpy()[0]
        n = len(t)
        rph0 = pt.mat_to_rph(Rotation.from_quat(q0[[1, 2, 3, 0]]).as_matrix())   # scipy: scalar last
        pva0 = pd.Series(np.r_[np.rad2deg(lat[0]), np.rad2deg(lon[0]), alt[0], v0, rph0],
                         index=TRAJECTORY_COLS, name=t[0])
        inc_arr = np.hstack((dth, dv))
        inc_arr[0] = 0.0                                    # our row 0 is unused: no "before" sample

        def ours():
            return integrate(t, dth, dv, lat[0], lon[0], alt[0], v0, q0, gravity="normal")

        def pyins_public():
            imu = pd.DataFrame(inc_arr, index=pd.Index(t, name="time"), columns=GYRO_COLS + ACCEL_COLS)
            increments = ps.compute_increments_from_imu(imu, "increment")
            return ps.Integrator(pva0).integrate(increments)

        # warm-up (compiles pyins's kernels) and the agreement check on the same runs
        nav, traj = ours(), pyins_public()
        if len(traj) != n:
            raise RuntimeError(f"pyins returned {len(traj)} rows for {n} samples")
        r_o = geodetic_to_ecef(nav.lat_rad, nav.lon_rad, nav.alt_m)
        r_p = geodetic_to_ecef(np.deg2rad(traj["lat"].to_numpy()), np.deg2rad(traj["lon"].to_numpy()),
                               traj["alt"].to_numpy())
        r_t = geodetic_to_ecef(lat, lon, alt)
        d_n = np.einsum("kij,kj->ki", C_en(nav.lat_rad, nav.lon_rad), r_p - r_o)
        horiz = float(np.max(np.hypot(d_n[:, 0], d_n[:, 1])))
        out["pyins_vs_testbed_pos_m"] = round(float(np.max(np.linalg.norm(r_p - r_o, axis=1))), 3)
        out["pyins_vs_testbed_horiz_m"] = round(horiz, 3)
        out["pyins_vs_testbed_vert_m"] = round(float(np.max(np.abs(d_n[:, 2]))), 3)
        out["pyins_vs_truth_pos_m"] = round(float(np.max(np.linalg.norm(r_p - r_t, axis=1))), 3)

        # bare kernel on pre-corrected increments (private API: failure here is not fatal)
        kernel = None
        try:
            from pyins._numba_integrate import integrate as pyins_kernel
            imu = pd.DataFrame(inc_arr, index=pd.Index(t, name="time"), columns=GYRO_COLS + ACCEL_COLS)
            increments = ps.compute_increments_from_imu(imu, "increment")
            k_dt = np.ascontiguousarray(increments["dt"].to_numpy())
            k_th = np.ascontiguousarray(increments[THETA_COLS].to_numpy())
            k_dv = np.ascontiguousarray(increments[P_DV_COLS].to_numpy())
            c_nb0 = pt.mat_from_rph(pva0[RPH_COLS].to_numpy(float))

            def kernel():
                lla, v_n, c_nb = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3, 3))
                lla[0], v_n[0], c_nb[0] = pva0[LLA_COLS].to_numpy(float), pva0[P_VEL_COLS].to_numpy(float), c_nb0
                pyins_kernel(k_dt, lla, v_n, c_nb, k_th, k_dv, 0, True)
                return lla

            if np.max(np.abs(kernel() - traj[LLA_COLS].to_numpy())) > 1e-9:
                raise RuntimeError("bare kernel differs from the public API")
        except Exception as e:
            kernel = None
            out["pyins_error"] = f"kernel figure skipped: {type(e).__name__}: {e}"

        best = {"ours": math.inf, "pyins": math.inf, "kernel": math.inf}
        runs = {"ours": ours, "pyins": pyins_public, "kernel": kernel}
        for _ in range(repeats):
            for name, f in runs.items():
                if f is None:
                    continue
                t0 = time.perf_counter()
                f()
                best[name] = min(best[name], time.perf_counter() - t0)
        out["strapdown_normal_samples_per_s"] = round(n / best["ours"])
        out["pyins_strapdown_samples_per_s"] = round(n / best["pyins"])
        if kernel is not None:
            out["pyins_kernel_samples_per_s"] = round(n / best["kernel"])
        if horiz > PYINS_AGREE_HORIZ_M:
            out["pyins_error"] = (f"pyins and our strapdown disagree by {horiz:.1f} m horizontally "
                                  f"(> {PYINS_AGREE_HORIZ_M} m): not the same computation, no ratio")
        else:
            out["pyins_strapdown_ratio"] = round(best["pyins"] / best["ours"], 2)
        out["pyins_version"] = _dist_version("python-ins") or getattr(pyins, "__version__", None)
    except Exception as e:
        out["pyins_strapdown_ratio"] = None
        out["pyins_error"] = f"python-ins failed to run: {type(e).__name__}: {e}"
    return out


def bench_navigator(truth, repeats: int = 3, mission=None, gnss: str = "single") -> dict:
    """Whole-navigator real-time factor on sensed streams of ``truth`` (see module doc).
    ``gnss`` "satellites" (needs ``mission``, for the antenna and the GPS time): the
    satellite-level receiver with ``ekf_tc`` among the platforms, figures ``navigator_rtf_tc``,
    ``navigator_tc_wall_s``, ``navigator_tc_platform_s``."""
    from dataclasses import replace

    from testbed.nav.alignment import ImuPrior
    from testbed.nav.navigator import NavConfig, navigate
    from testbed.pipeline import _gnss_context, _gnss_lever_arm, _tight_platform
    from testbed.sensors.grades import load_grade
    from testbed.sensors.sense import SensorSuite, gnss_spec, sense

    grade = load_grade("book-mems")
    spec = gnss_spec(gnss)
    ctx = _gnss_context(spec, mission) if mission is not None else {}
    streams, _ = sense(truth, SensorSuite(imu=grade, gnss=spec, **ctx), seed=1)
    tight = _tight_platform(spec, streams)
    cfg = NavConfig(prior=ImuPrior.from_grade(grade), grade=grade,
                    gnss_lever_arm_b_m=_gnss_lever_arm(spec, streams["gnss"]))
    if tight:
        cfg = replace(cfg, platforms=cfg.platforms + tuple(tight), params=tight)
    sim_s = float(truth["t_s"].iloc[-1] - truth["t_s"].iloc[0])

    def once(c):
        t0, c0 = time.perf_counter(), time.process_time()
        navigate(streams["imu"], streams["gnss"], streams["baro"], c)
        return time.perf_counter() - t0, time.process_time() - c0
    once(cfg)
    runs = [once(cfg) for _ in range(repeats)]
    best, best_cpu = min(w for w, _ in runs), min(c for _, c in runs)
    parts = {}
    for name in cfg.platforms:
        parts[name] = round(min(once(replace(cfg, platforms=(name,), master=False))[0]
                                for _ in range(2)), 3)
    key, tc = ("navigator_tc", "_tc") if tight else ("navigator", "")
    return {f"navigator_rtf{tc}": round(sim_s / best, 1), f"navigator_cpu_rtf{tc}": round(sim_s / best_cpu, 1),
            f"{key}_wall_s": round(best, 3), f"{key}_platform_s": parts}


def _navigator_goals(r: dict) -> None:
    for k in ("navigator_rtf", "navigator_rtf_tc"):
        if k in r:
            print(f"goals: {k} >= 2000 ({'met' if r[k] >= 2000 else 'NOT met'}; "
                  f"floor 500 {'met' if r[k] >= 500 else 'NOT met'})")


CAMPAIGN = """
[campaign]
name = "bench"
draws = {draws}
base_seed = {seed}
[matrix]
missions = ["{mission}"]
imu = ["book-mems"]
gnss = ["single"]
"""


def _campaign(tmp: Path, mission: str, draws: int, seed: int):
    from testbed.campaign.spec import load_campaign
    p = tmp / f"bench-{seed}.toml"
    p.write_text(CAMPAIGN.format(draws=draws, seed=seed, mission=Path(mission).resolve()))
    return load_campaign(p)


def bench_campaign(mission: str, draws: int) -> dict:
    """Campaign throughput, local pool and dask (see the module doc)."""
    import tempfile

    from testbed.campaign.engines import run_campaign
    from testbed.pipeline import load_truth, run_mission

    load_truth(mission)                      # the flight in the truth cache, outside the timing
    run_mission(mission, imu="book-mems", seed=1)
    walls = []
    for seed in (2, 3, 4):
        t0 = time.perf_counter()
        r = run_mission(mission, imu="book-mems", seed=seed)
        walls.append((time.perf_counter() - t0, r.wall_s))
    best, stages = min(walls, key=lambda w: w[0])
    out = {"campaign_run_s": round(best, 3),
           "campaign_run_stage_s": {k: round(v, 3) for k, v in stages.items()}}
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        tmp = Path(tmp)
        c = _campaign(tmp, mission, draws, 11)
        r = run_campaign(c, tmp / "local")
        assert r["ok"] == draws, r
        out["campaign_runs"] = draws
        out["campaign_runs_per_s"] = round(draws / r["wall_s"], 3)
        from distributed import Client, LocalCluster
        for n in (1, 2):
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster, Client(cluster):
                addr = cluster.scheduler_address
                run_campaign(_campaign(tmp, mission, n, 100 + n), tmp / f"warm{n}", engine="dask",
                             scheduler=addr)
                r = run_campaign(c, tmp / f"dask{n}", engine="dask", scheduler=addr)
                assert r["ok"] == draws, r
                out[f"dask_runs_per_s_{n}w"] = round(draws / r["wall_s"], 3)
        out["dask_scaling_2w"] = round(out["dask_runs_per_s_2w"] / out["dask_runs_per_s_1w"], 3)
    return out


def _dist_version(name: str):
    try:
        from importlib.metadata import version
        return version(name)
    except Exception:
        return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true")
    p.add_argument("--mission", default=str(REPO / "missions" / "maneuvering.toml"))
    p.add_argument("--campaign-draws", type=int, default=24, help="runs of the campaign figures")
    p.add_argument("--only", choices=["campaign", "mavlink", "allan", "navigator"], help="only these figures")
    a = p.parse_args()
    if a.only == "allan":
        from allan_bench import bench_allan
        _print(bench_allan(), a.json)
        return 0
    if a.only == "mavlink":
        from mavlink_bench import bench_mavlink
        r = bench_mavlink()
        _print(r, a.json)
        if not a.json:
            _mavlink_goals(r)
        return 0
    if a.only == "navigator":            # the truth from the cache: the navigator figures alone
        from testbed.pipeline import load_truth
        m, truth, _, _ = load_truth(a.mission)
        r = {"mission": Path(a.mission).name, **bench_navigator(truth),
             **bench_navigator(truth, mission=m, gnss="satellites"), "cpu_count": os.cpu_count()}
        _print(r, a.json)
        if not a.json:
            _navigator_goals(r)
        return 0
    if a.only == "campaign":
        r = {"mission": Path(a.mission).name, **bench_campaign(a.mission, a.campaign_draws),
             "cpu_count": os.cpu_count()}
        _print(r, a.json)
        if not a.json:
            _campaign_goals(r)
        return 0
    flight, flight_rtf, bare_rtf = bench_flight(a.mission)
    sps = bench_strapdown(flight.truth)
    py = bench_pyins(flight.truth)
    nav = bench_navigator(flight.truth)
    from testbed.flight.missions import load_mission
    nav_tc = bench_navigator(flight.truth, mission=load_mission(a.mission), gnss="satellites")
    r = {
        "mission": Path(a.mission).name,
        "aircraft": flight.meta["aircraft"],
        "sim_rate_hz": flight.meta["sim_rate_hz"],
        "flight_rtf": round(flight_rtf, 2),
        "jsbsim_bare_rtf": round(bare_rtf, 2),
        "flight_overhead": round(bare_rtf / flight_rtf, 3),
        "strapdown_samples_per_s": round(sps),
        **py,
        **nav,
        **nav_tc,
        **bench_campaign(a.mission, a.campaign_draws),
        **_bench_mavlink(),
        **_bench_allan(),
        "cpu_count": os.cpu_count(),
    }
    _print(r, a.json)
    if not a.json:
        _campaign_goals(r)
        _mavlink_goals(r)
        print(f"goals: flight_overhead <= 1.5 ({'met' if r['flight_overhead'] <= 1.5 else 'NOT met'}), "
              f"strapdown >= 1e6 samples/s ({'met' if sps >= 1e6 else 'NOT met'})")
        _navigator_goals(r)
    return 0


def _print(r: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(r))
        return
    w = max(len(k) for k in r)
    for k, v in r.items():
        print(f"{k:<{w}}  {v}")


def _bench_mavlink() -> dict:
    from mavlink_bench import bench_mavlink
    return bench_mavlink()


def _bench_allan() -> dict:
    from allan_bench import bench_allan
    return bench_allan()


def _mavlink_goals(r: dict) -> None:
    print(f"goals: mavlink_loss_250hz < 0.001 ({'met' if r['mavlink_loss_250hz'] < 1e-3 else 'NOT met'}), "
          f"mavlink_pacing_p99_ms < 2 ({'met' if r['mavlink_pacing_p99_ms'] < 2 else 'NOT met'})")


def _campaign_goals(r: dict) -> None:
    print(f"goals: campaign_runs_per_s >= 2 ({'met' if r['campaign_runs_per_s'] >= 2 else 'NOT met'}), "
          f"dask_scaling_2w >= 1.6 ({'met' if r['dask_scaling_2w'] >= 1.6 else 'NOT met'})")


if __name__ == "__main__":
    raise SystemExit(main())
