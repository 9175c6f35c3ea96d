"""Strapdown INS in NED over IMU increments (API over :mod:`testbed.kernels.strapdown`).

:class:`Strapdown` holds one navigation state and advances it by blocks of
samples, so a platform can interleave corrections between blocks; the
per-sample loop is compiled.  :func:`integrate` is the one-shot form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from testbed.errors import check_times
from testbed.kernels import strapdown as K
from testbed.rotations import cross3

GRAVITY_MODELS = {"j2": K.GRAVITY_J2, "normal": K.GRAVITY_NORMAL}


@dataclass
class NavSolution:
    """Navigation output per sample: SI, NED, q_nb scalar-first."""
    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    alt_m: np.ndarray
    v_n_mps: np.ndarray      # (n, 3)
    q_nb: np.ndarray         # (n, 4)


def _gravity_code(gravity: str) -> int:
    try:
        return GRAVITY_MODELS[gravity]
    except KeyError:
        raise ValueError(f"gravity model '{gravity}' unknown (allowed: {', '.join(GRAVITY_MODELS)})") from None


class Strapdown:
    """A strapdown navigator started at an initial state.

    Parameters
    ----------
    lat_rad, lon_rad, alt_m : initial geodetic position (rad, rad, m above the ellipsoid)
    v_n_mps : initial NED velocity, m/s
    q_nb : initial attitude quaternion (scalar first)
    gravity : "j2" (JSBSim's model, default) or "normal" (Somigliana)
    baro_gains : (k1 [1/s], k2 [1/s^2], k3 [1/s^3]) third-order baro loop; None = open channel
    """

    def __init__(self, lat_rad, lon_rad, alt_m, v_n_mps, q_nb, gravity: str = "j2",
                 baro_gains=None):
        q = np.asarray(q_nb, float)
        if abs(np.linalg.norm(q) - 1.0) > 1e-6:
            raise ValueError(f"q_nb must be a unit quaternion, norm is {np.linalg.norm(q):.9f}")
        self.state = K.new_state(lat_rad, lon_rad, alt_m, np.asarray(v_n_mps, float), q)
        self.gravity = _gravity_code(gravity)
        self.baro_gains = np.zeros(3) if baro_gains is None else np.asarray(baro_gains, float)
        #: platform corrections held over each block (see kernels.strapdown.run_block):
        #: corr[0:3] n-frame rotation rate w_c [rad/s] (acts like a gyro drift in NED),
        #: corr[3:6] velocity correction acceleration a_c [m/s^2]
        self.corr = np.zeros(6)
        self._nan = None

    def run(self, t_s, dtheta_rad, dv_mps, baro_alt_m=None, out: NavSolution | None = None,
            out_offset: int = 0, validated: bool = False) -> NavSolution:
        """Advance through a block; row 0 of the block is the current epoch (its increments unused).

        Returns the solution at every row of the block (row 0 = the state on entry).
        ``validated``: the caller has checked the whole stream's times once (the navigator),
        so the per-block check is skipped.
        """
        t = np.ascontiguousarray(t_s, dtype=float)
        dth = np.ascontiguousarray(dtheta_rad, dtype=float)
        dv = np.ascontiguousarray(dv_mps, dtype=float)
        n = len(t)
        if dth.shape != (n, 3) or dv.shape != (n, 3):
            raise ValueError(f"increments must be ({n}, 3); got {dth.shape} and {dv.shape}")
        if not validated:
            check_times(t, "strapdown", min_rows=0, exc=ValueError)
        baro = self._no_baro(n) if baro_alt_m is None else np.ascontiguousarray(baro_alt_m, float)
        if out is None:
            out = NavSolution(t, np.empty(n), np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 4)))
            out_offset = 0
        K.run_block_out(dth, dv, t, self.state, self.gravity, baro, self.baro_gains, self.corr,
                        out.lat_rad, out.lon_rad, out.alt_m, out.v_n_mps, out.q_nb, out_offset)
        return out

    # -- corrections to the state (the kernel's previous-step entries move alike, so its
    # midpoint extrapolation sees no jump) ---------------------------------------------
    def shift_position_ned(self, dr_ned_m) -> None:
        """Move the position by dr (NED [m]) at the current latitude and height."""
        from testbed import earth
        st = self.state
        lat, h = float(st[K.S_LAT]), float(st[K.S_H])
        R_N, R_E = earth.radii(lat)
        dlat = float(dr_ned_m[0]) / (R_N + h)
        st[K.S_LAT] += dlat
        st[K.S_LAT_PREV] += dlat
        st[K.S_LON] += float(dr_ned_m[1]) / ((R_E + h) * np.cos(lat))
        st[K.S_H] -= float(dr_ned_m[2])
        st[K.S_H_PREV] -= float(dr_ned_m[2])

    def shift_velocity(self, dv_n_mps) -> None:
        """Add dv (NED [m/s]) to the velocity."""
        st = self.state
        st[K.S_VN:K.S_VD + 1] += dv_n_mps
        st[K.S_VN_PREV:K.S_VD_PREV + 1] += dv_n_mps

    def rotate_n(self, eps_n_rad) -> None:
        """Turn the attitude by the n-frame rotation vector eps: C_nb <- R(eps) C_nb (so
        ``rotate_n(-eps)`` removes an attitude error eps with C = (I + [eps x]) C_true)."""
        e = np.asarray(eps_n_rad, float)
        th = float(np.linalg.norm(e))
        if th == 0.0:
            return
        st = self.state
        w = np.cos(0.5 * th)
        v = np.sin(0.5 * th) / th * e
        q = st[K.S_QW:K.S_QZ + 1].copy()
        qn = np.array([w * q[0] - v @ q[1:], *(w * q[1:] + q[0] * v + cross3(v, q[1:]))])
        st[K.S_QW:K.S_QZ + 1] = qn / np.linalg.norm(qn)

    def take_state(self, other: "Strapdown") -> None:
        """Take another strapdown's position, velocity and attitude (its kernel history of
        increments stays this one's)."""
        st, so = self.state, other.state
        shift = so[:K.S_QZ + 1] - st[:K.S_QZ + 1]
        st[:K.S_QZ + 1] = so[:K.S_QZ + 1]
        for i_prev, i in ((K.S_VN_PREV, K.S_VN), (K.S_VE_PREV, K.S_VE), (K.S_VD_PREV, K.S_VD),
                          (K.S_LAT_PREV, K.S_LAT), (K.S_H_PREV, K.S_H)):
            st[i_prev] += shift[i]

    def _no_baro(self, n: int) -> np.ndarray:
        """n NaN baro samples (a view of one array kept per strapdown: the kernel only reads
        it, and a new np.full per block was a measurable share of a short block)."""
        a = self._nan
        if a is None or len(a) < n:
            a = self._nan = np.full(max(n, 256), np.nan)
        return a[:n]


def integrate(t_s, dtheta_rad, dv_mps, lat_rad, lon_rad, alt_m, v_n_mps, q_nb,
              gravity: str = "j2", baro_alt_m=None, baro_gains=None) -> NavSolution:
    """Integrate a whole increment stream from the initial state at t_s[0]."""
    sd = Strapdown(lat_rad, lon_rad, alt_m, v_n_mps, q_nb, gravity=gravity, baro_gains=baro_gains)
    return sd.run(t_s, dtheta_rad, dv_mps, baro_alt_m=baro_alt_m)
