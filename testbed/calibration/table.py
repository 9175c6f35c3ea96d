"""The calibration table: procedure schedules and the truth of an IMU mounted on it.

The table stands at a known place (latitude, height), so local gravity g^n (the J2 model
of :mod:`testbed.earth`, the INS's) and Earth rate w_ie^n are known.  The IMU sits at the
table's centre of rotation (no lever arm).  A schedule is a sequence of segments, each
either a **static** dwell in a known orientation C_nb or a **rotation** at a constant
rate about a body-fixed axis (a rate-table run, or the re-fixturing move between two
orientations).  Only segments marked ``used`` feed the estimator: the moves between
positions are made by hand or by an indexing head whose motion is not measured, as in a
real multi-position test.

Procedures (durations are those of a short MEMS factory calibration):

``six-position``
    each body axis down and up (the six faces), 60 s each, at one heading.
``twelve-position``
    the six faces, each at two headings 180 deg apart, 60 s each: the horizontal Earth
    rate reverses in body between the two, which separates more of the gyro terms.
``rate-table``
    table axis vertical: each body axis up, then down, 30 s static then a constant rate
    +w and -w for 8 turns each; then the same axis horizontal (table tilted 90 deg),
    8 turns each way, so gravity turns in the plane of the other two axes (that is what
    separates beta_ijk with k != j).  w = 90 deg/s, or 30 % of the gyro range if lower.
``full``
    twelve-position followed by rate-table, in one run (one turn-on).

Truth: a static dwell is :func:`testbed.sensors.static.static_truth`; a rotation at rate
w about body axis e from C_nb0 has C_nb(t) = C_nb0 R(e, w t), body rate
w e + C_bn(t) w_ie^n and specific force -C_bn(t) g^n, whose integrals over each output
interval (the increments: integrals in the instantaneous body axes, as the schema
defines them) are closed-form (Rodrigues' formula integrated term by term).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from testbed import earth
from testbed.io.schema import DTHETA_COLS, DV_COLS, FORCE_COLS, RATE_COLS
from testbed.rotations import DEG, dcm_to_rotvec, quat_from_dcm, skew

PROCEDURES = ("six-position", "twelve-position", "rate-table", "full")
DWELL_S = 60.0                 # multi-position dwell per orientation
TABLE_DWELL_S = 30.0           # static dwell before each rate-table run
TABLE_TURNS = 8                # turns per rate-table run and direction
TABLE_RATE_RADPS = 90.0 * DEG
MOVE_RATE_RADPS = 30.0 * DEG   # re-fixturing move between orientations (not used)
DEFAULT_LAT_RAD = 45.0 * DEG
DEFAULT_ALT_M = 0.0
AX = "xyz"


@dataclass(frozen=True)
class Segment:
    """One piece of a schedule: ``rate_radps`` about the body-fixed ``axis_b`` for
    ``n`` output intervals (rate 0: static).  ``used``: data for the estimator."""
    n: int
    rate_radps: float = 0.0
    axis_b: tuple = (0.0, 0.0, 1.0)
    used: bool = True
    label: str = ""

    @property
    def static(self) -> bool:
        return self.rate_radps == 0.0


@dataclass
class Schedule:
    """A procedure's segments from an initial orientation, at one output rate and place."""
    procedure: str
    rate_hz: float
    C_nb0: np.ndarray
    segments: list = field(default_factory=list)
    lat_rad: float = DEFAULT_LAT_RAD
    alt_m: float = DEFAULT_ALT_M

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def duration_s(self) -> float:
        return sum(s.n for s in self.segments) * self.dt_s

    def rows(self):
        """(first_row, last_row, segment) per segment; rows of the truth table, row 0 the epoch."""
        r = 1
        for s in self.segments:
            yield r, r + s.n - 1, s
            r += s.n


def face(down_axis: int, down_sign: int, heading_rad: float = 0.0) -> np.ndarray:
    """C_nb with body axis ``down_axis`` (0 x, 1 y, 2 z) pointing down (``down_sign`` +1) or
    up (-1), the next axis (cyclically) pointing to ``heading_rad`` from north."""
    d = np.zeros(3)
    d[down_axis] = down_sign
    h = np.zeros(3)
    h[(down_axis + 1) % 3] = 1.0
    C0 = np.vstack([h, np.cross(d, h), d])          # rows: the body vectors along N, E, D
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    Rd = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rd @ C0


def _steps(duration_s: float, rate_hz: float) -> int:
    return max(1, int(round(duration_s * rate_hz)))


class _Builder:
    """Appends segments while tracking the attitude, so moves can be planned."""

    def __init__(self, procedure: str, rate_hz: float, C_nb0: np.ndarray, lat_rad: float, alt_m: float):
        self.sched = Schedule(procedure, rate_hz, C_nb0.copy(), [], lat_rad, alt_m)
        self.C = C_nb0.copy()

    def static(self, duration_s: float, label: str):
        self.sched.segments.append(Segment(_steps(duration_s, self.sched.rate_hz), label=label))

    def rotate(self, axis_b, rate_radps: float, angle_rad: float, used: bool, label: str):
        n = _steps(abs(angle_rad / rate_radps), self.sched.rate_hz)
        w = math.copysign(abs(angle_rad) / (n * self.sched.dt_s), rate_radps)   # exact arrival
        e = np.asarray(axis_b, float) / np.linalg.norm(axis_b)
        self.sched.segments.append(Segment(n, w, tuple(e), used, label))
        self.C = self.C @ _rot(e, w * n * self.sched.dt_s)

    def move_to(self, C_target: np.ndarray):
        """The re-fixturing move: one rotation about the body axis that takes C to C_target."""
        rv = dcm_to_rotvec(self.C.T @ C_target)
        ang = float(np.linalg.norm(rv))
        if ang < 1e-12:
            return
        self.rotate(rv / ang, MOVE_RATE_RADPS, ang, used=False, label="move")
        self.C = C_target.copy()    # drop the rounding of the composed rotation


def _rot(e: np.ndarray, angle: float) -> np.ndarray:
    K = skew(e)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


FACE_NAMES = {(2, 1): "z down", (2, -1): "z up", (0, 1): "x down", (0, -1): "x up",
              (1, 1): "y down", (1, -1): "y up"}
_FACES = ((2, 1), (2, -1), (0, 1), (0, -1), (1, 1), (1, -1))


def _positions(b: _Builder, headings):
    for ax, sg in _FACES:
        for hd in headings:
            b.move_to(face(ax, sg, hd))
            b.static(DWELL_S, f"{FACE_NAMES[(ax, sg)]}, heading {hd / DEG:.0f} deg")


def table_rate_radps(grade) -> float:
    """The rate-table rate: 90 deg/s, or 30 % of the gyro range where that is lower."""
    rng = grade.gyro.range
    return min(TABLE_RATE_RADPS, 0.3 * rng) if math.isfinite(rng) else TABLE_RATE_RADPS


def _rate_table(b: _Builder, w: float):
    turns = TABLE_TURNS * 2.0 * math.pi
    for ax in range(3):
        e = np.zeros(3)
        e[ax] = 1.0
        for sg, what in ((-1, "up"), (1, "down")):
            b.move_to(face(ax, sg))
            b.static(TABLE_DWELL_S, f"{AX[ax]} {what}, table")
            for sign in (1.0, -1.0):
                b.rotate(e, sign * w, turns, True, f"{AX[ax]} {what}, {sign * w / DEG:+.0f} deg/s")
        nxt = (ax + 1) % 3                   # axis ax horizontal: the next axis down
        b.move_to(face(nxt, 1))
        b.static(TABLE_DWELL_S, f"{AX[ax]} horizontal, table")
        for sign in (1.0, -1.0):
            b.rotate(e, sign * w, turns, True, f"{AX[ax]} horizontal, {sign * w / DEG:+.0f} deg/s")


def schedule(procedure: str, rate_hz: float, table_rate: float = TABLE_RATE_RADPS,
             lat_rad: float = DEFAULT_LAT_RAD, alt_m: float = DEFAULT_ALT_M) -> Schedule:
    """The segments of a procedure (see the module) for an IMU at ``rate_hz``; ``table_rate``
    [rad/s] is the rate-table rate (:func:`table_rate_radps` of the grade)."""
    b = _Builder(procedure, rate_hz, face(2, 1), lat_rad, alt_m)
    if procedure == "six-position":
        _positions(b, (0.0,))
    elif procedure == "twelve-position":
        _positions(b, (0.0, math.pi))
    elif procedure == "rate-table":
        _rate_table(b, table_rate)
    elif procedure == "full":
        _positions(b, (0.0, math.pi))
        _rate_table(b, table_rate)
    else:
        raise ValueError(f"unknown procedure {procedure!r} (allowed: {', '.join(PROCEDURES)})")
    return b.sched


def _rotation_increments(C_nb0, w: float, e: np.ndarray, n: int, dt: float, w_ie_n, g_n):
    """Increments, rates and forces of n intervals rotating at w about body axis e from C_nb0.

    C_bn(t) = R(e, w t)^T C_bn0 with R^T = I - sin(wt) K + (1 - cos(wt)) K^2, so the interval
    integral of C_bn is (dt I - S K + (dt - C) K^2) C_bn0 with S = int sin, C = int cos,
    evaluated in product form (no cancellation at small w dt).
    """
    K = skew(e)
    K2 = K @ K
    C_bn0 = C_nb0.T
    t0 = np.arange(n) * dt
    tm = t0 + 0.5 * dt
    half = math.sin(0.5 * w * dt) * 2.0 / w
    S = half * np.sin(w * tm)                  # int_{t0}^{t0+dt} sin(w t) dt
    Cc = half * np.cos(w * tm)                 # int cos(w t) dt
    u_w = C_bn0 @ w_ie_n
    u_g = C_bn0 @ g_n
    Ku_w, K2u_w, Ku_g, K2u_g = K @ u_w, K2 @ u_w, K @ u_g, K2 @ u_g
    int_w = dt * u_w + np.outer(-S, Ku_w) + np.outer(dt - Cc, K2u_w)      # int C_bn w_ie^n
    int_g = dt * u_g + np.outer(-S, Ku_g) + np.outer(dt - Cc, K2u_g)      # int C_bn g^n
    dth = w * dt * e[None, :] + int_w
    dv = -int_g
    t1 = t0 + dt                               # instantaneous rate and force at the row times
    s1, c1 = np.sin(w * t1)[:, None], np.cos(w * t1)[:, None]
    rate = w * e[None, :] + u_w + (-s1) * Ku_w + (1.0 - c1) * K2u_w
    force = -(u_g + (-s1) * Ku_g + (1.0 - c1) * K2u_g)
    return dth, dv, rate, force


def table_truth(sched: Schedule):
    """The truth table (t_s, increments, rates, forces, q_nb) of a schedule.

    Row 0 is the epoch (zero increments); rows follow :meth:`Schedule.rows`.
    """
    import pandas as pd

    from testbed.sensors.static import static_truth

    dt = sched.dt_s
    w_ie_n = earth.earth_rate_n(sched.lat_rad)
    g_n = earth.gravity_j2_n(sched.lat_rad, sched.alt_m)
    parts, quats = [], []
    C = sched.C_nb0.copy()
    for s in sched.segments:
        if s.static:
            st = static_truth(s.n * dt / 3600.0, sched.rate_hz, sched.lat_rad, sched.alt_m,
                              quat_from_dcm(C))
            st = st.iloc[1:1 + s.n]
            parts.append(np.hstack([st[c].to_numpy() for c in (DTHETA_COLS, DV_COLS, RATE_COLS, FORCE_COLS)]))
            quats.append(np.repeat(quat_from_dcm(C)[None, :], s.n, axis=0))
        else:
            e = np.asarray(s.axis_b, float)
            dth, dv, rate, force = _rotation_increments(C, s.rate_radps, e, s.n, dt, w_ie_n, g_n)
            parts.append(np.hstack([dth, dv, rate, force]))
            ang = s.rate_radps * dt * np.arange(1, s.n + 1)
            Cs = C[None] @ _rots(e, ang)
            quats.append(quat_from_dcm(Cs))
            C = Cs[-1]
    data = np.vstack([np.zeros((1, 12))] + parts)
    q = np.vstack([quat_from_dcm(sched.C_nb0)[None, :]] + quats)
    cols = DTHETA_COLS + DV_COLS + RATE_COLS + FORCE_COLS
    C_bn0 = sched.C_nb0.T
    data[0, 6:9] = C_bn0 @ w_ie_n               # the epoch's rate and force (no increments)
    data[0, 9:12] = -C_bn0 @ g_n
    df = pd.DataFrame(data, columns=cols)
    df.insert(0, "t_s", np.arange(len(df)) * dt)
    for i, c in enumerate(("qw", "qx", "qy", "qz")):
        df[c] = q[:, i]
    return df


def _rots(e: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """R(e, angle) for each angle, (n, 3, 3)."""
    K = skew(e)
    s = np.sin(angles)[:, None, None]
    c = np.cos(angles)[:, None, None]
    return np.eye(3)[None] + s * K[None] + (1.0 - c) * (K @ K)[None]
