"""The receiver's own solution: satellite states from its measurements, weighted least squares
position/clock and Doppler velocity/clock drift per epoch, DOPs, residual-based fault
exclusion, fix type.

Everything here uses only what a receiver has: its pseudoranges and pseudorange rates, its
own time tags (``t_rcv = t + b``, its clock reading), the broadcast ephemerides and the
broadcast models.  (The Klobuchar and Saastamoinen corrections and the elevations used for
weighting are evaluated at the true antenna position: a position error of 100 m changes them
by less than a millimetre.)

Ranges (RTKLIB ``geodist``): satellite positions are ECEF at the transmit instant; the
Earth's rotation during the flight enters as the Sagnac term::

    rho = |r_s - r| + w_e (x_s y - y_s x) / c

Solution per epoch with n >= 4 usable satellites (tracked, local elevation >= the mask):
Gauss-Newton on (x, y, z, c b) with weights 1 / sigma_pr^2 (the modelled sigma of
:mod:`~testbed.sensors.gnss_sat.signals`), batched over epochs; then a chi-square test of
the weighted residuals (``fde_p_false_alarm``) and, with n >= 6, the exclusion of the
satellite of largest normalized residual, up to ``fde_max_exclusions`` times.  With 3
satellites and a 3D fix less than ``alt_hold_max_s`` old: a 2D fix, the height held
(a pseudo-measurement of sigma ``alt_hold_sigma_m``) and the vertical velocity taken as 0
(sigma 1 m/s).  Velocity and clock drift: linear
weighted least squares on the pseudorange rates of the satellites the position used.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from testbed import earth
from testbed.sensors.gnss import FIX_2D, FIX_3D, FIX_NONE
from testbed.sensors.gnss_sat.ephemeris import C_MPS, OMEGA_E_RADPS, NavData, sat_state
from testbed.sensors.gnss_sat.spec import SatGnssSpec


def receiver_sat_states(nav: NavData, rec: np.ndarray, t_rcv_s: np.ndarray, pr_m: np.ndarray):
    """(t_tx [s, file axis], SatState) the receiver computes: transmit time in SV time
    ``t_rcv - P / c``, corrected by the satellite clock to GPS time, and the satellite's
    position (ECEF at that instant), velocity and clock there."""
    t_sv = t_rcv_s[:, None] - pr_m / C_MPS
    st0 = sat_state(nav, rec, t_sv)
    t_tx = t_sv - np.nan_to_num(st0.clock_s)
    return t_tx, sat_state(nav, rec, t_tx)


def geodist(sat_pos_m: np.ndarray, rx_m: np.ndarray):
    """(range [m] with the Sagnac term, unit line of sight receiver -> satellite) for satellite
    positions (..., m, 3) (ECEF at transmission) and receiver positions (..., 3)."""
    d = sat_pos_m - rx_m[..., None, :]
    r = np.linalg.norm(d, axis=-1)
    sag = OMEGA_E_RADPS * (sat_pos_m[..., 0] * rx_m[..., None, 1] - sat_pos_m[..., 1] * rx_m[..., None, 0]) / C_MPS
    return r + sag, d / r[..., None]


def range_rate(sat_pos_m, sat_vel_mps, rx_m, rx_vel_mps, los):
    """Geometric range rate [m/s] with the Sagnac rate term (RTKLIB ``resdop``)."""
    rate = np.sum(los * (sat_vel_mps - rx_vel_mps[..., None, :]), axis=-1)
    sag = OMEGA_E_RADPS / C_MPS * (sat_vel_mps[..., 1] * rx_m[..., None, 0] + sat_pos_m[..., 1] * rx_vel_mps[..., None, 0]
                                   - sat_vel_mps[..., 0] * rx_m[..., None, 1] - sat_pos_m[..., 0] * rx_vel_mps[..., None, 1])
    return rate + sag


def _gn(pos, prc, w, x, n_iter, hold=None):
    """Batched Gauss-Newton for (x, y, z, cb): pos (N, m, 3), prc (N, m), w (N, m) weights
    (0: unused), x (N, 4) start.  ``hold`` (h_m (N,), weight (N,)): height pseudo-measurement."""
    N = len(x)
    for _ in range(n_iter):
        rho, los = geodist(pos, x[:, :3])
        v = np.where(w > 0, prc - rho - x[:, 3:4], 0.0)
        G = np.concatenate([-los, np.ones(los.shape[:-1] + (1,))], axis=-1)
        A = np.einsum("kmi,km,kmj->kij", G, w, G)
        b = np.einsum("kmi,km,km->ki", G, w, v)
        if hold is not None:
            h_ref, wh = hold
            lat, lon, h = earth.ecef_to_geodetic(x[:, :3])
            up = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat), np.zeros(N)], axis=1)
            A += wh[:, None, None] * up[:, :, None] * up[:, None, :]
            b += (wh * np.where(wh > 0, h_ref - h, 0.0))[:, None] * up
        A += np.eye(4) * 1e-12
        dx = np.linalg.solve(A, b[..., None])[..., 0]
        x = x + dx
        if np.all(np.abs(dx[:, :3]) < 1e-4):
            break
    rho, los = geodist(pos, x[:, :3])
    v = np.where(w > 0, prc - rho - x[:, 3:4], 0.0)
    return x, v, los


def solve(nav: NavData, sig: dict, spec: SatGnssSpec) -> tuple[pd.DataFrame, dict]:
    """The receiver's PV stream (``testbed.io.schema.GNSS_MODEL_COLS``) from the observables of
    :func:`testbed.sensors.gnss_sat.signals.simulate_signals`, and a dict of the per-satellite
    arrays the receiver made: ``t_rcv`` (n,), ``t_tx``, ``sat_pos``, ``sat_vel``, ``sat_clock``
    [s], ``sat_drift`` [s/s], ``pr_corr`` [m], ``prr_corr`` [m/s], ``used`` (n, m), ``x``
    (n, 4) the position/clock solution (NaN without a fix), ``v`` (n, 4) velocity/drift."""
    te = sig["t_s"]
    n, m = sig["pr"].shape
    tracked = sig["tracked"]
    rec = sig["geom"]["rec"]
    t_rcv = sig["t_rx"] + sig["clock_b_s"]
    pr = np.where(tracked, sig["pr"], np.nan)
    t_tx, st = receiver_sat_states(nav, rec, t_rcv, np.where(tracked, pr, 0.075 * C_MPS))
    prc = pr + C_MPS * st.clock_s - sig["iono_model"] - sig["tropo_model"]
    prrc = sig["prr"] + C_MPS * st.clock_drift_sps
    usable = tracked & (sig["el"] >= math.radians(spec.elevation_mask_deg)) & st.valid & np.isfinite(prc)
    w_all = np.where(usable, 1.0 / sig["sigma_pr"] ** 2, 0.0)
    pos = np.nan_to_num(st.pos_m)
    prc0 = np.nan_to_num(prc)

    x = np.full((n, 4), np.nan)
    used = np.zeros((n, m), bool)
    nuse = usable.sum(axis=1)
    E = np.flatnonzero(nuse >= 4)
    fix = np.full(n, FIX_NONE, np.uint8)
    if E.size:
        from scipy.stats import chi2          # here: scipy.stats loads most of scipy
        w = w_all[E].copy()
        xe, v, _ = _gn(pos[E], prc0[E], w, np.zeros((E.size, 4)), 30)
        for _ in range(spec.fde_max_exclusions):
            k = (w > 0).sum(axis=1)
            T = np.sum(w * v * v, axis=1)
            thr = chi2.ppf(1.0 - spec.fde_p_false_alarm, np.maximum(k - 4, 1))
            bad = (T > thr) & (k >= 6)
            if not bad.any():
                break
            worst = np.argmax(np.where(w > 0, np.abs(v) * np.sqrt(w), -1.0), axis=1)
            rows = np.flatnonzero(bad)
            w[rows, worst[rows]] = 0.0
            xb, vb, _ = _gn(pos[E[rows]], prc0[E[rows]], w[rows], xe[rows], 10)
            xe[rows], v[rows] = xb, vb
        x[E] = xe
        used[E] = w > 0
        fix[E] = FIX_3D
    # 2D fixes: 3 satellites, the last 3D fix's height held
    F = np.flatnonzero((nuse == 3))
    if F.size:
        t3 = np.where(fix == FIX_3D, te, -np.inf)
        last = np.maximum.accumulate(np.where(np.isfinite(t3), np.arange(n), -1))
        _, _, h3 = earth.ecef_to_geodetic(np.nan_to_num(x[:, :3]))
        ok = (last[F] >= 0) & (te[F] - te[np.maximum(last[F], 0)] <= spec.alt_hold_max_s)
        F = F[ok]
        if F.size:
            L = last[F]
            wh = np.full(F.size, 1.0 / spec.alt_hold_sigma_m**2)
            xf, _, _ = _gn(pos[F], prc0[F], w_all[F], x[L], 10, hold=(h3[L], wh))
            x[F] = xf
            used[F] = usable[F]
            fix[F] = FIX_2D

    S = np.flatnonzero(fix != FIX_NONE)
    nsat = np.where(fix != FIX_NONE, used.sum(axis=1), np.minimum(tracked.sum(axis=1), 3))
    lat = np.full(n, np.nan)
    lon, alt = lat.copy(), lat.copy()
    vel = np.full((n, 4), np.nan)
    hdop, vdop, sig_ned = lat.copy(), lat.copy(), np.full((n, 3), np.nan)
    if S.size:
        xs = x[S]
        la, lo, h = earth.ecef_to_geodetic(xs[:, :3])
        lat[S], lon[S], alt[S] = la, lo, h
        _, los = geodist(pos[S], xs[:, :3])
        u = used[S]
        G = np.concatenate([-los, np.ones(los.shape[:-1] + (1,))], axis=-1)
        Cen = earth.C_en(la, lo)
        two_d = fix[S] == FIX_2D
        up = -Cen[:, 2, :]
        extra = np.zeros((S.size, 4, 4))
        extra[:, :3, :3] = np.where(two_d[:, None, None], up[:, :, None] * up[:, None, :], 0.0)
        Q = np.linalg.inv(np.einsum("kmi,km,kmj->kij", G, u.astype(float), G) + extra + np.eye(4) * 1e-12)
        Qn = np.einsum("kij,kjl,kml->kim", Cen, Q[:, :3, :3], Cen)
        hdop[S] = np.sqrt(Qn[:, 0, 0] + Qn[:, 1, 1])
        vdop[S] = np.sqrt(Qn[:, 2, 2])
        wS = np.where(u, w_all[S], 0.0)
        extra_w = extra / spec.alt_hold_sigma_m**2
        P = np.linalg.inv(np.einsum("kmi,km,kmj->kij", G, wS, G) + extra_w + np.eye(4) * 1e-12)
        Pn = np.einsum("kij,kjl,kml->kim", Cen, P[:, :3, :3], Cen)
        sig_ned[S] = np.sqrt(np.stack([Pn[:, 0, 0], Pn[:, 1, 1], Pn[:, 2, 2]], axis=1))
        # velocity and clock drift from the pseudorange rates of the satellites used
        wv = np.where(u & np.isfinite(prrc[S]), 1.0 / sig["sigma_prr"][S] ** 2, 0.0)
        vs = np.nan_to_num(st.vel_mps[S])
        zero_v = np.zeros((S.size, 3))
        pred0 = range_rate(pos[S], vs, xs[:, :3], zero_v, los)
        z = np.where(wv > 0, np.nan_to_num(prrc[S]) - pred0, 0.0)
        Gv = np.concatenate([-los, np.ones(los.shape[:-1] + (1,))], axis=-1)
        # a 2D fix also holds the vertical velocity (0, sigma 1 m/s): 3 rates and the drift
        Av = np.einsum("kmi,km,kmj->kij", Gv, wv, Gv) + extra + np.eye(4) * 1e-12
        enough = (wv > 0).sum(axis=1) + two_d >= 4
        vv = np.linalg.solve(Av, np.einsum("kmi,km,km->ki", Gv, wv, z)[..., None])[..., 0]
        vv[~enough] = np.nan
        vel[S] = vv
    v_ned = np.einsum("kij,kj->ki", earth.C_en(np.nan_to_num(lat), np.nan_to_num(lon)), np.nan_to_num(vel[:, :3]))
    v_ned[~np.isfinite(vel[:, 0])] = np.nan
    df = pd.DataFrame({
        "t_s": te, "t_avail_s": te + spec.latency_s,
        "lat_rad": lat, "lon_rad": lon, "alt_m": alt,
        "vn_mps": v_ned[:, 0], "ve_mps": v_ned[:, 1], "vd_mps": v_ned[:, 2],
        "fix_type": fix, "num_sats": nsat.astype(np.uint8),
        "hdop": np.round(hdop, 2), "vdop": np.round(vdop, 2),
        "sigma_n_m": sig_ned[:, 0], "sigma_e_m": sig_ned[:, 1], "sigma_d_m": sig_ned[:, 2],
        "glitch": np.zeros(n, bool),
    })
    made = {"t_rcv": t_rcv, "t_tx": t_tx, "sat_pos": st.pos_m, "sat_vel": st.vel_mps,
            "sat_clock": st.clock_s, "sat_drift": st.clock_drift_sps, "pr_corr": prc, "prr_corr": prrc,
            "used": used, "x": x, "v": vel}
    return df, made
