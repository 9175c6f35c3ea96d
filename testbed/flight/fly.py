"""Fly a mission in JSBSim and record truth at the IMU rate.

The loop steps JSBSim at ``imu_rate_hz * substeps``; the autopilot and
guidance run at about 100 Hz; every JSBSim step's inertial state is kept in
10-s blocks, converted to IMU-rate truth columns as each block fills (the
per-sample JSBSim values likewise, written in place into numpy blocks, never into
Python lists), and the columns grow in place: a flight holds its truth table
about once, ~290 bytes per sample.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from testbed.flight import truth as T
from testbed.earth import G0_MPS2
from testbed.flight.autopilot import AP_RATE_HZ, GAINS, Autopilot, Gains
from testbed.flight.guidance import GuidanceContext, FlightError, TrackingStats, make_guidance
from testbed.flight.jsbsim_fdm import (SAMPLE_FACTORS, SAMPLE_INDEX, STEP_FACTORS,
                                      STEP_INDEX, JSBSimFDM)
from testbed.flight.modes import label_mode_codes
from testbed.errors import InputError
from testbed.io.schema import AIR_COLS, MODES, TRUTH_COLS

#: JSBSim is stepped at least this fast (Hz): increments are summed from exact
#: per-step differences, so a finer step makes them closer to a real MEMS's.
MIN_SIM_RATE_HZ = 1000.0
BLOCK_S = 10.0
IMU_RATE_RANGE_HZ = (50, 1000)
#: Beyond every project airframe's stall angle of attack (c172x ~16 deg): a stalled wing.
STALL_ALPHA_DEG = 20.0
#: A level segment that is this far off its altitude cannot be flown as commanded.
MAX_HOLD_ERR_M = 150.0


def substeps_for(imu_rate_hz: float) -> int:
    """JSBSim steps per IMU sample."""
    return max(1, math.ceil(MIN_SIM_RATE_HZ / imu_rate_hz - 1e-9))


@dataclass
class Flight:
    truth: pd.DataFrame
    meta: dict
    wall_s: float = 0.0
    sim_steps: int = 0


class _Columns:
    """Truth columns grown in place block by block: one array per column, enlarged by half
    again when full (``ndarray.resize``: a large array's realloc moves no data) and cut to
    length at the end, so a flight holds its table about once (a list of blocks joined at
    the end would hold it twice)."""

    def __init__(self, rows: int):
        self.cap = rows
        self.n = 0
        self.cols: dict[str, np.ndarray] = {}

    def add(self, **cols) -> None:
        k = len(next(iter(cols.values())))
        if self.n + k > self.cap:
            self.cap = max(self.n + k, self.cap + self.cap // 2)
            for a in self.cols.values():
                a.resize(self.cap, refcheck=False)
        for name, v in cols.items():
            a = self.cols.get(name)
            if a is None:
                a = self.cols[name] = np.empty(self.cap, dtype=np.asarray(v).dtype)
            a[self.n:self.n + k] = v
        self.n += k

    def take(self, name: str) -> np.ndarray:
        a = self.cols.pop(name)
        a.resize(self.n, refcheck=False)
        return a


class _Recorder:
    """Per-step inertial states in blocks -> IMU-rate truth columns (the states at the sample
    rows as NED position, velocity and attitude, and the IMU increments), into ``cols``."""

    def __init__(self, substeps: int, imu_rate_hz: float, cols: _Columns):
        self.n = substeps
        self.h = 1.0 / (imu_rate_hz * substeps)
        self.block = int(round(BLOCK_S * imu_rate_hz)) * substeps
        self.buf = np.empty((self.block + 1, len(STEP_INDEX)))
        self.fill = 0
        self.cols = cols
        self.att = None                           # attitude sign carry (truth.attitude_ned_block)
        self.started = False
        self.phi_prev = np.zeros((2, 3))          # last two JSBSim steps' rotation vectors
        self.dv_prev = np.zeros(3)

    def add(self, row) -> None:
        if not self.started:        # the state at t = 0 (SI): the first row, no increment yet
            self.started = True
            self._states(np.asarray(row, float)[None, :] * STEP_FACTORS, np.zeros((1, 3)), np.zeros((1, 3)))
        self.buf[self.fill] = row
        self.fill += 1
        if self.fill == self.block + 1:
            self.flush()

    def _states(self, st: np.ndarray, dtheta: np.ndarray, dv: np.ndarray) -> None:
        """Truth columns of the SI states ``st`` (k, STEP_COLS) at k sample rows."""
        c = STEP_INDEX
        ri = st[:, c["ri_x_m"]:c["ri_z_m"] + 1]
        vi = st[:, c["vi_x_mps"]:c["vi_z_mps"] + 1]
        lat, lon, alt, v_n = T.ned_states(ri, vi, st[:, c["epa_rad"]])
        q, roll, pitch, yaw, self.att = T.attitude_ned_block(
            st[:, c["roll_rad"]], st[:, c["pitch_rad"]], st[:, c["yaw_rad"]], self.att)
        self.cols.add(lat_rad=lat, lon_rad=lon, alt_m=alt,
                      vn_mps=v_n[:, 0], ve_mps=v_n[:, 1], vd_mps=v_n[:, 2],
                      qw=q[:, 0], qx=q[:, 1], qy=q[:, 2], qz=q[:, 3],
                      roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
                      dthx_rad=dtheta[:, 0], dthy_rad=dtheta[:, 1], dthz_rad=dtheta[:, 2],
                      dvx_mps=dv[:, 0], dvy_mps=dv[:, 1], dvz_mps=dv[:, 2])

    def flush(self) -> None:
        m = self.fill - 1          # steps in this block
        m -= m % self.n            # whole IMU samples only; the rest waits
        if m <= 0:
            return
        st = self.buf[: m + 1] * STEP_FACTORS
        c = STEP_INDEX
        C_ib = T.inertial_attitude(st[:, c["roll_rad"]], st[:, c["pitch_rad"]], st[:, c["yaw_rad"]],
                                   st[:, c["lat_geod_rad"]], st[:, c["lon_rad"]], st[:, c["epa_rad"]])
        ri = st[:, c["ri_x_m"]:c["ri_z_m"] + 1]
        vi = st[:, c["vi_x_mps"]:c["vi_z_mps"] + 1]
        phi, dv = T.step_increments(ri, vi, C_ib, self.h)
        del C_ib
        dth, dvk = T.imu_increments(phi, dv, self.n, self.phi_prev, self.dv_prev)
        self.phi_prev = np.vstack([self.phi_prev, phi])[-2:]
        self.dv_prev = dv[-1]
        sel = np.arange(self.n, m + 1, self.n)          # sample rows at the end of each interval
        self._states(st[sel], dth, dvk)
        rest = self.buf[m: self.fill].copy()
        self.buf[: len(rest)] = rest
        self.fill = len(rest)


class _Samples:
    """The per-sample JSBSim values (raw :data:`SAMPLE_COLS` rows) and the segment index: a
    row is written in place into a block buffer (no Python list per sample), each full block
    converted to SI truth columns into ``cols``."""

    def __init__(self, rows: int, cols: _Columns):
        self.cols = cols
        self.buf = np.empty((rows, len(SAMPLE_INDEX)))
        self.seg = np.empty(rows, np.int64)
        self.fill = 0

    def add(self, row, seg: int) -> None:
        if self.fill == len(self.buf):
            self.flush()
        self.buf[self.fill] = row
        self.seg[self.fill] = seg
        self.fill += 1

    def flush(self, keep: int | None = None) -> None:
        """The buffered rows (the first ``keep`` of them) into the columns."""
        m = self.fill if keep is None else min(keep, self.fill)
        k = SAMPLE_INDEX
        samp = self.buf[:m] * SAMPLE_FACTORS
        mass = samp[:, k["mass_kg"]]
        f_b = samp[:, k["fbx_n"]:k["fbz_n"] + 1] / mass[:, None]
        self.cols.add(wx_radps=samp[:, k["wx_radps"]], wy_radps=samp[:, k["wy_radps"]],
                      wz_radps=samp[:, k["wz_radps"]], fx_mps2=f_b[:, 0], fy_mps2=f_b[:, 1],
                      fz_mps2=f_b[:, 2], wow=samp[:, k["wow"]] > 0.5, segment=self.seg[:m],
                      **{name: samp[:, k[name]] for name in AIR_COLS})
        self.fill = 0


def _gust(wind, t_s: float) -> tuple[float, float, float]:
    n = e = d = 0.0
    for g in wind.gusts:
        if g.start_s <= t_s <= g.start_s + g.duration_s:
            k = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t_s - g.start_s) / g.duration_s))
            n += k * g.north_mps
            e += k * g.east_mps
            d += k * g.down_mps
    return n, e, d


def _check_safety(s: dict, af, guid, on_ground_ok: bool, guid_alt_m: float) -> str | None:
    """A reason to end the flight, or None."""
    if s["wow"] > 0.5 and not on_ground_ok:
        return "unintended ground contact (crash)"
    if s["wow"] < 0.5 and not on_ground_ok and s["tas_mps"] < 0.9 * af.stall_mps:
        return f"stall (TAS {s['tas_mps']:.1f} m/s below 0.9 x stall {af.stall_mps:.1f} m/s)"
    if s["wow"] < 0.5 and not af.aerobatic and s["alpha_rad"] > math.radians(STALL_ALPHA_DEG):
        return (f"stall (angle of attack {math.degrees(s['alpha_rad']):.0f} deg beyond "
                f"{STALL_ALPHA_DEG:.0f} deg)")
    if guid.holds_altitude and abs(s["alt_m"] - guid_alt_m) > MAX_HOLD_ERR_M:
        return (f"altitude not held ({s['alt_m']:.0f} m, commanded {guid_alt_m:.0f} m: "
                f"more than {MAX_HOLD_ERR_M:.0f} m off)")
    if not af.aerobatic:
        if abs(s["roll_rad"]) > math.radians(af.max_bank_deg + 30.0):
            return f"loss of control (bank {math.degrees(s['roll_rad']):.0f} deg)"
        if abs(s["pitch_rad"]) > math.radians(60.0):
            return f"loss of control (pitch {math.degrees(s['pitch_rad']):.0f} deg)"
    nz = -s["fbz_n"] / (s["mass_kg"] * G0_MPS2)
    if s["wow"] < 0.5 and (nz > 1.3 * af.max_load_factor or nz < 1.3 * min(af.min_load_factor, -0.5)):
        return f"overstress (load factor {nz:.2f})"
    return None


def _fuel_text(af, fuel_kg: float | None) -> str:
    kg = af.fuel_kg if fuel_kg is None else fuel_kg
    if kg is None:
        return "an unknown fuel load"
    text = f"{kg:.3g} kg of fuel"
    if af.cruise_fuel_flow_kgph:
        text += f": {kg / af.cruise_fuel_flow_kgph:.2f} h at cruise"
    return text


def fly(mission, imu_rate_hz: float | None = None, seed: int = 0, progress=None,
        fuel_kg: float | None = None) -> Flight:
    """Fly ``mission`` (a :class:`testbed.flight.missions.Mission`); return truth and metadata.

    Parameters
    ----------
    imu_rate_hz : truth/IMU sample rate, Hz (default: the mission's).
    seed : turbulence seed.
    progress : optional callable(sim_time_s) called about once per simulated second.
    fuel_kg : fuel on board at the start, kg (None: the model's load, the airframe's
        ``fuel_kg``); an override for tests, not a mission field (the truth cache does not
        key on it: :func:`testbed.flight.cache.fly_cached` never passes it).

    Raises
    ------
    FlightError naming the segment when the aircraft stalls, crashes or cannot
    reach what a segment commands, or runs out of fuel.
    """
    wall0 = time.perf_counter()
    af = mission.aircraft
    rate = float(imu_rate_hz or mission.imu_rate_hz)
    if not IMU_RATE_RANGE_HZ[0] <= rate <= IMU_RATE_RANGE_HZ[1]:
        raise InputError(f"imu_rate_hz: {rate:g} is out of range (allowed: {IMU_RATE_RANGE_HZ[0]} "
                         f"<= imu_rate_hz <= {IMU_RATE_RANGE_HZ[1]})")
    n_sub = substeps_for(rate)
    sim_rate = rate * n_sub
    ap_div = max(1, int(round(sim_rate / AP_RATE_HZ)))
    st = mission.start

    fdm = JSBSimFDM(af.name, af.jsbsim_xml_dir, sim_rate, seed=seed)
    tas0 = st.airspeed_mps if not st.on_ground else 0.0
    w = mission.wind
    fdm.initialize(lat_rad=st.lat_rad, lon_rad=st.lon_rad, alt_m=st.alt_m, ground_alt_m=st.ground_alt_m,
                   heading_rad=st.heading_rad, tas_mps=tas0, on_ground=st.on_ground,
                   gear_agl_m=af.gear_agl_m, throttle=af.cruise_throttle,
                   wind_ned_mps=(w.north_mps, w.east_mps, w.down_mps))
    fdm.set_turbulence(w.turbulence, w.turbulence_wind_mps)
    if fuel_kg is not None:
        fdm.set_fuel_kg(fuel_kg)

    gains = GAINS.get(af.name, Gains())
    ap = Autopilot(gains, elevator_trim=fdm.elevator_cmd(), throttle_trim=fdm.throttle_cmd(),
                   aileron_trim=fdm.aileron_cmd(), rudder_trim=fdm.rudder_cmd(), dt_s=ap_div / sim_rate)
    ctx = GuidanceContext(alt_m=st.alt_m, heading_rad=st.heading_rad, tas_mps=tas0 or af.cruise_mps,
                  airframe=af, ground_alt_m=st.ground_alt_m, gains=gains)
    segs = list(mission.segments)
    block = int(round(BLOCK_S * rate))
    states, sampled = _Columns(64 * block), _Columns(64 * block)
    rec = _Recorder(n_sub, rate, states)
    samples = _Samples(block, sampled)
    stats: list[TrackingStats] = []

    i_seg = 0
    guid = make_guidance(segs[0], 0)
    s = fdm.read_ap()
    s["t_s"] = 0.0          # mission time (JSBSim's clock also counts the settling on the gear)
    guid.start(s, ctx)
    stats.append(TrackingStats(guid.name, segs[0].type, t_start_s=0.0))
    limit = guid.time_limit_s(ctx)

    rec.add(fdm.read_step())
    samples.add(fdm.read_sample(), 0)
    j = 0
    run = fdm.fdm.run
    step_getters = [n.get_double_value for n in fdm._step_nodes]
    sample_getters = [n.get_double_value for n in fdm._sample_nodes]
    buf = rec.buf
    block_rows = rec.block + 1
    next_progress = 1.0
    while True:
        # An autopilot tick, then ap_div JSBSim steps.
        s = fdm.read_ap()
        t = j / sim_rate
        s["t_s"] = t
        sp, tracked, done = guid.update(s, ctx)
        nz = -s["fbz_n"] / (s["mass_kg"] * G0_MPS2)
        stats[-1].add(s, tracked, nz)
        ground_ok = guid.kind == "hold" or (guid.kind in ("takeoff", "landing")
                                            and guid.phase in ("roll", "rotate", "flare", "rollout"))
        if s["fuel_kg"] <= 0.0:
            # the engine stops on the next step: say so before the stall it leads to
            raise FlightError(f"{mission.path}: fuel exhausted at t = {t:.1f} s in segment "
                              f"{guid.name} ({af.name} carries {_fuel_text(af, fuel_kg)})")
        why = _check_safety(s, af, guid, ground_ok, ctx.alt_m)
        if why is None and t - guid.t0 > limit:
            why = f"command not reached within {limit:.0f} s: {guid.unreached(s, ctx)}"
        if why is not None:
            raise FlightError(f"{mission.path}: segment {guid.name}: {why} at t = {t:.1f} s")
        if done:
            stats[-1].t_end_s = t
            i_seg += 1
            if i_seg >= len(segs):
                break
            guid = make_guidance(segs[i_seg], i_seg)
            guid.start(s, ctx)
            stats.append(TrackingStats(guid.name, segs[i_seg].type, t_start_s=t))
            limit = guid.time_limit_s(ctx)
            sp, tracked, _ = guid.update(s, ctx)
        fdm.set_controls(*ap.update(s, sp))
        if w.gusts:
            fdm.set_gust(*_gust(w, t))
        if progress is not None and t >= next_progress:
            progress(t)
            next_progress += 1.0
        # The per-step part of the loop, kept tight: it runs at the JSBSim rate.
        for _ in range(ap_div):
            run()
            j += 1
            buf[rec.fill] = [get() for get in step_getters]
            rec.fill += 1
            if rec.fill == block_rows:
                rec.flush()
            if j % n_sub == 0:
                samples.add([get() for get in sample_getters], i_seg)
    # Keep whole IMU intervals only.
    n_keep = j - j % n_sub
    rec.fill -= j - n_keep
    rec.flush()
    del buf, rec
    samples.flush(keep=n_keep // n_sub + 1 - sampled.n)
    truth = _assemble(states, sampled, rate, segs)
    meta = {
        "mission": mission.name,
        "mission_path": str(mission.path),
        "aircraft": af.name,
        "imu_rate_hz": rate,
        "sim_rate_hz": sim_rate,
        "seed": int(seed),
        "gps_week": st.gps_week,
        "gps_sow_s": st.gps_sow_s,
        "duration_s": float(truth["t_s"].iloc[-1]),
        "segments": [{"index": k, "name": x.name, "type": x.type, "t_start_s": x.t_start_s,
                      "t_end_s": x.t_end_s} for k, x in enumerate(stats)],
        "tracking": [x.report() for x in stats],
    }
    return Flight(truth, meta, wall_s=time.perf_counter() - wall0, sim_steps=j)


def _assemble(states: _Columns, sampled: _Columns, rate: float, segs) -> pd.DataFrame:
    """IMU-rate truth table (columns of :data:`testbed.io.schema.TRUTH_COLS`, float64, ``segment``
    int64, ``mode`` a Categorical over :data:`~testbed.io.schema.MODES`) from the columns."""
    n = sampled.n
    if states.n != n:
        raise RuntimeError(f"internal: {states.n} states but {n} samples")
    out = {"t_s": np.arange(n) / rate}
    for c in TRUTH_COLS[1:]:
        if c != "mode":
            out[c] = (states if c in states.cols else sampled).take(c)
    wow = sampled.take("wow")
    df = pd.DataFrame(out, copy=False)
    df["mode"] = pd.Categorical.from_codes(label_mode_codes(df, wow, [s.type for s in segs]),
                                           categories=list(MODES))
    return df
