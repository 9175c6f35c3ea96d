"""Appendix A: accelerometer scale factors from the zero-velocity stops of a land vehicle.

The book's procedure.  The non-stationary part of the INS velocity error grows with the
velocity itself (eq. A.1): along the direction of travel delta V = mu V, mu the scale
factor of the accelerometer along it; across it Phi_up V, Phi_up the azimuth error.  It
vanishes whenever the vehicle stops, so at a stop the INS velocity (a zero-velocity update,
ZUPT) is the stationary error alone, while the position error at a surveyed stop holds
the non-stationary part integrated over the leg: mu L along track, Phi_up L across.  With
the IMU's x axis along the vehicle's longitudinal axis (stage 1) the legs give mu_x;
turned 90 deg on the vehicle (stage 2, y along the vehicle) they give mu_y.  The vertical
accelerometer never sees a velocity change on level ground: not observable here.

Simulation.  No ground-track mission exists in ``missions/`` (the flight missions have a
take-off roll, not stops), so the vehicle is simulated kinematically: a straight level
road along a parallel at a known place, east in stage 1 and back west in stage 2; each
stage starts with a 60 s stop (alignment), then legs of constant acceleration (2 m/s^2 to
15 m/s), cruise, constant braking and a 20 s stop.  The truth (:func:`vehicle_truth`, the
project's truth schema) follows from the navigation equation at constant latitude,
f^n = v' + (2 w_ie + w_en) x v - g^n with the J2 gravity and w_ib = w_ie + w_en (level,
constant heading), integrated exactly over each interval (the speed is piecewise linear).
Each stage is one power-on of the part (``simulate_imu``, ``unit_seed`` fixed, its own run
seed), navigated with the project's strapdown (:func:`testbed.nav.strapdown.integrate`).

Processing (per stage).  At every stop the INS is realigned: level and heading by TRIAD from
the mean specific force and the known road direction, the gyro bias as the mean rate less
the Earth rate, position reset to the surveyed point and velocity to 0; it then runs free
to the next stop.  There, with T the time since the reset, the stationary error (driven by
what the realignment left: a tilt growing with the residual gyro drift, so delta v ~ t^2)
gives delta r_stat = delta v(T) T / 3, and the along-track remainder of the position error
is mu L.  mu is the least-squares slope over the legs, its sigma from the scatter of the
legs about it (legs are independent after each realignment; a Student t with n - 1 dof).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from testbed import earth
from testbed.io.schema import DTHETA_COLS, DV_COLS, FORCE_COLS, RATE_COLS, TRUTH_COLS

DEFAULT_LAT_RAD = math.radians(45.0)
SPEED_MPS = 15.0
ACCEL_MPS2 = 2.0
CRUISE_S = 10.0
STOP_S = 20.0
FIRST_STOP_S = 60.0
LEGS = 16
RATE_HZ = 100.0
_ZUPT_TAG = 0x2A17


@dataclass(frozen=True)
class Route:
    """The drive of one stage: a first stop, then ``legs`` x (accelerate, cruise, brake, stop)."""
    legs: int = LEGS
    speed_mps: float = SPEED_MPS
    accel_mps2: float = ACCEL_MPS2
    cruise_s: float = CRUISE_S
    stop_s: float = STOP_S
    first_stop_s: float = FIRST_STOP_S

    def phases(self, rate_hz: float):
        """(n_intervals, acceleration m/s^2, leg index, stopped) per phase; durations on samples."""
        n = lambda s: int(round(s * rate_hz))  # noqa: E731
        na = n(self.speed_mps / self.accel_mps2)
        a = self.speed_mps / (na / rate_hz)             # exact arrival at the speed
        out = [(n(self.first_stop_s), 0.0, 0, True)]
        for k in range(1, self.legs + 1):
            out += [(na, a, k, False), (n(self.cruise_s), 0.0, k, False), (na, -a, k, False),
                    (n(self.stop_s), 0.0, k, True)]
        return out


def vehicle_truth(route: Route, heading_rad: float, mount_yaw_rad: float = 0.0,
                  lat_rad: float = DEFAULT_LAT_RAD, lon_rad: float = 0.0, alt_m: float = 0.0,
                  rate_hz: float = RATE_HZ):
    """Truth table (the truth schema) of a vehicle driving ``route`` along a parallel.

    heading_rad : the road direction, pi/2 (east) or -pi/2 (west); the IMU's yaw on the vehicle
    is ``mount_yaw_rad`` (0: IMU x forward; -pi/2: IMU y forward).  Returns (truth, stops):
    stops is a list of (first_row, last_row, leg) of each stop (leg 0: the first one).
    """
    import pandas as pd

    from testbed.io.schema import MODES
    from testbed.rotations import euler_from_dcm, quat_from_dcm

    east = round(math.sin(heading_rad))
    if abs(east) != 1:
        raise ValueError("heading_rad: the road runs along a parallel (allowed: pi/2 east, -pi/2 west)")
    dt = 1.0 / rate_hz
    acc, leg, stopped = [], [], []
    for n, a, k, st in route.phases(rate_hz):
        acc += [a] * n
        leg += [k] * n
        stopped += [st] * n
    acc = np.array(acc)
    V0 = np.concatenate([[0.0], np.cumsum(acc * dt)])           # speed at row times
    V0 = np.where(np.abs(V0) < 1e-9, 0.0, V0)
    v0 = V0[:-1]
    ds = v0 * dt + 0.5 * acc * dt * dt                         # per interval: exact for constant a
    dV2 = v0 * v0 * dt + v0 * acc * dt * dt + acc * acc * dt ** 3 / 3.0
    s = np.concatenate([[0.0], np.cumsum(ds)])
    R_N, R_E = earth.radii(lat_rad)
    rE = R_E + alt_m
    w_ie = earth.earth_rate_n(lat_rad)
    g_n = earth.gravity_j2_n(lat_rad, alt_m)
    tan = math.tan(lat_rad)
    C_nb = _yaw_dcm(heading_rad + mount_yaw_rad)
    C_bn = C_nb.T
    nrow = len(V0)
    # the increments: C_bn times the interval integrals of w_ie + w_en and of f^n
    int_w = np.outer(np.full(nrow - 1, dt), w_ie) + np.outer(east * ds / rE, [1.0, 0.0, -tan])
    # f^n = v' + (2 w_ie + w_en) x v - g^n with v = (0, u, 0): north 2 W sin(lat) u + u^2 tan/rE,
    # east u', down 2 W cos(lat) u + u^2 / rE (Coriolis and transport rate), then - g^n
    cor_n, cor_d = 2 * earth.OMEGA_IE_RADPS * math.sin(lat_rad), 2 * earth.OMEGA_IE_RADPS * math.cos(lat_rad)
    f_int = np.column_stack([cor_n * east * ds + dV2 * tan / rE - g_n[0] * dt,
                             east * acc * dt,
                             cor_d * east * ds + dV2 / rE - g_n[2] * dt])
    dth = np.vstack([np.zeros((1, 3)), int_w @ C_bn.T])
    dv = np.vstack([np.zeros((1, 3)), f_int @ C_bn.T])
    u = east * V0                                               # east velocity at the rows
    a_row = east * np.concatenate([acc[:1], acc])               # acceleration of the interval ending at the row
    rate = (w_ie[None, :] + np.outer(u / rE, [1.0, 0.0, -tan])) @ C_bn.T
    f_n = np.column_stack([cor_n * u + u * u * tan / rE - g_n[0], a_row, cor_d * u + u * u / rE - g_n[2]])
    force = f_n @ C_bn.T
    roll, pitch, yaw = euler_from_dcm(C_nb)
    q = quat_from_dcm(C_nb)
    from testbed.sensors.baro import isa_pressure_pa
    df = pd.DataFrame({
        "t_s": np.arange(nrow) * dt, "lat_rad": np.full(nrow, lat_rad),
        "lon_rad": lon_rad + east * s / (rE * math.cos(lat_rad)), "alt_m": np.full(nrow, alt_m),
        "vn_mps": np.zeros(nrow), "ve_mps": u, "vd_mps": np.zeros(nrow),
        "qw": q[0], "qx": q[1], "qy": q[2], "qz": q[3],
        "roll_rad": float(roll), "pitch_rad": float(pitch), "yaw_rad": float(yaw),
    })
    for cols, arr in ((RATE_COLS, rate), (FORCE_COLS, force), (DTHETA_COLS, dth), (DV_COLS, dv)):
        for i, c in enumerate(cols):
            df[c] = arr[:, i]
    df["pressure_alt_m"] = alt_m
    df["static_pressure_pa"] = float(isa_pressure_pa(alt_m))
    df["tas_mps"] = V0
    for c in ("wind_n_mps", "wind_e_mps", "wind_d_mps", "agl_m"):
        df[c] = 0.0
    df["segment"] = np.concatenate([[0], leg]).astype(np.int64)
    df["mode"] = pd.Categorical(["ground"] * nrow, categories=list(MODES))
    stops, r = [], 1
    for n, _, k, st in route.phases(rate_hz):
        if st:
            stops.append((r, r + n - 1, k))
        r += n
    return df[TRUTH_COLS], stops


def _yaw_dcm(yaw_rad: float) -> np.ndarray:
    """C_nb of a level body at yaw ``yaw_rad``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _triad(f_b: np.ndarray, fwd_b: np.ndarray, up_n: np.ndarray, road_n: np.ndarray) -> np.ndarray:
    """C_nb from the measured specific force (along up_n at rest) and the body axis along the road."""
    def frame(v1, v2):
        a = v1 / np.linalg.norm(v1)
        b = np.cross(a, v2)
        b /= np.linalg.norm(b)
        return np.column_stack([a, b, np.cross(a, b)])
    return frame(up_n, road_n) @ frame(f_b, fwd_b).T


@dataclass
class Leg:
    """One leg: from the realignment at the end of a stop to the start of the next stop."""
    leg: int
    length_m: float
    duration_s: float               # T, since the realignment
    dr_ned_m: np.ndarray            # INS position error at the stop, NED
    dv_ned_mps: np.ndarray          # INS velocity at the stop (the ZUPT): the stationary error
    along_m: float                  # along-track non-stationary error: dr - dv T/3, along the road


@dataclass
class StageResult:
    stage: int
    axis: str                       # the accelerometer along the vehicle: "x" or "y"
    name: str                       # its eq. 7.1 scale factor: "alpha_xx" or "alpha_yy"
    true: float
    estimate: float
    sigma: float
    cross_slope: float              # across-track error per metre: the azimuth error Phi_up
    seed: int
    legs: list = field(default_factory=list)

    @property
    def residual(self) -> float:
        return self.estimate - self.true


@dataclass
class ZuptResult:
    grade: str
    unit_seed: int
    stages: list                    # StageResult per stage (x, then y)

    def as_json(self) -> dict:
        return {"grade": self.grade, "procedure": "zupt", "unit_seed": self.unit_seed,
                "coefficients": [{"name": s.name, "unit": "-", "true": s.true, "estimate": s.estimate,
                                  "sigma": s.sigma, "residual": s.residual, "legs": len(s.legs),
                                  "seed": s.seed, "cross_slope": s.cross_slope} for s in self.stages]}

    def calibration(self, date: str | None = None):
        """A calibration file's content with the two scale factors (procedure "zupt")."""
        from testbed.calibration.calfile import Calibration, CoefficientEstimate, utc_now
        coefs = {s.name: CoefficientEstimate(s.name, "-", s.estimate, s.sigma) for s in self.stages}
        return Calibration(grade=self.grade, procedure="zupt", date=date or utc_now(), coefficients=coefs,
                           seed=self.stages[0].seed, unit_seed=self.unit_seed)


def zupt_run_seed(unit_seed: int, stage: int) -> int:
    """The run seed of stage ``stage`` (a power-on of its own) of part ``unit_seed``."""
    return int(np.random.SeedSequence([int(unit_seed), _ZUPT_TAG, int(stage)]).generate_state(1, np.uint32)[0])


def _stage(grade, unit_seed: int, stage: int, route: Route, lat_rad: float, rate_hz: float,
           disabled) -> StageResult:
    from testbed.nav.strapdown import integrate
    from testbed.rotations import quat_from_dcm
    from testbed.sensors.imu import simulate_imu

    heading = math.pi / 2 if stage == 1 else -math.pi / 2
    mount = 0.0 if stage == 1 else -math.pi / 2
    fwd_b = np.array([1.0, 0.0, 0.0]) if stage == 1 else np.array([0.0, 1.0, 0.0])
    truth, stops = vehicle_truth(route, heading, mount, lat_rad=lat_rad, rate_hz=rate_hz)
    seed = zupt_run_seed(unit_seed, stage)
    run = simulate_imu(truth, grade, seed=seed, unit_seed=unit_seed, disabled=disabled)
    t = run.imu["t_s"].to_numpy()
    dth = run.imu[DTHETA_COLS].to_numpy()
    dv = run.imu[DV_COLS].to_numpy()
    lat, lon, alt = (truth[c].to_numpy() for c in ("lat_rad", "lon_rad", "alt_m"))
    dt = 1.0 / rate_hz
    w_ie = earth.earth_rate_n(lat_rad)
    up_n = -earth.gravity_j2_n(lat_rad, float(alt[0]))
    road_n = np.array([0.0, math.sin(heading), 0.0])
    R_N, R_E = earth.radii(lat_rad)
    legs = []
    for (a0, a1, _), (b0, _, k) in zip(stops[:-1], stops[1:]):
        # realign over the stop a0..a1: level + heading by TRIAD, gyro bias = mean rate - Earth rate
        T_stop = (a1 - a0 + 1) * dt
        f_b = dv[a0:a1 + 1].sum(axis=0) / T_stop
        C_nb = _triad(f_b, fwd_b, up_n, road_n)
        b_g = dth[a0:a1 + 1].sum(axis=0) / T_stop - C_nb.T @ w_ie
        sl = slice(a1, b0 + 1)                      # row a1 is the reset epoch
        sol = integrate(t[sl], dth[sl] - b_g * dt, dv[sl], lat[a1], lon[a1], alt[a1], np.zeros(3),
                        quat_from_dcm(C_nb))
        T = t[b0] - t[a1]
        dr = np.array([(sol.lat_rad[-1] - lat[b0]) * (R_N + alt[b0]),
                       (sol.lon_rad[-1] - lon[b0]) * (R_E + alt[b0]) * math.cos(lat[b0]),
                       -(sol.alt_m[-1] - alt[b0])])
        dvn = sol.v_n_mps[-1].copy()
        L = abs(float(lon[b0] - lon[a1])) * (R_E + alt[b0]) * math.cos(lat_rad)
        ns = dr - dvn * T / 3.0
        legs.append(Leg(k, L, T, dr, dvn, float(ns @ road_n)))
    L = np.array([g.length_m for g in legs])
    y = np.array([g.along_m for g in legs])
    x = np.array([float((g.dr_ned_m - g.dv_ned_mps * g.duration_s / 3.0)[0]) for g in legs])
    mu = float(L @ y / (L @ L))
    res = y - mu * L
    sigma = math.sqrt(float(res @ res) / (len(L) - 1) / (L @ L))
    # across track (north): -Phi_up x the east displacement, east = sin(heading) L
    cross = float(-(L * math.sin(heading)) @ x / (L @ L))
    axis = "x" if stage == 1 else "y"
    true = float(run.errors["accel"]["error_matrix"]["xyz".index(axis)]["xyz".index(axis)])
    return StageResult(stage, axis, f"alpha_{axis}{axis}", true, mu, sigma, cross, seed, legs)


def calibrate_zupt(grade, unit_seed: int = 1, route: Route = Route(), lat_rad: float = DEFAULT_LAT_RAD,
                   rate_hz: float = RATE_HZ, disabled=()) -> ZuptResult:
    """Appendix A on part ``unit_seed`` of ``grade`` (a Grade or its name): both stages."""
    from testbed.sensors.grades import load_grade

    if isinstance(grade, str):
        grade = load_grade(grade)
    stages = [_stage(grade, int(unit_seed), k, route, lat_rad, rate_hz, disabled) for k in (1, 2)]
    return ZuptResult(grade.name, int(unit_seed), stages)
