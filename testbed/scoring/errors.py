"""Navigation errors against truth (DESIGN.md section 6): the error time series of a
solution on the truth rows, and the truth on a solution's times.

All errors are navigation minus truth.  Position errors are resolved in the truth's local
NED frame (m); the attitude error is the rotation vector of q_nav * conj(q_truth), i.e. the
small angle in n by which the computed frame is off (rad).  The per-row arithmetic is
compiled (:mod:`testbed.kernels.scoring`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from testbed.rotations import euler_from_quat, wrap_pi


@dataclass
class NavErrors:
    t_s: np.ndarray
    pos_ned_m: np.ndarray      # (n, 3)
    vel_ned_mps: np.ndarray    # (n, 3)
    att_rad: np.ndarray        # (n, 3) small-angle attitude error in n
    rpy_rad: np.ndarray        # (n, 3) roll, pitch, heading differences (heading wrapped)

    @property
    def pos_h_m(self) -> np.ndarray:
        return np.hypot(self.pos_ned_m[:, 0], self.pos_ned_m[:, 1])

    @property
    def pos_v_m(self) -> np.ndarray:
        return np.abs(self.pos_ned_m[:, 2])

    @property
    def vel_mps(self) -> np.ndarray:
        return np.linalg.norm(self.vel_ned_mps, axis=1)

    @property
    def att_deg(self) -> np.ndarray:
        return np.degrees(np.linalg.norm(self.att_rad, axis=1))


def position_error_ned(lat_rad, lon_rad, alt_m, lat_true_rad, lon_true_rad, alt_true_m):
    """Position error (n, 3) in the true local NED frame, m (exact, via ECEF; compiled in
    :mod:`testbed.kernels.scoring`)."""
    from testbed.kernels import scoring as KS
    arrs = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in
                                 (lat_rad, lon_rad, alt_m, lat_true_rad, lon_true_rad, alt_true_m)))
    return KS.position_error_ned(*(np.ascontiguousarray(x.reshape(-1)) for x in arrs))


def nav_errors(truth, lat_rad, lon_rad, alt_m, v_n_mps, q_nb) -> NavErrors:
    """Errors of a navigation solution sampled at the truth rows.

    ``truth`` is a truth table (columns of :mod:`testbed.io.schema`).  Roll and heading
    differences are wrapped to ±pi (a roll error through ±180 deg is small, not 360 deg).
    Rows whose attitude quaternion is not finite (a platform not yet started, or lost)
    get NaN attitude errors; the other errors follow the NaNs of their inputs.
    """
    from testbed.kernels import scoring as KS

    def col(x):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (len(truth),)))
    lt, ln, ht = (col(truth[c].to_numpy()) for c in ("lat_rad", "lon_rad", "alt_m"))
    pos = position_error_ned(col(lat_rad), col(lon_rad), col(alt_m), lt, ln, ht)
    vel = np.asarray(v_n_mps) - truth[["vn_mps", "ve_mps", "vd_mps"]].to_numpy()
    q_true = np.ascontiguousarray(truth[["qw", "qx", "qy", "qz"]].to_numpy(float))
    q_nb = np.ascontiguousarray(np.asarray(q_nb, dtype=float))
    att, rpy_nav = KS.attitude_errors(q_nb, q_true)
    rpy = np.stack([wrap_pi(rpy_nav[:, 0] - truth["roll_rad"].to_numpy()),
                    rpy_nav[:, 1] - truth["pitch_rad"].to_numpy(),
                    wrap_pi(rpy_nav[:, 2] - truth["yaw_rad"].to_numpy())], axis=1)
    return NavErrors(truth["t_s"].to_numpy(), pos, vel, att, rpy)


#: Metric name -> unit.  roll/pitch/heading and vel_n/e/d are signed component errors;
#: att_deg, vel_mps (norms), pos_h_m and pos_v_m are non-negative magnitudes.
METRICS = {
    "roll_deg": "deg", "pitch_deg": "deg", "heading_deg": "deg", "att_deg": "deg",
    "vel_n_mps": "m/s", "vel_e_mps": "m/s", "vel_d_mps": "m/s", "vel_mps": "m/s",
    "pos_h_m": "m", "pos_v_m": "m",
}


def error_series(errors: NavErrors) -> dict[str, np.ndarray]:
    """The metric time series of :data:`METRICS` (deg, m/s, m), roll and heading wrapped
    to ±180°."""
    rpy = np.degrees(np.column_stack([wrap_pi(errors.rpy_rad[:, 0]), errors.rpy_rad[:, 1],
                                      wrap_pi(errors.rpy_rad[:, 2])]))
    v = errors.vel_ned_mps
    return {"roll_deg": rpy[:, 0], "pitch_deg": rpy[:, 1], "heading_deg": rpy[:, 2],
            "att_deg": errors.att_deg, "vel_n_mps": v[:, 0], "vel_e_mps": v[:, 1],
            "vel_d_mps": v[:, 2], "vel_mps": errors.vel_mps,
            "pos_h_m": errors.pos_h_m, "pos_v_m": errors.pos_v_m}


def component_errors(errors: NavErrors) -> np.ndarray:
    """(n, 9) errors in the order of the sigma columns: roll, pitch, heading [rad] (wrapped),
    NED velocity [m/s], NED position [m]."""
    rpy = np.column_stack([wrap_pi(errors.rpy_rad[:, 0]), errors.rpy_rad[:, 1],
                           wrap_pi(errors.rpy_rad[:, 2])])
    return np.column_stack([rpy, errors.vel_ned_mps, errors.pos_ned_m])


def state_errors(errors: NavErrors) -> np.ndarray:
    """(n, 9) error-state vector [dr NED m, dv NED m/s, eps NED rad] with
    C_nb,nav = (I + [eps x]) C_nb,true: the order of the filters' covariances."""
    return np.column_stack([errors.pos_ned_m, errors.vel_ned_mps, errors.att_rad])


#: Largest gap between a navigation time and the truth row it is scored on [s]; beyond,
#: the truth is interpolated to the navigation times.
_SAME_TIME_S = 1e-9


def truth_at(truth: pd.DataFrame, t_s, with_mode: bool = True) -> pd.DataFrame:
    """The truth interpolated to the times ``t_s`` [s] (:func:`_interp_solution`): t_s,
    lat/lon/alt, NED velocity, q_nb, roll/pitch/yaw (of that quaternion) and ``mode`` (of
    the truth row whose interval (t_{k-1}, t_k] holds t; left out with ``with_mode``
    False).  Exact truth rows at row times; NaN (mode "") outside the truth's time span.
    """
    tt = truth["t_s"].to_numpy(float)
    tq = np.asarray(t_s, dtype=float)
    inside = (tq >= tt[0]) & (tq <= tt[-1])
    lat, lon, alt, v, q = _interp_solution(
        tt, *(truth[c].to_numpy(float) for c in ("lat_rad", "lon_rad", "alt_m")),
        truth[["vn_mps", "ve_mps", "vd_mps"]].to_numpy(float),
        truth[["qw", "qx", "qy", "qz"]].to_numpy(float), tq)
    k = np.clip(np.searchsorted(tt, tq, side="left"), 0, len(tt) - 1)
    exact = tt[k] == tq
    rpy = truth[["roll_rad", "pitch_rad", "yaw_rad"]].to_numpy(float)[k]
    between = inside & ~exact
    if between.any():
        rpy[between] = np.column_stack(euler_from_quat(q[between]))
    out = {"t_s": tq, "lat_rad": lat, "lon_rad": lon, "alt_m": alt,
           "vn_mps": v[:, 0], "ve_mps": v[:, 1], "vd_mps": v[:, 2],
           "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
           "roll_rad": rpy[:, 0], "pitch_rad": rpy[:, 1], "yaw_rad": rpy[:, 2]}
    out = {c: (x if c == "t_s" else np.where(inside, x, np.nan)) for c, x in out.items()}
    if with_mode:
        out["mode"] = np.where(inside, truth["mode"].astype(str).to_numpy()[k], "")
    return pd.DataFrame(out)


def _truth_rows(truth: pd.DataFrame, t_nav: np.ndarray):
    """The truth rows at the navigation times when the times agree (a slice when they are a
    contiguous run of rows, else their indices), None when the truth must be interpolated."""
    tt = truth["t_s"].to_numpy(float)
    if t_nav.size and tt.size:
        k = np.searchsorted(tt, t_nav)
        if np.all(k < tt.size) and np.all(np.abs(tt[np.minimum(k, tt.size - 1)] - t_nav) <= _SAME_TIME_S):
            k0 = int(k[0])
            return slice(k0, k0 + k.size) if np.array_equal(k, np.arange(k0, k0 + k.size)) else k
    return None


def scored_rows(truth: pd.DataFrame, run) -> slice:
    """The rows of ``run`` (a :class:`~testbed.nav.navigator.NavRun`, times ascending) a score
    compares with ``truth``: from ``run.row0`` on (before it the navigator has no solution),
    those whose time lies inside the truth's span [first, last truth time] [s].  A navigation
    that starts before its truth or runs on past its end (another navigator's output scored
    against a shorter flight, timestamps a fraction of a step late) is scored as if it had
    stopped at the truth's end: outside the span there is no truth to compare with, not an
    error to count (the NEES and the fault scores already kept to the span).  ValueError
    when no row is left."""
    t = np.asarray(run.t_s, dtype=float)
    tt = truth["t_s"].to_numpy(float)
    r0 = int(run.row0)
    lo = hi = r0
    if tt.size and t.size:
        lo = max(r0, int(np.searchsorted(t, tt[0], side="left")))
        hi = max(lo, int(np.searchsorted(t, tt[-1], side="right")))
    if hi <= lo:
        span = f"[{tt[0]:g}, {tt[-1]:g}] s" if tt.size else "empty"
        raise ValueError(f"no navigation row from row0 ({r0}) on lies inside the truth's time "
                         f"span ({span})")
    return slice(lo, hi)


def _scored_truth(truth: pd.DataFrame, t_nav: np.ndarray) -> pd.DataFrame:
    """Truth on the navigation rows: the truth rows themselves when the times agree."""
    k = _truth_rows(truth, t_nav)
    if k is None:
        return truth_at(truth, t_nav)
    rows = truth.iloc[k].reset_index(drop=True)
    return rows.assign(mode=rows["mode"].astype(str).to_numpy())


def _solution_rows(sol, rows: slice):
    return (np.asarray(sol.lat_rad, float)[rows], np.asarray(sol.lon_rad, float)[rows],
            np.asarray(sol.alt_m, float)[rows], np.asarray(sol.v_n_mps, float)[rows],
            np.asarray(sol.q_nb, float)[rows])


def _interp_solution(t, lat, lon, alt, v, q, tq):
    """A solution (rows at times t) at the times tq: position and velocity linear, the
    quaternion by normalized linear interpolation the shorter way; the rows themselves at
    row times; held at the end rows outside [t[0], t[-1]]."""
    k = np.clip(np.searchsorted(t, tq, side="left"), 1, len(t) - 1)
    w = np.clip((tq - t[k - 1]) / (t[k] - t[k - 1]), 0.0, 1.0)
    exact = w == 1.0

    def lin(x):
        x = np.asarray(x, float)
        ww = w.reshape((-1,) + (1,) * (x.ndim - 1))
        return np.where(exact.reshape(ww.shape), x[k], (1.0 - ww) * x[k - 1] + ww * x[k])
    q0, q1 = q[k - 1], q[k]
    q0 = np.where((np.sum(q0 * q1, axis=1) < 0.0)[:, None], -q0, q0)
    qi = (1.0 - w)[:, None] * q0 + w[:, None] * q1
    with np.errstate(invalid="ignore", divide="ignore"):
        qi = np.where(exact[:, None], q1, qi / np.linalg.norm(qi, axis=1, keepdims=True))
    return lin(lat), lin(lon), lin(alt), lin(v), qi
