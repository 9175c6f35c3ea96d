"""Numba kernels of the tightly coupled error-state Kalman filter (:mod:`testbed.nav.platforms.ekf_tc`).

The state is the loosely coupled EKF's (:mod:`testbed.kernels.ekf`, the first ``n1`` states)
followed by states the IMU error model does not touch: the receiver clock, the Klobuchar
scale, the per-satellite pseudorange biases.  In F they are constant or Gauss-Markov (a
diagonal -1/tau), coupled to nothing, so Phi is block diagonal: the nav block's Phi_n and a
diagonal D.  :func:`propagate` uses that: P_nn <- Phi_n P_nn Phi_n^T + Q, P_nx <- Phi_n P_nx D,
P_xx <- D P_xx D (the dense step on 55 states costs four times the nav block's 32), and the
sparsity of Phi_n itself (only the position, velocity and attitude rows move).  Same
arithmetic as :func:`testbed.kernels.ekf.propagate` on the whole state but for the products
with the zeros of Phi and the order of the sums (in increasing index here, BLAS's there):
the two agree to rounding.

:func:`apply_rows` applies one epoch's pseudorange and Doppler rows, each a scalar group
through the EKF's chi-square gate (1 dof) and, if it passes, the sequential Joseph update of
:func:`testbed.kernels.ekf.update`; the rows are sparse (at most 10 non-zeros) and the kernel
uses that; :func:`antenna_state` and :func:`epoch_geometry` give it the INS antenna and its
predicted observables and lines of sight.  :func:`window_nis` is the divergence monitor's
window sum.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from testbed.earth import A_M, C_MPS, E2, OMEGA_E_RADPS
from testbed.kernels.aiding import _search_left
from testbed.kernels.ekf import (I_E, I_R, I_V, add_noise_and_symmetrize, build_F, dcm_into,
                                 substep, substep_model)

#: row kinds of :func:`apply_rows`
ROW_PR, ROW_PRR = 0, 1


@njit(cache=True)
def _rows_nz(A, cols, cnt):
    """The non-zero columns of each row of A (n, n), in order: cols[i, :cnt[i]]."""
    n = A.shape[0]
    for i in range(n):
        c = 0
        for k in range(n):
            if A[i, k] != 0.0:
                cols[i, c] = k
                c += 1
        cnt[i] = c


@njit(cache=True)
def _sparse_mul(A, cols, cnt, B, out):
    """out = A B for A (r, k) whose row i is non-zero in columns cols[i, :cnt[i]] only, B (k, c):
    each out[i, j] summed over those columns in order."""
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = 0.0
        for c in range(cnt[i]):
            k = cols[i, c]
            f = A[i, k]
            for j in range(out.shape[1]):
                out[i, j] += f * B[k, j]


@njit(cache=True)
def _pattern(n1, tau, gravity_model, i_sg, n_sg, i_sa, colsF, cntF, colsP, cntP):
    """Where F (n1, n1) of :func:`testbed.kernels.ekf.build_F` and Phi = I + F dt + F^2 dt^2 / 2
    can be non-zero, per row (columns in order): F built at generic values (no entry it
    writes vanishes there), Phi's pattern that of I + |F| + |F|^2.  A sum over a superset of
    the non-zeros in the same order is the sum over the non-zeros: the zeros add nothing."""
    F = np.zeros((n1, n1))
    C = np.empty((3, 3))
    dcm_into(0.81, 0.23, -0.37, 0.39, C)     # a generic attitude (every element non-zero)
    build_F(F, np.array([0.31, -0.72, -9.3]), C, np.array([0.21, -0.37, 0.53]),
            np.array([0.43, 0.29, -9.1]), 0.61, 1234.0, 51.3, -17.9, 2.3, tau, gravity_model,
            i_sg, n_sg, i_sa)
    A = np.abs(F)
    B = np.dot(A, A)
    for i in range(n1):
        B[i, i] += 1.0
        for k in range(n1):
            B[i, k] += A[i, k]
    _rows_nz(F, colsF, cntF)
    _rows_nz(B, colsP, cntP)


@njit(cache=True)
def _step_split(x, P, F, Phi, tmp, tT, FF, colsF, cntF, colsP, cntP, Qc, q_man, dt, u, d):
    """One sub-step of the block-diagonal system (:func:`testbed.kernels.ekf._step` on the
    whole state): Phi = blockdiag(Phi_n = I + F dt + F^2 dt^2 / 2, D = diag(d)) with F (n1, n1)
    the nav block's and d (n - n1,) the other states'; x <- Phi x + u dt;
    P <- Phi P Phi^T + Qd, Qd = (Phi Qc Phi^T + Qc) dt / 2 + diag(q_man), formed as
    Phi (P + Qc dt / 2) Phi^T + Qc dt / 2 + diag(q_man).

    The products skip the zeros of F and Phi_n (:func:`_pattern`: the EKF's F has ~90
    non-zeros in 32 x 32: only the position, velocity and attitude rows move, the
    sensor-error states are random walks or Gauss-Markov), each sum over k in increasing
    order.  P stays symmetric: each off-diagonal pair of the cross and other blocks is
    computed once."""
    n = x.shape[0]
    n1 = F.shape[0]
    m = n - n1
    _sparse_mul(F, colsF, cntF, F, FF)
    for i in range(n1):
        for j in range(n1):
            Phi[i, j] = F[i, j] * dt + 0.5 * FF[i, j] * dt * dt
        Phi[i, i] += 1.0
    xn = np.empty(n1)
    for i in range(n1):
        s = 0.0
        for c in range(cntP[i]):
            k = colsP[i, c]
            s += Phi[i, k] * x[k]
        xn[i] = s
    for i in range(n1):
        x[i] = xn[i] + u[i] * dt
    for j in range(m):
        x[n1 + j] = d[j] * x[n1 + j] + u[n1 + j] * dt
    # Phi P Phi^T + Phi Qc Phi^T dt / 2 = Phi (P + Qc dt / 2) Phi^T (Qc diagonal), as in
    # testbed.kernels.ekf._step
    for i in range(n):
        P[i, i] += 0.5 * dt * Qc[i]
    # tmp = Phi_n [P_nn P_nx]: the nav rows of Phi P
    _sparse_mul(Phi, colsP, cntP, P, tmp)
    # P_nn = tmp_nn Phi_n^T, as its transpose Phi_n tmp_nn^T (rows contiguous; FF is free)
    for i in range(n1):
        for k in range(n1):
            tT[k, i] = tmp[i, k]
    _sparse_mul(Phi, colsP, cntP, tT, FF)
    for i in range(n1):
        for j in range(n1):
            P[i, j] = FF[j, i]
    # P_nx = tmp_nx D (and its transpose), P_xx = D P_xx D
    for i in range(n1):
        for j in range(m):
            v = tmp[i, n1 + j] * d[j]
            P[i, n1 + j] = v
            P[n1 + j, i] = v
    for i in range(m):
        for j in range(i, m):
            v = d[i] * P[n1 + i, n1 + j] * d[j]
            P[n1 + i, n1 + j] = v
            P[n1 + j, n1 + i] = v
    add_noise_and_symmetrize(P, Qc, q_man, dt, n1)       # the nav block's triangles


@njit(cache=True)
def propagate(t, dth, dv, q, lat, h, v, x, P, Qc, tau, k_man, u, dt_sub, gravity_model,
              i_sg, n_sg, i_sa, yaw_coupling, n1, Psi):
    """:func:`testbed.kernels.ekf.propagate` (same arguments, same sub-steps and noise: its
    :func:`~testbed.kernels.ekf.substep` and :func:`~testbed.kernels.ekf.substep_model`) for a
    state whose states from ``n1`` on are coupled to nothing in F: constants or Gauss-Markov
    (``tau``; inf or <= 0: constant), with no motion-dependent noise.  The first n1 states are
    the EKF's layout (:func:`testbed.kernels.ekf.build_F` on them).  Psi (n, n) <- Phi Psi
    each sub-step (the estimation error's transition; (0, 0): not tracked)."""
    m = t.shape[0]
    n = x.shape[0]
    F = np.zeros((n1, n1))
    Phi = np.zeros((n1, n1))
    tmp = np.zeros((n1, n))
    tT = np.zeros((n1, n1))
    FF = np.zeros((n1, n1))
    colsF = np.zeros((n1, n1), dtype=np.int64)
    cntF = np.zeros(n1, dtype=np.int64)
    colsP = np.zeros((n1, n1), dtype=np.int64)
    cntP = np.zeros(n1, dtype=np.int64)
    tau1 = tau[:n1].copy()
    _pattern(n1, tau1, gravity_model, i_sg, n_sg, i_sa, colsF, cntF, colsP, cntP)
    d = np.ones(n - n1)
    C = np.zeros((3, 3))
    q_man = np.zeros(n)
    f_n = np.zeros(3)
    w_b = np.zeros(3)
    f_b = np.zeros(3)
    k = 1
    while k < m:
        k, T, th = substep(t, dth, dv, q, k, dt_sub, C, f_n, w_b, f_b)
        substep_model(F, q_man, C, f_n, w_b, f_b, lat[k], h[k], v[k, 0], v[k, 1], v[k, 2], tau1,
                      gravity_model, i_sg, n_sg, i_sa, yaw_coupling, k_man, T, th)
        for j in range(n - n1):
            tj = tau[n1 + j]
            f = -1.0 / tj if (tj > 0.0 and tj < 1e300) else 0.0
            d[j] = f * T + 0.5 * (f * f) * T * T + 1.0
        _step_split(x, P, F, Phi, tmp, tT, FF, colsF, cntF, colsP, cntP, Qc, q_man, T, u, d)
        if Psi.shape[0] == n:
            # Psi <- blockdiag(Phi_n, diag(d)) Psi
            _sparse_mul(Phi, colsP, cntP, Psi[:n1], tmp)
            Psi[:n1] = tmp
            for j in range(n - n1):
                for c in range(n):
                    Psi[n1 + j, c] *= d[j]
        k += 1


@njit(cache=True)
def apply_rows(x, P, los_n, e_sp, e_sv, iono, slot, zp, zd, rp, rd, pend, dt, i_c, i_io, i_s,
               gate, est, est_frozen, freeze_var, frozen, t_tick, since, tally, nis, Psi):
    """Apply one epoch's rows to x (n,), P (n, n) in place: per satellite m (in order) its
    pseudorange row when it has a bias slot (``slot[m]`` >= 0), then its Doppler row::

        pseudorange  h = [-los_n (dr), los_n [(C l) x] (eps), 1 (c b), -dt (c d), I_m (iono),
                          1 (its bias slot)],  z = zp[m] + h . pend,  r = rp[m]
        Doppler      h = [-los_n (dv), los_n [(C (w x l)) x] (eps), 1 (c d)],
                     z = zd[m] + h . pend,  r = rd[m]

    (los_n (ns, 3) unit lines of sight in NED; e_sp, e_sv (ns, 3) los_n times the lever-arm
    skew matrices; states i_c (c b; c d at i_c + 1), i_io (iono scale), i_s + slot).  Each row
    is gated alone: NIS = nu^2 / S (S = h P h^T + r) against ``gate`` (the chi-square quantile,
    1 dof); a row that passes is applied as :func:`testbed.kernels.ekf.update` does (the
    Schmidt gain K = P h^T / S est, Joseph form P - K ph^T - ph K^T + S K K^T), with the
    estimated-state mask ``est``, or ``est_frozen`` when ``frozen`` or P[eps_D, eps_D] >
    ``freeze_var`` (the EKF's ``_est_now``, judged at each row).  The covariance is written
    whole row by row, P[a, b] = (P[a, b] - (K[a] ph[b] + ph[a] K[b])) + (K[a] K[b]) S, a form
    symmetric to the bit (the update kernel's triangle-and-mirror loop does not vectorize).

    The EKF's bookkeeping of a group, per kind (0 pseudorange, 1 Doppler): ``tally`` (4,)
    += (pseudoranges used, rejected, Dopplers used, rejected); ``since`` (2,) the time a kind
    has been rejected since (NaN: none; a row accepted clears it, a rejected row with a finite
    NIS sets it to ``t_tick`` when clear); ``nis`` the NIS of each row in the order applied
    (2 ns at most; NaN where S <= 0).  Psi (n, n) <- (I - K h) Psi for each row applied (the
    estimation error's transition; (0, 0): not tracked).  Returns the row count."""
    n = x.shape[0]
    ph = np.zeros(n)
    K = np.zeros(n)
    idx = np.zeros(10, dtype=np.int64)
    val = np.zeros(10)
    nr = 0
    e = I_E + 2
    for m in range(los_n.shape[0]):
        for kind in range(2):
            if kind == ROW_PR:
                if slot[m] < 0:          # a satellite without a bias state: no pseudorange
                    continue
                for c in range(3):
                    idx[c] = I_R + c
                    val[c] = -los_n[m, c]
                    idx[3 + c] = I_E + c
                    val[3 + c] = e_sp[m, c]
                idx[6] = i_c
                val[6] = 1.0
                idx[7] = i_c + 1
                val[7] = -dt
                idx[8] = i_io
                val[8] = iono[m]
                idx[9] = i_s + slot[m]
                val[9] = 1.0
                L = 10
                z = zp[m]
                r = rp[m]
            else:
                for c in range(3):
                    idx[c] = I_V + c
                    val[c] = -los_n[m, c]
                    idx[3 + c] = I_E + c
                    val[3 + c] = e_sv[m, c]
                idx[6] = i_c + 1
                val[6] = 1.0
                L = 7
                z = zd[m]
                r = rd[m]
            hp = 0.0
            for c in range(L):
                hp += val[c] * pend[idx[c]]
            z += hp
            # ph = P h^T, S = h P h^T + r and nu = z - h x, in the order update() sums them
            for a in range(n):
                s = 0.0
                for c in range(L):
                    s += P[a, idx[c]] * val[c]
                ph[a] = s
            S = r
            nu = z
            for c in range(L):
                a = idx[c]
                S += val[c] * ph[a]
                nu -= val[c] * x[a]
            if S > 0.0:
                y = nu / math.sqrt(S)
                v = y * y
            else:
                v = np.nan
            nis[nr] = v
            nr += 1
            if math.isfinite(v) and v <= gate:
                use = est_frozen if (frozen or P[e, e] > freeze_var) else est
                for a in range(n):
                    K[a] = ph[a] / S * use[a]
                    x[a] += K[a] * nu
                for a in range(n):
                    ka = K[a]
                    pa = ph[a]
                    for b in range(n):
                        P[a, b] = (P[a, b] - (ka * ph[b] + pa * K[b])) + (ka * K[b]) * S
                if Psi.shape[0] == n:
                    for b in range(n):
                        hs = 0.0
                        for c in range(L):
                            hs += val[c] * Psi[idx[c], b]
                        ph[b] = hs                 # h Psi (ph is free again)
                    for a in range(n):
                        if K[a] != 0.0:
                            for b in range(n):
                                Psi[a, b] -= K[a] * ph[b]
                tally[2 * kind] += 1
                since[kind] = np.nan
            else:
                tally[2 * kind + 1] += 1
                if math.isfinite(v) and math.isnan(since[kind]):
                    since[kind] = t_tick
    return nr


@njit(cache=True)
def window_nis(nis, a, b):
    """(count, sum) of the finite values of nis[a:b], summed in order (as the EKF's monitor)."""
    cnt = 0
    tot = 0.0
    for i in range(a, b):
        v = nis[i]
        if math.isfinite(v):
            cnt += 1
            tot += v
    return cnt, tot


@njit(cache=True)
def antenna_state(t, row0, lat, lon, alt, v_n, q_nb, t_s, lever, t_w, dtheta, r_e, v_e, Cen, C, wl):
    """The INS antenna at ``t_s`` [s]: fills r_e, v_e (3,) its ECEF position [m] and velocity
    [m/s], Cen (3, 3) C_en, C (3, 3) C_nb, wl (3,) w x l in b [m/s].

    Position and velocity linear between the solution rows around t_s (rows row0..), the
    attitude of the nearer row, the body rate of the run's row covering t_s (compensated
    increments ``dtheta`` over its interval of the rows' times ``t_w``), lever arm ``lever``
    (body FRD [m])."""
    n = t.shape[0]
    k = min(max(_search_left(t, 0, n, t_s), row0 + 1), n - 1)
    w = (t_s - t[k - 1]) / (t[k] - t[k - 1])
    w = min(max(w, 0.0), 1.0)
    la = (1.0 - w) * lat[k - 1] + w * lat[k]
    lo = (1.0 - w) * lon[k - 1] + w * lon[k]
    h = (1.0 - w) * alt[k - 1] + w * alt[k]
    kq = k if w >= 0.5 else k - 1
    dcm_into(q_nb[kq, 0], q_nb[kq, 1], q_nb[kq, 2], q_nb[kq, 3], C)
    nw = t_w.shape[0]
    kr = min(max(_search_left(t_w, 0, nw, t_s), 1), nw - 1)
    dtr = t_w[kr] - t_w[kr - 1]
    w0 = dtheta[kr, 0] / dtr
    w1 = dtheta[kr, 1] / dtr
    w2 = dtheta[kr, 2] / dtr
    wl[0] = w1 * lever[2] - w2 * lever[1]
    wl[1] = w2 * lever[0] - w0 * lever[2]
    wl[2] = w0 * lever[1] - w1 * lever[0]
    sl = math.sin(la)
    cl = math.cos(la)
    so = math.sin(lo)
    co = math.cos(lo)
    Cen[0, 0] = -sl * co
    Cen[0, 1] = -sl * so
    Cen[0, 2] = cl
    Cen[1, 0] = -so
    Cen[1, 1] = co
    Cen[1, 2] = 0.0
    Cen[2, 0] = -cl * co
    Cen[2, 1] = -cl * so
    Cen[2, 2] = -sl
    re = A_M / math.sqrt(1.0 - E2 * sl * sl)
    r_e[0] = (re + h) * cl * co
    r_e[1] = (re + h) * cl * so
    r_e[2] = (re * (1.0 - E2) + h) * sl
    cl_n = np.empty(3)           # C l, and v + C (w x l), in n
    vb_n = np.empty(3)
    for i in range(3):
        cl_n[i] = C[i, 0] * lever[0] + C[i, 1] * lever[1] + C[i, 2] * lever[2]
        vb_n[i] = ((1.0 - w) * v_n[k - 1, i] + w * v_n[k, i]
                   + (C[i, 0] * wl[0] + C[i, 1] * wl[1] + C[i, 2] * wl[2]))
    for j in range(3):
        r_e[j] += Cen[0, j] * cl_n[0] + Cen[1, j] * cl_n[1] + Cen[2, j] * cl_n[2]
        v_e[j] = Cen[0, j] * vb_n[0] + Cen[1, j] * vb_n[1] + Cen[2, j] * vb_n[2]


@njit(cache=True)
def epoch_geometry(sat_pos, sat_vel, sel, r_e, v_e, Cen, C, lever, wl, pr_hat, prr_hat, los_n,
                   e_sp, e_sv):
    """The predicted observables of satellites ``sel`` (columns of one epoch's sat_pos,
    sat_vel (m, 3) ECEF [m], [m/s]) at the antenna r_e, v_e (:func:`antenna_state`), with no
    clock: fills pr_hat (ns,) the range with the Sagnac term [m], prr_hat (ns,) its rate
    [m/s] (:func:`testbed.sensors.gnss_sat.interface.predict`), los_n (ns, 3) the unit line of
    sight receiver -> satellite in NED, e_sp, e_sv (ns, 3) los_n [(C l) x] and
    los_n [(C (w x l)) x] (the attitude columns of the pseudorange and Doppler rows)."""
    cl0 = C[0, 0] * lever[0] + C[0, 1] * lever[1] + C[0, 2] * lever[2]
    cl1 = C[1, 0] * lever[0] + C[1, 1] * lever[1] + C[1, 2] * lever[2]
    cl2 = C[2, 0] * lever[0] + C[2, 1] * lever[1] + C[2, 2] * lever[2]
    cw0 = C[0, 0] * wl[0] + C[0, 1] * wl[1] + C[0, 2] * wl[2]
    cw1 = C[1, 0] * wl[0] + C[1, 1] * wl[1] + C[1, 2] * wl[2]
    cw2 = C[2, 0] * wl[0] + C[2, 1] * wl[1] + C[2, 2] * wl[2]
    k_sag = OMEGA_E_RADPS / C_MPS
    for m in range(sel.shape[0]):
        j = sel[m]
        d0 = sat_pos[j, 0] - r_e[0]
        d1 = sat_pos[j, 1] - r_e[1]
        d2 = sat_pos[j, 2] - r_e[2]
        rho = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        l0 = d0 / rho
        l1 = d1 / rho
        l2 = d2 / rho
        pr_hat[m] = rho + OMEGA_E_RADPS * (sat_pos[j, 0] * r_e[1] - sat_pos[j, 1] * r_e[0]) / C_MPS
        rate = (l0 * (sat_vel[j, 0] - v_e[0]) + l1 * (sat_vel[j, 1] - v_e[1])
                + l2 * (sat_vel[j, 2] - v_e[2]))
        prr_hat[m] = rate + k_sag * (sat_vel[j, 1] * r_e[0] + sat_pos[j, 1] * v_e[0]
                                     - sat_vel[j, 0] * r_e[1] - sat_pos[j, 0] * v_e[1])
        for i in range(3):
            los_n[m, i] = Cen[i, 0] * l0 + Cen[i, 1] * l1 + Cen[i, 2] * l2
        e0, e1, e2 = los_n[m, 0], los_n[m, 1], los_n[m, 2]
        # e [a x] = (e x a)^T ... as a row: e @ skew(a) = [e1 a2 - e2 a1, e2 a0 - e0 a2, e0 a1 - e1 a0]
        e_sp[m, 0] = e1 * cl2 - e2 * cl1
        e_sp[m, 1] = e2 * cl0 - e0 * cl2
        e_sp[m, 2] = e0 * cl1 - e1 * cl0
        e_sv[m, 0] = e1 * cw2 - e2 * cw1
        e_sv[m, 1] = e2 * cw0 - e0 * cw2
        e_sv[m, 2] = e0 * cw1 - e1 * cw0
