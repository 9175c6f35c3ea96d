"""Helpers shared by several test modules (no test module imports another): synthetic
truth and logs, a perfect IMU at rest, a strict .tlog reader, a campaign store's rows.
Heavy imports stay inside the functions, so importing this module costs nothing."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pandas as pd

G = 9.80665                    # [m/s^2] standard gravity of the synthetic truth
RATE_HZ = 50.0                 # [Hz] the synthetic truth's default rate

LOG_NAMES = {"ulog": "run.ulg", "ardupilot-bin": "run.bin", "kfgins": ""}


def stationary_increments(lat, h, q_nb, n, dt):
    """Perfect IMU at rest on the rotating Earth: rate = C_bn w_ie, specific force = -C_bn g."""
    from testbed import earth
    from testbed.rotations import dcm_from_quat
    C_bn = dcm_from_quat(q_nb).T
    w_b = C_bn @ earth.earth_rate_n(lat)
    f_b = -C_bn @ earth.gravity_j2_n(lat, h)
    dth = np.tile(w_b * dt, (n, 1))
    dv = np.tile(f_b * dt, (n, 1))
    dth[0] = dv[0] = 0.0
    return dth, dv


def synthetic_truth(duration_s: float = 8.0, rate_hz: float = RATE_HZ) -> tuple[pd.DataFrame, dict]:
    """Level flight, a 30 deg coordinated turn, level flight: consistent SI truth columns."""
    from testbed.io.schema import (DTHETA_COLS, DV_COLS, FORCE_COLS, QUAT_COLS, RATE_COLS, RPY_COLS,
                                   TRUTH_COLS)
    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz)) + 1
    t = np.arange(n) * dt
    v = 60.0                                          # m/s ground speed = TAS (no wind)
    bank_max = np.radians(30.0)
    t1, t2 = duration_s / 4, 3 * duration_s / 4       # turn in [t1, t2)
    in_turn = (t >= t1) & (t < t2)
    roll = np.where(in_turn, bank_max, 0.0)
    yaw_rate = np.where(in_turn, G * np.tan(roll) / v, 0.0)
    yaw = 0.3 + np.concatenate([[0.0], np.cumsum(yaw_rate[:-1]) * dt])
    yaw = np.angle(np.exp(1j * yaw))
    pitch = np.zeros(n)
    vn, ve, vd = v * np.cos(yaw), v * np.sin(yaw), np.zeros(n)
    lat0, lon0, h0 = np.radians(47.4), np.radians(8.55), 1200.0
    r = 6378137.0 + h0
    lat = lat0 + np.concatenate([[0.0], np.cumsum(vn[:-1]) * dt]) / r
    lon = lon0 + np.concatenate([[0.0], np.cumsum(ve[:-1]) * dt]) / (r * np.cos(lat0))
    alt = np.full(n, h0)
    cr, sr, cp, sp, cy, sy = (np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2),
                              np.sin(pitch / 2), np.cos(yaw / 2), np.sin(yaw / 2))
    q = np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])
    # body rates of a level turn: yaw rate resolved in b (+ Earth rate ignored: test data)
    w = np.column_stack([np.zeros(n), np.sin(roll) * yaw_rate, np.cos(roll) * yaw_rate])
    f = np.column_stack([np.zeros(n), np.zeros(n), -G / np.cos(roll)])
    dth = np.vstack([np.zeros(3), w[1:] * dt])
    dv = np.vstack([np.zeros(3), f[1:] * dt])
    seg = np.where(t < t1, 0, np.where(in_turn, 1, 2)).astype(np.int64)
    mode = np.where(in_turn, "turn", "cruise")
    cols = {"t_s": t, "lat_rad": lat, "lon_rad": lon, "alt_m": alt,
            "vn_mps": vn, "ve_mps": ve, "vd_mps": vd}
    cols.update(dict(zip(QUAT_COLS, q.T)))
    cols.update(dict(zip(RPY_COLS, (roll, pitch, yaw))))
    cols.update(dict(zip(RATE_COLS, w.T)))
    cols.update(dict(zip(FORCE_COLS, f.T)))
    cols.update(dict(zip(DTHETA_COLS, dth.T)))
    cols.update(dict(zip(DV_COLS, dv.T)))
    p = 101325.0 * (1 - 2.25577e-5 * alt) ** 5.25588
    cols.update({"pressure_alt_m": alt - 30.0, "static_pressure_pa": p, "tas_mps": np.full(n, v),
                 "wind_n_mps": np.zeros(n), "wind_e_mps": np.zeros(n), "wind_d_mps": np.zeros(n),
                 "agl_m": alt - 400.0, "segment": seg, "mode": mode})
    df = pd.DataFrame(cols)[TRUTH_COLS]
    meta = {"mission": "synthetic_turn", "aircraft": "c172", "imu_rate_hz": rate_hz, "seed": 7,
            "gps_week": 2300, "gps_sow_s": 345600.0,
            "segments": [{"index": 0, "name": "level", "type": "cruise", "t_start_s": 0.0, "t_end_s": t1},
                         {"index": 1, "name": "turn30", "type": "turn", "t_start_s": t1, "t_end_s": t2},
                         {"index": 2, "name": "level2", "type": "cruise", "t_start_s": t2,
                          "t_end_s": float(t[-1])}],
            "tracking": [{"segment": "turn30", "max_alt_err_m": 3.0, "max_heading_err_deg": 1.0,
                          "max_bank_err_deg": 0.5, "max_airspeed_err_mps": 0.4}]}
    return df, meta


def synthetic_sensed_run(d: Path, duration_s: float = 20.0, rate_hz: float = 100.0, imu=None, gnss=None) -> Path:
    """A run directory with the analytic truth of :func:`synthetic_truth` and its sensed streams:
    imu.parquet (the truth increments, a perfect IMU) and gnss.parquet (1 Hz fixes from the
    truth, sigma 1.5/1.5/3 m).  ``imu``/``gnss``: callables changing the tables before they
    are written (the faults a log may have)."""
    from testbed.io.rundir import write_truth
    from testbed.io.schema import DTHETA_COLS, DV_COLS
    truth, meta = synthetic_truth(duration_s, rate_hz)
    d.mkdir(parents=True, exist_ok=True)
    write_truth(d, truth, meta)
    im = truth[["t_s", *DTHETA_COLS, *DV_COLS]].copy()
    im["sat_flags"] = np.zeros(len(im), np.uint8)
    step = int(round(rate_hz))
    g = truth.iloc[::step][["t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps"]].reset_index(drop=True)
    g.insert(1, "t_avail_s", g["t_s"] + 0.05)
    g["fix_type"] = 3
    g["num_sats"] = 12
    g["hdop"], g["vdop"] = 0.9, 1.4
    g["sigma_n_m"], g["sigma_e_m"], g["sigma_d_m"] = 1.5, 1.5, 3.0
    # a 48 uT field, 20 uT north and 44 uT down, in the body frame at 50 Hz
    from testbed.rotations import dcm_from_quat
    m = truth.iloc[::max(1, int(round(rate_hz / 50.0)))]
    c_nb = dcm_from_quat(m[["qw", "qx", "qy", "qz"]].to_numpy())          # body -> NED
    b = np.einsum("kji,j->ki", c_nb, np.array([20.0, 0.0, 44.0]))
    mag = pd.DataFrame({"t_s": m["t_s"].to_numpy(), "mx_uT": b[:, 0], "my_uT": b[:, 1], "mz_uT": b[:, 2]})
    return _write_streams(d, imu(im) if imu else im, gnss(g) if gnss else g, mag)


def _write_streams(d: Path, im: pd.DataFrame, g: pd.DataFrame, mag: pd.DataFrame) -> Path:
    """The sensed streams of a synthetic run directory: imu, gnss and mag.parquet."""
    for name, df in (("imu", im), ("gnss", g), ("mag", mag)):
        df.to_parquet(d / f"{name}.parquet", index=False)
    return d


def synthetic_log(d: Path, fmt: str, **kw) -> Path:
    """:func:`synthetic_sensed_run` exported as ``fmt`` (ulog, ardupilot-bin): the log's path."""
    from testbed.io.export import export_run
    run = synthetic_sensed_run(d / "run", **kw)
    export_run(run, fmt, d / "log")
    return d / "log" / LOG_NAMES[fmt]


def bin_without(src: Path, drop: tuple, dest: Path) -> Path:
    """The DataFlash log ``src`` with every message of the types ``drop`` removed, as ``dest``."""
    from pymavlink import DFReader
    data = src.read_bytes()
    r = DFReader.DFReader_binary(str(src))
    drop_ids = {i for i, f in r.formats.items() if f.name in drop}
    out, k = bytearray(), 0
    while k + 3 <= len(data):
        mid = data[k + 2]
        size = 89 if mid == 0x80 else r.formats[mid].len
        if mid not in drop_ids:
            out += data[k:k + size]
        k += size
    dest.write_bytes(bytes(out))
    return dest


def read_tlog(path) -> list:
    """[(timestamp_us, message, frame)] of a .tlog (a path or its bytes), parsed strictly:
    8-byte big-endian timestamp, then exactly one MAVLink 2 frame."""
    from testbed.stream.mavlink_env import new_parser
    raw = path if isinstance(path, bytes) else Path(path).read_bytes()
    out, i = [], 0
    p = new_parser()
    while i < len(raw):
        ts = struct.unpack(">Q", raw[i:i + 8])[0]
        i += 8
        assert raw[i] == 0xFD, f"not a MAVLink 2 frame at byte {i}"
        n = 12 + raw[i + 1] + (13 if raw[i + 2] & 1 else 0)
        frame = raw[i:i + n]
        i += n
        msgs = p.parse_buffer(frame)
        assert msgs is not None and len(msgs) == 1 and msgs[0].get_type() != "BAD_DATA"
        out.append((ts, msgs[0], frame))
    return out


def stored_rows(out) -> pd.DataFrame:
    """A store's rows without the wall times and error texts, in a fixed order: what two
    campaigns that ran the same runs must agree on bit for bit."""
    from testbed.campaign import store
    key = ["run_id", "mode", "platform"]
    df = store.read_results(out).drop(columns=["wall_s", "error"])
    return df.sort_values(key, na_position="first").reset_index(drop=True)


class CampaignGate:
    """The test's side of $TESTBED_CAMPAIGN_GATE (testbed.campaign.engines): which runs are
    held at the gate, which are stored in ``out``, letting a run go, and waiting for a state.
    ``TIMEOUT_S`` is a hang guard on reaching a state, not a speed figure; :meth:`check` (a
    subclass's) is asked on every poll whether waiting still makes sense."""

    TIMEOUT_S = 120.0
    POLL_S = 0.02

    def __init__(self, gate: Path, out: Path):
        self.gate, self.out = Path(gate), Path(out)

    def held(self) -> set[str]:
        return {p.name.removesuffix(".held") for p in self.gate.glob("*.held")}

    def stored(self) -> set[str]:
        return {p.stem for p in (self.out / "results").glob("*.parquet")}

    def release(self, run_id: str) -> None:
        (self.gate / f"{run_id}.go").touch()

    def check(self, what: str) -> None:
        """Raise when waiting for ``what`` is hopeless (here: never)."""

    def details(self) -> str:
        """Text appended to a timeout's message."""
        return ""

    def wait_until(self, cond, what: str) -> None:
        import time
        deadline = time.monotonic() + self.TIMEOUT_S
        while not cond():
            self.check(what)
            if time.monotonic() > deadline:
                raise AssertionError(f"no {what} after {self.TIMEOUT_S} s" + self.details())
            time.sleep(self.POLL_S)


def standing_sensed_run(d: Path, duration_s: float = 20.0, rate_hz: float = 100.0, pitch_deg: float = 4.4,
                        yaw_deg: float = -19.3, accel_bias_b_mps2=(0.0, 0.0, 0.0), gnss=None, mag=None) -> Path:
    """A run directory of a vehicle standing still (a copter on the ground, disarmed) at a
    pitch of ``pitch_deg`` and a heading of ``yaw_deg``: the truth of :func:`synthetic_truth`'s
    columns held at rest, a perfect IMU (:func:`stationary_increments`) whose accelerometers
    read ``accel_bias_b_mps2`` [m/s^2, body] more, 10 Hz fixes at rest (sigma 0.21 / 0.21 /
    0.4 m, as PX4's SITL reports) and a 50 uT field (20 north, 46 down) at 50 Hz.  ``gnss`` /
    ``mag``: callables changing those tables before they are written."""
    from testbed.io.rundir import write_truth
    from testbed.io.schema import DTHETA_COLS, DV_COLS, FORCE_COLS, QUAT_COLS, RATE_COLS, RPY_COLS
    from testbed.rotations import dcm_from_quat, quat_from_euler
    truth, meta = synthetic_truth(duration_s, rate_hz)
    n, dt = len(truth), 1.0 / rate_hz
    lat, lon, h = float(truth["lat_rad"].iloc[0]), float(truth["lon_rad"].iloc[0]), float(truth["alt_m"].iloc[0])
    q = np.asarray(quat_from_euler(0.0, np.radians(pitch_deg), np.radians(yaw_deg)), float).ravel()
    dth, dv = stationary_increments(lat, h, q, n, dt)
    truth["lat_rad"], truth["lon_rad"], truth["alt_m"] = lat, lon, h
    truth[["vn_mps", "ve_mps", "vd_mps", "tas_mps"]] = 0.0
    truth[QUAT_COLS] = q
    truth[RPY_COLS] = (0.0, np.radians(pitch_deg), np.radians(yaw_deg))
    truth[RATE_COLS] = dth[1] / dt
    truth[FORCE_COLS] = dv[1] / dt
    truth[DTHETA_COLS], truth[DV_COLS] = dth, dv
    truth["segment"], truth["mode"] = 0, "cruise"
    meta = {**meta, "mission": "standing", "segments": [{"index": 0, "name": "standing", "type": "cruise",
                                                         "t_start_s": 0.0, "t_end_s": float(truth["t_s"].iloc[-1])}],
            "tracking": []}
    d.mkdir(parents=True, exist_ok=True)
    write_truth(d, truth, meta)
    im = truth[["t_s", *DTHETA_COLS]].copy()
    bias = np.asarray(accel_bias_b_mps2, float)
    for j, c in enumerate(DV_COLS):
        im[c] = dv[:, j] + np.r_[0.0, np.full(n - 1, bias[j] * dt)]
    im["sat_flags"] = np.zeros(n, np.uint8)
    step = int(round(rate_hz / 10.0))
    g = truth.iloc[::step][["t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps"]].reset_index(drop=True)
    g.insert(1, "t_avail_s", g["t_s"])
    g["fix_type"], g["num_sats"], g["hdop"], g["vdop"] = 3, 10, 0.9, 1.4
    g["sigma_n_m"], g["sigma_e_m"], g["sigma_d_m"] = 0.3 / np.sqrt(2.0), 0.3 / np.sqrt(2.0), 0.4
    m = truth.iloc[::max(1, int(round(rate_hz / 50.0)))]
    b = dcm_from_quat(q).T @ np.array([20.0, 0.0, 46.0])
    mg = pd.DataFrame({"t_s": m["t_s"].to_numpy(), "mx_uT": b[0], "my_uT": b[1], "mz_uT": b[2]})
    return _write_streams(d, im, gnss(g) if gnss else g, mag(mg) if mag else mg)
