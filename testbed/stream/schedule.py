"""The packet plan: every packet of a stream, in time order, built before the first is sent.

Vehicles (one MAVLink system each, component 1, ``MAV_TYPE_FIXED_WING`` (a replay of a
multirotor's log: ``MAV_TYPE_QUADROTOR``),
``MAV_AUTOPILOT_PX4`` with a PX4 custom mode: see :mod:`testbed.stream.status`).  Every
vehicle sends the vehicle state at 1 Hz -- HEARTBEAT, SYS_STATUS, BATTERY_STATUS,
EXTENDED_SYS_STATE, SYSTEM_TIME -- and GPS_RAW_INT per receiver epoch (the aircraft's one
receiver); each position-bearing vehicle sends the track messages (ATTITUDE,
ATTITUDE_QUATERNION, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, VFR_HUD), ALTITUDE and ODOMETRY
at the nav rate once it has a solution, and WIND_COV at 1 Hz:

=========  =============================  =================================================
system id  vehicle                        messages besides the common ones above
=========  =============================  =================================================
1          the master filter's solution   ESTIMATOR_STATUS, EKF_STATUS_REPORT and
                                          NAMED_VALUE_FLOAT (mode, live errors) at the nav
                                          rate; HIGHRES_IMU at the IMU rate; SCALED_PRESSURE
                                          per baro sample; STATUSTEXT until aligned (every
                                          5 s), on mode switches and outages; with HIL:
                                          HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION
2          truth                          (the true wind in WIND_COV)
11..15     a single platform, on request  ESTIMATOR_STATUS, EKF_STATUS_REPORT at the nav
           (schuler 11, self_damped 12,   rate
           gnss_damped 13, ekf 14,
           scalar 15)
=========  =============================  =================================================

Rates are integer divisions of the run's IMU rate (``--imu-rate``, ``--nav-rate``), so every
packet carries one recorded sample and no value is interpolated: an IMU packet holds the mean
specific force and rate over its output interval (the sum of the increments over the interval
divided by its length), a navigation packet the solution at one IMU row, the baro, airspeed,
magnetometer and GNSS values their latest sample (sample-and-hold; the GNSS fix from the time
the receiver delivered it).  Times: ``time_boot_ms``/``time_usec`` are the simulated time of
the sample (seconds since mission start); a packet is sent at the simulated time of its data.

The plan is a pure function of the run directory and the options: the same inputs give the
same packets in the same order, so a ``.tlog`` written at ``--speed 0`` is the same file as
one written in real time with nothing inbound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from testbed.errors import InputError
from testbed.io.navfile import DEFAULT_NAV_RATE_HZ
from testbed.nav.platforms import PLATFORM_NAMES
from testbed.stream import hil as H
from testbed.stream import messages as M
from testbed.io.rundir import rate_divisor as divisor  # noqa: F401 (re-exported)
from testbed.stream import status as S
from testbed.stream.mavlink_env import mavlink as L
from testbed.stream.sender import tlog_epoch_us
from testbed.stream.rundata import RunData

MASTER_SYSID = 1
TRUTH_SYSID = 2
#: System id of each single platform's vehicle: 11, 12, ... in PLATFORM_NAMES order (fixed, so
#: an id always means one platform: schuler 11, self_damped 12, gnss_damped 13, ekf 14,
#: scalar 15); another platform streams as 16 + its place among the run's.
PLATFORM_SYSIDS = {p: 11 + i for i, p in enumerate(PLATFORM_NAMES)}
HEARTBEAT_RATE_HZ = 1.0

MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_PX4 = L.MAV_TYPE_FIXED_WING, L.MAV_AUTOPILOT_PX4
MAV_MODE_FLAG_HIL_ENABLED = L.MAV_MODE_FLAG_HIL_ENABLED
SEV_WARNING, SEV_NOTICE, SEV_INFO = L.MAV_SEVERITY_WARNING, L.MAV_SEVERITY_NOTICE, L.MAV_SEVERITY_INFO
#: The master's "not aligned" STATUSTEXT repeats at this interval until it is [s].
NOT_ALIGNED_REPEAT_S = 5.0

#: NAMED_VALUE_FLOAT names of the master vehicle (<= 10 characters, units in the names):
#: the detected class (index in testbed.nav.master.CLASSES, -1 before the navigator starts) and
#: the live errors against truth: horizontal position [m], altitude (nav - truth) [m], velocity
#: norm [m/s], roll, pitch, heading [deg] (a ground station shows them to a person).
ERROR_NAMES = ("mode", "epos_h_m", "epos_v_m", "evel_mps", "eroll_deg", "epitch_deg", "ehdg_deg")
_EPS_S = 1e-9


@dataclass(frozen=True)
class StreamConfig:
    """What to stream.  ``imu_rate_hz`` None: the run's IMU rate; ``duration_s`` None: the
    whole run; ``platforms``: single platforms to add as vehicles ("all" for every one)."""
    imu_rate_hz: float | None = None
    nav_rate_hz: float = DEFAULT_NAV_RATE_HZ
    duration_s: float | None = None
    hil: bool = False
    hil_eph: str = "dop"
    platforms: tuple = ()


@dataclass
class Vehicle:
    sysid: int
    name: str          # "master", "truth" or the platform's name
    solution: str      # nav.parquet prefix, or "truth"


@dataclass
class Plan:
    """Packets in send order: packet i is ``tables[table[i]].rows[row[i]]`` at ``t_s[i]``."""
    tables: list
    t_s: np.ndarray
    table: np.ndarray
    row: np.ndarray
    vehicles: list
    config: StreamConfig
    t_start_s: float
    t_end_s: float
    run_imu_rate_hz: float
    imu_rate_hz: float
    home: tuple                       # (lat_rad, lon_rad, alt_m) of the local origin
    info: dict = field(default_factory=dict)   # mission, aircraft, imu, gnss, seed

    def __len__(self) -> int:
        return len(self.t_s)

    def counts(self) -> dict:
        """Packets per message name."""
        out: dict = {}
        for tb in self.tables:
            out[tb.name] = out.get(tb.name, 0) + len(tb)
        return out

    def tables_of(self, sysid: int, msgid: int) -> list[int]:
        return [i for i, tb in enumerate(self.tables) if tb.sysid == sysid and tb.msgid == msgid]

    def latest_row(self, table: int, t_s: float) -> int | None:
        """Row of the last packet of ``tables[table]`` due at or before ``t_s`` (None: none
        is due yet)."""
        r = int(np.searchsorted(self.tables[table].t_s, t_s + _EPS_S, side="right")) - 1
        return r if r >= 0 else None

    def interval_s(self, table: int) -> float:
        """Nominal interval of a table's packets [s] (median spacing; 0 with fewer than two)."""
        t = np.unique(self.tables[table].t_s)
        return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def _hold(ts, tq) -> np.ndarray:
    """Index of the latest sample at or before each query time (-1: none yet)."""
    return np.searchsorted(np.asarray(ts, float), np.asarray(tq, float) + _EPS_S, side="right") - 1


def _new(idx: np.ndarray) -> np.ndarray:
    """True where a sample-and-hold index moved on since the previous query (a new sample)."""
    prev = np.concatenate([[-1], idx[:-1]])
    return (idx != prev) & (idx >= 0)


def _mean_rate(t, inc, k, d) -> np.ndarray:
    """(len(k), 3) mean rate over the interval (t[k-d], t[k]] from increments ``inc`` (n, 3):
    the sum of the increments over it divided by its length [unit of inc / s]; 0 at row 0."""
    c = np.vstack([np.zeros((1, 3)), np.cumsum(inc, axis=0)])     # c[j] = sum of inc[:j]
    j0 = np.maximum(k - d, 0)
    dt = t[k] - t[j0]
    s = c[k + 1] - c[j0 + 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(dt[:, None] > 0, s / dt[:, None], 0.0)


def _mag_at(mag_t, mag_uT, tq):
    """(held field (n, 3) [uT], mag bits where a new sample arrived) at the query times."""
    i = _hold(mag_t, tq)
    return mag_uT[np.maximum(i, 0)], np.where(_new(i), H.MAG_BITS, 0)


def _solution(run: RunData, p: str, rows) -> dict:
    from testbed.nav.platforms.base import SIGMA_COLS
    nav = run.nav
    col = lambda c: nav[f"{p}.{c}"].to_numpy(float)[rows]       # noqa: E731
    return {"lat": col("lat_rad"), "lon": col("lon_rad"), "alt": col("alt_m"),
            "v": np.column_stack([col("vn_mps"), col("ve_mps"), col("vd_mps")]),
            "q": np.column_stack([col("qw"), col("qx"), col("qy"), col("qz")]),
            "rpy": np.column_stack([col("roll_rad"), col("pitch_rad"), col("yaw_rad")]),
            "sigma": (np.column_stack([nav[f"{p}.sigma_{c}"].to_numpy(float)[rows] for c in ("n_m", "e_m", "d_m")])
                      if f"{p}.sigma_n_m" in nav.columns else None),
            "sigma9": (np.column_stack([nav[f"{p}.sigma_{c}"].to_numpy(float)[rows] for c in SIGMA_COLS])
                       if all(f"{p}.sigma_{c}" in nav.columns for c in SIGMA_COLS) else None)}


def _track(sysid, t, s, w, airspeed, home) -> list:
    """The five messages that draw a vehicle: attitude (Euler and quaternion), global and
    local position, HUD."""
    from testbed.scoring import position_error_ned
    h = [np.full(len(t), x) for x in home]      # whole arrays: numba warns on broadcast views
    ned = position_error_ned(s["lat"], s["lon"], s["alt"], *h)
    return [M.attitude(sysid, t, s["rpy"], w), M.attitude_quaternion(sysid, t, s["q"], w),
            M.global_position_int(sysid, t, s["lat"], s["lon"], s["alt"], home[2], s["v"], s["rpy"][:, 2]),
            M.local_position_ned(sysid, t, ned, s["v"]),
            M.vfr_hud(sysid, t, airspeed, s["v"], s["rpy"][:, 2], s["alt"])]


def _platform_list(run: RunData, requested) -> list[str]:
    singles = [p for p in run.platforms if p != "master"]
    out = []
    for p in requested:
        names = singles if p == "all" else [p]
        for q in names:
            if q not in singles:
                raise InputError(f"--platform: {q!r} is not a solution of {run.run_dir} "
                                 f"(allowed: {', '.join(singles + ['all'])})")
            if q not in out:
                out.append(q)
    return out


def build_plan(run: RunData, cfg: StreamConfig) -> Plan:
    """Every packet of the stream of ``run`` under ``cfg`` (see the module docstring)."""
    from testbed.nav.master import CLASSES
    from testbed.scoring import error_series, nav_errors, position_error_ned, truth_at
    from testbed.sensors._common import truth_columns_at as truth_cols

    if cfg.hil_eph not in H.HIL_EPH_MODES:
        raise InputError(f"--hil-eph: {cfg.hil_eph!r} unknown (allowed: {', '.join(H.HIL_EPH_MODES)})")
    R = run.imu_rate_hz
    imu_rate = float(cfg.imu_rate_hz) if cfg.imu_rate_hz is not None else R
    d_imu = divisor(R, imu_rate, "--imu-rate")
    d_nav = divisor(R, float(cfg.nav_rate_hz), "--nav-rate")
    stride = run.nav_stride
    if d_nav % stride:
        # nav.parquet holds every stride-th IMU row: a packet must fall on one of them
        raise InputError(f"--nav-rate: {float(cfg.nav_rate_hz):g} Hz is not a rate of {run.run_dir / 'nav.parquet'}, "
                         f"written at {R / stride:g} Hz (allowed: {R / stride:g} Hz divided by a whole "
                         f"number; or rerun with testbed run --nav-rate {float(cfg.nav_rate_hz):g} or full)")
    t = run.imu["t_s"].to_numpy(float)
    t0 = float(t[0])
    if cfg.duration_s is not None and not (math.isfinite(cfg.duration_s) and cfg.duration_s > 0):
        raise InputError(f"--duration: {cfg.duration_s:g} s is out of range (allowed: > 0 s)")
    t_end = float(t[-1]) if cfg.duration_s is None else min(t0 + float(cfg.duration_s), float(t[-1]))
    n = int(np.searchsorted(t, t_end + _EPS_S, side="right"))
    singles = _platform_list(run, cfg.platforms)

    truth = run.truth
    T0 = truth.iloc[0]
    home = (float(T0["lat_rad"]), float(T0["lon_rad"]), float(T0["alt_m"] - T0["agl_m"]))
    vehicles = [Vehicle(MASTER_SYSID, "master", "master"), Vehicle(TRUTH_SYSID, run.truth_name, "truth")]
    vehicles += [Vehicle(PLATFORM_SYSIDS.get(p, 16 + i), p, p) for i, p in enumerate(singles)]

    dth = run.imu[["dthx_rad", "dthy_rad", "dthz_rad"]].to_numpy(float)
    dv = run.imu[["dvx_mps", "dvy_mps", "dvz_mps"]].to_numpy(float)
    baro_t = run.baro["t_s"].to_numpy(float)
    p_baro = run.baro["pressure_pa"].to_numpy(float)
    h_baro = run.baro["baro_alt_m"].to_numpy(float)
    as_t = run.airspeed["t_s"].to_numpy(float)
    tas = run.airspeed["tas_mps"].to_numpy(float)
    g = run.gnss
    g_avail = (g["t_avail_s"] if "t_avail_s" in g.columns else g["t_s"]).to_numpy(float)
    g_fix = g["fix_type"].to_numpy().astype(np.int64)

    def gnss_ok_at(tq):
        i = _hold(g_avail, tq)
        return (i >= 0) & (g_fix[np.maximum(i, 0)] > 0)

    def eas_at(tq):
        """Equivalent airspeed [m/s] from the airspeed sensor's and the baro's latest samples."""
        return M.eas_mps(tas[np.maximum(_hold(as_t, tq), 0)], p_baro[np.maximum(_hold(baro_t, tq), 0)])

    tables: list = []
    k_nav = np.arange(0, n, d_nav)
    t_nav = t[k_nav]
    r_nav = k_nav // stride                    # their rows in nav.parquet
    t_file = run.nav["t_s"].to_numpy(float)
    n_file = int(np.searchsorted(t_file, t_end + _EPS_S, side="right"))
    w_nav = _mean_rate(t, dth, k_nav, d_nav)
    eas_nav = eas_at(t_nav)
    t_hb = t0 + np.arange(int(math.floor((t_end - t0) * HEARTBEAT_RATE_HZ + 1e-9)) + 1) / HEARTBEAT_RATE_HZ
    base_mode = S.BASE_MODE | (MAV_MODE_FLAG_HIL_ENABLED if cfg.hil else 0)
    gnss_ok_nav, gnss_ok_hb = gnss_ok_at(t_nav), gnss_ok_at(t_hb)
    r_hb = np.clip(_hold(t_file, t_hb), 0, len(t_file) - 1)     # the nav.parquet row of each heartbeat
    gyro_sat, accel_sat = _saturated(run, t, t_hb)
    mode = run.nav["master.mode"].astype(str).to_numpy() if "master.mode" in run.nav.columns else None
    detected = mode if mode is not None else np.where(
        np.isfinite(run.nav["master.lat_rad"].to_numpy(float)), "smooth", "none")
    epoch_us = tlog_epoch_us(run.meta)
    fixes = S.fixes_of(run)
    stale_s = 2.0 * fixes.interval_s
    kb = np.flatnonzero((baro_t >= t0 - _EPS_S) & (baro_t <= t_end + _EPS_S))
    kg = np.flatnonzero((g_avail >= t0 - _EPS_S) & (g_avail <= t_end + _EPS_S))
    gc = {c: g[c].to_numpy(float)[kg] for c in ("t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps",
                                                 "vd_mps", "hdop", "vdop", "num_sats", "sigma_n_m",
                                                 "sigma_e_m", "sigma_d_m")}
    gv = np.column_stack([gc["vn_mps"], gc["ve_mps"], gc["vd_mps"]])
    h_sig = np.hypot(gc["sigma_n_m"], gc["sigma_e_m"])
    vel_sig = _vel_sigma(run.errors)
    h_baro_nav = h_baro[np.maximum(_hold(baro_t, t_nav), 0)]
    tas_nav = tas[np.maximum(_hold(as_t, t_nav), 0)]

    def common(sysid, valid_hb, names, landed) -> list:
        """The 1 Hz state of a vehicle and the receiver's fixes (the aircraft's one receiver)."""
        return [M.heartbeat(sysid, t_hb, S.system_state(valid_hb), base_mode, run.mav_type,
                            MAV_AUTOPILOT_PX4, S.custom_modes(names)),
                S.sys_status_table(sysid, t_hb, run.mag is not None, gnss_ok_hb, valid_hb, gyro_sat, accel_sat),
                *S.battery_tables(sysid, t_hb), M.extended_sys_state(sysid, t_hb, landed),
                M.system_time(sysid, t_hb, epoch_us),
                M.gps_raw_int(sysid, g_avail[kg], gc["t_s"], g_fix[kg], gc["lat_rad"], gc["lon_rad"], gc["alt_m"],
                              gv, gc["hdop"], gc["vdop"], gc["num_sats"], h_sig, gc["sigma_d_m"],
                              np.where(g_fix[kg] > 0, vel_sig, np.nan))]

    def located(sysid, tt, s, w, monotonic, terrain, clearance, sigma, est_type) -> list:
        """ALTITUDE and ODOMETRY of a solution at nav times ``tt``."""
        h = [np.full(len(tt), x) for x in home]
        ned = position_error_ned(s["lat"], s["lon"], s["alt"], *h)
        return [M.altitude(sysid, tt, monotonic, s["alt"], -ned[:, 2], s["alt"] - home[2], terrain, clearance),
                S.odometry_table(sysid, tt, ned, s["q"], s["v"], w, sigma, est_type)]

    # --- navigation vehicles: master and the requested single platforms -----------------
    for v in [v for v in vehicles if v.solution != "truth"]:
        s = _solution(run, v.solution, r_nav)
        ok = np.isfinite(s["lat"]) & np.isfinite(s["q"]).all(axis=1)
        row_ok = np.isfinite(run.nav[f"{v.solution}.lat_rad"].to_numpy(float))
        valid_hb = row_ok[r_hb]
        if v.sysid == MASTER_SYSID:
            names = S.master_mode_names(detected[r_hb], gnss_ok_hb)
        else:
            names = S.platform_mode_names(valid_hb, v.solution, gnss_ok_hb)
        tables += common(v.sysid, valid_hb, names, S.detected_landed_state(detected[r_hb]))
        so = {k: (x[ok] if x is not None else None) for k, x in s.items()}
        tables += _track(v.sysid, t_nav[ok], so, w_nav[ok], eas_nav[ok], home)
        n_ok = int(ok.sum())
        tables += located(v.sysid, t_nav[ok], so, w_nav[ok], h_baro_nav[ok], np.full(n_ok, S.UNKNOWN_TERRAIN_M),
                          np.full(n_ok, -1.0), so["sigma9"], L.MAV_ESTIMATOR_TYPE_GPS_INS)
        if s["sigma"] is not None:
            sg = s["sigma"]
            est_ok = ok & np.isfinite(sg).all(axis=1)
            ratios = S.ratios_at(S.innovation_ratios(run, v.solution, fixes), t_nav, stale_s)
            tables += S.estimator_tables(v.sysid, t_nav, est_ok, sg, gnss_ok_nav, ratios)
        w_ok, wind, var_h, acc_h = S.nav_wind(run, v.solution, r_nav, t_nav, s["v"], s["q"], s["alt"], tas_nav,
                                              run.imu_rate_hz / d_nav)
        i1 = S.every_second(t_nav, t_hb)
        i1 = i1[w_ok[i1]]
        tables.append(S.wind_table(v.sysid, t_nav[i1], wind[i1], var_h[i1], s["alt"][i1], acc_h[i1]))
        if v.sysid != MASTER_SYSID:
            continue
        # live errors against truth, and the detected class
        T = truth_at(truth, t_nav[ok], with_mode=False)
        E = nav_errors(T, so["lat"], so["lon"], so["alt"], so["v"], so["q"])
        es = error_series(E)
        code = (np.array([CLASSES.index(m) if m in CLASSES else -1 for m in mode[r_nav[ok]]], float)
                if mode is not None else np.full(n_ok, -1.0))
        vals = dict(zip(ERROR_NAMES, (code, es["pos_h_m"], -E.pos_ned_m[:, 2], es["vel_mps"],
                                      es["roll_deg"], es["pitch_deg"], es["heading_deg"])))
        tables.append(M.named_value_float(v.sysid, t_nav[ok], vals))
        tables += _master_status(run, t_file, n_file, t_end, g_avail, g_fix, mode, row_ok)

    # --- truth ---------------------------------------------------------------------------
    tables += common(TRUTH_SYSID, np.ones(len(t_hb), bool), np.full(len(t_hb), S.MODE_NAMES["truth"], dtype=object),
                     S.truth_landed_state(truth_at(truth, t_hb)["mode"].to_numpy()))
    T = truth_at(truth, t_nav, with_mode=False)
    # a replay's reference may start after the IMU (or end before it): nothing to draw there
    kt = np.flatnonzero(np.isfinite(T[["lat_rad", "qw"]].to_numpy(float)).all(axis=1))
    t_tr = t_nav[kt]
    T = T.iloc[kt]
    extra = truth_cols(truth, t_tr, ["wx_radps", "wy_radps", "wz_radps", "tas_mps", "static_pressure_pa",
                                      "fx_mps2", "fy_mps2", "fz_mps2", "agl_m", "wind_n_mps", "wind_e_mps",
                                      "wind_d_mps"])
    st = {"lat": T["lat_rad"].to_numpy(), "lon": T["lon_rad"].to_numpy(), "alt": T["alt_m"].to_numpy(),
          "v": T[["vn_mps", "ve_mps", "vd_mps"]].to_numpy(), "q": T[["qw", "qx", "qy", "qz"]].to_numpy(),
          "rpy": T[["roll_rad", "pitch_rad", "yaw_rad"]].to_numpy()}
    eas_truth = M.eas_mps(extra[:, 3], extra[:, 4])
    tables += _track(TRUTH_SYSID, t_tr, st, extra[:, 0:3], eas_truth, home)
    tables += located(TRUTH_SYSID, t_tr, st, extra[:, 0:3], st["alt"], extra[:, 8], extra[:, 8], None,
                      L.MAV_ESTIMATOR_TYPE_UNKNOWN)
    i1 = S.every_second(t_tr, t_hb)
    if len(kt) < len(t_nav):
        i1 = np.unique(i1)
    z = np.zeros(len(i1))
    tables.append(S.wind_table(TRUTH_SYSID, t_tr[i1], extra[i1, 9:12], z, st["alt"][i1], z))

    # --- sensors of vehicle 1 ------------------------------------------------------------
    k_imu = np.arange(d_imu, n, d_imu)
    t_imu = t[k_imu]
    acc, gyro = _mean_rate(t, dv, k_imu, d_imu), _mean_rate(t, dth, k_imu, d_imu)
    ib, ia = np.maximum(_hold(baro_t, t_imu), 0), np.maximum(_hold(as_t, t_imu), 0)
    pb = p_baro[ib]
    diff = M.dynamic_pressure_pa(tas[ia], pb)
    temp = M.isa_temperature_k(pb)
    fresh = (np.where(_new(_hold(baro_t, t_imu)), H.BARO_BITS, 0)
             | np.where(_new(_hold(as_t, t_imu)), H.DIFF_PRESSURE_BIT, 0) | H.ACCEL_GYRO_BITS)
    if run.mag is not None:
        mag_imu, mag_bits = _mag_at(run.mag["t_s"].to_numpy(float),
                                    run.mag[["mx_uT", "my_uT", "mz_uT"]].to_numpy(float), t_imu)
    else:       # HIGHRES_IMU: no magnetometer, no mag bits
        mag_imu, mag_bits = np.zeros((len(t_imu), 3)), np.zeros(len(t_imu), np.int64)
    tables.append(M.imu_sensor("HIGHRES_IMU", MASTER_SYSID, t_imu, acc, gyro, mag_imu, pb, diff,
                               h_baro[ib], temp, fresh | mag_bits))
    ia_b = np.maximum(_hold(as_t, baro_t[kb]), 0)
    tables.append(M.scaled_pressure(MASTER_SYSID, baro_t[kb], p_baro[kb],
                                    M.dynamic_pressure_pa(tas[ia_b], p_baro[kb]), M.isa_temperature_k(p_baro[kb])))

    if cfg.hil:
        if run.mag is None:    # a flight stack needs a field: an ideal one from the truth attitude
            mag_imu, mag_bits = _mag_at(*H.ideal_mag(truth), t_imu)
        tables.append(M.imu_sensor("HIL_SENSOR", MASTER_SYSID, t_imu, acc, gyro, mag_imu, pb, diff,
                                   h_baro[ib], temp, fresh | mag_bits))
        tables.append(H.hil_gps(MASTER_SYSID, g_avail[kg], gc["t_s"], g_fix[kg], gc["lat_rad"], gc["lon_rad"],
                                gc["alt_m"], gv, gc["hdop"], gc["vdop"], gc["num_sats"], h_sig, gc["sigma_d_m"],
                                eph=cfg.hil_eph))
        tables.append(H.hil_state_quaternion(MASTER_SYSID, t_tr, st["q"], extra[:, 0:3], st["lat"], st["lon"],
                                             st["alt"], st["v"], eas_truth, extra[:, 3], extra[:, 5:8]))

    info = {"mission": run.nav_meta.get("mission", run.meta.get("mission", "")),
            "aircraft": run.nav_meta.get("aircraft", run.meta.get("aircraft", "")),
            "imu": run.nav_meta.get("imu", ""), "gnss": run.nav_meta.get("gnss", ""),
            "seed": run.nav_meta.get("seed", "")}
    return _merge(tables, vehicles, cfg, t0, t_end, R, imu_rate, home, info)


def _vel_sigma(errors: dict) -> float:
    """Horizontal velocity 1-sigma of the receiver [m/s] from errors.json (NaN: unknown)."""
    try:
        s = errors["gnss"]["spec"]["vel_sigma_mps"]
        return float(math.hypot(float(s[0]), float(s[1])))
    except (KeyError, TypeError, IndexError, ValueError):
        return float("nan")


def _master_status(run, t, n, t_end, g_avail, g_fix, mode, row_ok) -> list:
    """STATUSTEXT of vehicle 1: a banner, the navigator's start and each mode switch of the
    master (at the nav.parquet row where it happens: ``t`` its times, ``n`` its rows up to
    the end), each GNSS outage's start and end."""
    t0 = float(t[0])
    meta = run.nav_meta
    times, sev, texts = [t0], [SEV_INFO], [f"testbed {meta.get('mission', '')} IMU {meta.get('imu', '')} "
                                            f"seed {meta.get('seed', '')}"]
    if mode is not None:
        m = mode[:n]
        for r in np.flatnonzero(m[1:] != m[:-1]) + 1:
            prev, new = m[r - 1], m[r]
            times.append(float(t[r]))
            sev.append(SEV_INFO)
            texts.append(f"INS aligned, master mode {new}" if prev == "none" else f"master mode {prev} -> {new}")
    elif row_ok[:n].any():
        r = int(np.argmax(row_ok[:n]))
        times.append(float(t[r]))
        sev.append(SEV_INFO)
        texts.append("INS aligned")
    # until the navigator's first solution: "not aligned", repeated (a ground station that
    # connects late still hears why vehicle 1 draws no track yet)
    first = int(np.argmax(row_ok[:n])) if row_ok[:n].any() else n
    t_first = float(t[first]) if first < n else t_end + NOT_ALIGNED_REPEAT_S
    for tt in np.arange(t0, min(t_first, t_end + _EPS_S), NOT_ALIGNED_REPEAT_S):
        times.append(float(tt))
        sev.append(SEV_NOTICE)
        texts.append("INS not aligned: aligning")
    ok = g_fix > 0
    inside = (g_avail >= t0 - _EPS_S) & (g_avail <= t_end + _EPS_S)
    start = None
    for i in range(len(ok)):
        began = (not ok[i]) and (i == 0 or ok[i - 1])
        ended = ok[i] and i > 0 and not ok[i - 1]
        if began:
            start = g_avail[i]
        if not (began or ended) or not inside[i]:
            continue
        times.append(float(g_avail[i]))
        if began:
            sev.append(SEV_WARNING)
            texts.append("GNSS outage: no fix")
        else:
            sev.append(SEV_NOTICE)
            texts.append(f"GNSS fix regained after {g_avail[i] - start:.1f} s")
    order = np.argsort(np.asarray(times), kind="stable")
    return [M.statustext(MASTER_SYSID, np.asarray(times)[order], np.asarray(sev)[order],
                         [texts[i] for i in order])]


def _saturated(run, t, t_hb) -> tuple[np.ndarray, np.ndarray]:
    """(gyro, accelerometer) saturated during the second before each heartbeat time (the IMU's
    ``sat_flags``; never without the column)."""
    if "sat_flags" not in run.imu.columns:
        z = np.zeros(len(t_hb), bool)
        return z, z
    sat = run.imu["sat_flags"].to_numpy().astype(np.int64)
    c_g = np.concatenate([[0], np.cumsum((sat & 0x07) != 0)])
    c_a = np.concatenate([[0], np.cumsum((sat & 0x38) != 0)])
    hi = _hold(t, t_hb) + 1
    lo = _hold(t, t_hb - 1.0 / HEARTBEAT_RATE_HZ) + 1
    return c_g[hi] - c_g[lo] > 0, c_a[hi] - c_a[lo] > 0


def _merge(tables, vehicles, cfg, t0, t_end, R, imu_rate, home, info) -> Plan:
    """Sort every table's packets by (time, priority, table, row): a total, reproducible order."""
    tables = [tb for tb in tables if len(tb)]
    tt = np.concatenate([tb.t_s for tb in tables])
    pr = np.concatenate([np.full(len(tb), tb.prio) for tb in tables])
    ti = np.concatenate([np.full(len(tb), i, np.int32) for i, tb in enumerate(tables)])
    ri = np.concatenate([np.arange(len(tb), dtype=np.int32) for tb in tables])
    keep = (tt >= t0 - _EPS_S) & (tt <= t_end + _EPS_S)
    tt, pr, ti, ri = tt[keep], pr[keep], ti[keep], ri[keep]
    order = np.lexsort((ri, ti, pr, tt))
    return Plan(tables, tt[order], ti[order], ri[order], vehicles, cfg, t0, t_end, R, imu_rate, home, info)
