"""Numba kernels of the Gaussian-sum yaw estimator (:mod:`testbed.nav.yaw_gsf`).

A yaw-free AHRS (quaternion ``q_a`` of the body in a level frame A whose heading is
arbitrary) and N small EKFs, one per yaw hypothesis.  Model i is the AHRS turned about the
vertical by its yaw offset ``delta[i]`` (A -> n); its state is (v_N, v_E, delta) with the
covariance ``P[i]`` (3, 3).  Between GNSS fixes every model integrates the AHRS's horizontal
velocity increments turned by its offset; at a fix each model is updated with the GNSS
horizontal velocity and its weight multiplied by the fix's likelihood.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _yaw_of(q):
    return math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))


@njit(cache=True, inline="always")
def _rot_b_to_a(q, x, y, z):
    """C_ab (x, y, z) of the scalar-first quaternion q."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    r0 = (1.0 - 2.0 * (q2 * q2 + q3 * q3)) * x + 2.0 * (q1 * q2 - q0 * q3) * y + 2.0 * (q1 * q3 + q0 * q2) * z
    r1 = 2.0 * (q1 * q2 + q0 * q3) * x + (1.0 - 2.0 * (q1 * q1 + q3 * q3)) * y + 2.0 * (q2 * q3 - q0 * q1) * z
    r2 = 2.0 * (q1 * q3 - q0 * q2) * x + 2.0 * (q2 * q3 + q0 * q1) * y + (1.0 - 2.0 * (q1 * q1 + q2 * q2)) * z
    return r0, r1, r2


@njit(cache=True)
def advance(t, dth, dv, q_a, b_a, delta, v, P, q_v, sig_b, k_turn, tilt_gain, bias_gain, bias_max,
            g_mps2, speed_mps, dvA_cum, yawA):
    """Integrate rows 1..m-1 of a block (row k over (t[k-1], t[k]]) in place.

    dth, dv (m, 3) compensated body increments [rad, m/s]; q_a (4,) the AHRS and b_a (3,)
    its gyro-bias estimate [rad/s] (the levelling loop's integral, gain bias_gain [1/s^2],
    held within +-bias_max: without it a MEMS gyro's x/y bias leaves the AHRS tilted by
    bias / tilt_gain, and that tilt reads as a horizontal acceleration); delta (N,),
    v (N, 2), P (N, 3, 3) the models; q_v [m^2/s^3] the white-noise density of the models'
    velocity; sig_b [rad/s] the heading rate uncertainty (a residual gyro bias: constant, so
    the yaw sigma grows by sig_b dt, not as a random walk); k_turn [rad] the yaw variance added per
    radian turned about the vertical (gyro scale factor and misalignment); tilt_gain [1/s] the AHRS's accelerometer
    levelling gain; g_mps2 gravity; speed_mps the speed along body x for the centripetal
    correction (a fixed wing flies along its x axis; 0 for a hovering vehicle).
    Writes dvA_cum (m, 2): cumulative horizontal A-frame velocity increment from row 0
    (row 0 = 0), and yawA (m,): the AHRS heading per row (row 0 too)."""
    m = t.shape[0]
    N = delta.shape[0]
    # the offsets hold over the block (only a fix moves them): their rotations once, not
    # per row and model (24 of the row's trig calls, most of this kernel's time)
    cd = np.empty(N)
    sd = np.empty(N)
    for i in range(N):
        cd[i] = math.cos(delta[i])
        sd[i] = math.sin(delta[i])
    dvA_cum[0, 0] = 0.0
    dvA_cum[0, 1] = 0.0
    yawA[0] = _yaw_of(q_a)
    for k in range(1, m):
        dt = t[k] - t[k - 1]
        wx = dth[k, 0] - b_a[0] * dt
        wy = dth[k, 1] - b_a[1] * dt
        wz = dth[k, 2] - b_a[2] * dt
        ax, ay, az = dv[k, 0], dv[k, 1], dv[k, 2]
        # tilt correction: the measured 'up' (specific force less the centripetal
        # acceleration w x (V, 0, 0)) against the AHRS's up, weighted down away from 1 g
        if dt > 0.0 and tilt_gain > 0.0:
            fx, fy, fz = ax / dt, ay / dt, az / dt
            ux = fx
            uy = fy - (wz / dt) * speed_mps
            uz = fz + (wy / dt) * speed_mps
            un = math.sqrt(ux * ux + uy * uy + uz * uz)
            fn = math.sqrt(fx * fx + fy * fy + fz * fz)
            wgt = 1.0 - abs(fn - g_mps2) / (0.5 * g_mps2)
            if un > 0.1 and wgt > 0.0:
                ux /= un
                uy /= un
                uz /= un
                # the AHRS's up in body: C_ba (0, 0, -1) = -(third row of C_ab)
                q0, q1, q2, q3 = q_a[0], q_a[1], q_a[2], q_a[3]
                ex = -2.0 * (q1 * q3 - q0 * q2)
                ey = -2.0 * (q2 * q3 + q0 * q1)
                ez = -(1.0 - 2.0 * (q1 * q1 + q2 * q2))
                # rotate the AHRS so its up moves toward the measured one: a fixed A-frame
                # vector seen from the body turns with -w, so the body-rate correction
                # u x e (small angle, tilt_gain per second) turns e toward u
                kk = tilt_gain * wgt * dt
                cx = uy * ez - uz * ey
                cy = uz * ex - ux * ez
                cz = ux * ey - uy * ex
                wx += kk * cx
                wy += kk * cy
                wz += kk * cz
                ki = bias_gain * wgt * dt
                b_a[0] = min(max(b_a[0] - ki * cx, -bias_max), bias_max)
                b_a[1] = min(max(b_a[1] - ki * cy, -bias_max), bias_max)
                b_a[2] = min(max(b_a[2] - ki * cz, -bias_max), bias_max)
        # q_a <- q_a (x) exp(theta / 2)
        th = math.sqrt(wx * wx + wy * wy + wz * wz)
        if th > 0.0:
            s = math.sin(0.5 * th) / th
            c = math.cos(0.5 * th)
            bx, by, bz = wx * s, wy * s, wz * s
            q0, q1, q2, q3 = q_a[0], q_a[1], q_a[2], q_a[3]
            n0 = q0 * c - q1 * bx - q2 * by - q3 * bz
            n1 = q0 * bx + q1 * c + q2 * bz - q3 * by
            n2 = q0 * by - q1 * bz + q2 * c + q3 * bx
            n3 = q0 * bz + q1 * by - q2 * bx + q3 * c
            nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
            q_a[0] = n0 / nn
            q_a[1] = n1 / nn
            q_a[2] = n2 / nn
            q_a[3] = n3 / nn
        # the velocity increment in A (attitude at the row's end; the error of that is the
        # sculling / rotation term, far below what the models' noise allows)
        dA0, dA1, _ = _rot_b_to_a(q_a, ax, ay, az)
        dvA_cum[k, 0] = dvA_cum[k - 1, 0] + dA0
        dvA_cum[k, 1] = dvA_cum[k - 1, 1] + dA1
        yawA[k] = _yaw_of(q_a)
        dpsi = yawA[k] - yawA[k - 1]
        dpsi = abs(math.atan2(math.sin(dpsi), math.cos(dpsi)))
        for i in range(N):
            c = cd[i]
            s = sd[i]
            dn = c * dA0 - s * dA1
            de = s * dA0 + c * dA1
            v[i, 0] += dn
            v[i, 1] += de
            # Phi = I + F with F[0, 2] = -de, F[1, 2] = dn
            Pi = P[i]
            p02, p12, p22 = Pi[0, 2], Pi[1, 2], Pi[2, 2]
            Pi[0, 0] += -2.0 * de * p02 + de * de * p22 + q_v * dt
            Pi[1, 1] += 2.0 * dn * p12 + dn * dn * p22 + q_v * dt
            Pi[0, 1] += -de * p12 + dn * p02 - de * dn * p22
            Pi[1, 0] = Pi[0, 1]
            Pi[0, 2] = p02 - de * p22
            Pi[2, 0] = Pi[0, 2]
            Pi[1, 2] = p12 + dn * p22
            Pi[2, 1] = Pi[1, 2]
            sy = math.sqrt(p22) + sig_b * dt
            Pi[2, 2] = sy * sy + k_turn * dpsi


@njit(cache=True)
def update(z_n, z_e, r_n, r_e, sA_n, sA_e, delta, v, P, logw, gate):
    """One GNSS velocity fix (N, E [m/s], variances r [m^2/s^2]) valid sA earlier: sA (2,)
    the A-frame horizontal velocity increment from the fix's epoch to now.  Adds each
    model's log-likelihood to logw (N,) and updates the model, unless its normalized
    innovation squared exceeds ``gate``: a hypothesis that far off (a steep turn flown on a
    wrong heading) is outside its linear range, so its state is not corrected from it (that
    would drag it anywhere) but restarted on the fix's velocity, its heading kept: the
    likelihood alone judges it, and the next turn judges it afresh."""
    N = delta.shape[0]
    for i in range(N):
        c = math.cos(delta[i])
        s = math.sin(delta[i])
        # the model's velocity at the fix's epoch: v - R(delta) sA
        gn = c * sA_n - s * sA_e
        ge = s * sA_n + c * sA_e
        nu0 = z_n - (v[i, 0] - gn)
        nu1 = z_e - (v[i, 1] - ge)
        # H = [[1, 0, ge], [0, 1, -gn]]  (d/d delta of -R(delta) sA = (ge, -gn))
        Pi = P[i]
        h = np.array([[1.0, 0.0, ge], [0.0, 1.0, -gn]])
        PH = Pi @ h.T                  # (3, 2)
        S = h @ PH
        S[0, 0] += r_n
        S[1, 1] += r_e
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        if not (det > 0.0):
            continue
        i00 = S[1, 1] / det
        i11 = S[0, 0] / det
        i01 = -S[0, 1] / det
        nis = nu0 * (i00 * nu0 + i01 * nu1) + nu1 * (i01 * nu0 + i11 * nu1)
        logw[i] += -0.5 * nis - 0.5 * math.log(det)
        if nis > gate:
            v[i, 0] = z_n + gn
            v[i, 1] = z_e + ge
            for a in range(3):
                Pi[a, 2] = 0.0 if a < 2 else Pi[2, 2]
                Pi[2, a] = Pi[a, 2]
            Pi[0, 0] = r_n
            Pi[1, 1] = r_e
            Pi[0, 1] = 0.0
            Pi[1, 0] = 0.0
            continue
        Kg = np.empty((3, 2))
        for a in range(3):
            Kg[a, 0] = PH[a, 0] * i00 + PH[a, 1] * i01
            Kg[a, 1] = PH[a, 0] * i01 + PH[a, 1] * i11
        v[i, 0] += Kg[0, 0] * nu0 + Kg[0, 1] * nu1
        v[i, 1] += Kg[1, 0] * nu0 + Kg[1, 1] * nu1
        d = delta[i] + Kg[2, 0] * nu0 + Kg[2, 1] * nu1
        delta[i] = math.atan2(math.sin(d), math.cos(d))
        # Joseph form
        IKH = np.eye(3) - Kg @ h
        Rm = np.array([[r_n, 0.0], [0.0, r_e]])
        Pn = IKH @ Pi @ IKH.T + Kg @ Rm @ Kg.T
        for a in range(3):
            for b in range(3):
                Pi[a, b] = 0.5 * (Pn[a, b] + Pn[b, a])


@njit(cache=True)
def estimate(delta, P, logw):
    """(weighted circular mean of the offsets [rad], its 1-sigma [rad]) with the weights
    normalized in place (log weights shifted so the largest is 0)."""
    N = delta.shape[0]
    mx = logw[0]
    for i in range(1, N):
        if logw[i] > mx:
            mx = logw[i]
    tot = 0.0
    for i in range(N):
        logw[i] -= mx
        tot += math.exp(logw[i])
    sx = 0.0
    sy = 0.0
    for i in range(N):
        w = math.exp(logw[i]) / tot
        sx += w * math.cos(delta[i])
        sy += w * math.sin(delta[i])
    mean = math.atan2(sy, sx)
    var = 0.0
    for i in range(N):
        w = math.exp(logw[i]) / tot
        d = delta[i] - mean
        d = math.atan2(math.sin(d), math.cos(d))
        var += w * (P[i, 2, 2] + d * d)
    return mean, math.sqrt(var)
