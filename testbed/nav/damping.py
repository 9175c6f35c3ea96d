"""Damping laws of the calculated platforms, designed and checked as python-control models.

Each platform's horizontal error is the book's single-channel model (DESIGN.md section 5;
east velocity error and north tilt, the book's E-N-U form, kept as written):

    dV_E' = -g Phi_N + B_E            Phi_N' = dV_E / R + w_dr + w_c

with B_E the accelerometer bias [m/s^2], w_dr the gyro drift [rad/s] and w_c the damping
command [rad/s].  g is normal gravity and R = sqrt(R_N R_E) + h at the design point
(:func:`earth_g_R`); the Schuler rate is nu = sqrt(g/R) (period ~84.4 min).

Every model has the same inputs and outputs, so platforms compare and assemble by name:

    inputs   accel_bias [m/s^2], gyro_drift [rad/s], true_accel [m/s^2], gnss_vel_noise [m/s]
    outputs  vel_err = dV_E [m/s], tilt = Phi_N [rad]

An input a law is blind to has a zero column: P0 and P2 never see the true acceleration,
P0 and P1 never see GNSS.  Small angles throughout (the figures for large tilts are the
linear model's).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from testbed import earth

if TYPE_CHECKING:       # python-control (and the matplotlib and scipy it loads) where used
    import control

INPUTS = ("accel_bias", "gyro_drift", "true_accel", "gnss_vel_noise")
INPUT_UNITS = {"accel_bias": "m/s^2", "gyro_drift": "rad/s", "true_accel": "m/s^2",
               "gnss_vel_noise": "m/s"}
OUTPUTS = ("vel_err", "tilt")
OUTPUT_UNITS = {"vel_err": "m/s", "tilt": "rad"}
DEFAULT_LAT_RAD = np.deg2rad(45.0)


def earth_g_R(lat_rad: float = DEFAULT_LAT_RAD, alt_m: float = 0.0) -> tuple[float, float]:
    """Normal gravity g [m/s^2] and Schuler radius R = sqrt(R_N R_E) + h [m] at a point."""
    g = float(earth.normal_gravity_n(lat_rad, alt_m)[2])
    R_N, R_E = earth.radii(lat_rad)
    return g, float(np.sqrt(R_N * R_E) + alt_m)


def _check_positive(**kw):
    for name, v in kw.items():
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name}: expected a finite value > 0, found {v!r}")


@dataclass(frozen=True)
class DampingModel:
    """A platform's closed-loop single-channel error model.

    Attributes: ``name``; ``sys`` the python-control StateSpace (continuous, or discrete with
    ``sys.dt`` [s] after :func:`discretize`); ``gains`` the law's gains, unit in each key;
    ``design`` the placement targets (omega_n [rad/s], zeta [-], ...); ``g_mps2``, ``R_m``;
    ``continuous`` the continuous model a discrete one was made from (or None).
    """

    name: str
    sys: control.StateSpace
    gains: dict = field(default_factory=dict)
    design: dict = field(default_factory=dict)
    g_mps2: float = 0.0
    R_m: float = 0.0
    continuous: control.StateSpace | None = None

    def poles(self) -> np.ndarray:
        """Closed-loop poles [rad/s] (z-plane, dimensionless, when discrete)."""
        return self.sys.poles()

    def damping(self) -> tuple[float, float]:
        """(zeta [-], omega_n [rad/s]) of the dominant oscillatory pair, via control.damp.

        Dominant = the complex pair with the slowest decay zeta*omega_n.  Real poles (P2's
        third root, P1's integrator pole at 0) are not a pair; with no complex pair at all
        the slowest non-zero real pole is returned with zeta = 1.
        """
        import control
        with np.errstate(invalid="ignore"):          # a pole at 0 has no zeta (nan)
            wn, zeta, _ = control.damp(self.sys, doprint=False)
        # a discrete pole at z = 1 maps to omega_n ~ 1e-16, not exactly 0
        live = wn > 1e-9 * np.max(wn)
        osc = [(z * w, z, w) for w, z, ok in zip(wn, zeta, live) if ok and z < 1.0 - 1e-12]
        if osc:
            _, z, w = min(osc)
            return float(z), float(w)
        real = [w for w, ok in zip(wn, live) if ok]
        if not real:
            raise ValueError(f"{self.name}: expected a non-zero pole, found {self.poles()}")
        return 1.0, float(min(real))

    def natural_period_s(self) -> float:
        """Undamped natural period 2 pi / omega_n of the dominant pair [s]."""
        return 2.0 * np.pi / self.damping()[1]

    def damped_period_s(self) -> float:
        """Period of the dominant pair's damped oscillation 2 pi / (omega_n sqrt(1-zeta^2)) [s]."""
        zeta, wn = self.damping()
        return 2.0 * np.pi / (wn * np.sqrt(1.0 - zeta**2))

    def _input_index(self, input_name: str) -> int:
        if input_name not in INPUTS:
            raise ValueError(f"input: expected one of {INPUTS}, found {input_name!r}")
        return INPUTS.index(input_name)

    def time_grid(self, T_s: float, n_points: int = 2001) -> np.ndarray:
        """Times [s] from 0 to T_s: n_points evenly, or every sample when discrete."""
        import control
        _check_positive(T_s=T_s)
        if control.isdtime(self.sys, strict=True):
            return np.arange(int(np.floor(T_s / self.sys.dt + 1e-9)) + 1) * self.sys.dt
        return np.linspace(0.0, T_s, n_points)

    def forced(self, t_s, **inputs) -> dict:
        """Response from rest to input histories given by name (arrays over t_s, SI units).

        Returns {"t_s": times [s], "vel_err": [m/s], "tilt": [rad]}.
        """
        import control
        t = np.asarray(t_s, dtype=float)
        U = np.zeros((len(INPUTS), t.size))
        for name, u in inputs.items():
            U[self._input_index(name)] = np.broadcast_to(np.asarray(u, float), t.shape)
        resp = control.forced_response(self.sys, T=t, U=U)
        return {"t_s": resp.time, **{o: resp.outputs[i] for i, o in enumerate(OUTPUTS)}}

    def step(self, input_name: str, T_s: float, amplitude: float = 1.0,
             n_points: int = 2001) -> dict:
        """Response to a step of ``amplitude`` (unit: INPUT_UNITS) on one input, 0..T_s [s]."""
        return self.forced(self.time_grid(T_s, n_points), **{input_name: amplitude})

    def steady_state(self, input_name: str, amplitude: float = 1.0) -> dict:
        """Limit of each output after a step on one input, from rest: {"vel_err", "tilt"}.

        control.dcgain where the state matrix is regular.  P1's has a pole at 0 (its
        velocity channel integrates the true acceleration), where control.dcgain reports
        inf for every output although the tilt converges; there the limit is taken from the
        Laurent expansion (sI-A)^-1 = P0/s - A# + O(s): an output with C P0 B != 0 diverges
        (+-inf), else it tends to (D - C A# B) u.  For the undamped P0 the value is the
        centre the Schuler oscillation swings about, not a limit it reaches.  A ZOH model
        has its continuous parent's step response at the samples, hence its limits: they are
        taken from the parent, since z - 1 formed in float64 keeps only ~6 digits at dt=10 ms.
        """
        import control
        j = self._input_index(input_name)
        sys = self.sys if self.continuous is None else self.continuous
        A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
        if control.isdtime(sys, strict=True):
            A = A - np.eye(A.shape[0])     # z -> 1 plays the part of s -> 0
        U, s, Vt = np.linalg.svd(A)
        null = s < 1e-12 * s[0]
        if not null.any():
            gain = np.atleast_2d(control.dcgain(sys))[:, j]
        else:
            V, W = Vt[null].T, U[:, null]          # right and left null spaces of A
            P0 = V @ np.linalg.solve(W.T @ V, W.T)  # spectral projector onto eigenvalue 0
            Ag = np.linalg.inv(A + P0) - P0         # group inverse A#
            div = C @ P0 @ B[:, j]
            gain = D[:, j] - C @ Ag @ B[:, j]
            tol = 1e-9 * np.linalg.norm(C) * np.linalg.norm(P0) * np.linalg.norm(B[:, j])
            big = np.abs(div) > tol
            gain[big] = np.sign(div[big]) * np.inf
        return {o: float(gain[i] * amplitude) if amplitude else 0.0
                for i, o in enumerate(OUTPUTS)}


def _model(name, A, B, states, gains, design, g, R) -> DampingModel:
    import control
    C = np.zeros((2, len(states)))
    C[0, 0] = C[1, 1] = 1.0                  # states start with dV_E, Phi_N
    sys = control.ss(A, B, C, np.zeros((2, len(INPUTS))), states=list(states),
                     inputs=list(INPUTS), outputs=list(OUTPUTS), name=name)
    return DampingModel(name, sys, gains, design, g, R)


def schuler(lat_rad: float = DEFAULT_LAT_RAD, alt_m: float = 0.0) -> DampingModel:
    """P0, Schuler-tuned and undamped: w_c = 0.  Poles +-j nu, immune to vehicle acceleration.

    lat_rad [rad], alt_m [m]: the design point for g and R.
    """
    g, R = earth_g_R(lat_rad, alt_m)
    A = [[0.0, -g], [1.0 / R, 0.0]]
    B = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
    nu = np.sqrt(g / R)
    return _model("P0_schuler", A, B, ("dV_E", "Phi_N"), {},
                  {"omega_n_radps": nu, "zeta": 0.0}, g, R)


def self_damped_gains(omega_n: float, zeta: float, g_mps2: float, R_m: float) -> dict:
    """PI gains placing P1's tilt loop at s^2 + 2 zeta omega_n s + omega_n^2.

    The loop closes at s^2 + g kp s + g (1/R + ki) (see :func:`self_damped`), so
    kp = 2 zeta omega_n / g [rad/s per m/s^2] and ki = omega_n^2 / g - 1/R [rad/s per m/s]:
    ki only adds what the Schuler feedback 1/R does not already supply.
    """
    _check_positive(omega_n=omega_n, zeta=zeta)
    return {"kp_rad_s_per_m": 2.0 * zeta * omega_n / g_mps2,
            "ki_rad_per_m": omega_n**2 / g_mps2 - 1.0 / R_m}


def self_damped(tau_s: float = 120.0, zeta: float = 0.7, lat_rad: float = DEFAULT_LAT_RAD,
                alt_m: float = 0.0, smoothing_tau_s: float = 0.0) -> DampingModel:
    """P1, acceleration-damped leveling: w_c = kp e + ki int(e) dt.

    a~ = -g Phi + B + a_E is the apparent horizontal acceleration, the computed velocity's
    rate in the computed frame; the true acceleration a_E is the disturbance.  e is a~
    smoothed by the appendix-C filter (:mod:`testbed.nav.platforms.self_damped`), whose
    gain in smooth flight is a first-order lag of time constant ``smoothing_tau_s`` [s]
    (0: none, e = a~).  Without the lag, int(a~) = dV_E + int(a_E) dt and the tilt loop is
    second order, s^2 + g kp s + g (1/R + ki); the PI state's extra mode (int a_E) is a pole
    at s = 0 seen only in vel_err: P1 is a level reference whose velocity is slaved to its
    start.  The lag adds a fast real pole and shifts the pair slightly (the model is what
    the code does; the placement is for the lag-free loop).

    tau_s [s] is the envelope time constant of the pair, Re(pole) = -1/tau_s (60-120 s), so
    omega_n = 1/(zeta tau_s) [rad/s]; zeta [-] its damping ratio.  Steady states (derived):
    accel_bias B -> tilt B/g, vel_err 0;  gyro drift w -> tilt 0 (the integral absorbs it),
    vel_err -w/(1/R + ki);  constant a_E -> tilt ki a_E/(g(1/R + ki)) ~ a_E/g (it erects to
    the apparent vertical), vel_err -> -inf (it cancels the true velocity change).
    """
    _check_positive(tau_s=tau_s, zeta=zeta)
    g, R = earth_g_R(lat_rad, alt_m)
    omega_n = 1.0 / (zeta * tau_s)
    k = self_damped_gains(omega_n, zeta, g, R)
    kp, ki = k["kp_rad_s_per_m"], k["ki_rad_per_m"]
    design = {"tau_s": tau_s, "zeta": zeta, "omega_n_radps": omega_n}
    if smoothing_tau_s <= 0.0:
        # states dV_E, Phi_N, xi = int(a~) dt [m/s]
        A = [[0.0, -g, 0.0], [1.0 / R, -kp * g, ki], [0.0, -g, 0.0]]
        B = [[1.0, 0.0, 0.0, 0.0], [kp, 1.0, kp, 0.0], [1.0, 0.0, 1.0, 0.0]]
        return _model("P1_self_damped", A, B, ("dV_E", "Phi_N", "int_accel"), k, design, g, R)
    # states dV_E, Phi_N, xi = int(e) dt [m/s], e = smoothed a~ [m/s^2]
    c = 1.0 / smoothing_tau_s
    A = [[0.0, -g, 0.0, 0.0], [1.0 / R, 0.0, ki, kp], [0.0, 0.0, 0.0, 1.0],
         [0.0, -g * c, 0.0, -c]]
    B = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [c, 0.0, c, 0.0]]
    return _model("P1_self_damped", A, B, ("dV_E", "Phi_N", "int_accel", "accel_smoothed"), k,
                  {**design, "smoothing_tau_s": smoothing_tau_s}, g, R)


def gnss_damped_gains(omega_n: float, zeta: float, p: float, g_mps2: float,
                      R_m: float) -> dict:
    """K1, K2, K3 placing P2 at (s + p)(s^2 + 2 zeta omega_n s + omega_n^2).

    P2 closes at s^3 + K1 s^2 + nu^2 (1 + K2) s + nu^2 K3 (nu^2 = g/R), matched term by term:
    K1 = p + 2 zeta omega_n [1/s], K2 = (omega_n^2 + 2 zeta omega_n p)/nu^2 - 1 [-],
    K3 = p omega_n^2 / nu^2 [1/s].  omega_n, p [rad/s]; zeta [-].
    """
    _check_positive(omega_n=omega_n, zeta=zeta, p=p)
    nu2 = g_mps2 / R_m
    return {"K1_per_s": p + 2.0 * zeta * omega_n,
            "K2": (omega_n**2 + 2.0 * zeta * omega_n * p) / nu2 - 1.0,
            "K3_per_s": p * omega_n**2 / nu2}


def gnss_damped_from_gains(K1_per_s: float, K2: float, K3_per_s: float,
                           lat_rad: float = DEFAULT_LAT_RAD, alt_m: float = 0.0,
                           design: dict | None = None) -> DampingModel:
    """P2 from explicit gains (K3_per_s = 0: without the integral, for comparison).

    dv = dV_E - n is the INS - GNSS velocity difference (n = GNSS velocity error [m/s]):
    velocity correction -K1 dv, platform correction w_c = (K2 dv + K3 int(dv) dt)/R, the
    sign that adds to the Schuler feedback dV_E/R.
    """
    g, R = earth_g_R(lat_rad, alt_m)
    # states dV_E, Phi_N, xi = int(dv) dt [m]
    A = [[-K1_per_s, -g, 0.0], [(1.0 + K2) / R, 0.0, K3_per_s / R], [1.0, 0.0, 0.0]]
    B = [[1.0, 0.0, 0.0, K1_per_s], [0.0, 1.0, 0.0, -K2 / R], [0.0, 0.0, 0.0, -1.0]]
    gains = {"K1_per_s": K1_per_s, "K2": K2, "K3_per_s": K3_per_s}
    return _model("P2_gnss_damped", A, B, ("dV_E", "Phi_N", "int_dv"), gains,
                  design or {}, g, R)


def gnss_damped(omega_n: float = 0.05, zeta: float = 0.7, p: float | None = None,
                lat_rad: float = DEFAULT_LAT_RAD, alt_m: float = 0.0) -> DampingModel:
    """P2, third-order GNSS-velocity damping with roots placed (see :func:`gnss_damped_gains`).

    omega_n [rad/s], zeta [-] of the complex pair; p [rad/s] the real root, default omega_n:
    the real root then decays no slower than the pair's envelope (zeta omega_n = 0.7 omega_n)
    and K3 (the drift-recovering integral) stays as small as that allows, so GNSS noise is
    integrated into the platform no more than needed.  Steady states: B -> tilt B/g, vel_err
    0; drift w -> tilt 0 and vel_err 0 (K3 int(dv)/R settles at -w); GNSS error step n ->
    vel_err n, tilt 0.
    """
    p = omega_n if p is None else p
    g, R = earth_g_R(lat_rad, alt_m)
    k = gnss_damped_gains(omega_n, zeta, p, g, R)
    return gnss_damped_from_gains(k["K1_per_s"], k["K2"], k["K3_per_s"], lat_rad, alt_m,
                                  {"omega_n_radps": omega_n, "zeta": zeta, "p_radps": p})


def turn_tilt(model: DampingModel, bank_rad: float = np.deg2rad(30.0),
              duration_s: float = 60.0, n_points: int = 6001) -> tuple[float, float]:
    """Tilt from a level coordinated turn: (tilt at the turn's end, peak |tilt|) [rad].

    The turn's horizontal acceleration g tan(bank) is held on the true_accel input for
    duration_s [s] (one channel: the worst case, a turn too short to swing the acceleration
    round the axes), then removed; the peak is sought over 5 time constants of recovery.
    """
    _check_positive(duration_s=duration_s)
    a = model.g_mps2 * np.tan(bank_rad)
    zeta, wn = model.damping()
    recover_s = 5.0 / (zeta * wn) if zeta > 0 else duration_s   # undamped: one more turn
    # one even grid (forced_response needs it) with the turn's end on a sample, where the
    # response is then exact
    dt = duration_s / (n_points - 1)
    t = np.arange(n_points + int(np.ceil(recover_s / dt))) * dt
    r = model.forced(t, true_accel=np.where(np.arange(t.size) < n_points, a, 0.0))
    return float(r["tilt"][n_points - 1]), float(np.max(np.abs(r["tilt"])))


def discretize(model: DampingModel, dt_s: float) -> DampingModel:
    """Zero-order-hold equivalent at step dt_s [s] (control.c2d), names and gains kept."""
    import control
    _check_positive(dt_s=dt_s)
    if not control.isctime(model.sys, strict=True):
        raise ValueError(f"model: expected a continuous-time model, found dt={model.sys.dt}")
    sysd = control.c2d(model.sys, dt_s, "zoh")
    return DampingModel(model.name, sysd, dict(model.gains), {**model.design, "dt_s": dt_s},
                        model.g_mps2, model.R_m, continuous=model.sys)


def self_damped_discrete(tau_s: float, zeta: float, dt_s: float, smoothing_gain: float,
                         lat_rad: float = DEFAULT_LAT_RAD, alt_m: float = 0.0,
                         gains: dict | None = None) -> DampingModel:
    """P1 exactly as the platform code runs it: a sampled-data loop at the tick dt_s [s].

    Per tick k -> k+1: the plant (dV, Phi) is integrated exactly (ZOH) with the command u_k
    held over the tick; the measurement is the tick's mean apparent acceleration
    z = (dV_{k+1} - dV_k) / dt + a (a = true_accel); the smoothing filter at its steady gain
    K = ``smoothing_gain`` gives e_{k+1} = (1 - K) e_k + K z; the integral
    xi_{k+1} = xi_k + e_{k+1} dt; the command u_{k+1} = kp e_{k+1} + ki xi_{k+1}.  States
    (dV, Phi, e, xi); same inputs and outputs as :func:`self_damped`, ``sys.dt`` = dt_s.
    The continuous :func:`self_damped` with a lag ~ smoothing + one tick approximates it;
    this one is what the tests hold the code to.  ``gains`` (kp_rad_s_per_m, ki_rad_per_m)
    override the lag-free placement (see :func:`place_self_damped_discrete`).
    """
    import control
    import scipy.linalg

    _check_positive(tau_s=tau_s, zeta=zeta, dt_s=dt_s, smoothing_gain=smoothing_gain)
    g, R = earth_g_R(lat_rad, alt_m)
    omega_n = 1.0 / (zeta * tau_s)
    k = dict(gains) if gains is not None else self_damped_gains(omega_n, zeta, g, R)
    kp, ki = k["kp_rad_s_per_m"], k["ki_rad_per_m"]
    K, dt = smoothing_gain, dt_s
    # plant: x = (dV, Phi), inputs (B, w = drift + command)
    Ap = np.array([[0.0, -g], [1.0 / R, 0.0]])
    Bp = np.array([[1.0, 0.0], [0.0, 1.0]])
    M = scipy.linalg.expm(np.block([[Ap, Bp], [np.zeros((2, 4))]]) * dt)
    Ad, Bd = M[:2, :2], M[:2, 2:]
    # rows of the next plant state in terms of s = (dV, Phi, e, xi) and inputs
    # u = kp e + ki xi enters like w
    Xs = np.zeros((2, 4))
    Xs[:, :2] = Ad
    Xs[:, 2] = Bd[:, 1] * kp
    Xs[:, 3] = Bd[:, 1] * ki
    Xu = np.zeros((2, len(INPUTS)))
    Xu[:, 0] = Bd[:, 0]           # accel_bias
    Xu[:, 1] = Bd[:, 1]           # gyro_drift
    # e_{k+1} = (1-K) e + K ((dV_{k+1} - dV_k)/dt + a)
    Es = (K / dt) * (Xs[0] - np.array([1.0, 0.0, 0.0, 0.0]))
    Es[2] += 1.0 - K
    Eu = (K / dt) * Xu[0].copy()
    Eu[2] += K                    # true_accel
    A = np.vstack([Xs, Es, np.array([0.0, 0.0, 0.0, 1.0]) + dt * Es])
    B = np.vstack([Xu, Eu, dt * Eu])
    C = np.zeros((2, 4))
    C[0, 0] = C[1, 1] = 1.0
    sys = control.ss(A, B, C, np.zeros((2, len(INPUTS))), dt,
                     states=["dV_E", "Phi_N", "accel_smoothed", "int_accel"],
                     inputs=list(INPUTS), outputs=list(OUTPUTS), name="P1_self_damped_discrete")
    return DampingModel("P1_self_damped", sys, k,
                        {"tau_s": tau_s, "zeta": zeta, "omega_n_radps": omega_n, "dt_s": dt_s,
                         "smoothing_gain": K}, g, R)


def place_self_damped_discrete(tau_s: float, zeta: float, dt_s: float, smoothing_gain: float,
                               lat_rad: float = DEFAULT_LAT_RAD, alt_m: float = 0.0) -> dict:
    """PI gains that put the *sampled* P1 loop's dominant pair at the design point.

    The smoothing lag and the tick shift the pair of the lag-free placement
    (:func:`self_damped_gains`) by ~10 % in omega_n at tau = 60 s; this solves
    (kp, ki) so that :func:`self_damped_discrete`'s dominant pair has zeta and
    omega_n = 1/(zeta tau_s) exactly (Newton via least squares from the lag-free gains).
    """
    from scipy.optimize import least_squares

    g, R = earth_g_R(lat_rad, alt_m)
    wn = 1.0 / (zeta * tau_s)
    k0 = self_damped_gains(wn, zeta, g, R)
    x0 = np.array([k0["kp_rad_s_per_m"], k0["ki_rad_per_m"]])

    def res(x):
        m = self_damped_discrete(tau_s, zeta, dt_s, smoothing_gain, lat_rad, alt_m,
                                 gains={"kp_rad_s_per_m": x[0] * x0[0], "ki_rad_per_m": x[1] * x0[1]})
        z, w = m.damping()
        return [(z - zeta) / zeta, (w - wn) / wn]
    sol = least_squares(res, [1.0, 1.0], xtol=1e-12, ftol=1e-12)
    return {"kp_rad_s_per_m": float(sol.x[0] * x0[0]), "ki_rad_per_m": float(sol.x[1] * x0[1])}
