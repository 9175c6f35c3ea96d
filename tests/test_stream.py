"""testbed stream on a real run directory (maneuvering, book-mems, seed 1, a 5 s GNSS outage at
20 s): the .tlog written at --speed 0 decoded against the run's own values (and read back by
mavlogdump.py), HIL output, the handshake answers, a stream over UDP that garbage does not
stop, whom a stream listens to (a second sender on another port changes nothing, the peer
and the allowed are answered, --read-only answers nobody; udpout, udpin, tcpin on loopback),
the CLI's input errors, a mission file as SOURCE, MAVProxy as a real ground station
receiving a real-time stream at IMU 100 Hz, and MAVSDK (4.x) as a client reading the
vehicles' mode, health, battery, in-air state, GPS and position.

Nothing here asserts a duration or a rate of the machine: real-time streams are checked by
their outcome (packets, contents, answers), with generous hang guards; timing figures are
in bench/mavlink_bench.py."""

from __future__ import annotations

import json
import math
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pymap3d
import pytest

from helpers import read_tlog
from testbed import cli
from testbed.procs import popen_die_with_parent
from testbed.stream.handshake import Handshake
from testbed.stream.mavlink_env import mavlink as L
from testbed.stream.mavlink_env import new_mav, new_parser
from testbed.stream.run import stream_run
from testbed.stream.schedule import StreamConfig, build_plan
from testbed.stream.sender import tlog_epoch_us
from testbed.stream.source import load_run

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
OUTAGE = (20.0, 5.0)


@pytest.fixture(scope="module")
def run_result():
    from testbed.pipeline import run_mission
    return run_mission(REPO / "missions" / "maneuvering.toml", outages=[OUTAGE], seed=1)


@pytest.fixture(scope="module")
def run_dir(run_result, tmp_path_factory):
    """The run directory as testbed run writes it: nav.parquet at its default 10 Hz."""
    from testbed.pipeline import write_run
    d = tmp_path_factory.mktemp("stream-run")
    write_run(run_result, d)
    return d


def test_run_result_shows_briefly(run_result):
    """A notebook shows run_mission's result in one line (repr) or as the per-mode table
    (_repr_html_), not as the dataclass's 86 KB of arrays (here only because this module
    already holds a RunResult)."""
    from testbed.scoring import format_score
    r = repr(run_result)
    assert len(r) < 400 and "\n" not in r
    assert r.startswith("RunResult(mission='maneuvering', aircraft='c172x', imu='book-mems', gnss='single', seed=1,")
    h = run_result.score["overall"]["master"]["pos_h_rms_m"]
    assert f"master RMS {h:.3g} m horizontal" in r
    html = run_result._repr_html_()
    assert html.startswith("<pre>") and len(html) < 20_000
    assert format_score(run_result.score).splitlines()[0] in html


@pytest.fixture(scope="module")
def run(run_dir):
    return load_run(run_dir)


def _truth_at(run, t):
    from testbed.scoring import truth_at
    return truth_at(run.truth, t, with_mode=False)


def check_track(run, msgs, sysid: int, solution: str) -> int:
    """GLOBAL_POSITION_INT, ATTITUDE_QUATERNION, ATTITUDE, LOCAL_POSITION_NED of one vehicle
    equal to the run's own values: lat/lon within half a degE7, altitude within half a mm,
    local position to float32 precision, attitude to float32 precision (nav.parquet's attitude is float32: exactly its value; truth's is float64: its
    float32 rounding).  Returns the number of packets checked."""
    t_nav = run.nav["t_s"].to_numpy(float)
    row_of = {int(round(x * 1000.0)): k for k, x in enumerate(t_nav)}
    by = {k: [m for m in msgs if m.get_srcSystem() == sysid and m.get_type() == k]
          for k in ("GLOBAL_POSITION_INT", "ATTITUDE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED")}
    n = 0
    for kind, ms in by.items():
        assert ms, f"no {kind} from system {sysid}"
        k = np.array([row_of[m.time_boot_ms] for m in ms])
        if solution == "truth":
            T = _truth_at(run, t_nav[k])
            val = {c: T[c].to_numpy(float) for c in T.columns}
        else:
            val = {c: run.nav[f"{solution}.{c}"].to_numpy()[k] for c in
                   ("lat_rad", "lon_rad", "alt_m", "qw", "qx", "qy", "qz", "roll_rad", "pitch_rad", "yaw_rad",
                    "vn_mps")}
        if kind == "GLOBAL_POSITION_INT":
            lat = np.array([m.lat for m in ms]) * 1e-7
            lon = np.array([m.lon for m in ms]) * 1e-7
            alt = np.array([m.alt for m in ms]) * 1e-3
            assert np.abs(lat - np.degrees(val["lat_rad"])).max() <= 0.5e-7 + 1e-12
            assert np.abs(lon - np.degrees(val["lon_rad"])).max() <= 0.5e-7 + 1e-12
            assert np.abs(alt - val["alt_m"]).max() <= 0.5e-3 + 1e-9
            rel = np.array([m.relative_alt for m in ms]) * 1e-3
            home_alt = float(run.truth["alt_m"].iloc[0] - run.truth["agl_m"].iloc[0])
            assert np.abs(rel - (val["alt_m"] - home_alt)).max() <= 0.5e-3 + 1e-9
        elif kind == "LOCAL_POSITION_NED":
            # from home (the ground below the start), recomputed independently with pymap3d
            T0 = run.truth.iloc[0]
            ned = pymap3d.geodetic2ned(val["lat_rad"], val["lon_rad"], val["alt_m"], T0["lat_rad"], T0["lon_rad"],
                                       T0["alt_m"] - T0["agl_m"], deg=False)
            got = np.array([[m.x, m.y, m.z] for m in ms])
            assert np.allclose(got, np.column_stack(ned), rtol=2e-7, atol=2e-3)     # float32 on the wire
        elif kind == "ATTITUDE_QUATERNION":
            q = np.array([[m.q1, m.q2, m.q3, m.q4] for m in ms])
            ref = np.column_stack([val[c] for c in ("qw", "qx", "qy", "qz")]).astype(np.float32)
            assert np.array_equal(q.astype(np.float32), ref)
        else:
            e = np.array([[m.roll, m.pitch, m.yaw] for m in ms])
            ref = np.column_stack([val[c] for c in ("roll_rad", "pitch_rad", "yaw_rad")]).astype(np.float32)
            assert np.array_equal(e.astype(np.float32), ref)
        n += len(ms)
    return n


# ---------------------------------------------------------------------------
# .tlog at --speed 0
# ---------------------------------------------------------------------------

def test_tlog_matches_the_run(run_dir, run, tmp_path):
    p = tmp_path / "a.tlog"
    assert cli.main(["stream", str(run_dir), "--speed", "0", "--tlog", str(p), "--duration", "30",
                     "--platform", "ekf"]) == 0
    rec = read_tlog(p)
    plan = build_plan(run, StreamConfig(duration_s=30.0, platforms=("ekf",)))
    assert [m.get_type() for _, m, _ in rec] == [plan.tables[i].name for i in plan.table]
    # timestamps: the simulated time of each packet on the run's GPS epoch, to the microsecond
    ts = np.array([x for x, _, _ in rec])
    epoch = (315964800 + run.meta["gps_week"] * 604800 - 18) * 1_000_000 + round(run.meta["gps_sow_s"] * 1e6)
    assert tlog_epoch_us(run.meta) == epoch
    assert np.array_equal(ts, epoch + np.rint(plan.t_s * 1e6).astype(np.int64))
    assert ts[-1] - ts[0] == 30_000_000
    # one sequence counter per vehicle, no gaps
    seqs: dict = {}
    for _, m, _ in rec:
        s = m.get_srcSystem()
        if s in seqs:
            assert m.get_seq() == (seqs[s] + 1) % 256
        seqs[s] = m.get_seq()
    assert set(seqs) == {1, 2, 14} and all(m.get_srcComponent() == 1 for _, m, _ in rec)

    msgs = [m for _, m, _ in rec]
    assert check_track(run, msgs, 1, "master") > 500
    assert check_track(run, msgs, 2, "truth") > 800
    assert check_track(run, msgs, 14, "ekf") > 500
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    # a PX4 custom mode on every heartbeat (see test_ground_station_status for the names)
    assert {(m.type, m.autopilot) for m in hb} == {(L.MAV_TYPE_FIXED_WING, L.MAV_AUTOPILOT_PX4)}
    assert all(m.base_mode & L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED for m in hb)
    assert sum(m.get_srcSystem() == 1 for m in hb) == 31                 # 1 Hz over 0..30 s
    # vehicle 1 is CALIBRATING (aligning) until the navigator starts (7 s), then ACTIVE
    st1 = [(m.system_status) for m in hb if m.get_srcSystem() == 1]
    assert st1[:7] == [L.MAV_STATE_CALIBRATING] * 7 and set(st1[7:]) == {L.MAV_STATE_ACTIVE}

    _check_sensors(run, msgs)
    _check_status(run, msgs)

    # deterministic: the same command writes the same bytes
    p2 = tmp_path / "b.tlog"
    assert cli.main(["stream", str(run_dir), "--speed", "0", "--tlog", str(p2), "--duration", "30",
                     "--platform", "ekf"]) == 0
    assert p2.read_bytes() == p.read_bytes()

    # MAVProxy's environment's log reader (pymavlink's mavlogdump.py) reads it back
    out = subprocess.run([sys.executable, str(BIN / "mavlogdump.py"), "--format", "json", "--types",
                          "GLOBAL_POSITION_INT", str(p)], capture_output=True, text=True, timeout=300, check=True)
    lines = [json.loads(x) for x in out.stdout.splitlines() if x.startswith("{")]
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(lines) == len(gpi)
    assert lines[-1]["data"]["lat"] == gpi[-1].lat
    assert lines[-1]["meta"]["timestamp"] == pytest.approx(epoch * 1e-6 + 30.0, abs=1e-6)


def _check_sensors(run, msgs):
    t = run.imu["t_s"].to_numpy(float)
    dv = run.imu[["dvx_mps", "dvy_mps", "dvz_mps"]].to_numpy(float)
    dth = run.imu[["dthx_rad", "dthy_rad", "dthz_rad"]].to_numpy(float)
    imu = [m for m in msgs if m.get_type() == "HIGHRES_IMU"]
    assert len(imu) == 30 * 200                       # every IMU row after the first, 200 Hz
    for m in imu[::97]:
        k = int(np.flatnonzero(np.rint(t * 1e6) == m.time_usec)[0])
        dt = t[k] - t[k - 1]
        acc = np.array([m.xacc, m.yacc, m.zacc])
        gyro = np.array([m.xgyro, m.ygyro, m.zgyro])
        assert np.allclose(acc, dv[k] / dt, rtol=1e-6, atol=1e-6)
        assert np.allclose(gyro, dth[k] / dt, rtol=1e-6, atol=1e-9)
        assert m.fields_updated & 0x3F == 0x3F
    assert 9.0 < np.median([-m.zacc for m in imu]) < 10.6            # ~1 g up in level flight
    baro = [m for m in msgs if m.get_type() == "SCALED_PRESSURE"]
    assert len(baro) == 601                                           # 20 Hz, 0..30 s
    pb = run.baro["pressure_pa"].to_numpy(float)
    assert np.allclose([m.press_abs for m in baro], pb[:601] / 100.0, rtol=1e-7)
    assert all(400 < m.temperature < 600 for m in baro)               # 4..6 degC at 1500 m ISA

    g = run.gnss
    gps = [m for m in msgs if m.get_type() == "GPS_RAW_INT"]
    gps = [m for m in gps if m.get_srcSystem() == 1]
    assert len(gps) == 30                             # epochs 0..29, delivered 0.11 s later
    for m in gps:
        k = int(round(m.time_usec * 1e-6))
        row = g.iloc[k]
        if OUTAGE[0] <= k < OUTAGE[0] + OUTAGE[1]:
            assert (m.fix_type, m.lat, m.eph, m.h_acc) == (0, 0, 65535, 2 ** 32 - 1)
            assert m.satellites_visible <= 3
        else:
            assert m.fix_type == int(row["fix_type"]) == 3
            assert abs(m.lat * 1e-7 - math.degrees(row["lat_rad"])) <= 0.5e-7 + 1e-12
            assert m.eph == round(row["hdop"] * 100) and m.epv == round(row["vdop"] * 100)
            assert m.h_acc == round(math.hypot(row["sigma_n_m"], row["sigma_e_m"]) * 1000)
            assert m.v_acc == round(row["sigma_d_m"] * 1000)
            assert m.satellites_visible == int(row["num_sats"])
    sys1 = [m for m in msgs if m.get_type() == "SYS_STATUS" and m.get_srcSystem() == 1]
    gps_ok = [bool(m.onboard_control_sensors_health & 32) for m in sys1]
    # no fix delivered yet at 0 s (the first comes at 0.11 s), none from 21 to 25 s (the outage's
    # epochs 20..24 arrive 0.11 s late)
    assert gps_ok == [False] + [True] * 20 + [False] * 5 + [True] * 5


def _check_status(run, msgs):
    texts = [(m.get_srcSystem(), m.severity, m.text) for m in msgs if m.get_type() == "STATUSTEXT"]
    assert (1, L.MAV_SEVERITY_WARNING, "GNSS outage: no fix") in texts
    assert (1, L.MAV_SEVERITY_NOTICE, "GNSS fix regained after 5.0 s") in texts
    assert any(t.startswith("INS aligned, master mode ") for _, _, t in texts)
    mode = run.nav["master.mode"].astype(str).to_numpy()[run.nav["t_s"].to_numpy() <= 30.0 + 1e-9]
    assert sum(t.startswith("master mode ") for _, _, t in texts) == int((mode[1:] != mode[:-1]).sum()) - 1

    # live errors against truth, recomputed here independently (pymap3d) at each packet's row
    nv = [m for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"]
    names = Counter(m.name for m in nv)
    assert set(names) == {"mode", "epos_h_m", "epos_v_m", "evel_mps", "eroll_deg", "epitch_deg", "ehdg_deg"}
    t_nav = run.nav["t_s"].to_numpy(float)
    row_of = {int(round(x * 1000.0)): k for k, x in enumerate(t_nav)}
    eh = [m for m in nv if m.name == "epos_h_m"]
    k = np.array([row_of[m.time_boot_ms] for m in eh])
    T = _truth_at(run, t_nav[k])
    n, e, d = pymap3d.geodetic2ned(run.nav["master.lat_rad"].to_numpy()[k], run.nav["master.lon_rad"].to_numpy()[k],
                                   run.nav["master.alt_m"].to_numpy()[k], T["lat_rad"].to_numpy(),
                                   T["lon_rad"].to_numpy(), T["alt_m"].to_numpy(), deg=False)
    assert np.allclose([m.value for m in eh], np.hypot(n, e), rtol=1e-5, atol=1e-4)
    ev = [m.value for m in nv if m.name == "epos_v_m"]
    assert np.allclose(ev, -d, rtol=1e-5, atol=1e-4)
    codes = {m.value for m in nv if m.name == "mode"}
    assert codes <= {0.0, 1.0, 2.0} and len(codes) == 2


def test_ground_station_status(run, tmp_path):
    """What a ground station shows of each vehicle, decoded from the .tlog and checked against
    the run's own numbers: the flight mode name as MAVProxy decodes it (pymavlink's
    mode_string_v10), health and battery (SYS_STATUS, BATTERY_STATUS), landed state, GPS time,
    ALTITUDE, ODOMETRY, the truth's WIND_COV and the estimators' innovation test ratios
    (recomputed here with pymap3d), the "not aligned" notice of the master."""
    from pymavlink import mavutil

    from testbed.stream.status import BATTERY
    p = tmp_path / "s.tlog"
    stream_run(run.run_dir, StreamConfig(duration_s=30.0, platforms=("ekf", "schuler")), to=None, speed=0, tlog=p)
    msgs = [m for _, m, _ in read_tlog(p)]

    def of(kind, sysid):
        return [m for m in msgs if m.get_type() == kind and m.get_srcSystem() == sysid]

    t_nav = run.nav["t_s"].to_numpy(float)
    mode = run.nav["master.mode"].astype(str).to_numpy()
    g = run.gnss

    def fix_at(tt) -> bool:
        """The receiver's last delivered fix at time tt is valid (none delivered: False)."""
        k = np.flatnonzero(g["t_avail_s"].to_numpy(float) <= tt + 1e-9)
        return bool(k.size) and int(g["fix_type"].iloc[k[-1]]) > 0

    master_name = {("smooth", True): "POSCTL", ("smooth", False): "ALTCTL", ("maneuver", True): "ACRO",
                   ("maneuver", False): "STABILIZED", ("ground", True): "LOITER", ("ground", False): "LOITER"}
    for sysid in (1, 2, 11, 14):
        hb = of("HEARTBEAT", sysid)
        assert len(hb) == 31
        names = [mavutil.mode_string_v10(m) for m in hb]
        for k, (m, name) in enumerate(zip(hb, names)):
            r = int(np.searchsorted(t_nav, k + 1e-9, side="right") - 1)
            aligned = np.isfinite(run.nav["master.lat_rad"].iloc[r]) if sysid != 2 else True
            if sysid == 2:
                want = "MISSION"
            elif not aligned:
                want = "MANUAL"
            elif sysid == 1:
                want = master_name[(mode[r], fix_at(float(k)))]
            elif sysid == 14:
                want = "POSCTL" if fix_at(float(k)) else "ALTCTL"
            else:
                want = "ALTCTL"                                       # schuler: baro only
            assert name == want, (sysid, k)
            assert m.system_status == (L.MAV_STATE_ACTIVE if aligned else L.MAV_STATE_CALIBRATING)
        # health: every present sensor enabled; GPS healthy with a fix, the AHRS once aligned
        ss = of("SYS_STATUS", sysid)
        for k, m in enumerate(ss):
            assert m.onboard_control_sensors_present == m.onboard_control_sensors_enabled
            present = m.onboard_control_sensors_present
            for bit in (L.MAV_SYS_STATUS_SENSOR_3D_GYRO, L.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                        L.MAV_SYS_STATUS_SENSOR_GPS, L.MAV_SYS_STATUS_AHRS, L.MAV_SYS_STATUS_SENSOR_BATTERY):
                assert present & bit
            assert not present & L.MAV_SYS_STATUS_SENSOR_3D_MAG                # the run has no magnetometer
            h = m.onboard_control_sensors_health
            assert bool(h & L.MAV_SYS_STATUS_SENSOR_GPS) == fix_at(float(k))
            assert bool(h & L.MAV_SYS_STATUS_AHRS) == (sysid == 2 or k >= 7)
            assert h & L.MAV_SYS_STATUS_GEOFENCE                                # no fence, none breached
            assert m.voltage_battery == round(BATTERY.voltage_v(float(k)) * 1000)
            assert m.current_battery == 120 and m.battery_remaining == round(BATTERY.remaining(float(k)) * 100)
        bs = of("BATTERY_STATUS", sysid)
        assert len(bs) == 31
        assert all(m.voltages[:3] == [round(BATTERY.cell_v(float(k)) * 1000)] * 3 and m.voltages[3] == 65535
                   for k, m in enumerate(bs))
        assert 4180 < bs[-1].voltages[0] < 4200 and bs[-1].current_consumed == 10    # 1.2 A for 30 s: 10 mAh
        # time on the run's GPS epoch; the vehicles in the air from the start (maneuvering is airborne)
        st = of("SYSTEM_TIME", sysid)
        assert [m.time_unix_usec for m in st] == [tlog_epoch_us(run.meta) + k * 1_000_000 for k in range(31)]
        landed = [m.landed_state for m in of("EXTENDED_SYS_STATE", sysid)]
        assert landed == ([L.MAV_LANDED_STATE_IN_AIR] * 31 if sysid == 2 else
                          [L.MAV_LANDED_STATE_UNDEFINED] * 7 + [L.MAV_LANDED_STATE_IN_AIR] * 24)
        assert len(of("GPS_RAW_INT", sysid)) == 30
        # ALTITUDE and ODOMETRY agree with GLOBAL_POSITION_INT and LOCAL_POSITION_NED
        gpi, lpn = of("GLOBAL_POSITION_INT", sysid), of("LOCAL_POSITION_NED", sysid)
        alt, od = of("ALTITUDE", sysid), of("ODOMETRY", sysid)
        assert len(alt) == len(od) == len(gpi) == len(lpn) > 200
        assert np.allclose([m.altitude_amsl for m in alt], [m.alt * 1e-3 for m in gpi], atol=1e-3)
        assert np.allclose([m.altitude_relative for m in alt], [m.relative_alt * 1e-3 for m in gpi], atol=1e-3)
        assert np.allclose([m.altitude_local for m in alt], [-m.z for m in lpn], atol=1e-3)
        assert np.allclose([[m.x, m.y, m.z] for m in od], [[m.x, m.y, m.z] for m in lpn], atol=1e-3)
        assert np.allclose(np.linalg.norm([[m.vx, m.vy, m.vz] for m in od], axis=1),
                           np.linalg.norm([[m.vx, m.vy, m.vz] for m in lpn], axis=1), rtol=1e-5, atol=1e-4)
        assert all(m.frame_id == L.MAV_FRAME_LOCAL_NED and m.child_frame_id == L.MAV_FRAME_BODY_FRD for m in od)

    # the truth's wind and AGL; this mission is flown without wind
    tw = of("WIND_COV", 2)
    from testbed.sensors._common import truth_columns_at as truth_cols
    wt = truth_cols(run.truth, np.arange(31.0), ["wind_n_mps", "wind_e_mps", "wind_d_mps"])
    assert len(tw) == 31 and np.abs(wt).max() < 1e-12
    assert np.array_equal(np.array([[m.wind_x, m.wind_y, m.wind_z] for m in tw]), wt.astype(np.float32))
    agl = run.truth["agl_m"].to_numpy(float)
    assert of("ALTITUDE", 2)[0].altitude_terrain == pytest.approx(agl[0], abs=1e-3)
    # the navigation vehicles send the ekf's wind estimate (nav.parquet's ekf.wind_*) from its
    # first tick on (the wind triangle only for a run without one): near calm
    w1 = of("WIND_COV", 1)
    t_w = run.nav["t_s"].to_numpy(float)[np.isfinite(run.nav["ekf.wind_n_mps"].to_numpy(float))]
    assert [m.time_usec for m in w1] == [k * 1_000_000 for k in range(math.ceil(t_w[0]), 31)]
    assert all(math.hypot(m.wind_x, m.wind_y) < 3.0 for m in w1)
    k20 = int(np.searchsorted(run.nav["t_s"].to_numpy(float), 20.0 + 1e-9, side="right") - 1)
    m20 = next(m for m in w1 if m.time_usec == 20_000_000)
    assert (m20.wind_x, m20.wind_y) == (np.float32(run.nav["ekf.wind_n_mps"].iloc[k20]),
                                        np.float32(run.nav["ekf.wind_e_mps"].iloc[k20]))

    # innovation test ratios of the ekf vehicle against the fix of 15 s (delivered at 15.11 s),
    # recomputed: dp^2 / (25 (s_ins^2 + s_fix^2)), horizontal and vertical, and the velocity's
    es = {m.time_usec: m for m in of("ESTIMATOR_STATUS", 14)}
    rep = of("EKF_STATUS_REPORT", 14)                 # no time field: one per ESTIMATOR_STATUS, 10 Hz
    assert sorted(es) == [k * 100_000 for k in range(301)] and len(rep) == 301
    m = es[15_200_000]
    r = int(np.searchsorted(t_nav, 15.0 + 1e-9, side="right") - 1)
    row, nav = g.iloc[15], run.nav.iloc[r]
    n, e, d = pymap3d.geodetic2ned(row["lat_rad"], row["lon_rad"], row["alt_m"], nav["ekf.lat_rad"],
                                   nav["ekf.lon_rad"], nav["ekf.alt_m"], deg=False)
    s2h = nav["ekf.sigma_n_m"] ** 2 + nav["ekf.sigma_e_m"] ** 2 + row["sigma_n_m"] ** 2 + row["sigma_e_m"] ** 2
    assert m.pos_horiz_ratio == pytest.approx((n * n + e * e) / (25 * s2h), rel=1e-5)
    assert m.pos_vert_ratio == pytest.approx(d * d / (25 * (nav["ekf.sigma_d_m"] ** 2 + row["sigma_d_m"] ** 2)),
                                             rel=1e-5)
    dv2 = sum((row[f"v{c}_mps"] - nav[f"ekf.v{c}_mps"]) ** 2 for c in "ned")
    sv2 = sum(nav[f"ekf.sigma_v{c}_mps"] ** 2 for c in "ned") + 0.05 ** 2 + 0.05 ** 2 + 0.08 ** 2
    assert m.vel_ratio == pytest.approx(dv2 / (25 * sv2), rel=1e-5)
    assert 0 < m.pos_horiz_ratio < 1 and 0 < m.vel_ratio < 1                 # a good filter passes its gate
    n2 = run.nav.iloc[int(np.searchsorted(t_nav, 15.2 + 1e-9, side="right") - 1)]
    assert m.flags & L.ESTIMATOR_POS_HORIZ_ABS and not m.flags & L.ESTIMATOR_GPS_GLITCH
    assert m.pos_horiz_accuracy == pytest.approx(math.hypot(n2["ekf.sigma_n_m"], n2["ekf.sigma_e_m"]), rel=1e-6)
    assert m.pos_vert_accuracy == pytest.approx(n2["ekf.sigma_d_m"], rel=1e-6)
    assert rep[152].pos_horiz_variance == pytest.approx(math.sqrt(m.pos_horiz_ratio), rel=1e-6)
    assert rep[152].velocity_variance == pytest.approx(math.sqrt(m.vel_ratio), rel=1e-6)
    assert rep[152].flags == m.flags
    # before alignment nothing is valid; in the outage (no fix since 19.11 s) the ratios fall to 0
    # after two receiver intervals and the horizontal position is relative only
    assert es[3_000_000].flags == 0 and rep[30].flags == L.EKF_UNINITIALIZED
    m = es[23_000_000]
    assert (m.vel_ratio, m.pos_horiz_ratio, m.pos_vert_ratio) == (0, 0, 0)
    assert not m.flags & L.ESTIMATOR_POS_HORIZ_ABS and m.flags & L.ESTIMATOR_POS_HORIZ_REL

    # the master says why it draws no track yet, every 5 s until it is aligned
    texts = [m.text for m in of("STATUSTEXT", 1)]
    assert texts.count("INS not aligned: aligning") == 2                      # at 0 and 5 s
    assert texts.index("INS not aligned: aligning") < texts.index(next(t for t in texts if t.startswith("INS aligned")))


def test_hil_output(run, tmp_path):
    p = tmp_path / "hil.tlog"
    plan, rep = stream_run(run.run_dir, StreamConfig(duration_s=5.0, hil=True), to=None, speed=0, tlog=p)
    msgs = [m for _, m, _ in read_tlog(p)]
    assert rep.sent == len(plan) == len(msgs)
    hs = [m for m in msgs if m.get_type() == "HIL_SENSOR"]
    hi = [m for m in msgs if m.get_type() == "HIGHRES_IMU"]
    assert len(hs) == len(hi) == 1000
    assert all((a.xacc, a.ygyro, a.abs_pressure) == (b.xacc, b.ygyro, b.abs_pressure) for a, b in zip(hs, hi))
    bits = np.array([m.fields_updated for m in hs])
    assert np.all(bits & 0x3F == 0x3F)
    # baro (abs pressure, pressure altitude, temperature) and airspeed flagged once per 20 Hz
    # sample (0 .. 5.0 s: 101, the first IMU packet carries the t=0 one), the ideal
    # magnetometer once per 50 Hz sample (251); the rest of the packets hold them
    assert int(((bits & 0x1A00) == 0x1A00).sum()) == 101 and int((bits & 0x400 != 0).sum()) == 101
    assert int(((bits & 0x1C0) == 0x1C0).sum()) == 251 and int((bits & 0x1FC0 == 0).sum()) == 1000 - 251 - 101 + 51
    field_g = np.linalg.norm([[m.xmag, m.ymag, m.zmag] for m in hs], axis=1)
    assert np.allclose(field_g, 0.4819, atol=2e-4)         # WMM2025 47 N 8 E: 48.19 uT
    assert all(m.xmag == 0 and m.fields_updated & 0x1C0 == 0 for m in hi)   # the run has no mag stream
    gps = [m for m in msgs if m.get_type() == "HIL_GPS"]
    raw = [m for m in msgs if m.get_type() == "GPS_RAW_INT" and m.get_srcSystem() == 1]
    assert [(m.lat, m.eph, m.epv) for m in gps] == [(m.lat, m.eph, m.epv) for m in raw]
    assert {m.eph for m in gps} == {120}
    sq = [m for m in msgs if m.get_type() == "HIL_STATE_QUATERNION"]
    assert len(sq) == 51
    T = _truth_at(run, np.array([m.time_usec * 1e-6 for m in sq]))
    assert np.array_equal(np.array([m.attitude_quaternion for m in sq], np.float32),
                          T[["qw", "qx", "qy", "qz"]].to_numpy().astype(np.float32))
    assert np.abs(np.array([m.lat for m in sq]) * 1e-7 - np.degrees(T["lat_rad"].to_numpy())).max() <= 0.5e-7 + 1e-12
    assert all(m.base_mode & L.MAV_MODE_FLAG_HIL_ENABLED for m in msgs if m.get_type() == "HEARTBEAT")

    # --hil-eph cm: the receiver's 1-sigma accuracy in cm, as PX4 reads eph/epv
    p2 = tmp_path / "hil-cm.tlog"
    stream_run(run.run_dir, StreamConfig(duration_s=5.0, hil=True, hil_eph="cm"), to=None, speed=0, tlog=p2)
    g = run.gnss
    cm = [m for _, m, _ in read_tlog(p2) if m.get_type() == "HIL_GPS"]
    assert [m.eph for m in cm] == [round(math.hypot(a, b) * 100) for a, b in zip(g.sigma_n_m[:5], g.sigma_e_m[:5])]
    assert [m.epv for m in cm] == [round(x * 100) for x in g.sigma_d_m[:5]]


# ---------------------------------------------------------------------------
# handshake
# ---------------------------------------------------------------------------

class _GCS:
    """Builds inbound messages as a ground station (system 255, component 190) would send them,
    through a real encoder and parser (so source ids are those of the wire)."""

    def __init__(self, sysid: int = 255, compid: int = 190):
        self.frames = []
        self.mav = new_mav(self, sysid, compid)

    def write(self, b):
        self.frames.append(bytes(b))

    def msg(self, method, *args):
        getattr(self.mav, method)(*args)
        return new_parser().parse_buffer(self.frames[-1])[0]


def test_handshake_answers(run):
    plan = build_plan(run, StreamConfig(duration_s=30.0, platforms=("ekf",)))
    hs = Handshake(plan, 1.0)
    g = _GCS()

    def ask(method, *args, t=12.0):
        return hs.handle(g.msg(method, *args), t)

    r = ask("param_request_list_send", 1, 1)
    assert [x.method for x in r] == ["param_value_send"] * 7
    params = {x.args[0].decode(): x.args[1] for x in r}
    from testbed.sensors.grades import list_grades
    assert params == {"TB_SPEED": 1.0, "TB_IMU_RATE": 200.0, "TB_NAV_RATE": 10.0,
                      "TB_IMU_GRADE": float(list_grades().index("book-mems")), "TB_SEED": 1.0,
                      "TB_HIL": 0.0, "TB_SOLUTION": 0.0}
    assert [x.args[3:] for x in r] == [(7, i) for i in range(7)]
    assert ask("param_request_read_send", 1, 1, b"TB_NAV_RATE", -1)[0].args[:2] == (b"TB_NAV_RATE", 10.0)
    assert ask("param_request_read_send", 14, 1, b"", 6)[0].args[:2] == (b"TB_SOLUTION", 13.0)
    assert ask("param_request_read_send", 1, 1, b"NO_SUCH", -1) == []
    assert ask("param_set_send", 1, 1, b"TB_SPEED", 5.0, 9)[0].args[:2] == (b"TB_SPEED", 1.0)   # read-only
    assert {x.sysid for x in ask("param_request_list_send", 0, 0)} == {1, 2, 14}                # broadcast

    for mt in (0, 1, 2):
        (c,) = ask("mission_request_list_send", 2, 1, mt)
        assert (c.sysid, c.method, c.args) == (2, "mission_count_send", (255, 190, 0, mt))

    def cmd(sysid, command, *p, t=12.0):
        p = list(p) + [0.0] * (7 - len(p))
        return ask("command_long_send", sysid, 1, command, 0, *p, t=t)

    ack = cmd(1, L.MAV_CMD_REQUEST_MESSAGE, L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, t=3.0)
    assert ack[0].args[:2] == (L.MAV_CMD_REQUEST_MESSAGE, L.MAV_RESULT_TEMPORARILY_REJECTED) and len(ack) == 1
    ack, gpi = cmd(1, L.MAV_CMD_REQUEST_MESSAGE, L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, t=12.04)
    assert ack.args[:2] == (L.MAV_CMD_REQUEST_MESSAGE, L.MAV_RESULT_ACCEPTED) and ack.args[4:] == (255, 190)
    assert gpi.method == "global_position_int_send" and gpi.args[0] == 12000
    ack, gpi = cmd(2, L.MAV_CMD_REQUEST_MESSAGE, L.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, t=3.0)
    assert ack.args[1] == L.MAV_RESULT_ACCEPTED and gpi.sysid == 2 and gpi.args[0] == 3000
    assert cmd(1, L.MAV_CMD_REQUEST_MESSAGE, 9999)[0].args[1] == L.MAV_RESULT_UNSUPPORTED
    ack, ver = cmd(1, L.MAV_CMD_REQUEST_MESSAGE, L.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.args[1] == L.MAV_RESULT_ACCEPTED and ver.args[0] & L.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    ack, home = cmd(1, L.MAV_CMD_GET_HOME_POSITION)
    assert ack.args[1] == L.MAV_RESULT_ACCEPTED and home.method == "home_position_send"
    assert home.args[0] == round(math.degrees(run.truth["lat_rad"].iloc[0]) * 1e7)
    assert home.args[2] == round((run.truth["alt_m"].iloc[0] - run.truth["agl_m"].iloc[0]) * 1000)

    imu = plan.tables_of(1, L.MAVLINK_MSG_ID_HIGHRES_IMU)
    assert cmd(1, L.MAV_CMD_SET_MESSAGE_INTERVAL, L.MAVLINK_MSG_ID_HIGHRES_IMU, 1000)[0].args[1] == L.MAV_RESULT_DENIED
    assert cmd(1, L.MAV_CMD_SET_MESSAGE_INTERVAL, L.MAVLINK_MSG_ID_HIGHRES_IMU, 20000)[0].args[1] == L.MAV_RESULT_ACCEPTED
    assert [hs.table_gate[i] for i in imu] == [0.02]
    ack, iv = cmd(1, L.MAV_CMD_GET_MESSAGE_INTERVAL, L.MAVLINK_MSG_ID_HIGHRES_IMU)
    assert iv.args == (L.MAVLINK_MSG_ID_HIGHRES_IMU, 20000)
    assert cmd(1, L.MAV_CMD_SET_MESSAGE_INTERVAL, L.MAVLINK_MSG_ID_HIGHRES_IMU, -1)[0].args[1] == L.MAV_RESULT_ACCEPTED
    assert cmd(1, L.MAV_CMD_GET_MESSAGE_INTERVAL, L.MAVLINK_MSG_ID_HIGHRES_IMU)[1].args[1] == -1
    assert cmd(1, L.MAV_CMD_SET_MESSAGE_INTERVAL, L.MAVLINK_MSG_ID_HIGHRES_IMU, 0)[0].args[1] == L.MAV_RESULT_ACCEPTED
    assert cmd(2, L.MAV_CMD_GET_MESSAGE_INTERVAL, L.MAVLINK_MSG_ID_ATTITUDE)[1].args == (L.MAVLINK_MSG_ID_ATTITUDE, 100000)
    assert cmd(1, L.MAV_CMD_SET_MESSAGE_INTERVAL, L.MAVLINK_MSG_ID_RC_CHANNELS, 1e6)[0].args[1] == L.MAV_RESULT_UNSUPPORTED
    assert cmd(1, L.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].args[:2] == (L.MAV_CMD_COMPONENT_ARM_DISARM,
                                                                    L.MAV_RESULT_UNSUPPORTED)
    (ack,) = ask("command_int_send", 1, 1, 0, L.MAV_CMD_DO_REPOSITION, 0, 0, 0, 0, 0, 0, 0, 0, 0.0)
    assert ack.args[:2] == (L.MAV_CMD_DO_REPOSITION, L.MAV_RESULT_UNSUPPORTED)
    # not ours: another component, another system, our own echo, anything else
    assert ask("command_long_send", 1, 5, L.MAV_CMD_REQUEST_MESSAGE, 0, 33, 0, 0, 0, 0, 0, 0) == []
    assert ask("param_request_list_send", 7, 1) == []
    assert hs.handle(_GCS(1, 1).msg("param_request_list_send", 1, 1), 12.0) == []
    assert ask("heartbeat_send", 6, 8, 0, 0, 4) == []
    assert ask("request_data_stream_send", 1, 1, 0, 4, 1) == []

    # MAVLink FTP refused at once: NAK, next sequence number, same session, the request's opcode
    req = bytearray(251)
    req[0:2], req[2], req[3], req[4] = (41).to_bytes(2, "little"), 3, L.MAV_FTP_OPCODE_OPENFILERO, 14
    req[12:26] = b"@PARAM/param.pck"[:14]
    (nak,) = ask("file_transfer_protocol_send", 0, 1, 1, list(req))
    assert nak.sysid == 1 and nak.method == "file_transfer_protocol_send" and nak.args[:3] == (0, 255, 190)
    pl = bytes(nak.args[3])
    assert (int.from_bytes(pl[0:2], "little"), pl[2], pl[3], pl[4], pl[5], pl[12]) == (
        42, 3, L.MAV_FTP_OPCODE_NAK, 1, L.MAV_FTP_OPCODE_OPENFILERO, L.MAV_FTP_ERR_FILENOTFOUND)
    req[3] = L.MAV_FTP_OPCODE_RESETSESSION
    assert bytes(ask("file_transfer_protocol_send", 0, 14, 1, list(req))[0].args[3])[12] == L.MAV_FTP_ERR_FAIL
    assert ask("file_transfer_protocol_send", 0, 1, 5, list(req)) == []           # another component


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _datagrams(s: socket.socket) -> list[bytes]:
    """What has arrived on ``s`` so far (non-blocking)."""
    s.setblocking(False)
    out = []
    while True:
        try:
            out.append(s.recv(65535))
        except BlockingIOError:
            return out


def _in_order_within(got, ref) -> bool:
    """Every item of ``got`` is in ``ref``, in the same order (a subsequence: nothing altered,
    reordered or invented; what a full socket buffer dropped may be missing)."""
    it = iter(ref)
    return all(any(x == y for y in it) for x in got)


def test_stream_over_udp_survives_garbage(run_dir, tmp_path):
    """A client on loopback gets the stream, sends garbage then real requests, and is answered;
    the stream runs to its end.  What was sent is read from the stream's own .tlog (every packet
    handed to the link); what the client got is those packets, in order and unaltered (their
    number is not checked: a loaded machine may drop datagrams from a full socket buffer; TCP
    completeness is test_tcpin_stream_is_complete_and_takes_one_client)."""
    client = _udp()
    client.settimeout(0.05)
    result = {}
    tlog = tmp_path / "udp.tlog"

    def streamer():
        result["plan"], result["rep"] = stream_run(run_dir, StreamConfig(duration_s=12.0, imu_rate_hz=100.0),
                                                   to=f"udpout:127.0.0.1:{client.getsockname()[1]}", speed=3.0,
                                                   tlog=tlog)
    th = threading.Thread(target=streamer)
    th.start()
    g = _GCS()
    g.mav.command_long_send(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0)
    bad_crc = bytearray(g.frames[-1])
    bad_crc[-1] ^= 0xFF
    # malformed (4): text, a truncated frame, a bad CRC (of a command that must then get no
    # ACK), a length running past the datagram; well-formed but meaningless (1): a MAVLink 1
    # frame of a message id the dialect (ardupilotmega) does not have; and an empty datagram (nothing)
    garbage = [b"garbage " * 25, b"\xfd\x09\x00\x00\x01\xff\xbe\x4c\x00", bytes(bad_crc),
               b"\xfe\x05\x00\xff\xbe\xc7hello\x00\x00", b"\xfd\xff" + bytes(30), b""]
    got, sent_requests = [], False
    deadline = time.monotonic() + 300.0     # a hang guard, not a timing check
    while time.monotonic() < deadline:
        try:
            data, peer = client.recvfrom(65535)
        except socket.timeout:
            if th.is_alive():
                continue
            break                           # the stream has ended and the socket is drained
        got.append(data)                    # parsed afterwards: the loop only drains
        if not sent_requests and len(got) > 200:
            for x in garbage:
                client.sendto(x, peer)
            g.frames.clear()
            g.mav.param_request_list_send(1, 1)
            g.mav.mission_request_list_send(2, 1, 0)
            g.mav.command_long_send(1, 1, L.MAV_CMD_SET_MESSAGE_INTERVAL, 0, L.MAVLINK_MSG_ID_HIGHRES_IMU,
                                    -1, 0, 0, 0, 0, 0)
            for f in g.frames:
                client.sendto(f, peer)
            sent_requests = True
    th.join(timeout=300.0)
    client.close()
    rep, plan = result["rep"], result["plan"]
    assert not th.is_alive() and not rep.interrupted and not rep.closed
    assert rep.sent + rep.skipped == rep.planned                          # ran to its end
    assert rep.inbound_bad == 4 and rep.inbound_packets == 3 + 1 and rep.inbound_errors == 0
    assert rep.inbound_ignored == 0 and rep.send_errors == 0
    rec = read_tlog(tlog)
    assert len(rec) == rep.tlog_packets == rep.sent + rep.replies
    msgs = [m for _, m, _ in rec]
    kinds = Counter(m.get_type() for m in msgs)
    assert kinds["PARAM_VALUE"] == 7 and kinds["MISSION_COUNT"] == 1
    acks = [k for k, m in enumerate(msgs) if m.get_type() == "COMMAND_ACK"]
    assert [(msgs[k].command, msgs[k].result) for k in acks] == [(L.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                                 L.MAV_RESULT_ACCEPTED)]
    # HIGHRES_IMU stopped with the ACK, nothing else did, and the stream went on to its end
    after = msgs[acks[0]:]
    assert sum(m.get_type() == "HIGHRES_IMU" for m in after) == 0
    n_imu = sum(plan.tables[i].name == "HIGHRES_IMU" for i in plan.table)
    assert rep.skipped == n_imu - kinds["HIGHRES_IMU"] > 0
    assert rec[-1][0] == rec[0][0] + 12_000_000 and len(after) > 200
    # the client got the stream's packets, unaltered, in order
    assert len(got) > 200 and _in_order_within(got, [f for _, _, f in rec])


# ---------------------------------------------------------------------------
# whom the stream listens to: the peer, the allowed, nobody with --read-only
# ---------------------------------------------------------------------------

LISTEN_CFG = StreamConfig(duration_s=4.0, imu_rate_hz=50.0)


def _intruder_requests() -> list[bytes]:
    """What a third party sends: a message interval that would stop the IMU (the incident) and
    another that would stop the truth's attitude, a parameter write, the parameter list, a
    command and the mission list."""
    g = _GCS(250, 1)
    g.mav.command_long_send(1, 1, L.MAV_CMD_SET_MESSAGE_INTERVAL, 0, L.MAVLINK_MSG_ID_HIGHRES_IMU, -1, 0, 0, 0, 0, 0)
    g.mav.command_long_send(2, 1, L.MAV_CMD_SET_MESSAGE_INTERVAL, 0, L.MAVLINK_MSG_ID_ATTITUDE, -1, 0, 0, 0, 0, 0)
    g.mav.param_set_send(1, 1, b"TB_SPEED", 5.0, 9)
    g.mav.param_request_list_send(0, 0)
    g.mav.command_long_send(1, 1, L.MAV_CMD_REQUEST_MESSAGE, 0, L.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    g.mav.mission_request_list_send(1, 1, 0)
    return list(g.frames)


def _gcs_requests() -> list[bytes]:
    """The ground station's own: stop SCALED_PRESSURE, read TB_IMU_RATE."""
    g = _GCS()
    g.mav.command_long_send(1, 1, L.MAV_CMD_SET_MESSAGE_INTERVAL, 0, L.MAVLINK_MSG_ID_SCALED_PRESSURE,
                            -1, 0, 0, 0, 0, 0)
    g.mav.param_request_read_send(1, 1, b"TB_IMU_RATE", -1)
    return list(g.frames)


@pytest.fixture(scope="module")
def listen_ref(run_dir, tmp_path_factory):
    """The LISTEN_CFG stream at --speed 0: what a real-time stream with nothing answered writes."""
    p = tmp_path_factory.mktemp("listen") / "ref.tlog"
    stream_run(run_dir, LISTEN_CFG, to=None, speed=0, tlog=p)
    return p.read_bytes()


def _udpout_stream(run_dir, tlog, gcs, senders, **kw):
    """Stream LISTEN_CFG at 4x to ``gcs``; ``senders`` [(socket, frames)] send to the stream's
    port once it is open, before the first packet (the sender reads them at its first poll)."""
    def ready(plan, link):
        for sock, frames in senders:
            for f in frames:
                sock.sendto(f, ("127.0.0.1", link.local_port))
    return stream_run(run_dir, LISTEN_CFG, to=f"udpout:127.0.0.1:{gcs.getsockname()[1]}", speed=4.0,
                      tlog=tlog, on_ready=ready, **kw)[1]


def test_a_second_sender_changes_nothing(run_dir, listen_ref, tmp_path):
    """The incident: a third party on another port sends SET_MESSAGE_INTERVAL (and a parameter
    write, a command, ...) to the stream's port.  Nothing of it is read: the real-time .tlog
    is byte for byte the --speed 0 one, no reply goes anywhere, and the report counts the
    datagrams by sender.  The ground station's own requests in the same stream are honoured
    (SCALED_PRESSURE stops after its ACK, its parameter read is answered), the intruder's
    still are not (every HIGHRES_IMU packet sent)."""
    gcs, intruder = _udp(), _udp()
    bad = _intruder_requests()
    who = f"127.0.0.1:{intruder.getsockname()[1]}"

    rep = _udpout_stream(run_dir, tmp_path / "b.tlog", gcs, [(intruder, bad)])
    assert (tmp_path / "b.tlog").read_bytes() == listen_ref
    assert (rep.inbound_ignored, rep.ignored_from, rep.inbound_packets, rep.replies, rep.skipped) == \
        (len(bad), {who: len(bad)}, 0, 0, 0)
    assert rep.local.startswith("127.0.0.1:") and rep.peer == f"127.0.0.1:{gcs.getsockname()[1]}"
    assert _datagrams(intruder) == []                                    # it gets nothing either

    rep = _udpout_stream(run_dir, tmp_path / "c.tlog", gcs, [(intruder, bad), (gcs, _gcs_requests())])
    msgs = [m for _, m, _ in read_tlog(tmp_path / "c.tlog")]
    ref = [m for _, m, _ in read_tlog(listen_ref)]
    assert rep.inbound_ignored == len(bad) and rep.inbound_packets == 2
    assert rep.handled == {"COMMAND_LONG": 1, "PARAM_REQUEST_READ": 1} and rep.replies == 2
    replies = [m for m in msgs if m.get_type() in ("COMMAND_ACK", "PARAM_VALUE")]
    assert [(r.get_type(), r.get_srcSystem()) for r in replies] == [("COMMAND_ACK", 1), ("PARAM_VALUE", 1)]
    assert (replies[0].command, replies[0].result) == (L.MAV_CMD_SET_MESSAGE_INTERVAL, L.MAV_RESULT_ACCEPTED)
    assert (replies[1].param_id, replies[1].param_value) == ("TB_IMU_RATE", 50.0)
    k_ack = msgs.index(replies[0])
    assert not any(m.get_type() == "SCALED_PRESSURE" for m in msgs[k_ack:])
    counts, ref_counts = Counter(m.get_type() for m in msgs), Counter(m.get_type() for m in ref)
    assert rep.skipped == ref_counts["SCALED_PRESSURE"] - counts["SCALED_PRESSURE"] > 0
    for kind in ("HIGHRES_IMU", "ATTITUDE", "HEARTBEAT"):
        assert counts[kind] == ref_counts[kind] > 0, kind
    assert _datagrams(intruder) == []
    gcs.close()
    intruder.close()


def test_read_only_answers_nobody(run_dir, listen_ref, tmp_path):
    """--read-only: the ground station's own requests are read and counted, not answered and
    without effect (the .tlog is the --speed 0 one); the intruder's are ignored as ever."""
    gcs, intruder = _udp(), _udp()
    bad, mine = _intruder_requests(), _gcs_requests()
    rep = _udpout_stream(run_dir, tmp_path / "ro.tlog", gcs, [(intruder, bad), (gcs, mine)], read_only=True)
    assert (tmp_path / "ro.tlog").read_bytes() == listen_ref
    assert rep.read_only and rep.replies == 0 and rep.handled == {} and rep.skipped == 0
    assert rep.inbound_packets == len(mine) and rep.inbound_ignored == len(bad)
    assert _datagrams(intruder) == []
    gcs.close()
    intruder.close()


def test_an_allowed_sender_is_heard_and_answered(run_dir, tmp_path):
    """--allow 127.0.0.1:PORT: that sender's requests are honoured (its SET_MESSAGE_INTERVAL
    stops the IMU) and it gets the answers, exactly the replies the stream sent; the stream
    itself still goes to the peer only."""
    gcs, second = _udp(), _udp()
    tlog = tmp_path / "allow.tlog"
    rep = _udpout_stream(run_dir, tlog, gcs, [(second, _intruder_requests())],
                         allow=[f"127.0.0.1:{second.getsockname()[1]}"])
    rec = read_tlog(tlog)
    msgs = [m for _, m, _ in rec]
    assert rep.inbound_ignored == 0 and rep.inbound_packets == 6
    assert rep.handled == {"COMMAND_LONG": 3, "PARAM_SET": 1, "PARAM_REQUEST_LIST": 1, "MISSION_REQUEST_LIST": 1}
    acks = [m for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(L.MAV_CMD_SET_MESSAGE_INTERVAL, L.MAV_RESULT_ACCEPTED)] * 2 + \
        [(L.MAV_CMD_REQUEST_MESSAGE, L.MAV_RESULT_ACCEPTED)]
    assert not any(m.get_type() == "HIGHRES_IMU" for m in msgs[msgs.index(acks[0]):])
    # the allowed sender got the replies (1 x 7 params for each of the 2 vehicles, the rest 1 each)
    answers = _datagrams(second)
    assert len(answers) == rep.replies == 3 + 1 + 1 + 2 * 7 + 1
    assert _in_order_within(answers, [f for _, _, f in rec])
    assert Counter(new_parser().parse_buffer(a)[0].get_type() for a in answers) == {
        "COMMAND_ACK": 3, "AUTOPILOT_VERSION": 1, "PARAM_VALUE": 15, "MISSION_COUNT": 1}
    gcs.close()
    second.close()


def test_udpin_streams_to_its_first_peer(run_dir, listen_ref, tmp_path):
    """udpin on loopback: the first ground station's datagram starts the stream and makes it the
    peer; a second sender that comes later is neither heard nor streamed to."""
    gcs, intruder = _udp(), _udp()
    bad = _intruder_requests()

    def waiting(link):
        assert link.local_address.startswith("127.0.0.1:")
        hb = _GCS()
        hb.mav.heartbeat_send(6, 8, 0, 0, 4)
        gcs.sendto(hb.frames[-1], ("127.0.0.1", link.local_port))
        assert link.wait_peer(60.0) and link.peer == gcs.getsockname()
        for f in bad:                       # now that the ground station is the peer
            intruder.sendto(f, ("127.0.0.1", link.local_port))

    tlog = tmp_path / "udpin.tlog"
    _, rep = stream_run(run_dir, LISTEN_CFG, to="udpin:127.0.0.1:0", speed=4.0, tlog=tlog, on_wait=waiting)
    assert tlog.read_bytes() == listen_ref
    assert rep.peer == f"127.0.0.1:{gcs.getsockname()[1]}" and rep.inbound_packets == 1
    assert rep.inbound_ignored == len(bad) and rep.replies == 0 and rep.unsent == 0
    got = _datagrams(gcs)
    assert got and _in_order_within(got, [f for _, _, f in read_tlog(tlog)])
    assert _datagrams(intruder) == []
    gcs.close()
    intruder.close()


def test_tcpin_stream_is_complete_and_takes_one_client(run_dir, listen_ref, tmp_path):
    """tcpin in real time: the ground station receives every byte the stream sent (TCP cannot
    drop, so this completeness check holds on a loaded machine), its request over the same
    connection is honoured, and a second client is refused once the first is connected."""
    g = _GCS()
    g.mav.command_long_send(1, 1, L.MAV_CMD_SET_MESSAGE_INTERVAL, 0, L.MAVLINK_MSG_ID_SCALED_PRESSURE,
                            -1, 0, 0, 0, 0, 0)
    box = {"data": bytearray()}

    def reader(sock, port):
        sock.settimeout(300.0)              # a hang guard
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                return
            if not box["data"]:             # connected and streaming: the listener is closed
                try:
                    socket.create_connection(("127.0.0.1", port), timeout=60).close()
                    box["second"] = "connected"
                except ConnectionRefusedError:
                    box["second"] = "refused"
            box["data"] += chunk

    def waiting(link):
        s = socket.create_connection(("127.0.0.1", link.local_port), timeout=60)
        s.sendall(g.frames[-1])
        box["sock"] = s
        box["thread"] = threading.Thread(target=reader, args=(s, link.local_port))
        box["thread"].start()

    tlog = tmp_path / "tcp.tlog"
    _, rep = stream_run(run_dir, LISTEN_CFG, to="tcpin:127.0.0.1:0", speed=4.0, tlog=tlog, on_wait=waiting)
    box["thread"].join(timeout=300.0)
    client = box["sock"].getsockname()
    box["sock"].close()
    rec = read_tlog(tlog)
    assert bytes(box["data"]) == b"".join(f for _, _, f in rec)         # every byte, in order
    assert box["second"] == "refused"
    assert rep.peer == f"127.0.0.1:{client[1]}" and rep.local.startswith("127.0.0.1:")
    assert rep.inbound_packets == 1 and rep.replies == 1 and rep.inbound_ignored == 0 and not rep.closed
    msgs = [m for _, m, _ in rec]
    (ack,) = [m for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert (ack.command, ack.result) == (L.MAV_CMD_SET_MESSAGE_INTERVAL, L.MAV_RESULT_ACCEPTED)
    assert not any(m.get_type() == "SCALED_PRESSURE" for m in msgs[msgs.index(ack):])
    ref = Counter(m.get_type() for _, m, _ in read_tlog(listen_ref))
    assert Counter(m.get_type() for m in msgs)["HIGHRES_IMU"] == ref["HIGHRES_IMU"]


# ---------------------------------------------------------------------------
# CLI input errors, mission file as SOURCE
# ---------------------------------------------------------------------------

def test_cli_input_errors(run_dir, tmp_path, capsys):
    partial = tmp_path / "partial"
    partial.mkdir()
    for f in ("truth.parquet", "run.json"):
        shutil.copy(run_dir / f, partial / f)
    cases = [
        ([str(partial)], "missing nav.parquet, imu.parquet, gnss.parquet, baro.parquet, airspeed.parquet"),
        ([str(tmp_path / "nope")], "not a run directory or a mission .toml"),
        ([str(run_dir), "--to", "udp:127.0.0.1:14550"], "--to: 'udp:127.0.0.1:14550' is not a MAVLink address"),
        ([str(run_dir), "--to", "udpout:127.0.0.1:99999"], "port 99999 is out of range"),
        ([str(run_dir), "--speed", "-2"], "--speed: -2 is out of range"),
        ([str(run_dir), "--speed", "nan"], "--speed: nan is out of range"),
        ([str(run_dir), "--speed", "0"], "give --tlog FILE"),
        ([str(run_dir), "--speed", "0", "--tlog", "x.tlog", "--to", "udpout:127.0.0.1:1"], "--speed 0 writes only"),
        ([str(run_dir), "--duration", "-5"], "--duration: -5 s is out of range"),
        ([str(run_dir), "--nav-rate", "30"], "--nav-rate: 30 Hz is not the run's IMU rate 200 Hz divided"),
        ([str(run_dir), "--nav-rate", "20"], f"--nav-rate: 20 Hz is not a rate of {run_dir / 'nav.parquet'}, "
                                             "written at 10 Hz (allowed: 10 Hz divided by a whole number"),
        ([str(run_dir), "--imu-rate", "0"], "--imu-rate: 0 Hz is out of range"),
        ([str(run_dir), "--platform", "kalman"], "--platform: 'kalman' is not a solution"),
        ([str(run_dir), "--speed", "0", "--tlog", str(tmp_path / "no" / "x.tlog")], "--tlog"),
        ([str(run_dir), "--hil-eph", "m"], "invalid choice"),
        ([str(run_dir), "--allow", "127.0.0.1:x"], "--allow: '127.0.0.1:x': port 'x' is not a number"),
        ([str(run_dir), "--to", "udpin:127.0.0.1:14550", "--bind", "127.0.0.1"],
         "--bind: 127.0.0.1: a listening link binds the HOST of --to"),
        ([str(run_dir), "--to", "tcp:127.0.0.1:5760", "--allow", "127.0.0.1"], "--allow: a tcp: link has its one peer"),
        ([str(run_dir), "--speed", "0", "--tlog", "x.tlog", "--allow", "127.0.0.1"], "--allow: --speed 0 writes only"),
        ([str(run_dir), "--speed", "0", "--tlog", "x.tlog", "--bind", "127.0.0.1"], "--bind: --speed 0 writes only"),
        ([str(run_dir), "--bind", "999.0.0.1"], "--bind: cannot resolve host '999.0.0.1'"),
    ]
    for argv, msg in cases:
        try:
            rc = cli.main(["stream", *argv])
        except SystemExit as e:             # argparse's own errors (the CLI's parser: exit 2)
            rc = e.code
        err = capsys.readouterr().err
        assert rc == 2 and msg in err, (argv, rc, err)


def test_decimated_run_streams_as_the_full_rate_one(run_result, run_dir, tmp_path):
    """nav.parquet at 10 Hz (the default) and at the full 200 Hz stream the same packets at
    any nav rate the decimated file holds (10 and 5 Hz), but for the master's mode-switch
    STATUSTEXT: the same switches, at the decimated file's row (up to 0.1 s later) instead of
    the IMU row; a faster nav rate needs the full file."""
    from testbed.pipeline import write_run
    full = tmp_path / "full"
    write_run(run_result, full, nav_rate_hz="full")
    n = len(pd.read_parquet(full / "nav.parquet", columns=["t_s"]))
    assert n == len(run_result.run.t_s) and len(pd.read_parquet(run_dir / "nav.parquet", columns=["t_s"])) == -(-n // 20)
    for rate in ("10", "5"):
        tlogs = []
        for d in (run_dir, full):
            p = tmp_path / f"{d.name}-{rate}.tlog"
            assert cli.main(["stream", str(d), "--speed", "0", "--tlog", str(p), "--duration", "40",
                             "--nav-rate", rate, "--platform", "all", "--hil"]) == 0
            tlogs.append(read_tlog(p))
        # repr: a NaN field (an accuracy before alignment) equals itself
        other = [[(ts, m.get_srcSystem(), repr(m.to_dict())) for ts, m, _ in rec if m.get_type() != "STATUSTEXT"]
                 for rec in tlogs]
        assert len(other[0]) > 20000 and other[0] == other[1], rate
        texts = [[(ts, m.text) for ts, m, _ in rec if m.get_type() == "STATUSTEXT"] for rec in tlogs]
        assert [x for _, x in texts[0]] == [x for _, x in texts[1]]
        assert all(0 <= a - b < 100_000 for (a, _), (b, _) in zip(*texts))
    p = tmp_path / "fast.tlog"
    assert cli.main(["stream", str(full), "--speed", "0", "--tlog", str(p), "--duration", "20",
                     "--nav-rate", "50"]) == 0
    ms = [m.time_boot_ms for _, m, _ in read_tlog(p) if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1]
    assert len(ms) > 500 and set(np.diff(ms)) == {20}


class _Lines:
    """A stand-in for sys.stderr that another thread can read while the CLI writes to it."""

    def __init__(self):
        self.parts = []

    def write(self, text):
        self.parts.append(text)
        return len(text)

    def flush(self):
        pass

    def text(self) -> str:
        return "".join(list(self.parts))


def test_cli_listening_stream_with_allow_list_read_only(run_dir, capsys, monkeypatch):
    """testbed stream --to udpin:127.0.0.1:PORT --allow 127.0.0.1:GCS --read-only --json: a
    sender not on the list neither becomes the peer nor is heard (counted by address in the
    JSON), the allowed ground station gets the stream and no answers."""
    port = _free_udp_port()
    gcs, intruder = _udp(), _udp()
    res = {}
    argv = ["stream", str(run_dir), "--to", f"udpin:127.0.0.1:{port}", "--allow", f"127.0.0.1:{gcs.getsockname()[1]}",
            "--read-only", "--speed", "4", "--duration", "2", "--imu-rate", "50", "--json"]
    stderr = _Lines()
    monkeypatch.setattr(sys, "stderr", stderr)
    th = threading.Thread(target=lambda: res.update(rc=cli.main(argv)))
    th.start()
    deadline = time.monotonic() + 300.0                 # hang guard
    while "waiting for a peer" not in stderr.text():    # printed once the socket is bound
        assert th.is_alive() and time.monotonic() < deadline, stderr.text()
        time.sleep(0.05)
    err = stderr.text()
    assert f"listening on 127.0.0.1:{port} at 4x (answering nothing: --read-only)" in err
    hb = _GCS()
    hb.mav.heartbeat_send(6, 8, 0, 0, 4)
    intruder.sendto(hb.frames[-1], ("127.0.0.1", port))
    gcs.sendto(hb.frames[-1], ("127.0.0.1", port))
    th.join(timeout=300.0)
    assert not th.is_alive() and res["rc"] == 0
    d = json.loads(capsys.readouterr().out)
    assert d["peer"] == f"127.0.0.1:{gcs.getsockname()[1]}" and d["local"] == f"127.0.0.1:{port}"
    assert d["read_only"] is True and d["replies"] == 0 and d["inbound_packets"] == 1
    assert d["inbound_ignored"] == 1 and d["ignored_from"] == {f"127.0.0.1:{intruder.getsockname()[1]}": 1}
    assert d["sent"] == d["planned"] > 0 and _datagrams(gcs) and _datagrams(intruder) == []
    gcs.close()
    intruder.close()


def test_cli_udpout_bind_and_summary(run_dir, capsys):
    """--bind 127.0.0.1:PORT puts udpout's reply socket there; the summary names what was heard."""
    gcs = _udp()
    port = _free_udp_port()
    assert cli.main(["stream", str(run_dir), "--to", f"udpout:127.0.0.1:{gcs.getsockname()[1]}", "--bind",
                     f"127.0.0.1:{port}", "--speed", "8", "--duration", "2", "--imu-rate", "50"]) == 0
    out, err = capsys.readouterr()
    assert f"from 127.0.0.1:{port} at 8x (hearing only the peer)" in err
    assert "inbound: 0 packets, 0 malformed, 0 ignored from others; answered nothing with 0 packets" in out
    gcs.close()


def test_mission_file_as_source(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mission = REPO / "missions" / "maneuvering.toml"
    assert cli.main(["stream", str(mission), "--speed", "0", "--tlog", "m.tlog", "--duration", "10"]) == 0
    assert (tmp_path / "runs" / "maneuvering-book-mems-s1" / "nav.parquet").is_file()
    msgs = [m for _, m, _ in read_tlog(tmp_path / "m.tlog")]
    assert sum(m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1 for m in msgs) == 31  # 7..10 s


# ---------------------------------------------------------------------------
# MAVProxy, a real ground station, in real time
# ---------------------------------------------------------------------------

def _port_taken(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def _read_log(path) -> list:
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while True:
        x = m.recv_match()
        if x is None:
            return out
        out.append(x)


def test_mavproxy_receives_a_real_time_stream(run, tmp_path):
    """MAVProxy --daemon as the ground station (udpin on loopback) of a 16 s real-time stream:
    it detects both vehicles, fetches the parameters (it is heard: its replies come from the
    stream's target), and logs the stream's packets unaltered with the run's values.  No
    timing or loss figure is asserted (those are bench/mavlink_bench.py's)."""
    port = _free_udp_port()
    gcs_dir = tmp_path / "gcs"
    gcs_dir.mkdir()
    out = open(tmp_path / "mavproxy.out", "w")
    proc = subprocess.Popen([sys.executable, str(BIN / "mavproxy.py"), "--master", f"udpin:127.0.0.1:{port}",
                             "--daemon", "--logfile", "gcs.tlog", "--state-basedir", str(gcs_dir),
                             # flushlogs: every packet reaches its .tlog before the SIGINT;
                             # param_ftp off: it fetches the parameters with PARAM_REQUEST_LIST at
                             # once, not after its MAVLink FTP attempt times out (~10 s)
                             "--cmd", "set flushlogs True; set param_ftp False"],
                            cwd=gcs_dir, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                            **popen_die_with_parent())      # gone with this process, even if it is killed
    try:
        deadline = time.monotonic() + 300.0         # a hang guard: a loaded machine starts it slowly
        while not (_port_taken(port) and (gcs_dir / "gcs.tlog").exists()):
            assert proc.poll() is None, (tmp_path / "mavproxy.out").read_text()
            assert time.monotonic() < deadline, "MAVProxy did not start listening"
            time.sleep(0.1)
        time.sleep(0.5)
        plan, rep = stream_run(run.run_dir, StreamConfig(duration_s=16.0, imu_rate_hz=100.0),
                               to=f"udpout:127.0.0.1:{port}", speed=1.0, tlog=tmp_path / "ours.tlog")
        time.sleep(1.0)                     # let MAVProxy's log writer catch up
        proc.send_signal(signal.SIGINT)     # one SIGINT: MAVProxy's clean shutdown in --daemon mode
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        out.close()
    text = (tmp_path / "mavproxy.out").read_text()
    assert "Detected vehicle 1:1" in text and "Detected vehicle 2:1" in text, text
    assert rep.replies > 0 and rep.handled.get("COMMAND_LONG", 0) > 0   # MAVProxy asked, was answered
    # MAVProxy fetched the parameters
    parm = dict(line.split()[:2] for line in (gcs_dir / "mav.parm").read_text().splitlines() if line.strip())
    assert float(parm["TB_IMU_RATE"]) == 100.0 and float(parm["TB_SPEED"]) == 1.0 and len(parm) == 7

    # MAVProxy's answers came from the address it listens on: the stream's peer, heard
    assert rep.inbound_ignored == 0 and rep.peer == f"127.0.0.1:{port}"
    logged = [m for m in _read_log(gcs_dir / "gcs.tlog") if m.get_srcSystem() in (1, 2)]
    sent = rep.sent + rep.replies
    assert sent == rep.tlog_packets and rep.sent == len(plan) == rep.planned
    # what MAVProxy logged is what the stream sent, unaltered and in order, and its packet
    # values are the run's.  How many arrived is not asserted: on a loaded machine MAVProxy
    # may fall behind and its socket drop datagrams (loss and pacing at real time are
    # bench/mavlink_bench.py's figures; completeness is test_tcpin_stream_is_complete...)
    ours = [f for _, _, f in read_tlog(tmp_path / "ours.tlog")]
    assert _in_order_within([bytes(m.get_msgbuf()) for m in logged], ours)
    assert sum(m.get_type() == "HIGHRES_IMU" for m in logged) > 0
    assert check_track(run, logged, 1, "master") > 0
    assert check_track(run, logged, 2, "truth") > 0


def test_a_recorded_magnetometer_is_streamed(run_dir, tmp_path):
    """A run directory with mag.parquet (testbed sense --mag): HIGHRES_IMU and HIL_SENSOR carry
    its samples (uT -> gauss) with the mag bits at its 50 Hz, SYS_STATUS reports the sensor."""
    import pandas as pd
    from testbed.stream.hil import ideal_mag
    d = tmp_path / "with-mag"
    d.mkdir()
    for f in run_dir.iterdir():
        (d / f.name).symlink_to(f)
    run = load_run(d)
    t, b = ideal_mag(run.truth)
    b = b + np.array([5.0, -3.0, 2.0])                        # a hard-iron offset, uT
    pd.DataFrame({"t_s": t, "mx_uT": b[:, 0], "my_uT": b[:, 1], "mz_uT": b[:, 2]}).to_parquet(d / "mag.parquet")
    p = tmp_path / "mag.tlog"
    stream_run(d, StreamConfig(duration_s=2.0, hil=True), to=None, speed=0, tlog=p)
    msgs = [m for _, m, _ in read_tlog(p)]
    for kind in ("HIGHRES_IMU", "HIL_SENSOR"):
        ms = [m for m in msgs if m.get_type() == kind]
        fresh = [m for m in ms if m.fields_updated & 0x1C0 == 0x1C0]
        assert len(fresh) == 101                               # 0..2 s at 50 Hz
        # the latest sample at each packet's time (the first packet, at 5 ms, carries t=0's)
        k = np.floor(np.array([m.time_usec for m in fresh]) * 1e-6 * 50.0 + 1e-6).astype(int)
        got = np.array([[m.xmag, m.ymag, m.zmag] for m in fresh])
        assert np.allclose(got, b[k] / 100.0, rtol=1e-6)
    ss = [m for m in msgs if m.get_type() == "SYS_STATUS"]
    assert all(m.onboard_control_sensors_present & L.MAV_SYS_STATUS_SENSOR_3D_MAG for m in ss)


def test_stream_json_is_strict(run_dir, tmp_path, capsys):
    """`testbed stream --json` at --speed 0 has no lateness figures: null, not NaN."""
    assert cli.main(["stream", str(run_dir), "--speed", "0", "--tlog", str(tmp_path / "j.tlog"), "--duration", "2",
                     "--json"]) == 0

    def strict(c):
        raise ValueError(f"not JSON: {c}")
    d = json.loads(capsys.readouterr().out, parse_constant=strict)
    assert d["sent"] == d["planned"] > 0 and d["late_p50_ms"] is None and d["late_max_ms"] is None


# ---------------------------------------------------------------------------
# MAVSDK (the native MAVSDK-Python 4.x), a client library, in real time
# ---------------------------------------------------------------------------

def _with_mag(run_dir, d):
    """A copy of the run directory (symlinks) with a recorded magnetometer (mag.parquet, as
    `testbed sense --mag` writes it): MAVSDK 4.x takes the magnetometer's calibration from
    SYS_STATUS's MAG bit only, so only a vehicle that has one can be "all ok" to it."""
    from testbed.stream.hil import ideal_mag
    d.mkdir()
    for f in run_dir.iterdir():
        (d / f.name).symlink_to(f)
    t, b = ideal_mag(load_run(d).truth)
    pd.DataFrame({"t_s": t, "mx_uT": b[:, 0], "my_uT": b[:, 1], "mz_uT": b[:, 2]}).to_parquet(d / "mag.parquet")
    return d


def _subsequence(got, sent) -> bool:
    it = iter(sent)
    return all(any(x == y for y in it) for x in got)


def _runs_of(xs) -> list:
    return [x for k, x in enumerate(xs) if k == 0 or x != xs[k - 1]]


def test_mavsdk_reads_the_vehicles(run, run_dir, tmp_path):
    """MAVSDK 4.x (pip `mavsdk`, the native library, no mavsdk_server) as a ground-station
    client of an 18 s stream at twice real time: it discovers the master (1) and truth (2)
    vehicles and reads back the run's values: the flight mode names (MANUAL until the master
    is aligned, then its detected mode: ACRO in the maneuver, POSCTL in smooth flight with a
    fix; the truth MISSION), health_all_ok (false until aligned with a fix, then true),
    the battery (the modelled pack's voltage, current, remaining charge), in-air, GPS info
    (satellites and fix type of the receiver's epochs) and the position (each a row of
    nav.parquet or the truth, to its degE7/mm quantisation).  Which packets arrive is not
    asserted beyond "some of each" (a loaded machine may drop datagrams): every value read
    must be one the run sent, in the order sent."""
    from conftest import import_or_need
    mavsdk = import_or_need("mavsdk", minversion="4")
    from mavsdk.plugins.telemetry import Telemetry
    from pymavlink import mavutil

    from testbed.stream.status import BATTERY
    d = _with_mag(run_dir, tmp_path / "mag-run")
    port = _free_udp_port()
    cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    got: dict = {}
    lock = threading.Lock()

    def keep(sysid, name):
        def cb(value, _ud=None):
            with lock:
                got.setdefault((sysid, name), []).append(value)
        return cb

    result = {}
    tels = {}

    def subscribe(m):
        for s in m.get_systems():
            sid = s.get_system_id()
            if sid in (1, 2) and sid not in tels:
                tels[sid] = t = Telemetry(s)
                for name in ("flight_mode", "health_all_ok", "health", "battery", "in_air", "landed_state",
                             "gps_info", "position"):
                    getattr(t, "subscribe_" + name)(keep(sid, name))

    with mavsdk.Mavsdk(cfg) as m:
        assert m.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
        # discovery first, on short warm-up streams (as many as a loaded machine needs, at
        # most 10: a hang guard counted in streams, not seconds), so the stream under test
        # does not race the client's discovery
        for _ in range(10):
            th = threading.Thread(target=stream_run, args=(d, StreamConfig(duration_s=4.0)),
                                  kwargs={"to": f"udpout:127.0.0.1:{port}", "speed": 2.0})
            th.start()
            while th.is_alive():
                subscribe(m)
                th.join(timeout=0.05)
            subscribe(m)
            if len(tels) == 2:
                break
        assert sorted(tels) == [1, 2]
        time.sleep(0.5)                              # the warm-up's last callbacks
        with lock:
            got.clear()                              # only the stream under test is read back
        th = threading.Thread(target=lambda: result.update(out=stream_run(
            d, StreamConfig(duration_s=18.0), to=f"udpout:127.0.0.1:{port}", speed=2.0, tlog=tmp_path / "s.tlog")))
        th.start()
        th.join()
        time.sleep(0.5)                              # the last callbacks
        for t in tels.values():
            t.destroy()
    assert "out" in result
    plan, rep = result["out"]
    assert rep.sent == rep.planned and rep.send_errors == 0
    sent = [m for _, m, _ in read_tlog(tmp_path / "s.tlog")]

    def sent_of(kind, sysid):
        return [m for m in sent if m.get_type() == kind and m.get_srcSystem() == sysid]

    # flight mode: the names MAVProxy shows for the same heartbeats, in their order
    for sysid, last in ((1, "POSCTL"), (2, "MISSION")):
        names = [mavutil.mode_string_v10(h) for h in sent_of("HEARTBEAT", sysid)]
        modes = [f.name for f in got[(sysid, "flight_mode")]]
        assert _subsequence(_runs_of(modes), _runs_of(names)), (modes, names)
        assert modes[-1] == names[-1] == last
    assert _runs_of([mavutil.mode_string_v10(h) for h in sent_of("HEARTBEAT", 1)]) == ["MANUAL", "ACRO", "POSCTL"]

    # health: the master is not all ok before it is aligned, all ok once it is (GPS fix, a
    # magnetometer, home); the truth from the start
    ok = got[(1, "health_all_ok")]      # (subscribed once discovered: maybe after the alignment)
    assert ok[-1] is True and _runs_of(ok) in ([False, True], [True])
    h = got[(1, "health")][-1]
    assert (h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok and h.is_magnetometer_calibration_ok
            and h.is_global_position_ok and h.is_local_position_ok and h.is_home_position_ok)
    assert got[(2, "health_all_ok")][-1] is True

    # battery: BATTERY_STATUS's pack (3 cells, each in whole mV) at its whole seconds
    k = np.arange(19.0)
    volts = {round(3 * round(float(BATTERY.cell_v(x)) * 1000) * 1e-3, 3) for x in k}
    left = {round(float(BATTERY.remaining(x)) * 100) for x in k}
    for sysid in (1, 2):
        bs = [b for b in got[(sysid, "battery")] if b.battery_function != 0]     # BATTERY_STATUS's
        assert bs and all(round(b.voltage_v, 3) in volts and b.remaining_percent in left for b in bs)
        assert all(b.current_battery_a == pytest.approx(1.2, abs=1e-6) for b in bs)
        assert 12.5 < bs[-1].voltage_v <= 12.6

    # in the air: the truth from the start, the master once its ground detection runs (aligned)
    assert set(got[(2, "in_air")]) == {True}
    assert got[(1, "in_air")][-1] is True and _runs_of(got[(1, "in_air")]) in ([False, True], [True])
    assert got[(1, "landed_state")][-1].name == "IN_AIR"

    # GPS info of the receiver's epochs delivered in those 18 s
    g = run.gnss[run.gnss["t_avail_s"].to_numpy() <= 18.0]
    epochs = set(zip(g["num_sats"].astype(int), g["fix_type"].astype(int)))
    gi = got[(1, "gps_info")]
    assert gi and all((x.num_satellites, int(x.fix_type)) in epochs for x in gi)
    assert int(gi[-1].fix_type) == 3 and gi[-1].num_satellites >= 6

    # position: each one a row of the master's solution (nav.parquet) or of the truth
    for sysid, lat, lon, alt in ((1, run.nav["master.lat_rad"], run.nav["master.lon_rad"], run.nav["master.alt_m"]),
                                 (2, run.truth["lat_rad"], run.truth["lon_rad"], run.truth["alt_m"])):
        key = {(int(a), int(b)): c for a, b, c in zip(np.round(np.degrees(lat.to_numpy()) * 1e7),
                                                     np.round(np.degrees(lon.to_numpy()) * 1e7), alt.to_numpy())
               if np.isfinite(c)}
        ps = got[(sysid, "position")]
        assert len(ps) > 10
        for p in ps:
            a = key[(round(p.latitude_deg * 1e7), round(p.longitude_deg * 1e7))]
            assert p.absolute_altitude_m == pytest.approx(a, abs=1e-3)
            assert p.relative_altitude_m == pytest.approx(a - plan.home[2], abs=1e-3)
