"""Numba kernel: NED strapdown mechanization over a block of IMU increments.

Plain float64 arrays in, preallocated arrays out; no Python objects per
sample.  Nothing outside ``testbed.kernels`` imports numba.  The API over it
is :mod:`testbed.nav.strapdown`.

One step k -> k+1 (dt = t[k+1] - t[k]; row k+1 of the inputs holds the
increments over that interval), second order throughout:

1. coning: phi = dth + (dth_prev / 6 - dth_prev2 / 24) x dth  (exact to third order for a
   rate quadratic in time over the last three samples; dth_prev x dth / 12 at the second sample)
2. rotation + sculling: dv_b = dv + dth x dv / 2 + dth x (dth x dv) / 6
                                + (dth_prev x dv + dv_prev x dth) / 12
3. midpoint (extrapolated from the last step) latitude, height, velocity for
   gravity, Earth rate and transport rate; zeta = (w_ie + w_en) dt
4. velocity: v += (I - [zeta x]/2) C_nb dv_b + (g - (2 w_ie + w_en) x v) dt
5. position: trapezoidal height, latitude, longitude (radii at the midpoint)
6. attitude: q_nb <- q(-zeta') (x) q_nb (x) q(phi), zeta' from the actual
   midpoint of the step; normalized every step
7. optional baro damping of the vertical channel (third-order loop, gains k1..k3)

State vector layout: see the ``S_*`` indices.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from testbed.earth import A_M, E2, GM_M3PS2, J2, JSBSIM_A_M, OMEGA_IE_RADPS, GAMMA_E_MPS2, F

S_LAT, S_LON, S_H = 0, 1, 2
S_VN, S_VE, S_VD = 3, 4, 5
S_QW, S_QX, S_QY, S_QZ = 6, 7, 8, 9
S_DTH_PREV = 10          # 10..12
S_DV_PREV = 13           # 13..15
S_VN_PREV, S_VE_PREV, S_VD_PREV = 16, 17, 18
S_LAT_PREV, S_H_PREV = 19, 20
S_HAS_PREV = 21
S_BARO_DACC = 22         # baro loop: vertical acceleration correction, m/s^2
S_BARO_T = 23            # time of the last baro update, s
S_DT_PREV = 24
S_DTH_PREV2 = 25         # 25..27: increments two samples back (third-order coning)
STATE_LEN = 28

GRAVITY_J2 = 0
GRAVITY_NORMAL = 1

# Somigliana constants (see testbed.earth.normal_gravity_n)
_B_M = A_M * (1.0 - F)
_GAMMA_P = 9.8321849378
_K_SOM = _B_M * _GAMMA_P / (A_M * GAMMA_E_MPS2) - 1.0
_M_SOM = OMEGA_IE_RADPS ** 2 * A_M ** 2 * _B_M / 3.986004418e14


@njit(cache=True, inline="always")
def gravity_ned(lat, h, model):
    """Gravity (north, down) in NED, m/s^2, at geodetic lat (rad) and height h (m)."""
    sl = math.sin(lat)
    cl = math.cos(lat)
    if model == GRAVITY_NORMAL:
        s2 = sl * sl
        g0 = GAMMA_E_MPS2 * (1.0 + _K_SOM * s2) / math.sqrt(1.0 - E2 * s2)
        gd = g0 * (1.0 - 2.0 / A_M * (1.0 + F + _M_SOM - 2.0 * F * s2) * h + 3.0 * h * h / (A_M * A_M))
        return 0.0, gd
    re = A_M / math.sqrt(1.0 - E2 * sl * sl)
    rho = (re + h) * cl
    z = (re * (1.0 - E2) + h) * sl
    r2 = rho * rho + z * z
    r = math.sqrt(r2)
    sc2 = z * z / r2
    pre = 1.5 * J2 * JSBSIM_A_M * JSBSIM_A_M / r2
    gm_r3 = GM_M3PS2 / (r2 * r)
    g_rho = -gm_r3 * (1.0 + pre * (1.0 - 5.0 * sc2)) * rho + OMEGA_IE_RADPS * OMEGA_IE_RADPS * rho
    g_z = -gm_r3 * (1.0 + pre * (3.0 - 5.0 * sc2)) * z
    return -sl * g_rho + cl * g_z, -cl * g_rho - sl * g_z


@njit(cache=True, inline="always")
def _radii(lat):
    s = math.sin(lat)
    w = 1.0 - E2 * s * s
    re = A_M / math.sqrt(w)
    return re * (1.0 - E2) / w, re


@njit(cache=True)
def run_block(dth, dv, t, state, gravity_model, baro_h, baro_gains, corr,
              out_lat, out_lon, out_h, out_v, out_q, out_offset):
    """Advance ``state`` through samples 1..n-1 of the block (row 0 is the current epoch).

    Parameters
    ----------
    dth, dv : (n, 3) increments [rad], [m/s]; row k covers (t[k-1], t[k]]
    t : (n,) sample times [s]
    state : (STATE_LEN,) float64, updated in place
    gravity_model : GRAVITY_J2 or GRAVITY_NORMAL
    baro_h : (n,) baro height [m] per sample, NaN where none (the damping hook)
    baro_gains : (3,) k1 [1/s], k2 [1/s^2], k3 [1/s^3]; zeros = open vertical channel
    corr : (6,) platform corrections held over the block: corr[0:3] = w_c, a rotation rate of
        the computed navigation frame [rad/s, NED] that enters the attitude exactly like a gyro
        drift resolved in the n-frame (C_nb <- (I + [w_c dt x]) C_nb); corr[3:6] = a_c, an
        acceleration added to the velocity [m/s^2, NED].  Zeros: the free strapdown.
    out_* : outputs written at rows out_offset + k for k = 1..n-1
    """
    n = dth.shape[0]
    wie = OMEGA_IE_RADPS
    lat = state[S_LAT]
    lon = state[S_LON]
    h = state[S_H]
    vn = state[S_VN]
    ve = state[S_VE]
    vd = state[S_VD]
    qw = state[S_QW]
    qx = state[S_QX]
    qy = state[S_QY]
    qz = state[S_QZ]
    pdx = state[S_DTH_PREV]
    pdy = state[S_DTH_PREV + 1]
    pdz = state[S_DTH_PREV + 2]
    qdx = state[S_DTH_PREV2]
    qdy = state[S_DTH_PREV2 + 1]
    qdz = state[S_DTH_PREV2 + 2]
    pvx = state[S_DV_PREV]
    pvy = state[S_DV_PREV + 1]
    pvz = state[S_DV_PREV + 2]
    vn_p = state[S_VN_PREV]
    ve_p = state[S_VE_PREV]
    vd_p = state[S_VD_PREV]
    lat_p = state[S_LAT_PREV]
    h_p = state[S_H_PREV]
    has_prev = state[S_HAS_PREV]
    dacc = state[S_BARO_DACC]
    t_baro = state[S_BARO_T]
    dt_p = state[S_DT_PREV]
    k1 = baro_gains[0]
    k2 = baro_gains[1]
    k3 = baro_gains[2]
    baro_on = (k1 != 0.0) or (k2 != 0.0) or (k3 != 0.0)
    wcn = corr[0]
    wce = corr[1]
    wcd = corr[2]
    acn = corr[3]
    ace = corr[4]
    acd = corr[5]

    for k in range(1, n):
        dt = t[k] - t[k - 1]
        ax = dth[k, 0]
        ay = dth[k, 1]
        az = dth[k, 2]
        bx = dv[k, 0]
        by = dv[k, 1]
        bz = dv[k, 2]
        if has_prev == 0.0:
            pdx = pdy = pdz = 0.0
            pvx = pvy = pvz = 0.0
        # 1. coning: exact for a quadratic rate over three samples (linear over two)
        if has_prev >= 2.0:
            kx = pdx / 6.0 - qdx / 24.0
            ky = pdy / 6.0 - qdy / 24.0
            kz = pdz / 6.0 - qdz / 24.0
        else:
            kx = pdx / 12.0
            ky = pdy / 12.0
            kz = pdz / 12.0
        phx = ax + (ky * az - kz * ay)
        phy = ay + (kz * ax - kx * az)
        phz = az + (kx * ay - ky * ax)
        # 2. rotation + sculling
        # rotation term to third order (Savage): dth x dv / 2 + dth x (dth x dv) / 6
        rx = ay * bz - az * by
        ry = az * bx - ax * bz
        rz = ax * by - ay * bx
        cx = bx + 0.5 * rx + (ay * rz - az * ry) / 6.0 + ((pdy * bz - pdz * by) + (pvy * az - pvz * ay)) / 12.0
        cy = by + 0.5 * ry + (az * rx - ax * rz) / 6.0 + ((pdz * bx - pdx * bz) + (pvz * ax - pvx * az)) / 12.0
        cz = bz + 0.5 * rz + (ax * ry - ay * rx) / 6.0 + ((pdx * by - pdy * bx) + (pvx * ay - pvy * ax)) / 12.0
        # C_nb(k) dv_b via the quaternion: v' = v + 2w (u x v) + 2 u x (u x v)
        tx = 2.0 * (qy * cz - qz * cy)
        ty = 2.0 * (qz * cx - qx * cz)
        tz = 2.0 * (qx * cy - qy * cx)
        fn = cx + qw * tx + (qy * tz - qz * ty)
        fe = cy + qw * ty + (qz * tx - qx * tz)
        fd = cz + qw * tz + (qx * ty - qy * tx)
        # 3. extrapolated midpoint
        if has_prev != 0.0 and dt_p > 0.0:
            r = 0.5 * dt / dt_p
            lat_m = lat + r * (lat - lat_p)
            h_m = h + r * (h - h_p)
            vn_m = vn + r * (vn - vn_p)
            ve_m = ve + r * (ve - ve_p)
            vd_m = vd + r * (vd - vd_p)
        else:
            rn0, re0 = _radii(lat)
            lat_m = lat + 0.5 * vn * dt / (rn0 + h)
            h_m = h - 0.5 * vd * dt
            vn_m = vn
            ve_m = ve
            vd_m = vd
        rn, re = _radii(lat_m)
        slm = math.sin(lat_m)
        clm = math.cos(lat_m)
        wie_n = wie * clm
        wie_d = -wie * slm
        wen_n = ve_m / (re + h_m)
        wen_e = -vn_m / (rn + h_m)
        wen_d = -ve_m * slm / clm / (re + h_m)
        zn = (wie_n + wen_n) * dt
        ze = wen_e * dt
        zd = (wie_d + wen_d) * dt
        # 4. velocity: specific force with the n-frame rotation, Coriolis, gravity
        sfn = fn - 0.5 * (ze * fd - zd * fe)
        sfe = fe - 0.5 * (zd * fn - zn * fd)
        sfd = fd - 0.5 * (zn * fe - ze * fn)
        gn, gd = gravity_ned(lat_m, h_m, gravity_model)
        # (2 w_ie + w_en) x v
        on = 2.0 * wie_n + wen_n
        oe = wen_e
        od = 2.0 * wie_d + wen_d
        corn = oe * vd_m - od * ve_m
        core = od * vn_m - on * vd_m
        cord = on * ve_m - oe * vn_m
        vn1 = vn + sfn + (gn - corn + acn) * dt
        ve1 = ve + sfe + (ace - core) * dt
        vd1 = vd + sfd + (gd - cord + acd) * dt + dacc * dt
        # 5. position
        h1 = h - 0.5 * (vd + vd1) * dt
        hm2 = 0.5 * (h + h1)
        rn, re = _radii(lat_m)
        lat1 = lat + 0.5 * (vn + vn1) * dt / (rn + hm2)
        latm2 = 0.5 * (lat + lat1)
        rn2, re2 = _radii(latm2)
        lon1 = lon + 0.5 * (ve + ve1) * dt / ((re2 + hm2) * math.cos(latm2))
        # 7. baro damping (vertical channel): error = ins - baro height
        if baro_on and not math.isnan(baro_h[k]):
            dtb = t[k] - t_baro if t_baro == t_baro and t_baro < t[k] else dt
            e = h1 - baro_h[k]
            h1 -= k1 * e * dtb
            vd1 += k2 * e * dtb
            dacc += k3 * e * dtb
            t_baro = t[k]
        # 6. attitude with the actual midpoint
        slm2 = math.sin(latm2)
        clm2 = math.cos(latm2)
        vnm2 = 0.5 * (vn + vn1)
        vem2 = 0.5 * (ve + ve1)
        zn = (wie * clm2 + vem2 / (re2 + hm2)) * dt
        ze = (-vnm2 / (rn2 + hm2)) * dt
        zd = (-wie * slm2 - vem2 * slm2 / clm2 / (re2 + hm2)) * dt
        # platform correction: the computed frame turns by -w_c dt against the true rate
        zn -= wcn * dt
        ze -= wce * dt
        zd -= wcd * dt
        # body quaternion q(phi)
        th2 = phx * phx + phy * phy + phz * phz
        if th2 < 1e-6:
            bw = 1.0 - th2 / 8.0 + th2 * th2 / 384.0
            bs = 0.5 - th2 / 48.0 + th2 * th2 / 3840.0
        else:
            th = math.sqrt(th2)
            bw = math.cos(0.5 * th)
            bs = math.sin(0.5 * th) / th
        bx_ = bs * phx
        by_ = bs * phy
        bz_ = bs * phz
        # q <- q (x) q(phi)
        w2 = qw * bw - qx * bx_ - qy * by_ - qz * bz_
        x2 = qw * bx_ + qx * bw + qy * bz_ - qz * by_
        y2 = qw * by_ - qx * bz_ + qy * bw + qz * bx_
        z2 = qw * bz_ + qx * by_ - qy * bx_ + qz * bw
        # nav quaternion q(-zeta)
        z2n = zn * zn + ze * ze + zd * zd
        nw = 1.0 - z2n / 8.0
        ns = -(0.5 - z2n / 48.0)
        nx_ = ns * zn
        ny_ = ns * ze
        nz_ = ns * zd
        # q <- q(-zeta) (x) q
        qw = nw * w2 - nx_ * x2 - ny_ * y2 - nz_ * z2
        qx = nw * x2 + nx_ * w2 + ny_ * z2 - nz_ * y2
        qy = nw * y2 - nx_ * z2 + ny_ * w2 + nz_ * x2
        qz = nw * z2 + nx_ * y2 - ny_ * x2 + nz_ * w2
        qn = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw *= qn
        qx *= qn
        qy *= qn
        qz *= qn
        # shift
        vn_p = vn
        ve_p = ve
        vd_p = vd
        lat_p = lat
        h_p = h
        dt_p = dt
        lat = lat1
        lon = lon1
        h = h1
        vn = vn1
        ve = ve1
        vd = vd1
        qdx = pdx
        qdy = pdy
        qdz = pdz
        pdx = ax
        pdy = ay
        pdz = az
        pvx = bx
        pvy = by
        pvz = bz
        has_prev = min(has_prev + 1.0, 2.0)
        o = out_offset + k
        out_lat[o] = lat
        out_lon[o] = lon
        out_h[o] = h
        out_v[o, 0] = vn
        out_v[o, 1] = ve
        out_v[o, 2] = vd
        out_q[o, 0] = qw
        out_q[o, 1] = qx
        out_q[o, 2] = qy
        out_q[o, 3] = qz

    state[S_LAT] = lat
    state[S_LON] = lon
    state[S_H] = h
    state[S_VN] = vn
    state[S_VE] = ve
    state[S_VD] = vd
    state[S_QW] = qw
    state[S_QX] = qx
    state[S_QY] = qy
    state[S_QZ] = qz
    state[S_DTH_PREV] = pdx
    state[S_DTH_PREV + 1] = pdy
    state[S_DTH_PREV + 2] = pdz
    state[S_DTH_PREV2] = qdx
    state[S_DTH_PREV2 + 1] = qdy
    state[S_DTH_PREV2 + 2] = qdz
    state[S_DV_PREV] = pvx
    state[S_DV_PREV + 1] = pvy
    state[S_DV_PREV + 2] = pvz
    state[S_VN_PREV] = vn_p
    state[S_VE_PREV] = ve_p
    state[S_VD_PREV] = vd_p
    state[S_LAT_PREV] = lat_p
    state[S_H_PREV] = h_p
    state[S_HAS_PREV] = has_prev
    state[S_BARO_DACC] = dacc
    state[S_BARO_T] = t_baro
    state[S_DT_PREV] = dt_p


@njit(cache=True)
def run_block_out(dth, dv, t, state, gravity_model, baro_h, baro_gains, corr,
                  out_lat, out_lon, out_h, out_v, out_q, out_offset):
    """:func:`run_block` with row ``out_offset`` (the block's row 0) first set to the state on
    entry: the whole block's output in one compiled call (the five numpy row writes before it
    cost about as much as the integration of a short block)."""
    o = out_offset
    out_lat[o] = state[S_LAT]
    out_lon[o] = state[S_LON]
    out_h[o] = state[S_H]
    for i in range(3):
        out_v[o, i] = state[S_VN + i]
    for i in range(4):
        out_q[o, i] = state[S_QW + i]
    run_block(dth, dv, t, state, gravity_model, baro_h, baro_gains, corr,
              out_lat, out_lon, out_h, out_v, out_q, out_offset)


def new_state(lat_rad, lon_rad, alt_m, v_n_mps, q_nb):
    """Initial kernel state (no previous increments)."""
    s = np.zeros(STATE_LEN)
    s[S_LAT], s[S_LON], s[S_H] = lat_rad, lon_rad, alt_m
    s[S_VN:S_VD + 1] = v_n_mps
    s[S_QW:S_QZ + 1] = q_nb
    s[S_BARO_T] = np.nan
    return s
