"""testbed replay (issue 14): the readers on logs in their real formats, written by our own
writers (testbed export --format ardupilot-bin|ulog|kfgins) from a simulated flight whose truth
is known; the record of replay.json under injected faults; bad logs refused with exit 2.

Two kinds of log:

* :func:`synthetic_sensed_run`: a run directory from the analytic truth of
  :func:`helpers.synthetic_truth` with a perfect IMU and 1 Hz GNSS (no flight, no
  navigation): cheap, for the readers' record and the bad-log cases;
* the module fixture ``flown``: a 70 s flight (cached truth), sensed with consumer-mems
  at 50 Hz and a magnetometer, exported in the three formats and replayed (this is what
  costs time: one navigation per format).
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from helpers import LOG_NAMES, bin_without, standing_sensed_run, synthetic_log, synthetic_sensed_run
from testbed import cli
from testbed.errors import InputError
from testbed.io.export import export_run
from testbed.replay import read_log

MISSION = """name = "replay-short"
description = "straight, 90 deg turn at 30 deg bank, straight: a short flight for testbed replay"
aircraft = "c172x"
imu_rate_hz = 50

[start]
lat_deg = 47.0
lon_deg = 8.0
heading_deg = 0.0
ground_alt_m = 400.0
alt_m = 1500.0

[[segments]]
type = "straight"
duration_s = 30.0

[[segments]]
type = "turn"
to_heading_deg = 90.0
bank_deg = 30.0

[[segments]]
type = "straight"
duration_s = 15.0
"""
# ---------------------------------------------------------------------------
# synthetic (analytic) runs: the readers' record and the bad logs
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("fmt", ["ulog", "ardupilot-bin"])
def test_reader_reads_the_streams_written(tmp_path, fmt):
    """The increments, fixes and reference read back to the rounding of the log's fields
    (float32 increments; DataFlash Lat/Lng 1e-7 deg, Alt cm), on t_s from 0."""
    log = synthetic_log(tmp_path, fmt)
    rec = read_log(log)
    imu = pd.read_parquet(tmp_path / "run" / "imu.parquet")
    # timestamps are integer microseconds
    np.testing.assert_allclose(rec.imu["t_s"].to_numpy(), imu["t_s"].to_numpy(), rtol=0, atol=0.5e-6)
    for c in ("dthx_rad", "dthz_rad", "dvz_mps"):
        want = imu[c].to_numpy()
        want32 = want.astype(np.float32).astype(np.float64)
        # row 0 owns no interval: the reader zeroes it
        assert np.array_equal(rec.imu[c].to_numpy()[1:], want32[1:]), c
    g = pd.read_parquet(tmp_path / "run" / "gnss.parquet")
    fixes = rec.gnss[rec.gnss["fix_type"] > 0] if "fix_type" in rec.gnss else rec.gnss
    assert len(fixes) == len(g)
    np.testing.assert_allclose(fixes["t_s"], g["t_s"], atol=1.5e-3)       # GPA.SMS: ms
    np.testing.assert_allclose(np.degrees(fixes["lat_rad"]), np.degrees(g["lat_rad"]), atol=0.6e-7)
    np.testing.assert_allclose(fixes["alt_m"], g["alt_m"], atol=0.006)
    np.testing.assert_allclose(fixes[["vn_mps", "ve_mps", "vd_mps"]], g[["vn_mps", "ve_mps", "vd_mps"]], atol=1e-4)
    # eph = hypot(sigma_n, sigma_e) back to per-axis sigma; DataFlash HAcc/VAcc in cm
    np.testing.assert_allclose(fixes[["sigma_n_m", "sigma_e_m", "sigma_d_m"]].to_numpy(),
                               np.tile([1.5, 1.5, 3.0], (len(g), 1)), atol=0.01)
    truth = pd.read_parquet(tmp_path / "run" / "truth.parquet")
    assert rec.reference_info["kind"] == "autopilot-ekf"
    ref = rec.reference
    k = np.searchsorted(truth["t_s"].to_numpy(), ref["t_s"].to_numpy())
    assert len(ref) >= 20 * 50 - 1
    np.testing.assert_allclose(ref["roll_rad"], truth["roll_rad"].to_numpy()[k], atol=1e-5)
    np.testing.assert_allclose(ref["vn_mps"], truth["vn_mps"].to_numpy()[k], atol=1e-4)
    r = rec.record
    assert r["imu"]["rate_hz"] == pytest.approx(100.0)
    assert r["imu"]["gaps"]["count"] == 0 and r["imu"]["repairs"] == []
    assert r["gnss"]["rate_hz"] == pytest.approx(1.0) and r["gnss"]["fixes"] == len(g)
    assert r["gnss"]["sigma_source"] == "receiver accuracy"
    # the magnetometer: ULog in gauss (float32), DataFlash in integer mGauss (0.1 uT)
    mag = pd.read_parquet(tmp_path / "run" / "mag.parquet")
    assert r["mag"]["rate_hz"] == pytest.approx(50.0) and len(rec.mag) == len(mag)
    np.testing.assert_allclose(rec.mag[["mx_uT", "my_uT", "mz_uT"]], mag[["mx_uT", "my_uT", "mz_uT"]],
                               atol=1e-4 if fmt == "ulog" else 0.05 + 1e-9)


def test_kfgins_export_reads_back(flown):
    """The KF-GINS export (imu.txt, gnss_vel.txt, baro.txt, truth.nav) of the flown run reads
    back as its sensed streams, with the .nav as the truth reference."""
    root, run, logs = flown
    rec = read_log(logs["kfgins"])
    imu = pd.read_parquet(run / "imu.parquet")
    g = pd.read_parquet(run / "gnss.parquet")
    g = g[g["fix_type"] > 0]
    assert len(rec.imu) == len(imu) and len(rec.gnss) == len(g)
    # times on whole nanoseconds of the text: testbed run's own, exactly
    assert np.array_equal(rec.imu["t_s"].to_numpy(), imu["t_s"].to_numpy() - imu["t_s"].iloc[0])
    assert np.array_equal(rec.gnss["t_s"].to_numpy(), g["t_s"].to_numpy())
    # the receiver's delivery (0.11 s after the epoch) from gnss_vel.txt's 14th column
    assert np.array_equal(rec.gnss["t_avail_s"].to_numpy(), g["t_avail_s"].to_numpy())
    assert np.allclose(rec.gnss["t_avail_s"] - rec.gnss["t_s"], 0.11, rtol=0, atol=1e-9)
    row = (root / "kfgins" / "gnss_vel.txt").read_text().splitlines()[0].split()
    assert len(row) == 14 and len((root / "kfgins" / "gnss.txt").read_text().splitlines()[0].split()) == 7
    np.testing.assert_allclose(rec.imu[["dthx_rad", "dvz_mps"]].to_numpy()[1:],
                               imu[["dthx_rad", "dvz_mps"]].to_numpy()[1:], rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(rec.gnss[["vn_mps", "ve_mps", "vd_mps"]], g[["vn_mps", "ve_mps", "vd_mps"]], atol=1e-6)
    np.testing.assert_allclose(rec.gnss["alt_m"], g["alt_m"], atol=1e-6)
    assert rec.reference_info["kind"] == "truth" and "truth.nav" in rec.reference_info["source"]
    assert rec.baro is not None and len(rec.baro) == len(pd.read_parquet(run / "baro.parquet"))


# -- the in-motion alignment replay falls back to ----------------------------

@pytest.fixture(scope="module")
def turning():
    """Streams of the analytic 20 s flight (30 deg bank turn over 5..15 s): perfect IMU at
    100 Hz, 1 Hz fixes, and the truth."""
    from helpers import synthetic_truth
    from testbed.io.schema import DTHETA_COLS, DV_COLS
    truth, _ = synthetic_truth(20.0, 100.0)
    imu = truth[["t_s", *DTHETA_COLS, *DV_COLS]].assign(sat_flags=np.uint8(0))
    g = truth.iloc[::100][["t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps"]].reset_index(drop=True)
    g = g.assign(fix_type=3, sigma_n_m=1.0, sigma_e_m=1.0, sigma_d_m=2.0)
    return imu, g, truth


@pytest.mark.parametrize("heading", ["given", "track"])
def test_in_motion_alignment_levels_in_a_turn(turning, heading):
    """Mid-turn (30 deg bank, 60 m/s), where neither the ground nor the air alignment has a
    window: the accelerometer level, resolved in the epoch's body frame through the turn
    (5.4 deg/s) with the GNSS acceleration (a 2 s chord of 1 Hz velocities) removed, finds
    bank and pitch to 0.1 deg (measured 0.016 / 0.001 deg; in level flight 0.04 deg, the
    Coriolis term the analytic truth leaves out; before the in-motion alignment kept the
    turn, pitch was 3.1 deg off here), the heading is the one given or the GNSS track (no
    wind, no crab), with the stated sigmas."""
    import math
    from testbed.nav.alignment import GIVEN_SIGMA_RPY_RAD, IN_MOTION_TRACK_SIGMA_RAD, align
    from testbed.rotations import euler_from_quat
    imu, g, truth = turning
    psi_true = float(np.interp(8.0, truth["t_s"], np.unwrap(truth["yaw_rad"])))
    kw = {"initial_heading_rad": psi_true} if heading == "given" else {}
    a = align(imu, g, mode="in-motion", t_align_s=6.0, window_s=2.0, **kw)
    assert a.mode == "in-motion" and a.t_s == pytest.approx(8.0)
    r, p, y = (float(x) for x in euler_from_quat(a.q_nb))
    k = int(np.searchsorted(truth["t_s"].to_numpy(), a.t_s))
    assert abs(math.degrees(r) - 30.0) < 0.1 < math.degrees(a.sigma_rpy_rad[0])
    assert abs(math.degrees(p - truth["pitch_rad"].iloc[k])) < 0.1
    assert abs(math.degrees(np.angle(np.exp(1j * (y - psi_true))))) < (1e-6 if heading == "given" else 0.5)
    assert a.sigma_rpy_rad[2] == pytest.approx(GIVEN_SIGMA_RPY_RAD[2] if heading == "given"
                                               else IN_MOTION_TRACK_SIGMA_RAD)
    assert a.lat_rad == pytest.approx(g["lat_rad"].iloc[8], abs=1e-12)


def test_in_motion_alignment_takes_a_given_attitude_and_needs_a_heading(turning):
    from testbed.nav.alignment import AlignmentError, align
    imu, g, truth = turning
    q = truth[["qw", "qx", "qy", "qz"]].iloc[800].to_numpy()
    a = align(imu, g, mode="in-motion", t_align_s=6.0, window_s=2.0, initial_q_nb=q)
    np.testing.assert_allclose(a.q_nb, q, atol=1e-12)
    assert "attitude given" in a.method
    # no GNSS: attitude-only, and without a heading there is none to be had
    with pytest.raises(AlignmentError, match="no heading"):
        align(imu, g.iloc[:0], mode="in-motion", t_align_s=6.0, window_s=2.0)
    b = align(imu, g.iloc[:0], mode="in-motion", t_align_s=6.0, window_s=2.0, initial_heading_rad=0.3,
              position=(0.8, 0.1, 1000.0))
    assert (b.lat_rad, b.alt_m) == (0.8, 1000.0) and np.array_equal(b.v_n_mps, np.zeros(3))
    assert (np.asarray(b.sigma_pos_ned_m) == 1e4).all()


# -- the record (replay.json "streams") under injected faults ----------------

def _faulty_imu(im: pd.DataFrame) -> pd.DataFrame:
    """Rows 500..549 dropped (a 0.51 s gap), row 300 repeated twice, rows 800/801 swapped
    (a step back in time), row 1000 NaN, rows 1200..1209 clipping on gyro x and accel z."""
    im = im.copy()
    im.loc[1200:1209, "sat_flags"] = np.uint8(0b001 | 0b100000)
    im.loc[1000, ["dthx_rad", "dvz_mps"]] = np.nan
    order = np.arange(len(im))
    order[[800, 801]] = order[[801, 800]]
    im = im.iloc[order]
    im = pd.concat([im.iloc[:301], im.iloc[[300, 300]], im.iloc[301:]])
    return im.drop(index=range(500, 550)).reset_index(drop=True)


def _faulty_gnss(g: pd.DataFrame) -> pd.DataFrame:
    """Epochs 5..8 lost (a 5 s gap), epoch 12 twice."""
    g = g.drop(index=range(5, 9))
    return pd.concat([g.loc[:12], g.loc[[12]], g.loc[13:]]).reset_index(drop=True)


@pytest.mark.parametrize("fmt", ["ulog", "ardupilot-bin"])
def test_record_names_gaps_repairs_and_clipping(tmp_path, fmt, monkeypatch):
    from testbed.io import dataflash, ulog_writer

    def in_order_given(blocks):
        # a logger whose clock stepped back wrote its records out of time order; our writers
        # sort by time, so for this log they write each stream's rows in the order given
        return b"".join(raw for _, raw, _ in blocks)
    monkeypatch.setattr(dataflash, "merged_by_time", in_order_given)
    monkeypatch.setattr(ulog_writer, "merged_by_time", in_order_given)
    log = synthetic_log(tmp_path, fmt, imu=_faulty_imu, gnss=_faulty_gnss)
    rec = read_log(log)
    r = json.loads(json.dumps(rec.record))                  # JSON-ready, as replay.json holds it
    imu = r["imu"]
    assert imu["rate_hz"] == pytest.approx(100.0)
    assert imu["gaps"]["count"] == 1
    assert imu["gaps"]["list"][0]["after_t_s"] == pytest.approx(4.99)
    assert imu["gaps"]["max_s"] == pytest.approx(0.51, abs=1e-6)
    reps = " | ".join(imu["repairs"])
    assert "dropped 1 rows with a non-finite time or value" in reps
    assert "sorted 1 steps back in time" in reps
    assert "dropped 2 rows repeating the previous timestamp" in reps
    # DataFlash logs the accelerometers' clipping only (VIBE.Clip), ULog both, per axis
    assert imu["saturated_samples"] == {"gyro": 10 if fmt == "ulog" else 0, "accel": 10}
    assert imu["instance"] in ("vehicle_imu[0]", "IMU[0]", "IMT[0]", 0) or "0" in str(imu["instance"])
    # the cleaned stream is strictly increasing, finite, one row per distinct timestamp
    t = rec.imu["t_s"].to_numpy()
    assert (np.diff(t) > 0).all() and np.isfinite(rec.imu.to_numpy(float)).all()
    assert len(t) == 2001 - 50 - 1                       # 50 dropped, the NaN row dropped
    assert int((rec.imu["sat_flags"] > 0).sum()) == 10
    g = r["gnss"]
    assert g["gaps"]["count"] == 1 and g["gaps"]["max_s"] == pytest.approx(5.0, abs=2e-3)
    assert any("repeating the previous timestamp" in s for s in g["repairs"])
    assert g["fixes"] == 21 - 4
    assert r["mag"]["samples"] == 1001 and "airspeed" in r["missing"]


#: (format, exporter keywords, what the record says of the heights): the log's MSL heights
#: with the geoid height N beside them (GPA.Und; ULog altitude_ellipsoid_m), and a ULog whose
#: fixes have no ellipsoidal height, N taken from EKF2's vehicle_global_position
HEIGHT_CASES = {
    "bin MSL + GPA.Und": ("ardupilot-bin", {}, "ellipsoidal = GPS.Alt (MSL) + GPA.Und (median 47.25 m)"),
    "ulog ellipsoidal": ("ulog", {}, "ellipsoidal (altitude_ellipsoid_m"),
    "ulog MSL only": ("ulog", {"ellipsoid": False}, "ellipsoidal = MSL + 47.250 m, the geoid height EKF2 logs"),
}


@pytest.mark.parametrize("case", list(HEIGHT_CASES), ids=list(HEIGHT_CASES))
def test_reader_converts_heights_vertical_speed_clocks_and_accuracies(tmp_path, case):
    """issue 14 point 6, what the reader converts, not the user: MSL heights to ellipsoidal
    (N = 47.25 m), the vertical speed as logged down-positive (a run descending at 3 m/s),
    the board clock for every time (fix epoch: GPA.SMS / timestamp_sample; delivery: TimeUS /
    timestamp, 50 ms later) and the GPS clock only to date t_s = 0, and the receiver's
    reported accuracies as the fixes' sigmas (position) and the filters' velocity sigma."""
    from testbed.io import log_export
    from testbed.io.export import Run
    from testbed.io.rundir import read_truth
    fmt, kw, height = HEIGHT_CASES[case]
    run = synthetic_sensed_run(tmp_path / "run", gnss=lambda g: g.assign(vd_mps=3.0))
    truth, meta = read_truth(run)
    (tmp_path / "log").mkdir()
    write = log_export.export_ardupilot if fmt == "ardupilot-bin" else log_export.export_ulog
    log = write(Run(run, truth, meta), tmp_path / "log", undulation_m=47.25, speed_accuracy_mps=0.35, **kw)[0]
    rec = read_log(log)
    g = pd.read_parquet(run / "gnss.parquet")
    fixes = rec.gnss[rec.gnss["fix_type"] > 0]
    assert len(fixes) == len(g)
    cm = 0.006 if fmt == "ardupilot-bin" else 1e-6
    np.testing.assert_allclose(fixes["alt_m"], g["alt_m"], rtol=0, atol=cm)
    assert rec.record["gnss"]["height"].startswith(height), rec.record["gnss"]["height"]
    k = np.searchsorted(truth["t_s"].to_numpy(), rec.reference["t_s"].to_numpy())
    np.testing.assert_allclose(rec.reference["alt_m"], truth["alt_m"].to_numpy()[k], rtol=0, atol=cm + 1e-3)
    np.testing.assert_allclose(fixes["vd_mps"], 3.0, rtol=0, atol=1e-5)
    np.testing.assert_allclose(fixes["t_s"], g["t_s"], rtol=0, atol=1.5e-3)
    np.testing.assert_allclose(fixes["t_avail_s"] - fixes["t_s"], 0.05, rtol=0, atol=1.5e-3)
    sow = rec.gps_sow_s + rec.gps_week * 604800.0
    assert abs(sow - (meta["gps_sow_s"] + meta["gps_week"] * 604800.0)) <= 1e-3
    np.testing.assert_allclose(fixes[["sigma_n_m", "sigma_e_m", "sigma_d_m"]].to_numpy(),
                               np.tile([1.5, 1.5, 3.0], (len(g), 1)), atol=0.01)
    assert rec.gnss_vel_sigma_mps == pytest.approx((0.35,) * 3, abs=1e-6)


def test_velocity_flagged_invalid_is_differenced_from_the_positions(tmp_path):
    """A ULog whose receiver flags its velocity as not measured (vel_ned_valid = 0, the
    fields 0: PX4 v1.8's SITL GPS, the px4_sitl_quad_gps.ulg of tests/real_logs.py) is not
    read as a vehicle at rest: the fixes' velocity is the derivative of their positions (the
    analytic flight at 60 m/s through a 30 deg bank turn, 1 Hz fixes: median error 0.07
    m/s, the 2 s chord across the instant roll-in and roll-out 1.4 m/s), with the 1-sigma the positions allow (sigma_p / (sqrt(2)
    dt): 1.06 m/s horizontal, 2.12 m/s vertical), recorded.  Before, the zeros went in as
    measurements: the stream's noise estimate of an all-zero velocity is 0, floored to
    0.01 m/s, and the ekf took the standing SITL quad's 1.7 deg tilt mismatch for a
    2.9 deg/s gyro bias (13.7 deg RMS pitch against EKF2)."""
    from testbed.io import log_export
    from testbed.io.export import Run
    from testbed.io.rundir import read_truth
    run = synthetic_sensed_run(tmp_path / "run")
    truth, meta = read_truth(run)
    (tmp_path / "log").mkdir()
    kw = dict(speed_accuracy_mps=0.35)
    valid = read_log(log_export.export_ulog(Run(run, truth, meta), tmp_path / "log", **kw)[0])
    log = log_export.export_ulog(Run(run, truth, meta), tmp_path / "log", velocity_valid=False, **kw)[0]
    rec = read_log(log)
    g = pd.read_parquet(run / "gnss.parquet")
    v = rec.gnss[["vn_mps", "ve_mps", "vd_mps"]].to_numpy()
    err = np.abs(v - g[["vn_mps", "ve_mps", "vd_mps"]].to_numpy())
    assert np.median(err) < 0.1 and err.max() < 1.5, err.max(axis=0)
    assert np.hypot(v[:, 0], v[:, 1]).min() > 59.0
    assert rec.gnss_vel_sigma_mps == pytest.approx((1.5 / np.sqrt(2), 1.5 / np.sqrt(2), 3.0 / np.sqrt(2)), rel=1e-6)
    r = rec.record["gnss"]
    assert r["velocity"]["from_positions"] == len(g) and "vel_ned_valid = 0" in r["velocity"]["why"]
    assert r["vel_sigma"]["sigma_mps"] == pytest.approx(list(rec.gnss_vel_sigma_mps))
    # a valid velocity is read as logged, with the receiver's speed accuracy
    assert "velocity" not in valid.record["gnss"] and valid.gnss_vel_sigma_mps == pytest.approx((0.35,) * 3)
    np.testing.assert_allclose(valid.gnss[["vn_mps", "ve_mps"]], g[["vn_mps", "ve_mps"]], atol=1e-5)


def test_magnetometer_not_reading_the_earths_field(tmp_path):
    """A ULog's magnetometer is in gauss (PX4's vehicle_magnetometer), read as uT x 100; a
    field 4 x the model's (px4_sitl_quad_gps.ulg: 2.00 G = 200 uT against the WMM's 51.0 uT
    at 40.74 N 74.18 W, no power of ten: the simulator's) is not the Earth's: --mag auto runs
    without it and says why (before, it went to the ekf, which rejected every epoch), --mag
    on uses its direction at the model's intensity, recorded; a field within a factor 2 is
    used as read."""
    from testbed.nav.navigator import NavConfig
    from testbed.replay import MAG_MAX_RATIO, _mag_config
    for k, factor in ((0, 1.0), (1, 4.0)):
        run = standing_sensed_run(tmp_path / f"run{k}", mag=lambda m: m.assign(
            **{c: m[c] * factor for c in ("mx_uT", "my_uT", "mz_uT")}))
        export_run(run, "ulog", tmp_path / f"log{k}")
    rec = read_log(tmp_path / "log1" / "run.ulg")
    norm = np.linalg.norm(rec.mag[["mx_uT", "my_uT", "mz_uT"]].to_numpy(), axis=1)
    np.testing.assert_allclose(norm, 4.0 * np.hypot(20.0, 46.0), rtol=1e-6)     # gauss -> uT
    _, stream, m = _mag_config(NavConfig(), rec, "auto", None, None)
    assert stream is None and not m["used"] and f"within a factor {MAG_MAX_RATIO:g}" in m["why"]
    assert m["log_median_uT"] == pytest.approx(4.0 * np.hypot(20.0, 46.0), rel=1e-6)
    cfg, stream, m = _mag_config(NavConfig(), rec, "on", None, None)
    assert m["used"] and m["scaled"]["by"] == pytest.approx(m["intensity_uT"] / m["log_median_uT"])
    np.testing.assert_allclose(np.linalg.norm(stream[["mx_uT", "my_uT", "mz_uT"]].to_numpy(), axis=1),
                               cfg.mag_intensity_uT, rtol=1e-6)
    ok = read_log(tmp_path / "log0" / "run.ulg")
    _, stream, m = _mag_config(NavConfig(), ok, "auto", None, None)
    assert m["used"] and "scaled" not in m and stream is ok.mag


def test_standing_vehicle_on_the_logs_attitude_keeps_its_gyro_bias(tmp_path):
    """The mechanism of px4_sitl_quad_gps.ulg on a log of our own: a copter standing 20 s at
    4.4 deg pitch (too short for the ground alignment: the in-motion one on the log's
    attitude), whose accelerometers read 0.29 m/s^2 less on x (level from them: 2.7 deg; the
    autopilot's EKF2 had that bias).  The ekf must hold the pitch the log started it on and
    put the mismatch into the accelerometer bias or the tilt, not the gyros.  Measured: 13.5
    deg RMS pitch, +2.5 deg/s into the y gyro bias (the shared compensation: every platform
    pitches down; 159 velocity rejections, 3 resets; the real quad: 13.7 deg, 2.9 deg/s)
    while the ekf tied the given tilt to the accelerometer bias
    (``EkfPlatform._level_bias_correlation``); without that tie, for a given attitude only:
    0.54 deg and no gyro bias."""
    from testbed.replay import replay_log
    run = standing_sensed_run(tmp_path / "run", accel_bias_b_mps2=(-0.29, 0.0, 0.0))
    export_run(run, "ulog", tmp_path / "log")
    r = replay_log(tmp_path / "log" / "run.ulg", vehicle="multirotor")
    assert r.replay["config"]["alignment"]["attitude"] == "the log's own (autopilot's) attitude at the epoch"
    o = r.score["overall"]
    assert np.degrees(np.abs(r.run.compensation.b_g)).max() < 0.1, np.degrees(r.run.compensation.b_g)
    for p in ("ekf", "master"):
        assert o[p]["pitch_rms_deg"] < 1.0, (p, o[p])


class _Stop(BaseException):       # past the CLI's internal-error net (Exception)
    pass


def _alignment_call(monkeypatch, log, *argv):
    """The arguments ``testbed replay LOG ARGV`` hands the navigator's alignment (the replay
    stopped there: nothing navigated, nothing written), and the CLI's exit code."""
    import testbed.nav.navigator as nav
    seen = {}

    def spy(imu, gnss, baro=None, **kw):
        seen.update(kw, gnss=gnss)
        raise _Stop
    monkeypatch.setattr(nav, "align", spy)
    with pytest.raises(_Stop):
        cli.main(["replay", str(log), "--out", str(log.parent / "out"), *map(str, argv)])
    return seen


def test_alignment_thresholds_initial_state_and_latency_options(tmp_path, monkeypatch, capsys):
    """issue 14 point 6: --align-threshold NAME=VALUE reaches testbed.nav.alignment.align (its
    arguments, and the static / steady-flight quiet-window tests), --initial-attitude and
    --initial-position give the in-motion alignment its state, --gnss-latency-s shifts the
    fixes' epochs back and keeps when they were delivered."""
    from testbed.nav.alignment import STATIC, STEADY_FLIGHT
    from testbed.rotations import quat_from_euler
    log = synthetic_log(tmp_path, "ulog")
    kw = _alignment_call(monkeypatch, log, "--align", "ground", "--align-threshold", "min_static_s=8",
                         "--align-threshold", "static.accel_norm_mps2=0.3", "--align-threshold",
                         "steady.gyro_std_radps=0.05", "--gnss-latency-s", "0.2")
    assert kw["min_static_s"] == 8.0
    assert kw["static_thresholds"] == STATIC.__class__(**{**STATIC.__dict__, "accel_norm_mps2": 0.3})
    assert kw["steady_thresholds"].gyro_std_radps == 0.05 and kw["steady_thresholds"].accel_norm_mps2 == \
        STEADY_FLIGHT.accel_norm_mps2
    g = pd.read_parquet(tmp_path / "run" / "gnss.parquet")
    np.testing.assert_allclose(kw["gnss"]["t_s"], g["t_s"] - 0.2, atol=1e-6)
    np.testing.assert_allclose(kw["gnss"]["t_avail_s"], g["t_avail_s"], atol=1e-6)
    kw = _alignment_call(monkeypatch, log, "--initial-attitude", "5,-2,135", "--initial-position", "47.1,8.2,900")
    assert np.allclose(kw["initial_q_nb"], quat_from_euler(*np.radians([5.0, -2.0, 135.0])), atol=1e-12)
    assert kw["position"] == pytest.approx((np.radians(47.1), np.radians(8.2), 900.0))
    assert not (tmp_path / "log" / "out").exists()
    for argv, says in ((["--align-threshold", "min_static=8"], "--align-threshold: unknown name 'min_static'"),
                       (["--align-threshold", "static.accel_norm_mps2=9"], "out of range"),
                       (["--align-threshold", "min_static_s"], "is not NAME=VALUE"),
                       (["--initial-attitude", "1,2"], "not three comma-separated numbers"),
                       (["--initial-attitude", "0,0,0", "--initial-heading", "10"], "give one of them")):
        try:
            rc = cli.main(["replay", str(log), "--out", str(tmp_path / "bad"), *argv])
        except SystemExit as e:          # argparse's own exit on a bad option value
            rc = e.code
        assert rc == cli.EXIT_BAD_INPUT
        assert says in capsys.readouterr().err, argv
        assert not (tmp_path / "bad").exists()


def test_gnss_without_accuracy_gets_a_stated_default_not_nan(tmp_path):
    """A GNSS stream without sigma columns (a stream directory of Parquet tables): the record
    says which default replaced them, and the alignment and EKF see finite sigmas."""
    from testbed.nav.alignment import gnss_sigma_ned
    d = synthetic_sensed_run(tmp_path / "run", gnss=lambda g: g.drop(columns=["sigma_n_m", "sigma_e_m",
                                                                             "sigma_d_m", "hdop", "vdop"]))
    rec = read_log(d)
    assert "default sigmas" in rec.record["gnss"]["sigma_source"]
    sig, source = gnss_sigma_ned(rec.gnss)
    assert source == "default" and sig.shape == (len(rec.gnss), 3)
    assert np.isfinite(sig).all() and (sig > 0).all()


# -- bad logs -----------------------------------------------------------------

def _replay(argv, capsys):
    rc = cli.main(["replay", *map(str, argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def _truncated(log: Path, n_bytes: int | None = None) -> Path:
    """The log cut after ``n_bytes`` (default: inside a message about 3/4 in), in place."""
    data = log.read_bytes()
    log.write_bytes(data[:n_bytes if n_bytes is not None else 3 * len(data) // 4 + 7])
    return log


BAD_LOGS = {
    # name: (fmt, kwargs of synthetic_log, post-processing of the log, what the message says[,
    # further arguments])
    "ulog IMU at 10 Hz": ("ulog", {"rate_hz": 10.0}, None, r"10 Hz.*too slow"),
    "bin IMU at 10 Hz": ("ardupilot-bin", {"rate_hz": 10.0}, None, r"10 Hz.*too slow"),
    "ulog of 2 s": ("ulog", {"duration_s": 2.0}, None, r"2\.00 s: too short"),
    "bin of 2 s": ("ardupilot-bin", {"duration_s": 2.0}, None, r"2\.00 s: too short"),
    "ulog truncated in the header": ("ulog", {}, lambda p: _truncated(p, 40), r"run\.ulg"),
    "bin truncated in the FMT": ("ardupilot-bin", {}, lambda p: _truncated(p, 200),
                                 r"run\.bin"),
    "ulog z up": ("ulog", {"imu": lambda im: im.assign(dvz_mps=-im["dvz_mps"])}, None, r"forward-right-down"),
    "bin without IMU": ("ardupilot-bin", {}, lambda p: bin_without(p, ("IMU", "IMT"), p.with_name("noimu.bin")),
                        r"noimu\.bin: .*IMU"),
    "a DataFlash log read as ULog": ("ardupilot-bin", {}, None, r"run\.bin: not a ULog", ["--format", "ulog"]),
    "a ULog read as DataFlash": ("ulog", {}, None, r"run\.ulg: ", ["--format", "ardupilot"]),
    "a text file": ("ulog", {}, lambda p: (p.with_name("notes.txt").write_text("flight notes\n"),
                                           p.with_name("notes.txt"))[1], r"notes\.txt: not a recognized"),
}


@pytest.mark.parametrize("case", list(BAD_LOGS), ids=list(BAD_LOGS))
def test_bad_log_exit_2_names_the_file(tmp_path, capsys, case):
    """issue 14 point 7: a bad log exits 2 naming the file and what is wrong, and writes
    nothing (no run directory, not even a partial one)."""
    fmt, kw, post, says, *extra = BAD_LOGS[case]
    log = synthetic_log(tmp_path, fmt, **kw)
    if post:
        log = post(log)
    out = tmp_path / "out"
    rc, _, err = _replay([log, "--out", out, *(extra[0] if extra else [])], capsys)
    assert rc == cli.EXIT_BAD_INPUT, err
    assert "Traceback" not in err and str(log) in err
    import re
    assert re.search(says, err), err
    assert not out.exists() and not list(tmp_path.glob(".out*"))


@pytest.mark.parametrize("into", [1, 2, 9])
def test_truncated_data_is_repaired_and_recorded(tmp_path, into):
    """A DataFlash log cut inside a message (a logger stopped by power loss) still reads:
    the partial message is dropped and the record says so, wherever in it the cut falls."""
    log = synthetic_log(tmp_path, "ardupilot-bin")
    data = log.read_bytes()
    start = data.find(b"\xa3\x95", 3 * len(data) // 4)      # a message header 3/4 in
    rec = read_log(_truncated(log, start + into))
    assert any("partial message(s) at the end dropped" in s for s in rec.record["repairs"]), rec.record
    assert 14.0 < rec.imu["t_s"].iloc[-1] < 19.0


# ---------------------------------------------------------------------------
# a flown run, exported and replayed: scored against truth within bounds
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def flown(flights, tmp_path_factory):
    """``testbed run`` of MISSION (truth cached; consumer-mems at 50 Hz, single GNSS, seed 3),
    its run directory exported as ULog, DataFlash and KF-GINS text; and the same run without
    air data (``run-no-air``: KF-GINS text has no airspeed, so its replay is that run's)."""
    root = tmp_path_factory.mktemp("replay")
    mission = root / "replay-short.toml"
    mission.write_text(MISSION)
    flights.get("replay-short", path=mission)                # flown once (or from the cache)
    run = root / "run"
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["run", str(mission), "--imu", "consumer-mems", "--seed", "3", "--out", str(run)]) == 0
        assert cli.main(["run", str(mission), "--imu", "consumer-mems", "--seed", "3", "--no-air-data",
                         "--out", str(root / "run-no-air")]) == 0
    logs = {}
    for fmt, name in LOG_NAMES.items():
        export_run(run, fmt, root / fmt)
        logs[fmt] = root / fmt / name if name else root / fmt
    return root, run, logs


def _replay_json(log, out, *extra):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["replay", str(log), "--out", str(out), "--json", *map(str, extra)])
    assert rc == 0
    s = json.loads(buf.getvalue())
    assert s == json.loads((out / "score.json").read_text())
    return s, json.loads((out / "replay.json").read_text())


#: bounds of the replay of the flown run against its truth (consumer-mems at 50 Hz, single
#: GNSS, one turn in 65 s), about 1.5-2x what was measured (ekf / master: horizontal position
#: 1.0 / 1.1 m, roll 0.47-0.50 / 0.90-0.94 deg, pitch 0.40-0.44 / 0.46 deg, heading
#: 1.6-2.6 deg, velocity 0.06-0.07 m/s; the three formats within 0.05 of each other)
BOUNDS = {"ekf": {"pos_h_rms_m": 2.0, "roll_rms_deg": 0.8, "pitch_rms_deg": 0.8, "heading_rms_deg": 4.0,
                  "vel_rms_mps": 0.15},
          "master": {"pos_h_rms_m": 2.0, "roll_rms_deg": 1.5, "pitch_rms_deg": 0.8, "heading_rms_deg": 4.0,
                     "vel_rms_mps": 0.15}}


@pytest.fixture(scope="module")
def replays(flown):
    """{fmt: (score.json, replay.json)}: the ULog against its autopilot topics (the truth the
    exporter wrote there: kind autopilot-ekf), the DataFlash log against --reference RUN_DIR
    and the KF-GINS set against its .nav (kind truth)."""
    root, run, logs = flown
    return {fmt: _replay_json(logs[fmt], root / f"out-{fmt}", *extra)
            for fmt, extra in (("ulog", []), ("ardupilot-bin", ["--reference", run]), ("kfgins", []))}


def test_replay_result_shows_one_line(flown):
    """A notebook cell showing a ReplayResult prints one line (the dataclass's repr held
    every table) and renders the replay's table as HTML."""
    from testbed.replay import format_replay, replay_log
    _, _, logs = flown
    r = replay_log(logs["kfgins"])
    line = repr(r)
    assert line.startswith("ReplayResult(log=") and "format='kfgins'" in line and "reference='truth'" in line
    assert "\n" not in line and len(line) < 300
    assert format_replay(r).splitlines()[0] in r._repr_html_()


@pytest.mark.parametrize("fmt", ["ulog", "ardupilot-bin", "kfgins"])
def test_replay_scores_against_the_truth(flown, replays, fmt):
    """Each format replays end to end, names its reference, and ekf and master are within
    :data:`BOUNDS` of the truth."""
    root, _, _ = flown
    s, rp = replays[fmt]
    kind = "autopilot-ekf" if fmt == "ulog" else "truth"
    assert s["reference"]["kind"] == kind and rp["reference"]["kind"] == kind
    assert s["reference"]["source"] == rp["reference"]["source"] and s["reference"]["source"]
    for p, bounds in BOUNDS.items():
        for k, b in bounds.items():
            assert s["overall"][p][k] < b, (fmt, p, k, s["overall"][p])
    # the defaults used and where every value came from
    c = rp["config"]
    assert c["imu"] == {"grade": "consumer-mems", "source": c["imu"]["source"]} and "default" in c["imu"]["source"]
    assert c["vehicle"] == {"type": "fixed-wing", "source": {"ulog": "vehicle_status.vehicle_type = 2 (fixed wing)",
                                                             "ardupilot-bin": "MSG 'ArduPlane'"}.get(fmt, c["vehicle"]["source"])}
    assert c["gnss_vel_sigma"] == {"sigma_mps": None,
                                   "source": "estimated from the stream by the navigator (gnss_velocity_noise)"}
    if fmt != "kfgins":
        assert c["gnss_latency"] == {"s": 0.0, "source": {"ulog": "parameter EKF2_GPS_DELAY",
                                                          "ardupilot-bin": "GPA.lag (median)"}[fmt]}
        assert c["gnss_lever_arm_b_m"] == {"m": [0.0, 0.0, 0.0], "source": "the log's parameters"}
        assert rp["streams"]["gnss"]["vel_sigma"] == {"source": "not logged"}
    st = rp["streams"]
    assert st["imu"]["rate_hz"] == pytest.approx(50.0) and st["imu"]["gaps"]["count"] == 0
    assert st["gnss"]["fixes"] >= 60
    nav = pd.read_parquet(root / f"out-{fmt}" / "nav.parquet")
    assert {"ekf.lat_rad", "master.roll_rad"} <= set(nav.columns)
    for f in ("errors.png", "modes.png"):
        assert (root / f"out-{fmt}" / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_formats_agree(replays):
    """The ULog and DataFlash readers hand the navigator the same flight: the scores agree
    to the rounding of the formats."""
    for fmt in ("ardupilot-bin",):
        for p in ("ekf", "master"):
            a, b = replays["ulog"][0]["overall"][p], replays[fmt][0]["overall"][p]
            assert abs(a["pos_h_rms_m"] - b["pos_h_rms_m"]) < 0.1, (fmt, p)
            assert abs(a["roll_rms_deg"] - b["roll_rms_deg"]) < 0.1, (fmt, p)


#: the replay of an exported run against testbed run's own navigation of it, per format:
#: (attitude [rad], lat/lon [rad], alt [m], velocity [m/s]) max differences over every
#: platform and sample.  ULog: float32 increments and float64 fixes, so the navigation is
#: testbed run's to float32 rounding (nav.parquet stores attitude and velocity as float32:
#: 2.4e-7 rad); DataFlash: fixes at 1e-7 deg and 1 cm.
#: Measured (attitude, lat/lon, alt, velocity): ulog 6.0e-7 rad, 1.5e-10 rad, 2.5e-5 m,
#: 3.5e-5 m/s; ardupilot-bin 2.5e-6 rad, 7.4e-10 rad, 2.0e-3 m, 1.7e-4 m/s.
#: KF-GINS text: increments written with 17 significant digits (exact), lat/lon with 12
#: decimals of a degree (half a unit: 8.7e-15 rad), heights, velocities, STDs and baro
#: heights with 9 decimals (5e-10), pressures with 6, times with 9 (read back on whole
#: nanoseconds, exact); the bounds are 10 half-units of the printed digits (the filters
#: carry an input's rounding along) and, for the float32 columns of nav.parquet (attitude,
#: velocity), one float32 spacing at the column's largest value: "f32".  Measured: attitude 7.5e-9 rad
#: (float32 spacing at 0.1 rad), lat/lon 4.7e-15 rad, alt 9.8e-10 m, velocity 3.0e-8 m/s
#: (aided platforms: ekf, master, scalar; gnss_damped 1.8e-14 rad, 4.2e-9 m).  The free
#: inertial platforms (schuler, self_damped) carry the alignment's tilt from the GNSS
#: acceleration, whose velocities are rounded to 5e-10 m/s (5e-11 rad over the 1 s between
#: fixes), as g t^2 / 2 over the 57 s after it: 8e-7 m, 1.3e-13 rad; bound 4x that
#: (:data:`ROUND_TRIP_FREE`; measured 3.2e-13 rad, 1.4e-8 m).
ROUND_TRIP = {"ulog": (1e-6, 1e-9, 1e-4, 1e-4), "ardupilot-bin": (1e-5, 3e-9, 0.01, 1e-3),
              "kfgins": ("f32", 10 * np.radians(0.5e-12), 10 * 0.5e-9, "f32")}
ROUND_TRIP_FREE = {"kfgins": {p: ("f32", 4 * 1.3e-13, 4 * 1.4e-8, "f32") for p in ("schuler", "self_damped")} |
                   {"gnss_damped": ("f32", 4 * 1.8e-14, 4 * 4.2e-9, "f32")}}


def _round_trip_tol(fmt: str, platform: str) -> tuple:
    """A platform's round-trip bounds; the master's are the largest of the platforms it blends
    (its output is a convex combination of theirs, so its difference is bounded by the widest
    of their differences, plus what a float32 sigma's rounding moves the weights: 4 x 2^-24
    relative under sigma^-4 weights times the platforms' spread; 7e-9 m measured on the
    master's altitude, gnss_damped's own up to 4.2e-9 m)."""
    free = ROUND_TRIP_FREE.get(fmt, {})
    if platform != "master" or not free:
        return free.get(platform, ROUND_TRIP[fmt])
    # with GNSS its position and velocity come from the aided platforms (MasterConfig's
    # policy): ekf, scalar and gnss_damped; the free-inertial ones only in outages (none here)
    rows = [ROUND_TRIP[fmt]] + [free[p] for p in ("gnss_damped",) if p in free]
    return tuple("f32" if any(r[i] == "f32" for r in rows) else max(r[i] for r in rows)
                 for i in range(4))


#: formats without an airspeed channel: their replays navigate as testbed run --no-air-data
NO_AIRSPEED = ("kfgins",)


@pytest.mark.parametrize("fmt", sorted(ROUND_TRIP))
def test_round_trip_gives_testbed_runs_navigation(flown, replays, fmt):
    """issue 14 point 4: testbed export RUN --format F, testbed replay of it: the same
    navigation as testbed run on RUN, to the rounding of the log's fields."""
    root, run, _ = flown
    a = pd.read_parquet((root / "run-no-air" if fmt in NO_AIRSPEED else run) / "nav.parquet")
    b = pd.read_parquet(root / f"out-{fmt}" / "nav.parquet")
    ka, kb = (np.round(x["t_s"].to_numpy() * 1e6).astype(np.int64) for x in (a, b))
    common, ia, ib = np.intersect1d(ka, kb, return_indices=True)
    assert len(common) >= 0.95 * len(a)
    worst = {}
    for c in a.columns:
        if c == "t_s" or c not in b or a[c].dtype.kind != "f" or ".sigma" in c:
            continue
        tol_att, tol_ll, tol_alt, tol_v = _round_trip_tol(fmt, c.split(".")[0])
        x, y = a[c].to_numpy(float)[ia], b[c].to_numpy(float)[ib]
        ok = np.isfinite(x) & np.isfinite(y)
        assert (np.isfinite(x) == np.isfinite(y)).all(), c
        d = np.abs(x[ok] - y[ok])
        if c.endswith("yaw_rad"):
            d = np.abs(np.angle(np.exp(1j * (x[ok] - y[ok]))))
        tol = (tol_ll if c.endswith(("lat_rad", "lon_rad")) else tol_alt if c.endswith("alt_m")
               else tol_v if c.endswith("_mps") else tol_att)
        if tol == "f32" and d.size:     # one float32 spacing at the column's scale (stored as float32)
            assert b[c].dtype == np.float32, c
            tol = float(np.spacing(np.float32(np.abs(x[ok]).max())))
        worst[c] = float(d.max()) if d.size else 0.0
        assert (d <= tol).all(), (c, worst[c], tol)
    assert any(c.startswith("master.") for c in worst) and "ekf.roll_rad" in worst


def test_stream_of_a_replay_directory(flown, replays, tmp_path, capsys):
    """issue 14 point 3: testbed stream takes a replay directory.  The .tlog (decoded by
    pymavlink's parser) carries the master's solution as vehicle 1, the log's reference (the
    autopilot's solution) as vehicle 2, ekf as 14 and the log's GNSS fixes, each equal to the
    replay's own tables; it is dated on the log's GPS time, and the same command writes the
    same bytes."""
    from helpers import read_tlog
    from testbed.scoring import truth_at
    from testbed.stream.sender import tlog_epoch_us
    root, _, _ = flown
    d = root / "out-ulog"
    p, p2 = tmp_path / "a.tlog", tmp_path / "b.tlog"
    assert cli.main(["stream", str(d), "--speed", "0", "--tlog", str(p), "--platform", "ekf"]) == 0
    err = capsys.readouterr().err
    assert "reference (autopilot-ekf) (system 2)" in err, err
    rec = read_tlog(p)
    msgs = [m for _, m, _ in rec]
    assert {m.get_srcSystem() for m in msgs} == {1, 2, 14}
    nav = pd.read_parquet(d / "nav.parquet")
    ref = pd.read_parquet(d / "reference.parquet")
    rp = json.loads((d / "replay.json").read_text())
    t_nav = nav["t_s"].to_numpy(float)
    row_of = {int(round(x * 1000.0)): k for k, x in enumerate(t_nav)}

    def by(sysid, kind):
        return [m for m in msgs if m.get_srcSystem() == sysid and m.get_type() == kind]
    for sysid, sol in ((1, "master"), (14, "ekf")):
        gp = by(sysid, "GLOBAL_POSITION_INT")
        k = np.array([row_of[m.time_boot_ms] for m in gp])
        assert len(gp) > 500
        assert np.abs(np.array([m.lat for m in gp]) * 1e-7 - np.degrees(nav[f"{sol}.lat_rad"].to_numpy()[k])).max() <= 0.5e-7 + 1e-12
        assert np.abs(np.array([m.alt for m in gp]) * 1e-3 - nav[f"{sol}.alt_m"].to_numpy()[k]).max() <= 0.5e-3 + 1e-9
    # vehicle 2: the reference, interpolated to the nav times (float32 attitude on the wire)
    gp, aq = by(2, "GLOBAL_POSITION_INT"), by(2, "ATTITUDE_QUATERNION")
    assert len(gp) > 500 and len(aq) == len(gp)
    T = truth_at(ref, np.array([m.time_boot_ms for m in gp]) * 1e-3, with_mode=False)
    assert np.abs(np.array([m.lat for m in gp]) * 1e-7 - np.degrees(T["lat_rad"].to_numpy())).max() <= 0.5e-7 + 1e-12
    assert np.abs(np.array([m.lon for m in gp]) * 1e-7 - np.degrees(T["lon_rad"].to_numpy())).max() <= 0.5e-7 + 1e-12
    assert np.abs(np.array([m.alt for m in gp]) * 1e-3 - T["alt_m"].to_numpy()).max() <= 0.5e-3 + 1e-9
    assert np.abs(np.array([m.vx for m in gp]) * 1e-2 - T["vn_mps"].to_numpy()).max() <= 0.5e-2 + 1e-9
    q = np.array([[m.q1, m.q2, m.q3, m.q4] for m in aq], np.float32)
    assert np.array_equal(q, T[["qw", "qx", "qy", "qz"]].to_numpy().astype(np.float32))
    # the log's fixes as GPS_RAW_INT, and the heartbeats at 1 Hz over the log
    g = pd.read_parquet(d / "gnss.parquet")
    g = g[g["fix_type"] > 0]
    raw = by(1, "GPS_RAW_INT")
    assert len(raw) == len(g)
    assert np.abs(np.array([m.lat for m in raw]) * 1e-7 - np.degrees(g["lat_rad"].to_numpy())).max() <= 0.5e-7 + 1e-12
    span = t_nav[-1] - t_nav[0]
    assert len(by(2, "HEARTBEAT")) == int(span) + 1
    assert {m.type for m in msgs if m.get_type() == "HEARTBEAT"} == {1}      # the log's fixed wing
    # dated on the log's GPS time, deterministic
    epoch = tlog_epoch_us({"gps_week": rp["gps_time_of_t0"]["week"], "gps_sow_s": rp["gps_time_of_t0"]["sow_s"]})
    assert rec[0][0] == epoch + round(t_nav[0] * 1e6)
    assert cli.main(["stream", str(d), "--speed", "0", "--tlog", str(p2), "--platform", "ekf"]) == 0
    assert p.read_bytes() == p2.read_bytes()


def test_stream_of_a_replay_directory_missing_its_reference(flown, tmp_path, capsys):
    root, _, _ = flown
    d = tmp_path / "rp"
    shutil.copytree(root / "out-ulog", d)
    (d / "reference.parquet").unlink()
    rc = cli.main(["stream", str(d), "--speed", "0", "--tlog", str(tmp_path / "x.tlog")])
    err = capsys.readouterr().err
    assert rc == cli.EXIT_BAD_INPUT and f"{d}: missing reference.parquet" in err, err
    assert not (tmp_path / "x.tlog").exists()


def test_replay_twice_is_bit_identical(flown, replays):
    """The same log replayed again: the same score.json and replay.json, and nav.parquet
    and every stream table equal bit for bit."""
    root, _, logs = flown
    a, ra = replays["kfgins"]
    b, rb = _replay_json(logs["kfgins"], root / "twice")
    assert a == b and ra == rb
    for f in ("nav", "imu", "gnss", "baro", "reference"):
        x, y = (pd.read_parquet(root / d / f"{f}.parquet") for d in ("out-kfgins", "twice"))
        pd.testing.assert_frame_equal(x, y, check_exact=True)
        assert all(np.array_equal(x[c].to_numpy(), y[c].to_numpy(), equal_nan=x[c].dtype.kind == "f")
                   for c in x.columns), f


# ---------------------------------------------------------------------------
# a real public log (tests/data/README.md: source and licence)
# ---------------------------------------------------------------------------

PX4_SITL = Path(__file__).parent / "data" / "px4_sitl_events.ulg"


def test_real_px4_log_reads_as_logged():
    """pyulog's sample_px4_events.ulg (PX4 SITL multirotor on the ground, BSD-3): what the
    ULog reader finds and records."""
    rec = read_log(PX4_SITL)
    r = rec.record
    assert r["imu"]["source"] == "sensor_combined" and r["imu"]["rate_hz"] == pytest.approx(250.0)
    assert r["imu"]["samples"] == 7783 and r["imu"]["gaps"]["count"] == 0
    assert r["imu_candidates_hz"]["sensor_combined"] == pytest.approx(250.0, abs=0.01)
    assert (r["gnss"]["epochs"], r["gnss"]["fixes"]) == (583, 437)
    assert r["gnss"]["latency"] == {"s": pytest.approx(0.11), "source": "parameter EKF2_GPS_DELAY"}
    assert r["gnss"]["vel_sigma"]["sigma_mps"] == pytest.approx(0.25)
    assert r["gnss"]["sigma_source"] == "receiver accuracy"
    assert rec.vehicle == "multirotor" and r["missing"] == ["airspeed"]
    assert rec.reference_info["kind"] == "autopilot-ekf" and len(rec.reference) == 622
    # standing still: the accelerometers read 1 g up, body FRD
    f = rec.imu[["dvx_mps", "dvy_mps", "dvz_mps"]].to_numpy()[1:] / np.diff(rec.imu["t_s"].to_numpy())[:, None]
    assert np.median(f[:, 2]) == pytest.approx(-9.8, abs=0.1)
    assert np.isfinite(rec.gnss.loc[rec.gnss["fix_type"] > 0, ["sigma_n_m", "sigma_e_m", "sigma_d_m"]]).all().all()


@pytest.mark.slow
def test_real_px4_log_replays_and_agrees_with_ekf2(tmp_path):
    """The real log end to end: no 30 s static window (SITL's ground jitter), so the
    in-motion alignment takes over, recorded; ekf and master agree with EKF2's attitude
    (issue 14 goal: <= 1 deg roll/pitch, <= 5 deg heading; measured 0.14 / 0.34 / 0.1 deg)."""
    s, rp = _replay_json(PX4_SITL, tmp_path / "out")
    assert s["reference"]["kind"] == "autopilot-ekf"
    assert rp["config"]["alignment"]["mode"] == "in-motion"
    assert "static interval" in rp["config"]["alignment"]["why"]
    assert rp["config"]["vehicle"]["type"] == "multirotor"
    for p in ("ekf", "master"):
        o = s["overall"][p]
        assert max(o["roll_rms_deg"], o["pitch_rms_deg"]) < 1.0, (p, o)
        assert o["heading_rms_deg"] < 5.0 and o["pos_h_rms_m"] < 1.0, (p, o)


# ---------------------------------------------------------------------------
# further public logs, not committed (third-party data): tests/real_logs.py says where they
# are looked for; a test is skipped when its log is not there
# ---------------------------------------------------------------------------

def _real(name: str) -> Path:
    from tests.real_logs import find_real_log, search_dirs
    p = find_real_log(name)
    if p is None:
        pytest.skip(f"{name} not found (with its SHA-256) in {', '.join(map(str, search_dirs()))}")
    return p


def test_real_hardware_log_without_gnss_replays_attitude_only(tmp_path):
    """pyulog's sample.ulg (AUAV-X2.1 on a multirotor, real hardware, BSD-3): 69 s, IMU at
    248 Hz, EKF2's attitude, no GPS.  The replay aligns in motion on the log's own attitude,
    marks the position outputs unavailable, and its attitude agrees with EKF2's as an unaided
    INS can (measured, all 67 s: ekf roll/pitch/heading 3.31 / 5.06 / 6.59 deg, master 2.33 /
    3.09 / 6.59 deg; bounds 1.5x: a regression check, the issue's 1 deg goal is for a flight
    with GPS)."""
    s, rp = _replay_json(_real("px4_auav_x21_no_gps.ulg"), tmp_path / "out")
    assert s["reference"]["kind"] == "autopilot-ekf" and "vehicle_attitude" in s["reference"]["source"]
    assert rp["outputs_unavailable"] == ["position", "velocity (unaided)"]
    al = rp["config"]["alignment"]
    assert al["mode"] == "in-motion" and al["attitude"] == "the log's own (autopilot's) attitude at the epoch"
    assert rp["config"]["vehicle"]["type"] == "multirotor" and rp["streams"]["imu"]["rate_hz"] == pytest.approx(248, abs=2)
    bounds = {"ekf": (3.31, 5.06, 6.59), "master": (2.33, 3.09, 6.59)}
    for p, b in bounds.items():
        o = s["overall"][p]
        got = (o["roll_rms_deg"], o["pitch_rms_deg"], o["heading_rms_deg"])
        assert all(g < 1.5 * x for g, x in zip(got, b)), (p, got)
        assert o["pos_h_rms_m"] is None or not np.isfinite(o["pos_h_rms_m"]), o   # no reference position


@pytest.mark.slow
def test_px4_sitl_quad_with_gps_replays(tmp_path):
    """A PX4 v1.8 SITL quadrotor on the ground for 28.6 s with GPS (MIT, from px4-ulog-rs):
    end to end against EKF2.  Its receiver flags its velocity as not measured
    (vel_ned_valid = 0, zeros): differenced from the positions (sigma 1.49 m/s); its
    magnetometer reads 2.00 G, 3.9 x the WMM's 51.0 uT: not used.  Measured (all 24 s after
    alignment): master and ekf roll/pitch/heading 2.16 / 2.29 / 23.3 deg, horizontal position
    0.27 / 0.28 m.  Neither holds on the stationary vehicle (the issue's goal is 1 / 5 deg):
    the ekf's initial level-bias correlation, false on the log's attitude, puts the 1.7 deg
    tilt mismatch into the y gyro bias (test_standing_vehicle_on_the_logs_attitude_keeps_its
    _gyro_bias), and without a magnetometer the heading of a standing vehicle is held by
    nothing; bounds 1.5x the measured, a regression check (before the velocity was
    differenced: ekf 0.66 / 13.7 / 3.38 deg, 2.9 deg/s in the y gyro bias)."""
    s, rp = _replay_json(_real("px4_sitl_quad_gps.ulg"), tmp_path / "out")
    assert s["reference"]["kind"] == "autopilot-ekf" and rp["streams"]["gnss"]["fixes"] > 200
    assert rp["streams"]["gnss"]["velocity"]["from_positions"] == 260
    assert rp["config"]["magnetometer"]["used"] is False and "3.92 x" in rp["config"]["magnetometer"]["why"]
    for p, b in {"master": (2.16, 2.29, 23.3, 0.27), "ekf": (2.16, 2.29, 23.3, 0.28)}.items():
        o = s["overall"][p]
        got = (o["roll_rms_deg"], o["pitch_rms_deg"], o["heading_rms_deg"], o["pos_h_rms_m"])
        assert all(g < 1.5 * x for g, x in zip(got, b)), (p, got)


@pytest.mark.parametrize("name,says", [
    ("px4_fmu_v3_imu_10hz.ulg", r"sensor_combined: the IMU is logged at 9\.62 Hz .*too slow"),
    ("arducopter_sitl_imu_25hz.bin", r"IMU instance 0: the IMU is logged at 25 Hz .*too slow"),
])
def test_public_logs_with_a_slow_imu_are_refused(tmp_path, capsys, name, says):
    """A real Pixhawk log of PX4's default logging profile (sensor_combined at 9.6 Hz) and an
    ArduCopter SITL log written by ArduPilot itself (IMU logged at 25 Hz, ArduPilot's default):
    exit 2 naming the file and the rate, nothing written."""
    import re
    log = _real(name)
    rc, _, err = _replay([log, "--out", tmp_path / "out"], capsys)
    assert rc == cli.EXIT_BAD_INPUT and str(log) in err and re.search(says, err), err
    assert not (tmp_path / "out").exists()


def test_world_magnetic_field_matches_the_sensor_models_defaults():
    """The replay's Earth field (WMM through pygeomag) at the place and epoch the sensor
    model's documented defaults were taken from: D +3.41, I +63.11 deg, F 48.19 uT (WMM2025,
    47 N 8 E, 1.5 km, 2026.0); the edition follows the year (2018: WMM2015v2) and a year
    beyond the last edition is clamped, saying so."""
    from testbed.sensors.mag import MagSpec, world_magnetic_field
    f = world_magnetic_field(47.0, 8.0, 1500.0, 2026.0)
    m = MagSpec()
    assert f["model"] == "WMM_2025"
    assert abs(f["declination_deg"] - m.declination_deg) < 0.01
    assert abs(f["inclination_deg"] - m.inclination_deg) < 0.01
    assert abs(f["intensity_uT"] - m.intensity_uT) < 0.01
    assert world_magnetic_field(47.0, 8.0, 0.0, 2018.0)["model"] == "WMM_2015v2"
    late = world_magnetic_field(47.0, 8.0, 0.0, 2040.0)
    assert late["model"] == "WMM_2025" and late["year"] < 2030.0
    # the southern hemisphere's field points up: inclination negative
    assert world_magnetic_field(-34.0, 151.0, 0.0, 2026.0)["inclination_deg"] < -60.0


def test_decimal_year_of_gps_time():
    from testbed.replay import _decimal_year
    assert _decimal_year(None, 0.0) is None
    assert _decimal_year(0, 0.0) == pytest.approx(1980.0 + 5.0 / 366.0)        # 1980-01-06
    # GPS week 2400 starts on 2026-01-04 (sow 0)
    assert _decimal_year(2400, 0.0) == pytest.approx(2026.0 + 3.0 / 365.0)


@pytest.fixture(scope="module")
def flown_mag(flown):
    """The flown mission's ``testbed run --mag`` (a magnetometer in the sensed streams and
    the ekf's heading updates), exported as DataFlash."""
    root, _, _ = flown
    run = root / "run-mag"
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["run", str(root / "replay-short.toml"), "--imu", "consumer-mems", "--seed", "3",
                         "--mag", "--out", str(run)]) == 0
    export_run(run, "ardupilot-bin", root / "bin-mag")
    return run, root / "bin-mag" / LOG_NAMES["ardupilot-bin"]


def test_replay_takes_heading_from_the_magnetometer(flown_mag):
    """issue 14 point 6: the log's magnetometer goes to the ekf (auto when the log has one),
    with the WMM field at the first fix and the log's date, recorded in replay.json; the
    ekf's heading then matches testbed run --mag's on the same data; --mag off replays as
    before; --mag on without a magnetometer, or a declination out of range, is refused."""
    from testbed.replay import replay_log
    run_dir, log = flown_mag
    ref = json.loads((run_dir / "score.json").read_text())["overall"]["ekf"]["heading_rms_deg"]
    on = replay_log(log, reference=run_dir)
    off = replay_log(log, reference=run_dir, mag="off")
    m = on.replay["config"]["magnetometer"]
    assert m["used"] and m["model"] == "WMM_2025" and m["place"]["source"] == "the first GNSS fix"
    assert m["year_source"] == "the log's GPS time" and abs(m["declination_deg"] - 3.41) < 0.3
    assert off.replay["config"]["magnetometer"] == {"used": False, "why": "--mag off"}
    h_on = on.score["overall"]["ekf"]["heading_rms_deg"]
    h_off = off.score["overall"]["ekf"]["heading_rms_deg"]
    print(f"ekf heading RMS: testbed run --mag {ref:.3f}, replay with mag {h_on:.3f}, without {h_off:.3f} deg")
    assert abs(h_on - ref) < 0.1 + 0.1 * ref
    # the magnetometer reaches the filter (58 updates) and moves its solution.  Its heading
    # was the better one (0.59 deg with, 0.66 without) until the crab row learned the gyro
    # drift before the first turn: now 0.49 with, 0.31 without (the crab row runs in both,
    # 22 updates each: the magnetometer's own updates cost it, not yet investigated)
    assert on.run.info["filters"]["ekf"]["mag_used"] >= 50
    assert off.run.info["filters"]["ekf"]["mag_used"] == 0 and abs(h_on - h_off) > 0.01
    given = replay_log(log, reference=run_dir, mag_declination_deg=10.0)
    assert given.replay["config"]["magnetometer"]["declination_source"] == "--mag-declination-deg"
    with pytest.raises(InputError, match="--mag-declination-deg"):
        replay_log(log, mag_declination_deg=400.0)
    with pytest.raises(InputError, match="no magnetometer"):
        replay_log(flown_mag[0].parent / "ardupilot-bin" / LOG_NAMES["ardupilot-bin"], mag="on")


def test_replay_cli_magnetometer_options(flown_mag, tmp_path, capsys):
    """testbed replay --mag off|on and --mag-declination-deg reach replay.json; an out-of-range
    declination or an unknown choice is a usage error (exit 2) naming the option."""
    run_dir, log = flown_mag
    out = tmp_path / "r"
    assert cli.main(["replay", str(log), "--reference", str(run_dir), "--mag-declination-deg", "5.5",
                     "--out", str(out)]) == 0
    m = json.loads((out / "replay.json").read_text())["config"]["magnetometer"]
    assert m["used"] and m["declination_deg"] == 5.5 and m["declination_source"] == "--mag-declination-deg"
    capsys.readouterr()
    for bad in (["--mag-declination-deg", "200"], ["--mag", "maybe"]):
        with pytest.raises(SystemExit) as e:
            cli.main(["replay", str(log), *bad, "--out", str(tmp_path / "x")])
        assert e.value.code == 2 and bad[0] in capsys.readouterr().err
