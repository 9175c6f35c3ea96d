"""Strapdown mechanization: analytic cases (rest, Schuler, constant rotation), a plain-numpy
reference of the same equations, block stepping, baro hook, input errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import stationary_increments
from testbed import earth
from testbed.nav.strapdown import Strapdown, integrate
from testbed.rotations import (dcm_from_quat, quat_conj, quat_from_dcm, quat_from_euler,
                               quat_mult, quat_to_rotvec, rotvec_to_dcm, rotvec_to_quat)

RATE = 100.0


def test_at_rest_stays_at_rest():
    """One hour at rest with a perfect IMU: no drift beyond rounding.

    Rounding in the attitude update (~1e-16 rad per step) tilts the platform by ~1e-13 rad,
    and the unstable vertical channel amplifies a 2e-13 m/s^2 third-order residual of the
    n-frame rotation term: both stay below 0.1 mm and 1e-7 m/s in an hour.
    """
    lat, lon, h = math.radians(47.0), math.radians(8.0), 500.0
    q = quat_from_euler(0.1, -0.05, 1.0)
    n, dt = int(3600 * RATE) + 1, 1.0 / RATE
    dth, dv = stationary_increments(lat, h, q, n, dt)
    t = np.arange(n) * dt
    sol = integrate(t, dth, dv, lat, lon, h, np.zeros(3), q)
    R_N, R_E = earth.radii(lat)
    assert abs(sol.lat_rad[-1] - lat) * R_N < 1e-4
    assert abs(sol.lon_rad[-1] - lon) * R_E < 1e-4
    assert abs(sol.alt_m[-1] - h) < 1e-4
    assert np.max(np.abs(sol.v_n_mps)) < 1e-7
    att = np.linalg.norm(quat_to_rotvec(quat_mult(sol.q_nb[-1], quat_conj(q))))
    assert att < 1e-11


def test_schuler_period_equator():
    """A 1 m/s north velocity error at rest oscillates with the Schuler period 2 pi sqrt(R/g)."""
    lat, lon, h = 0.0, 0.0, 0.0
    q = np.array([1.0, 0.0, 0.0, 0.0])
    dt = 1.0
    n = 2 * 5100 + 1
    dth, dv = stationary_increments(lat, h, q, n, dt)
    t = np.arange(n) * dt
    # Baro-damp the (otherwise unstable) vertical channel so only the horizontal loop is free.
    baro = np.full(n, h)
    sol = integrate(t, dth, dv, lat, lon, h, np.array([1.0, 0.0, 0.0]), q,
                    baro_alt_m=baro, baro_gains=(0.3, 0.03, 0.001))
    vn = sol.v_n_mps[:, 0]
    # downward zero crossings of vn: at T/4 and 5T/4 (linear interpolation)
    k = np.flatnonzero((vn[:-1] > 0) & (vn[1:] <= 0))
    tz = t[k] + vn[k] / (vn[k] - vn[k + 1]) * dt
    period = tz[1] - tz[0]
    R_N, _ = earth.radii(lat)
    g = earth.gravity_j2_n(lat, h)[2]
    expected = 2 * math.pi * math.sqrt(R_N / g)          # 84.3 min
    assert abs(period - expected) / expected < 2e-3
    # amplitude conserved (undamped): next positive peak within 1 % of 1 m/s
    assert abs(np.max(vn[len(vn) // 2:]) - 1.0) < 0.01


def _spin_errors(dt):
    """Errors after 60 s of an IMU spinning at a constant inertial body rate while at rest.

    C_nb(t) = exp(-[W t x]) C0 exp([w t x]) with W = w_ie^n has inertial body rate w exactly, so
    dtheta = w dt and dv = integral of -C_bn(t) g dt (Gauss-Legendre, exact to rounding).
    The specific force turns in body axes, which exercises the rotation and sculling terms.
    """
    lat, lon, h = math.radians(40.0), 0.0, 100.0
    q0 = quat_from_euler(0.2, 0.1, -0.4)
    C0 = dcm_from_quat(q0)
    w = np.array([0.3, -0.2, 0.5])
    W = earth.earth_rate_n(lat)
    g_n = earth.gravity_j2_n(lat, h)
    n = int(round(60.0 / dt)) + 1
    t = np.arange(n) * dt

    def rot(v, tt):
        """exp([v tt x]) for every tt (m,): Rodrigues' formula, (m, 3, 3)."""
        a = np.linalg.norm(v)
        k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]]) / a
        th = a * np.asarray(tt, float)[:, None, None]
        return np.eye(3) + np.sin(th) * k + (1.0 - np.cos(th)) * (k @ k)

    def C_nb(tt):
        return rot(-W, tt) @ C0 @ rot(w, tt)

    x, wq = np.polynomial.legendre.leggauss(6)
    ts = t[:-1, None] + (x + 1) * dt / 2                       # (n - 1, 6) Gauss points
    f_b = -np.einsum("mji,j->mi", C_nb(ts.ravel()), g_n).reshape(n - 1, 6, 3)
    dv = np.zeros((n, 3))
    dv[1:] = np.einsum("k,mkc->mc", wq, f_b) * dt / 2
    dth = np.tile(w * dt, (n, 1))
    dth[0] = 0.0
    sol = integrate(t, dth, dv, lat, lon, h, np.zeros(3), q0)
    att = np.linalg.norm(quat_to_rotvec(quat_mult(sol.q_nb[-1], quat_conj(quat_from_dcm(C_nb([t[-1]])[0])))))
    R_N, _ = earth.radii(lat)
    return att, np.max(np.abs(sol.v_n_mps)), abs(sol.lat_rad[-1] - lat) * R_N


def test_spinning_at_rest_third_order():
    """The mechanization's error on a spinning IMU is third order in the step (Savage's
    rotation term plus two-sample sculling), and small at 100 Hz even at 36 deg/s."""
    att1, v1, p1 = _spin_errors(0.01)
    att2, v2, p2 = _spin_errors(0.005)
    assert att1 < 5e-11 and v1 < 1e-5 and p1 < 3e-4       # measured 2.2e-11, 3.7e-6, 1.1e-4
    for e1, e2 in ((att1, att2), (v1, v2), (p1, p2)):
        assert 6.0 < e1 / e2 < 10.0                         # 2^3 = 8


def test_block_stepping_matches_one_shot(flights):
    truth, _ = flights.get("maneuvering", "c172x")
    tr = truth.iloc[:20001]
    t = tr["t_s"].to_numpy()
    dth = tr[["dthx_rad", "dthy_rad", "dthz_rad"]].to_numpy()
    dv = tr[["dvx_mps", "dvy_mps", "dvz_mps"]].to_numpy()
    init = (tr["lat_rad"].iloc[0], tr["lon_rad"].iloc[0], tr["alt_m"].iloc[0],
            tr[["vn_mps", "ve_mps", "vd_mps"]].to_numpy()[0], tr[["qw", "qx", "qy", "qz"]].to_numpy()[0])
    one = integrate(t, dth, dv, *init)
    sd = Strapdown(*init)
    parts = []
    edges = [0, 777, 5000, 12345, 20000]
    for a, b in zip(edges[:-1], edges[1:]):
        s = sd.run(t[a:b + 1], dth[a:b + 1], dv[a:b + 1])
        parts.append(s.alt_m[1:] if a else s.alt_m)
    assert np.array_equal(np.concatenate(parts), one.alt_m)
    assert np.array_equal(s.q_nb[-1], one.q_nb[-1])


def test_baro_hook_damps_vertical_channel():
    lat, lon, h = math.radians(47.0), 0.0, 1000.0
    q = np.array([1.0, 0.0, 0.0, 0.0])
    dt, n = 0.01, 60001
    dth, dv = stationary_increments(lat, h, q, n, dt)
    t = np.arange(n) * dt
    open_ = integrate(t, dth, dv, lat, lon, h + 10.0, np.zeros(3), q)
    baro = np.full(n, np.nan)
    baro[::10] = h          # 10 Hz baro
    damped = integrate(t, dth, dv, lat, lon, h + 10.0, np.zeros(3), q,
                       baro_alt_m=baro, baro_gains=(0.3, 0.03, 0.001))
    # open: the 10 m error grows (time constant sqrt(R/2g) ~ 570 s: cosh(600/570) ~ 1.6)
    assert open_.alt_m[-1] - h > 14.0
    assert abs(damped.alt_m[-1] - h) < 0.05


def numpy_reference(t, dth, dv, lat, lon, h, v, q):
    """The same mechanization written plainly with numpy and testbed.earth (slow, independent)."""
    out_h = [h]
    pd = np.zeros(3)
    pd2 = np.zeros(3)
    pv = np.zeros(3)
    prev = None
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        a, b = dth[k], dv[k]
        phi = a + np.cross(pd / 12 if k < 3 else pd / 6 - pd2 / 24, a)
        r = np.cross(a, b)
        c = b + r / 2 + np.cross(a, r) / 6 + (np.cross(pd, b) + np.cross(pv, a)) / 12
        f_n = dcm_from_quat(q) @ c
        if prev is None:
            R_N, _ = earth.radii(lat)
            lat_m, h_m, v_m = lat + 0.5 * v[0] * dt / (R_N + h), h - 0.5 * v[2] * dt, v
        else:
            rr = 0.5 * dt / prev[3]
            lat_m, h_m = lat + rr * (lat - prev[0]), h + rr * (h - prev[1])
            v_m = v + rr * (v - prev[2])
        w_ie = earth.earth_rate_n(lat_m)
        w_en = earth.transport_rate_n(lat_m, h_m, v_m[0], v_m[1])
        zeta = (w_ie + w_en) * dt
        sf = f_n - 0.5 * np.cross(zeta, f_n)
        g = earth.gravity_j2_n(lat_m, h_m)
        v1 = v + sf + (g - np.cross(2 * w_ie + w_en, v_m)) * dt
        h1 = h - 0.5 * (v[2] + v1[2]) * dt
        R_N, _ = earth.radii(lat_m)
        lat1 = lat + 0.5 * (v[0] + v1[0]) * dt / (R_N + 0.5 * (h + h1))
        latm2 = 0.5 * (lat + lat1)
        R_N2, R_E2 = earth.radii(latm2)
        hm2 = 0.5 * (h + h1)
        lon1 = lon + 0.5 * (v[1] + v1[1]) * dt / ((R_E2 + hm2) * math.cos(latm2))
        vm2 = 0.5 * (v + v1)
        zeta2 = (earth.earth_rate_n(latm2) + earth.transport_rate_n(latm2, hm2, vm2[0], vm2[1])) * dt
        q = quat_mult(rotvec_to_quat(-zeta2), quat_mult(q, rotvec_to_quat(phi)))
        q = q / np.linalg.norm(q)
        prev = (lat, h, v, dt)
        lat, lon, h, v = lat1, lon1, h1, v1
        pd2, pd, pv = pd, a, b
        out_h.append(h)
    return lat, lon, np.array(out_h), v, q


def test_kernel_matches_numpy_reference(flights):
    truth, _ = flights.get("maneuvering", "c172x")
    tr = truth.iloc[6000:7001]          # 5 s inside the first turn
    t = tr["t_s"].to_numpy()
    dth = tr[["dthx_rad", "dthy_rad", "dthz_rad"]].to_numpy()
    dv = tr[["dvx_mps", "dvy_mps", "dvz_mps"]].to_numpy()
    init = (tr["lat_rad"].iloc[0], tr["lon_rad"].iloc[0], tr["alt_m"].iloc[0],
            tr[["vn_mps", "ve_mps", "vd_mps"]].to_numpy()[0], tr[["qw", "qx", "qy", "qz"]].to_numpy()[0])
    fast = integrate(t, dth, dv, *init)
    lat, lon, h, v, q = numpy_reference(t, dth, dv, *init)
    assert abs(fast.lat_rad[-1] - lat) < 1e-13
    assert abs(fast.lon_rad[-1] - lon) < 1e-13
    assert np.max(np.abs(fast.alt_m - h)) < 1e-8
    assert np.max(np.abs(fast.v_n_mps[-1] - v)) < 1e-10
    assert np.max(np.abs(fast.q_nb[-1] - q)) < 1e-12


@pytest.mark.parametrize("bad, match", [
    ("backwards", r"strapdown: t_s must increase: t\[3\] = 0\.010000 s after 0\.020000 s"),
    ("shape", r"increments must be \(5, 3\)"),
    ("quat", r"q_nb must be a unit quaternion"),
])
def test_bad_input_is_refused(bad, match):
    t = np.arange(5) * 0.01
    dth = np.zeros((5, 3))
    dv = np.zeros((5, 3))
    q = np.array([1.0, 0, 0, 0])
    if bad == "backwards":
        t[3] = 0.01
    if bad == "shape":
        dv = np.zeros((4, 3))
    if bad == "quat":
        q = np.array([1.0, 0.1, 0, 0])
    with pytest.raises(ValueError, match=match):
        integrate(t, dth, dv, 0.1, 0.2, 0.0, np.zeros(3), q)
