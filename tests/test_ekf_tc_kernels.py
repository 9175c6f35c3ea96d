"""The compiled kernels of ``ekf_tc`` (:mod:`testbed.kernels.ekf_tc`) against the
implementation they replace: the loosely coupled EKF's propagation on the whole state, and
plain numpy versions of the platform's former Python (antenna state, predicted observables,
one dense row at a time through the chi-square gate and the Joseph update, the monitor's
window sum)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed import earth
from testbed.kernels import ekf as KE
from testbed.kernels import ekf_tc as KT
from testbed.kernels import strapdown as KS
from testbed.sensors.gnss_sat.interface import predict

N1 = 32                       # the EKF's layout: 16 + 9 gyro matrix + 3 accel scale + 2 wind + 2 airspeed
I_SG, N_SG, I_SA = 16, 9, 25
N = N1 + 3 + 20               # + clock (2), iono scale, 20 bias slots


def _spd(rng, n, scale):
    A = rng.standard_normal((n, n)) * 0.3
    return (A @ A.T + np.eye(n)) * np.outer(scale, scale)


def _block(rng, m=101, rate=100.0):
    """A turning, accelerating second of IMU rows and the solution along it."""
    t = 50.0 + np.arange(m) / rate
    w = np.array([0.3, 0.05, 0.2])                    # rad/s: more than THETA_SUB per 0.1 s
    dth = np.tile(w / rate, (m, 1)) + 1e-5 * rng.standard_normal((m, 3))
    dv = np.tile(np.array([0.8, 0.5, -9.6]) / rate, (m, 1)) + 1e-4 * rng.standard_normal((m, 3))
    ang = 0.2 + 0.3 * (t - t[0])
    q = np.stack([np.cos(ang / 2), np.sin(ang / 2) * 0.6, np.sin(ang / 2) * 0.0, np.sin(ang / 2) * 0.8], 1)
    lat = np.full(m, math.radians(47.2)) + 1e-6 * (t - t[0])
    h = 1500.0 + 2.0 * (t - t[0])
    v = np.tile([55.0, 12.0, -2.0], (m, 1))
    return t, dth, dv, q, lat, h, v


@pytest.mark.parametrize("i_sg, n_sg, i_sa, n1", [(I_SG, N_SG, I_SA, N1),     # the default
                                                  (16, 3, 19, 26),             # gyro scale only
                                                  (-1, 0, -1, 20)])            # biases only
def test_propagate_matches_the_ekf_kernel_on_the_whole_state(i_sg, n_sg, i_sa, n1):
    rng = np.random.default_rng(5)
    t, dth, dv, q, lat, h, v = _block(rng)
    n = n1 + 23
    scale = np.r_[np.full(3, 5.0), np.full(3, 0.3), np.full(3, 0.01), np.full(3, 1e-3),
                  np.full(3, 0.05), 3.0, np.full(n1 - 20, 1e-3), np.full(2, 2.0),
                  0.01, 0.5, 30.0, 1.0, 0.2, np.full(20, 1.5)]
    P0 = _spd(rng, n, scale)
    x0 = 0.1 * scale * rng.standard_normal(n)
    Qc = (0.01 * scale) ** 2
    Qc[n1 + 3] = 0.0                                 # a slot without noise: pure decay
    tau = np.full(n, np.inf)
    tau[KE.I_BG:KE.I_BG + 3] = 300.0                 # nav-block Gauss-Markov states
    tau[n1 + 2] = 1800.0                             # iono scale
    tau[n1 + 3:n1 + 13] = 1800.0                     # half the bias slots in use
    u = np.zeros(n)
    u[KE.I_V:KE.I_E + 3] = 1e-3 * rng.standard_normal(6)
    k_man = np.array([2e-3, 1e-3])
    args = (t, dth, dv, q, lat, h, v)
    x_ref, P_ref, psi_ref = x0.copy(), P0.copy(), np.eye(n)
    KE.propagate(*args, x_ref, P_ref, Qc, tau, k_man, u, 0.1, KS.GRAVITY_J2, i_sg, n_sg, i_sa, 0.7,
                 psi_ref)
    x, P, psi = x0.copy(), P0.copy(), np.eye(n)
    KT.propagate(*args, x, P, Qc, tau, k_man, u, 0.1, KS.GRAVITY_J2, i_sg, n_sg, i_sa, 0.7, n1, psi)
    # the estimation error's transition too (the NEES model's), and without it x and P alike
    assert np.max(np.abs(psi - psi_ref)) < 1e-12
    x2, P2 = x0.copy(), P0.copy()
    KT.propagate(*args, x2, P2, Qc, tau, k_man, u, 0.1, KS.GRAVITY_J2, i_sg, n_sg, i_sa, 0.7, n1,
                 np.zeros((0, 0)))
    assert np.array_equal(x2, x) and np.array_equal(P2, P)
    s = np.sqrt(np.diag(P_ref))
    assert np.max(np.abs(P - P_ref) / np.outer(s, s)) < 1e-12
    assert np.max(np.abs(x - x_ref) / s) < 1e-12
    assert np.array_equal(P, P.T)
    # it propagated something: the nav block moved, the cross block too, the slots decayed
    assert np.max(np.abs(P - P0)[:n1, :n1] / np.outer(s, s)[:n1, :n1]) > 1e-2
    assert np.max(np.abs(P - P0)[:n1, n1:] / np.outer(s, s)[:n1, n1:]) > 1e-2
    T = t[-1] - t[0]
    assert P[n1 + 3, n1 + 3] / P0[n1 + 3, n1 + 3] == pytest.approx(math.exp(-2.0 * T / 1800.0), rel=1e-7)


def _rows_reference(x, P, los_n, e_sp, e_sv, iono, slot, zp, zd, rp, rd, pend, dt, i_c, i_io,
                    i_s, gate, est, est_frozen, freeze_var, frozen, t_tick, since):
    """The platform's former Python: one dense (1, n) row per observable, its NIS through the
    gate, the Joseph update in numpy."""
    n = len(x)
    rows = []
    for m in range(len(slot)):
        if slot[m] >= 0:
            h = np.zeros(n)
            h[KE.I_R:KE.I_R + 3] = -los_n[m]
            h[KE.I_E:KE.I_E + 3] = e_sp[m]
            h[[i_c, i_c + 1, i_io, i_s + slot[m]]] = [1.0, -dt, iono[m], 1.0]
            rows.append((0, h, zp[m] + h @ pend, rp[m]))
        h = np.zeros(n)
        h[KE.I_V:KE.I_V + 3] = -los_n[m]
        h[KE.I_E:KE.I_E + 3] = e_sv[m]
        h[i_c + 1] = 1.0
        rows.append((1, h, zd[m] + h @ pend, rd[m]))
    tally = np.zeros(4, int)
    nis = []
    for kind, h, z, r in rows:
        S = h @ P @ h + r
        nu = z - h @ x
        v = nu * nu / S if S > 0 else np.nan
        nis.append(v)
        if np.isfinite(v) and v <= gate:
            e = est_frozen if (frozen or P[KE.I_E + 2, KE.I_E + 2] > freeze_var) else est
            K = P @ h / S * e
            x = x + K * nu
            A = np.eye(n) - np.outer(K, h)
            P = A @ P @ A.T + r * np.outer(K, K)
            tally[2 * kind] += 1
            since[kind] = np.nan
        else:
            tally[2 * kind + 1] += 1
            if np.isfinite(v) and np.isnan(since[kind]):
                since[kind] = t_tick
    return x, P, tally, since, np.array(nis)


@pytest.mark.parametrize("frozen", [False, True])
def test_apply_rows_matches_dense_rows_through_gate_and_joseph(frozen):
    rng = np.random.default_rng(11 + frozen)
    i_c, i_io, i_s = N1, N1 + 2, N1 + 3
    P0 = _spd(rng, N, np.r_[np.full(N1, 0.5), 30.0, 1.0, 0.2, np.full(20, 1.5)])
    x0 = 0.05 * rng.standard_normal(N)
    ns = 7
    los = rng.standard_normal((ns, 3))
    los_n = los / np.linalg.norm(los, axis=1)[:, None]
    e_sp = 0.5 * rng.standard_normal((ns, 3))
    e_sv = 0.05 * rng.standard_normal((ns, 3))
    iono = rng.uniform(1.0, 8.0, ns)
    slot = np.array([0, 3, -1, 5, 2, 7, 19])
    zp = rng.standard_normal(ns)
    zd = 0.1 * rng.standard_normal(ns)
    zp[6] = 400.0                                   # a glitch on the last pseudorange: rejected
    zd[4] = 50.0                                    # a Doppler glitch
    rp = np.full(ns, 4.0)
    rd = np.full(ns, 0.01)
    pend = 1e-3 * rng.standard_normal(N)
    est = np.ones(N)
    est[I_SG:I_SG + 12] = 0.0                       # consider states
    est_fr = est.copy()
    est_fr[KE.I_BG + 2] = 0.0
    est_fr[KE.I_BA:KE.I_BA + 2] = 0.0
    gate, fv, t_tick = 32.0, 1.0, 123.0
    args = (los_n, e_sp, e_sv, iono, slot, zp, zd, rp, rd, pend, 0.11, i_c, i_io, i_s, gate, est,
            est_fr, fv, frozen, t_tick)
    x_r, P_r, tally_r, since_r, nis_r = _rows_reference(x0, P0, *args, np.array([np.nan, 7.0]))
    x, P, psi = x0.copy(), P0.copy(), np.eye(N)
    since, tally, nis = np.array([np.nan, 7.0]), np.zeros(4, np.int64), np.zeros(2 * ns)
    nr = KT.apply_rows(x, P, *args, since, tally, nis, psi)
    # Psi: the part of the update that depends on x (the gains do not, nor do the gates here:
    # the same rows pass from x = 0, the glitches' innovations being far beyond the others')
    xz = np.zeros(N)
    KT.apply_rows(xz, P0.copy(), *args, np.array([np.nan, 7.0]), np.zeros(4, np.int64),
                  np.zeros(2 * ns), np.zeros((0, 0)))
    np.testing.assert_allclose(x - xz, psi @ x0, rtol=0.0, atol=1e-12)
    assert nr == 2 * ns - 1                         # the satellite without a slot: Doppler only
    assert tally.tolist() == tally_r.tolist() == [5, 1, 6, 1]
    np.testing.assert_allclose(nis[:nr], nis_r, rtol=1e-11)
    np.testing.assert_array_equal(since, since_r)
    # the last pseudorange was rejected (since: now), the last Doppler accepted (since: clear)
    assert since[0] == t_tick and np.isnan(since[1])
    s = np.sqrt(np.diag(P_r))
    assert np.max(np.abs(P - P_r) / np.outer(s, s)) < 1e-11
    assert np.max(np.abs(x - x_r) / np.sqrt(np.diag(P0))) < 1e-11
    assert np.array_equal(P, P.T)
    # consider states never move; the frozen biases only when frozen
    assert np.array_equal(x[I_SG:I_SG + 12], x0[I_SG:I_SG + 12])
    assert (x[KE.I_BG + 2] == x0[KE.I_BG + 2]) == frozen


def _antenna_reference(t, row0, lat, lon, alt, v_n, q_nb, t_s, lever, dtheta):
    """The platform's former ``_antenna_state`` (numpy)."""
    k = int(np.clip(np.searchsorted(t, t_s), row0 + 1, len(t) - 1))
    w = float(np.clip((t_s - t[k - 1]) / (t[k] - t[k - 1]), 0.0, 1.0))
    la = (1.0 - w) * lat[k - 1] + w * lat[k]
    lo = (1.0 - w) * lon[k - 1] + w * lon[k]
    h = (1.0 - w) * alt[k - 1] + w * alt[k]
    v = (1.0 - w) * v_n[k - 1] + w * v_n[k]
    q = q_nb[k if w >= 0.5 else k - 1]
    C = np.empty((3, 3))
    KE.dcm_into(q[0], q[1], q[2], q[3], C)
    kr = int(np.clip(np.searchsorted(t, t_s), 1, len(t) - 1))
    wl = np.cross(dtheta[kr] / (t[kr] - t[kr - 1]), lever)
    Cen = earth.C_en(la, lo)
    r = earth.geodetic_to_ecef(la, lo, h) + Cen.T @ (C @ lever)
    return r, Cen.T @ (v + C @ wl), Cen, C, wl


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


@pytest.mark.parametrize("t_s", [50.031, 50.0675, 49.0])   # between rows, nearer either, before row0
def test_antenna_state_and_geometry_match_numpy(t_s):
    rng = np.random.default_rng(3)
    t, dth, _, q, lat, h, v = _block(rng, m=20)
    lon = np.full(len(t), math.radians(8.5)) + 2e-6 * (t - t[0])
    lever = np.array([0.8, -0.1, -1.1])
    row0 = 2
    r_ref, v_ref, Cen_ref, C_ref, wl_ref = _antenna_reference(t, row0, lat, lon, h, v, q, t_s, lever, dth)
    r, ve, wl = np.empty(3), np.empty(3), np.empty(3)
    Cen, C = np.empty((3, 3)), np.empty((3, 3))
    KT.antenna_state(t, row0, lat, lon, h, v, q, t_s, lever, t, dth, r, ve, Cen, C, wl)
    np.testing.assert_allclose(r, r_ref, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ve, v_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Cen, Cen_ref, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(C, C_ref)
    np.testing.assert_allclose(wl, wl_ref, rtol=0, atol=1e-15)
    # satellites 20000 km up around the receiver
    m = 9
    d = rng.standard_normal((m, 3))
    d[:, 2] = np.abs(d[:, 2])
    sat = r_ref + 2.2e7 * d / np.linalg.norm(d, axis=1)[:, None]
    sat_v = 3000.0 * rng.standard_normal((m, 3))
    sel = np.array([0, 2, 3, 5, 8])
    pr_ref, prr_ref, los = predict(sat[sel], sat_v[sel], r_ref, v_ref)
    los_n_ref = los @ Cen_ref.T
    ns = len(sel)
    pr, prr = np.empty(ns), np.empty(ns)
    los_n, e_sp, e_sv = np.empty((ns, 3)), np.empty((ns, 3)), np.empty((ns, 3))
    KT.epoch_geometry(sat, sat_v, sel, r, ve, Cen, C, lever, wl, pr, prr, los_n, e_sp, e_sv)
    np.testing.assert_allclose(pr, pr_ref, rtol=0, atol=2e-8)
    np.testing.assert_allclose(prr, prr_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(los_n, los_n_ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(e_sp, los_n_ref @ _skew(C_ref @ lever), rtol=0, atol=1e-14)
    np.testing.assert_allclose(e_sv, los_n_ref @ _skew(C_ref @ wl_ref), rtol=0, atol=1e-15)


def test_window_nis_sums_the_finite_values_in_order():
    rng = np.random.default_rng(2)
    v = rng.chisquare(1, 500)
    v[[3, 77, 400]] = np.nan
    v[10] = np.inf
    cnt, tot = KT.window_nis(v, 5, 450)
    ref = 0.0
    for x in v[5:450]:
        if math.isfinite(x):
            ref += x
    assert cnt == 445 - 3 and tot == ref
