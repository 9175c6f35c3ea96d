"""Numba kernels of the loosely coupled error-state Kalman filter (:mod:`testbed.nav.platforms.ekf`).

Error state (16 + the optional ones), SI, NED::

    0..2  dr    position error, INS - truth, NED [m]
    3..5  dv    velocity error, INS - truth, NED [m/s]
    6..8  eps   attitude error in n [rad]: C_nb_computed = (I + [eps x]) C_nb_true
    9..11 b_g   residual gyro bias (measured - true, after the shared compensation), body [rad/s]
    12..14 b_a  residual accelerometer bias, body [m/s^2]
    15    b_baro baro height error, baro - truth [m]
    optional, in this order (their start indices are arguments, -1 when absent):
    e_gnss (3) GNSS position error, GNSS - truth, NED [m] (Gauss-Markov)
    M_g (3 or 9) residual gyro scale factors (3: the diagonal) or the whole error matrix (9,
             row-major: scale factors on the diagonal, misalignments off it); dimensionless,
             measured - true rate = M_g w
    s_a (3)  residual accelerometer scale factors (measured - true = diag(s_a) f)

Continuous error dynamics (the phi-angle model in this sign convention; derived from
C' = (I + E) C with E = [eps x]: E' = [C b_g x] + [(eps x w_in) x] - [dw_in x])::

    dr'  = dv
    dv'  = -[f_n x] eps + C b_a - [(2 w_ie + w_en) x] dv + [v x] A dv
           + [v x] 2 dw_ie/dr_N dr_N + (2 g / R) dr_D e_D          (vertical instability)
    eps' = -[w_in x] eps - A dv - dw_ie/dr_N dr_N + C b_g           (+ w_c, the platform command)
    b'   = -b / tau + w    (Gauss-Markov; tau = inf: random walk)
    M_g: eps' += C M_g w_b;  s_a: dv' += C diag(f_b) s_a;      M', s' = 0

with w_en = A v, A = [[0, 1/(R_E+h), 0], [-1/(R_N+h), 0, 0], [0, -tan(L)/(R_E+h), 0]] and
dw_ie/dr_N = [-W sin L, 0, -W cos L] / (R_N + h).  The Schuler pair checks out:
dv_N' = -g eps_E, eps_E' = dv_N / R (platforms.base's sign convention).

The kernels: :func:`propagate` (mean and covariance over one block of IMU rows at
sub-steps: :func:`substep`, :func:`substep_model`, :func:`_step`) and :func:`update` (sequential scalar measurements, innovation gating, Joseph form).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from testbed.earth import OMEGA_IE_RADPS
from testbed.kernels.strapdown import _radii, gravity_ned

NX = 16
THETA_C = 0.5     # rad turned over which the unmodeled gyro errors are taken as coherent
TAU_A_S = 0.5     # s, correlation of the unmodeled accelerometer errors
THETA_SUB = 0.035  # rad (2 deg): the most the body may turn within one propagation sub-step
I_R, I_V, I_E, I_BG, I_BA, I_BB = 0, 3, 6, 9, 12, 15


@njit(cache=True)
def build_F(F, f_n, C, w_b, f_b, lat, h, vn, ve, vd, tau, gravity_model, i_sg, n_sg, i_sa):
    """Fill F (n, n) (zeroed first) for one sub-step.

    f_n (3,) specific force in n [m/s^2]; C (3, 3) C_nb; w_b, f_b (3,) body rate [rad/s] and
    specific force (for the scale-factor columns); tau (n,) Gauss-Markov correlation times
    [s] (inf or <= 0: random walk / constant); i_sg, n_sg the first gyro error-matrix state
    and their count (3: scale factors, 9: the whole matrix; i_sg -1: none); i_sa the first
    accelerometer scale-factor state (-1: none)."""
    n = F.shape[0]
    F[:, :] = 0.0
    W = OMEGA_IE_RADPS
    rn, re = _radii(lat)
    rnh = rn + h
    reh = re + h
    sl = math.sin(lat)
    cl = math.cos(lat)
    tl = sl / cl
    # earth rate, transport rate
    wie0, wie1, wie2 = W * cl, 0.0, -W * sl
    wen0, wen1, wen2 = ve / reh, -vn / rnh, -ve * tl / reh
    win0, win1, win2 = wie0 + wen0, wie1 + wen1, wie2 + wen2
    o0, o1, o2 = 2.0 * wie0 + wen0, 2.0 * wie1 + wen1, 2.0 * wie2 + wen2
    # A: d w_en / d v
    a01 = 1.0 / reh
    a10 = -1.0 / rnh
    a21 = -tl / reh
    # d w_ie / d r_N
    d0 = -W * sl / rnh
    d2 = -W * cl / rnh
    # dr' = dv
    for i in range(3):
        F[I_R + i, I_V + i] = 1.0
    # dv' = -[f x] eps
    fn0, fn1, fn2 = f_n[0], f_n[1], f_n[2]
    F[I_V + 0, I_E + 1] = fn2
    F[I_V + 0, I_E + 2] = -fn1
    F[I_V + 1, I_E + 0] = -fn2
    F[I_V + 1, I_E + 2] = fn0
    F[I_V + 2, I_E + 0] = fn1
    F[I_V + 2, I_E + 1] = -fn0
    # dv' = -[o x] dv + [v x] A dv;  [v x] = [[0, -vd, ve], [vd, 0, -vn], [-ve, vn, 0]]
    F[I_V + 0, I_V + 1] = o2
    F[I_V + 0, I_V + 2] = -o1
    F[I_V + 1, I_V + 0] = -o2
    F[I_V + 1, I_V + 2] = o0
    F[I_V + 2, I_V + 0] = o1
    F[I_V + 2, I_V + 1] = -o0
    # [v x] A : A has columns: col0 = (0, a10, 0), col1 = (a01, 0, a21)
    # [v x] col0 = (-vd*a10... ) computed explicitly
    c0x = -vd * a10
    c0y = 0.0
    c0z = vn * a10
    c1x = -vd * 0.0 + ve * a21
    c1y = vd * a01 - vn * a21
    c1z = -ve * a01
    F[I_V + 0, I_V + 0] += c0x
    F[I_V + 1, I_V + 0] += c0y
    F[I_V + 2, I_V + 0] += c0z
    F[I_V + 0, I_V + 1] += c1x
    F[I_V + 1, I_V + 1] += c1y
    F[I_V + 2, I_V + 1] += c1z
    # dv' += [v x] (2 dw_ie/dr_N) dr_N
    F[I_V + 0, I_R] += 2.0 * (-vd * 0.0 + ve * d2)
    F[I_V + 1, I_R] += 2.0 * (vd * d0 - vn * d2)
    F[I_V + 2, I_R] += 2.0 * (-ve * d0)
    # vertical gravity gradient: dv_D' = +2 g / R dr_D  (dr_D = -dh)
    gn, gd = gravity_ned(lat, h, gravity_model)
    F[I_V + 2, I_R + 2] += 2.0 * gd / (math.sqrt(rn * re) + h)
    # dv' = C b_a
    for i in range(3):
        for j in range(3):
            F[I_V + i, I_BA + j] = C[i, j]
            F[I_E + i, I_BG + j] = C[i, j]
    # eps' = -[w_in x] eps
    F[I_E + 0, I_E + 1] = win2
    F[I_E + 0, I_E + 2] = -win1
    F[I_E + 1, I_E + 0] = -win2
    F[I_E + 1, I_E + 2] = win0
    F[I_E + 2, I_E + 0] = win1
    F[I_E + 2, I_E + 1] = -win0
    # eps' = -A dv - dw_ie/dr_N dr_N
    F[I_E + 0, I_V + 1] = -a01
    F[I_E + 1, I_V + 0] = -a10
    F[I_E + 2, I_V + 1] = -a21
    F[I_E + 0, I_R] = -d0
    F[I_E + 2, I_R] = -d2
    # Gauss-Markov states
    for i in range(I_BG, n):
        if tau[i] > 0.0 and tau[i] < 1e300:
            F[i, i] = -1.0 / tau[i]
    if i_sg >= 0:
        for i in range(3):
            if n_sg == 9:
                # eps' = C M w: d/dM[j, k] = C[:, j] w[k]
                for j in range(3):
                    for k in range(3):
                        F[I_E + i, i_sg + 3 * j + k] = C[i, j] * w_b[k]
            else:
                for j in range(3):
                    F[I_E + i, i_sg + j] = C[i, j] * w_b[j]
    if i_sa >= 0:
        for i in range(3):
            for j in range(3):
                F[I_V + i, i_sa + j] = C[i, j] * f_b[j]


@njit(cache=True, inline="always")
def dcm_into(q0, q1, q2, q3, C):
    """C_nb of the scalar-first quaternion (q0..q3), written into C (3, 3)."""
    C[0, 0] = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    C[0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    C[0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    C[1, 0] = 2.0 * (q1 * q2 + q0 * q3)
    C[1, 1] = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    C[1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    C[2, 0] = 2.0 * (q1 * q3 - q0 * q2)
    C[2, 1] = 2.0 * (q2 * q3 + q0 * q1)
    C[2, 2] = 1.0 - 2.0 * (q1 * q1 + q2 * q2)


@njit(cache=True)
def _step(x, P, F, Phi, tmp, Qc, q_man, dt, u, Psi):
    """One sub-step: Phi = I + F dt + F^2 dt^2 / 2; x <- Phi x + u dt; P <- Phi P Phi^T + Qd,
    Qd = (Phi Qc Phi^T + Qc) dt / 2 + diag(q_man); Psi <- Phi Psi when Psi is (n, n) (the
    estimation error's transition, see :func:`propagate`; (0, 0): not tracked)."""
    n = x.shape[0]
    FF = np.dot(F, F)
    for i in range(n):
        for j in range(n):
            Phi[i, j] = F[i, j] * dt + 0.5 * FF[i, j] * dt * dt
        Phi[i, i] += 1.0
    xn = np.dot(Phi, x)
    for i in range(n):
        x[i] = xn[i] + u[i] * dt
    if Psi.shape[0] == n:
        np.dot(Phi, Psi, tmp)
        Psi[:, :] = tmp
    # Phi P Phi^T + Phi Qc Phi^T dt / 2 = Phi (P + Qc dt / 2) Phi^T (Qc diagonal): two
    # products instead of a third, element-wise one (a third of the sub-step's time)
    for i in range(n):
        P[i, i] += 0.5 * dt * Qc[i]
    np.dot(Phi, P, tmp)
    np.dot(tmp, Phi.T, P)
    add_noise_and_symmetrize(P, Qc, q_man, dt, n)


@njit(cache=True)
def add_noise_and_symmetrize(P, Qc, q_man, dt, n_sym):
    """The end of a sub-step's covariance: P_ii += Qc_i dt / 2 + q_man_i over every state,
    then the leading ``n_sym`` block made symmetric (its two triangles were summed apart)."""
    for i in range(P.shape[0]):
        P[i, i] += 0.5 * dt * Qc[i] + q_man[i]
    for i in range(n_sym):
        for j in range(i + 1, n_sym):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s


@njit(cache=True)
def propagate(t, dth, dv, q, lat, h, v, x, P, Qc, tau, k_man, u, dt_sub, gravity_model,
              i_sg, n_sg, i_sa, yaw_coupling, Psi):
    """Propagate the mean x (n,) and covariance P (n, n) in place over rows 1..m-1 of a block.

    t (m,) row times [s]; dth, dv (m, 3) the increments the strapdown integrated (row k over
    (t[k-1], t[k]]); q (m, 4) q_nb, lat, h (m,), v (m, 3) the strapdown's solution per row;
    Qc (n,) continuous white-noise PSDs (diagonal); tau (n,) Gauss-Markov times;
    k_man (2,) unmodeled gyro / accelerometer scale-factor-and-misalignment figures
    (dimensionless): their errors are systematic (coherent over a turn), so the attitude
    variance grows by k_g^2 |dtheta| THETA_C per sub-step and axis (a random walk per radian
    turned, correlated over THETA_C = 1 rad: a half turn gives ~ (k_g pi)^2), the velocity
    variance by (k_a |a|)^2 TAU_A_S dt with a = f_n + g_n the non-gravitational acceleration
    (the 1 g part is bias-like: the bias states); u (n,) a constant input rate over the
    block (the platform commands: velocity and attitude corrections); i_sg, n_sg, i_sa the
    sensor-error states (see :func:`build_F`); yaw_coupling (0..1) scales the heading's
    coupling into the horizontal velocity (the eps_D column of -[f_n x]): the platform's
    observability gate (see :mod:`testbed.nav.platforms.ekf`); Psi (n, n) is multiplied
    on the left by each sub-step's Phi: the transition of the estimation error
    (x - the true error), which the input u and the noise leave out, for the error's
    correlation over time ((0, 0): not tracked).  Rows are accumulated into sub-steps of
    >= dt_sub."""
    m = t.shape[0]
    n = x.shape[0]
    F = np.zeros((n, n))
    Phi = np.zeros((n, n))
    tmp = np.zeros((n, n))
    C = np.zeros((3, 3))
    q_man = np.zeros(n)
    f_n = np.zeros(3)
    w_b = np.zeros(3)
    f_b = np.zeros(3)
    k = 1
    while k < m:
        k, T, th = substep(t, dth, dv, q, k, dt_sub, C, f_n, w_b, f_b)
        substep_model(F, q_man, C, f_n, w_b, f_b, lat[k], h[k], v[k, 0], v[k, 1], v[k, 2], tau,
                      gravity_model, i_sg, n_sg, i_sa, yaw_coupling, k_man, T, th)
        _step(x, P, F, Phi, tmp, Qc, q_man, T, u, Psi)
        k += 1


@njit(cache=True)
def substep(t, dth, dv, q, k, dt_sub, C, f_n, w_b, f_b):
    """One propagation sub-step from row ``k`` of a block (t, dth, dv, q as in
    :func:`propagate`): rows are accumulated until dt_sub has passed, the body has turned
    THETA_SUB or the block ends.  Fills C (3, 3) with the DCM of the sub-step's last row and
    f_n, w_b, f_b (3,) with its mean specific force in n [m/s^2], body rate [rad/s] and
    specific force in b [m/s^2]; returns (its last row, its length [s], the angle turned
    [rad]).  Shared by this propagation and the tightly coupled one (kernels.ekf_tc)."""
    m = t.shape[0]
    acc_dt = 0.0
    sth0 = sth1 = sth2 = 0.0
    sv0 = sv1 = sv2 = 0.0
    sf0 = sf1 = sf2 = 0.0
    while True:
        dt = t[k] - t[k - 1]
        dcm_into(q[k, 0], q[k, 1], q[k, 2], q[k, 3], C)
        a0, a1, a2 = dv[k, 0], dv[k, 1], dv[k, 2]
        sf0 += C[0, 0] * a0 + C[0, 1] * a1 + C[0, 2] * a2
        sf1 += C[1, 0] * a0 + C[1, 1] * a1 + C[1, 2] * a2
        sf2 += C[2, 0] * a0 + C[2, 1] * a1 + C[2, 2] * a2
        sth0 += dth[k, 0]
        sth1 += dth[k, 1]
        sth2 += dth[k, 2]
        sv0 += a0
        sv1 += a1
        sv2 += a2
        acc_dt += dt
        # a sub-step ends after dt_sub, or sooner when the body has turned THETA_SUB: F
        # holds one attitude per sub-step, and in a 155 deg/s roll 0.1 s is 15 deg
        if (acc_dt >= dt_sub * (1.0 - 1e-9) or k == m - 1
                or sth0 * sth0 + sth1 * sth1 + sth2 * sth2 >= THETA_SUB * THETA_SUB):
            break
        k += 1
    T = acc_dt
    f_n[0] = sf0 / T
    f_n[1] = sf1 / T
    f_n[2] = sf2 / T
    w_b[0] = sth0 / T
    w_b[1] = sth1 / T
    w_b[2] = sth2 / T
    f_b[0] = sv0 / T
    f_b[1] = sv1 / T
    f_b[2] = sv2 / T
    return k, T, math.sqrt(sth0 * sth0 + sth1 * sth1 + sth2 * sth2)


@njit(cache=True)
def substep_model(F, q_man, C, f_n, w_b, f_b, lat, h, vn, ve, vd, tau, gravity_model, i_sg,
                  n_sg, i_sa, yaw_coupling, k_man, T, th):
    """F (the states :func:`build_F` knows) and the unmodeled-error noise q_man (see
    :func:`propagate`) of one sub-step of :func:`substep` (its C, f_n, w_b, f_b, length T [s],
    angle turned th [rad]) at the last row's lat [rad], h [m], vn, ve, vd [m/s]."""
    build_F(F, f_n, C, w_b, f_b, lat, h, vn, ve, vd, tau, gravity_model, i_sg, n_sg, i_sa)
    F[I_V + 0, I_E + 2] *= yaw_coupling
    F[I_V + 1, I_E + 2] *= yaw_coupling
    gn, gd = gravity_ned(lat, h, gravity_model)
    a2 = (f_n[0] + gn) ** 2 + f_n[1] ** 2 + (f_n[2] + gd) ** 2
    for i in range(3):
        q_man[I_E + i] = k_man[0] * k_man[0] * th * THETA_C
        q_man[I_V + i] = k_man[1] * k_man[1] * a2 * TAU_A_S * T


@njit(cache=True, inline="always")
def _cholesky(S, L):
    """The lower Cholesky factor of S (m, m) into L; False (L partial) when S is not positive
    definite.  By hand: numba's np.linalg needs no LAPACK here, and a failure is an answer."""
    m = S.shape[0]
    for i in range(m):
        for j in range(i + 1):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not (s > 0.0):
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@njit(cache=True)
def nis_of(x, P, H, z, r):
    """Normalized innovation squared nu^T S^-1 nu of a measurement vector (H (m, n), z (m,),
    r (m,) its variances), S = H P H^T + diag(r); NaN when S is not positive definite."""
    m, n = H.shape
    PH = np.dot(P, H.T)
    S = np.dot(H, PH)
    nu = z - np.dot(H, x)
    for i in range(m):
        S[i, i] += r[i]
    L = np.zeros((m, m))
    if not _cholesky(S, L):
        return np.nan
    y = np.zeros(m)
    for i in range(m):
        s = nu[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    out = 0.0
    for i in range(m):
        out += y[i] * y[i]
    return out


@njit(cache=True)
def update(x, P, H, z, r, gate, accepted, est, Psi):
    """Sequential scalar updates of x (n,), P (n, n) in place, Joseph form; Psi (n, n) <-
    (I - K h) Psi for each row applied (the estimation error's transition, see
    :func:`propagate`; (0, 0): not tracked).

    H (m, n) rows, z (m,) measurements, r (m,) their variances; a component whose innovation
    |z_i - H_i x| exceeds gate sqrt(S_i) (S_i = H_i P H_i^T + r_i, with P after the components
    before it) is rejected: accepted[i] = False.  est (n,) 1.0 for an estimated state, 0.0
    for a *consider* state (Schmidt-Kalman: in the covariance, never corrected; its gain is
    zero and the Joseph form, valid for any gain, keeps P right).  Returns the count rejected."""
    m, n = H.shape
    ph = np.zeros(n)
    K = np.zeros(n)
    rej = 0
    for i in range(m):
        hi = H[i]
        for a in range(n):
            s = 0.0
            for b in range(n):
                s += P[a, b] * hi[b]
            ph[a] = s
        S = r[i]
        nu = z[i]
        for a in range(n):
            S += hi[a] * ph[a]
            nu -= hi[a] * x[a]
        if not (S > 0.0) or math.isnan(nu) or abs(nu) > gate * math.sqrt(S):
            accepted[i] = False
            rej += 1
            continue
        accepted[i] = True
        for a in range(n):
            K[a] = ph[a] / S * est[a]
            x[a] += K[a] * nu
        # Joseph: (I - K h) P (I - K h)^T + K r K^T = P - K ph^T - ph K^T + S K K^T
        for a in range(n):
            for b in range(a, n):
                v = P[a, b] - K[a] * ph[b] - ph[a] * K[b] + S * K[a] * K[b]
                P[a, b] = v
                P[b, a] = v
        if Psi.shape[0] == n:
            for b in range(n):
                s = 0.0
                for a in range(n):
                    s += hi[a] * Psi[a, b]
                ph[b] = s                  # h Psi (ph is free again)
            for a in range(n):
                if K[a] != 0.0:
                    for b in range(n):
                        Psi[a, b] -= K[a] * ph[b]
    return rej


@njit(cache=True)
def nees_cov_step(Psi, S, G, M, P, n_nav):
    """One tick of the NEES correlation recursion (see
    :meth:`testbed.nav.platforms.ekf.EkfPlatform._record_nees_cov`), in place:
    S <- Psi (S + G) Psi^T; W = M^-1 (M (n_nav, n_nav) the recorded second moment);
    v = tr(W S[:n_nav, :n_nav]); G <- P[:, :n_nav] W P[:n_nav, :]; Psi <- I.  Returns v,
    NaN (and G = 0) when M is not positive definite."""
    n = S.shape[0]
    A = S + G
    np.dot(Psi, A, G)                 # G is free until it is formed again below
    np.dot(G, Psi.T, S)
    # W = M^-1 through the Cholesky factor
    k = n_nav
    L = np.zeros((k, k))
    ok = _cholesky(M, L)
    for i in range(n):
        for j in range(n):
            Psi[i, j] = 1.0 if i == j else 0.0
    if not ok:
        G[:, :] = 0.0
        return np.nan
    Li = np.zeros((k, k))             # L^-1, lower triangular
    for i in range(k):
        Li[i, i] = 1.0 / L[i, i]
        for j in range(i):
            s = 0.0
            for m in range(j, i):
                s -= L[i, m] * Li[m, j]
            Li[i, j] = s / L[i, i]
    W = np.dot(Li.T, Li)
    v = 0.0
    for i in range(k):
        for j in range(k):
            v += W[i, j] * S[i, j]
    Pn = np.ascontiguousarray(P[:, :k])
    np.dot(np.dot(Pn, W), Pn.T, G)
    return v
