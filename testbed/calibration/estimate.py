"""Least-squares estimation of the eq. 7.1 coefficients from a simulated calibration run.

:func:`calibrate` builds a procedure's table truth (:mod:`testbed.calibration.table`), runs
the project's IMU model on it (:func:`testbed.sensors.imu.simulate_imu`, the grade, the
run ``seed`` and the part's ``unit_seed``) and estimates every coefficient of
:mod:`testbed.calibration.coefficients` with its standard deviation.

Observations.  Per sensor axis i (the six axes decouple: each axis's error depends only
on its own coefficients, and its noise is independent of the others'), the error rate
e_k = (measured - true increment)/dt of the samples of the used segments is reduced to
linear functionals w^T e: the mean of each 5 s bin of a static segment; the projections of
a constant-rate segment on 1, t, and the cosine and sine of the table angle and of twice
it.  The same functional of the per-sample regressors
(:func:`~testbed.calibration.coefficients.regressors`) is the design row, so each
observation is exactly linear in the coefficients; in a constant-rate segment every
regressor is a combination of those harmonics, so the projection keeps all they say.

Noise model (generalized least squares).  What calibration cannot remove is the noise of
the fit, with the covariance R of the observations:

* white noise (ARW / VRW), N^2/dt per sample, N **measured from the data**: the scatter of
  sample-to-sample differences of e within the static segments (the deterministic part
  cancels there), less the quantization's share, pooled over the triad's three axes;
* quantization with the remainder carried: an increment is off by r_k - r_{k-1} with r the
  carried remainder (uniform, lsb^2/12), so observations on touching supports correlate;
* the in-run bias (first-order Gauss-Markov, or random walk, plus rate random walk)
  from the grade's figures (a lab takes them from its Allan characterization: a 30 min
  calibration cannot measure a 100 s correlation time), exact for the sampled process.

The estimate is the GLS solution; its covariance (H^T R^-1 H)^-1, the normal-equation
covariance.  The turn-on (run-to-run) bias is the same in every observation: one run cannot
separate it from the repeatable bias, so a bias estimate carries it, and its sigma adds
the grade's run-to-run spread in quadrature.  The "true" value a coefficient is compared
with is the repeatable part (``bias_fixed``, ``error_matrix``, ``g_misalignment``); the
residual estimate - true is what the turn-on bias, the in-run drift and the noise leave.
The whitened residuals give chi^2 / dof per axis, the check of that noise model (about 1
within sqrt(2/dof) when it holds); sigma is not rescaled by it.

Observability, per coefficient, from the whitened design with its columns scaled to unit
norm: its singular values give the rank (a singular value below 1e-10 of the largest
is zero) and the null space.  A coefficient whose unit vector has a component in the
null space (above 1e-6) is **not separable** by the procedure: only combinations with
other coefficients are determined.  An estimable coefficient whose sigma from the data is
not below the grade's spread of it is **too weak**: compensating with it would, on
average, add error rather than remove it.  Both are reported unobservable (estimate None,
a reason).  They are dropped one at a time (:func:`_fit_axis`), and a dropped coefficient
stays in the model as a random effect with the grade's spread, so what it may do to the
data is in the sigmas of the rest: an estimate is what the data say about it, given that
the procedure cannot tell the dropped ones apart.  A coefficient the grade does not have
(spread 0) is held at 0.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_factor, solve_triangular

from testbed.calibration import coefficients as co
from testbed.calibration.table import (DEFAULT_ALT_M, DEFAULT_LAT_RAD, PROCEDURES, schedule,
                                       table_rate_radps, table_truth)
from testbed.earth import G0_MPS2
from testbed.errors import InputError
from testbed.io.schema import DTHETA_COLS, DV_COLS

STATIC_BIN_S = 5.0
RANK_RTOL = 1e-10
ESTIMABLE_TOL = 1e-6
#: Numerical floor of an observation's sigma, relative to the largest rate or specific force
#: of the record: float64 rounding of the increments and of the interval leaves ~1e-13 of the
#: signal; the floor keeps R positive definite (and sigma honest) for a noise-free run, far
#: below any real part's noise.
REL_FLOOR = 1e-11
DEFAULT_RATE_HZ = 100.0
_CAL_TAG = 0xCA1B


def calibration_run_seed(unit_seed: int) -> int:
    """The run seed of the calibration run of part ``unit_seed`` (turn-on bias, noise).

    Derived, never the unit seed itself: ``testbed run --seed N`` flies part N with run
    seed N, and a calibration drawn with the same run seed would share its turn-on bias
    and so "calibrate away" what no factory calibration can.
    """
    return int(np.random.SeedSequence([int(unit_seed), _CAL_TAG]).generate_state(1, np.uint32)[0])


@dataclass
class CoefficientResult:
    """One coefficient's outcome (SI, see :mod:`~testbed.calibration.coefficients`)."""
    name: str
    unit: str
    true: float                      # the repeatable value of this part
    estimate: float | None           # None: unobservable
    sigma: float | None              # 1-sigma of estimate - true
    observable: bool
    reason: str | None               # why not observable
    prior: float                     # the grade's spread of it
    sigma_data: float | None         # sigma from the data alone (without the turn-on spread);
                                     # for a too-weak coefficient, the sigma it was dropped with
    run_to_run: float | None = None  # this run's turn-on bias (bias coefficients)

    @property
    def residual(self) -> float | None:
        return None if self.estimate is None else self.estimate - self.true


@dataclass
class AxisFit:
    """The fit of one sensor axis (for the record and the chi^2 check)."""
    sensor: str
    axis: str
    observations: int
    rank: int
    columns: int
    condition: float                 # of the scaled whitened design, over its rank
    chi2: float
    dof: int
    white_noise: float               # measured N: rad/sqrt(s) or m/s/sqrt(s)

    @property
    def chi2_per_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else float("nan")

    def as_dict(self) -> dict:
        return {"observations": self.observations, "rank": self.rank, "columns": self.columns,
                "condition": _finite(self.condition), "chi2_per_dof": _finite(self.chi2_per_dof),
                "dof": self.dof, "white_noise": self.white_noise}


@dataclass
class CalibrationResult:
    procedure: str
    grade: str
    seed: int
    unit_seed: int
    rate_hz: float
    duration_s: float
    lat_rad: float
    alt_m: float
    gravity_mps2: float
    coefficients: list = field(default_factory=list)     # CoefficientResult, eq. 7.1 order
    fits: list = field(default_factory=list)              # AxisFit
    errors: dict = field(default_factory=dict)            # simulate_imu's record of the run

    def by_name(self) -> dict:
        return {c.name: c for c in self.coefficients}

    def __repr__(self) -> str:
        """One line (the dataclass's own repr prints every fit and the whole error record)."""
        est = sum(c.estimate is not None for c in self.coefficients)
        return (f"CalibrationResult(procedure={self.procedure!r}, grade={self.grade!r}, "
                f"seed={self.seed}, unit_seed={self.unit_seed}, {self.duration_s:.0f} s at "
                f"{self.rate_hz:g} Hz, {est} of {len(self.coefficients)} coefficients estimated)")

    def as_json(self) -> dict:
        """``testbed calibrate --json``: grade, procedure, coefficients (name, unit, true,
        estimate, sigma; plus residual, observable, reason and, for biases, this run's
        turn-on bias), and the run and fit figures (SI; None/null where not estimated)."""
        return {
            "grade": self.grade, "procedure": self.procedure, "seed": self.seed,
            "unit_seed": self.unit_seed, "duration_s": self.duration_s, "rate_hz": self.rate_hz,
            "lat_rad": self.lat_rad, "alt_m": self.alt_m,
            "coefficients": [{"name": c.name, "unit": c.unit, "true": c.true, "estimate": c.estimate,
                              "sigma": c.sigma, "residual": c.residual, "observable": c.observable,
                              "reason": c.reason, "turn_on": c.run_to_run} for c in self.coefficients],
            "fits": [{"sensor": f.sensor, "axis": f.axis, **f.as_dict()} for f in self.fits],
        }

    def calibration(self, date: str | None = None):
        """The calibration file's content (:class:`~testbed.calibration.calfile.Calibration`):
        estimates and sigmas only, no truth."""
        from testbed.calibration.calfile import Calibration, CoefficientEstimate, utc_now

        return Calibration(
            grade=self.grade, procedure=self.procedure, seed=self.seed, unit_seed=self.unit_seed,
            date=date or utc_now(), lat_rad=self.lat_rad, alt_m=self.alt_m, duration_s=self.duration_s,
            rate_hz=self.rate_hz,
            coefficients={c.name: CoefficientEstimate(c.name, c.unit, c.estimate, c.sigma, c.reason)
                          for c in self.coefficients},
            fits={f"{f.sensor}_{f.axis}": f.as_dict() for f in self.fits})


def _finite(x: float) -> float | None:
    """JSON has no NaN or infinity: None (a fit with no free coefficient has no condition)."""
    return x if math.isfinite(x) else None


# ---------------------------------------------------------------------------
# observations and their noise covariance
# ---------------------------------------------------------------------------

@dataclass
class _Group:
    """Observations on one support, rows s .. s+n-1: the orthonormal weight columns W (n, m),
    one observation each (the data functional w^T e, its design row w^T X)."""
    s: int
    W: np.ndarray

    @property
    def n(self) -> int:
        return self.W.shape[0]

    @property
    def e(self) -> int:
        return self.s + self.n - 1


def _groups(sched) -> list[_Group]:
    """The observations of the used segments, in time order.

    A static segment: the mean of each 5 s bin.  A constant-rate segment: its projections on
    1, t, cos, sin of the table angle and of twice it.  Within such a segment every
    regressor of eq. 7.1 is exactly a combination of 1, cos and sin of the angle (the
    products of two of them: of twice it), so nothing the coefficients do is lost; t takes
    up the in-run drift across the segment.
    """
    out = []
    for r0, r1, seg in sched.rows():
        if not seg.used:
            continue
        n = r1 - r0 + 1
        if seg.static:
            per = max(1, int(round(STATIC_BIN_S * sched.rate_hz)))
            for chunk in np.array_split(np.arange(n), max(1, int(round(n / per)))):
                out.append(_Group(r0 + int(chunk[0]), np.full((len(chunk), 1), 1.0 / math.sqrt(len(chunk)))))
        else:
            th = seg.rate_radps * sched.dt_s * (np.arange(n) + 0.5)
            u = (np.arange(n) - 0.5 * (n - 1)) / n
            B = np.column_stack([np.ones(n), u, np.cos(th), np.sin(th), np.cos(2 * th), np.sin(2 * th)])
            Q, Rq = np.linalg.qr(B)
            d = np.abs(np.diag(Rq))
            out.append(_Group(r0, Q[:, d > 1e-8 * d.max()]))
    return out


def _noise_cov(groups: list[_Group], spec, N: float, dt: float, floor: float = 0.0) -> np.ndarray:
    """Covariance of the observations' noise [rate units^2]: white, in-run, quantization.

    White: N^2/dt per sample, so N^2/dt I (orthonormal weights), plus ``floor``^2.  Gauss-Markov
    sigma^2 phi^|k-l| (as simulate_imu samples it): within a support w^T F w' with F w the
    two-sided exponential filter; between supports g before h the product of g's end moment,
    h's start moment and phi^gap.  Random walk (bias_model "random-walk", and the rate random
    walk): q^2 dt min(row_k, row_l).  Quantization: an increment is off by r_k - r_{k-1},
    r the carried remainder (independent, lsb^2/12; r_0 = 0), so w^T e is off by
    sum_j c_j r_j with c = -diff([0, w, 0])/dt; supports that touch share one r.
    """
    from scipy.signal import lfilter

    m = [g.W.shape[1] for g in groups]
    O = sum(m)
    gi = np.repeat(np.arange(len(groups)), m)           # group of each observation
    R = np.zeros((O, O))
    blocks = np.cumsum([0] + m)
    R[np.diag_indices(O)] += N ** 2 / dt + floor ** 2
    later = gi[:, None] < gi[None, :]
    s_obs = np.array([groups[g].s for g in gi])
    e_obs = np.array([groups[g].e for g in gi])
    if spec.bias_instability > 0 and spec.bias_model == "gauss-markov":
        tau, var = spec.bias_tau_s, spec.gm_sigma ** 2
        phi = math.exp(-dt / tau)
        mu_s, mu_e = np.empty(O), np.empty(O)
        for g, grp in enumerate(groups):
            t = np.arange(grp.n)
            sl = slice(blocks[g], blocks[g + 1])
            mu_s[sl] = grp.W.T @ np.exp(-t * dt / tau)
            mu_e[sl] = grp.W.T @ np.exp(-(grp.n - 1 - t) * dt / tau)
            fw = (lfilter([1.0], [1.0, -phi], grp.W, axis=0)
                  + lfilter([1.0], [1.0, -phi], grp.W[::-1], axis=0)[::-1] - grp.W)
            R[sl, sl] += var * (grp.W.T @ fw)
        gap = np.where(later, s_obs[None, :] - e_obs[:, None], 0)
        C = np.where(later, var * np.outer(mu_e, mu_s) * np.exp(-gap * dt / tau), 0.0)
        R += C + C.T
    q2 = spec.rate_random_walk ** 2
    if spec.bias_instability > 0 and spec.bias_model == "random-walk":
        q2 += spec.bias_instability ** 2 / spec.bias_tau_s
    if q2 > 0:
        mom, tot = np.empty(O), np.empty(O)
        for g, grp in enumerate(groups):
            sl = slice(blocks[g], blocks[g + 1])
            rows = grp.s + np.arange(grp.n)
            mom[sl] = grp.W.T @ rows
            tot[sl] = grp.W.sum(axis=0)
            tail = np.cumsum(grp.W[::-1], axis=0)[::-1][1:]          # sum over rows >= j, j = s+1 .. e
            R[sl, sl] += q2 * dt * (grp.s * np.outer(tot[sl], tot[sl]) + tail.T @ tail)
        C = np.where(later, q2 * dt * np.outer(mom, tot), 0.0)
        R += C + C.T
    if spec.lsb > 0:
        vr = spec.lsb ** 2 / 12.0
        first, last = np.empty(O), np.empty(O)
        for g, grp in enumerate(groups):
            sl = slice(blocks[g], blocks[g + 1])
            c = -np.diff(np.vstack([np.zeros((1, m[g])), grp.W, np.zeros((1, m[g]))]), axis=0) / dt
            v = np.full(grp.n + 1, vr)
            if grp.s == 1:
                v[0] = 0.0                                # r_0 = 0: the record starts exact
            R[sl, sl] += (c * v[:, None]).T @ c
            first[sl], last[sl] = c[0], c[-1]
        touch = later & (s_obs[None, :] - 1 == e_obs[:, None])
        C = np.where(touch, vr * np.outer(last, first), 0.0)
        R += C + C.T
    return R


def _white_noise(err_inc: np.ndarray, sched, lsb: float) -> float:
    """N from the sample-to-sample differences of the error increments (n, 3) in the static
    segments, pooled over the three axes (one figure per triad, as a grade gives it).

    Var(diff) = 2 N^2 dt + lsb^2/2 (second difference of the carried remainder) + the tiny
    in-run increments; the deterministic error is constant there and cancels.
    """
    sq, cnt = 0.0, 0
    for r0, r1, s in sched.rows():
        if s.used and s.static and r1 > r0:
            d = np.diff(err_inc[r0:r1 + 1], axis=0)
            sq += float(np.sum(d * d))
            cnt += d.size
    if cnt == 0:
        return 0.0
    return math.sqrt(max(0.0, (sq / cnt - lsb ** 2 / 2.0) / (2.0 * sched.dt_s)))


# ---------------------------------------------------------------------------
# the fit of one sensor axis
# ---------------------------------------------------------------------------

def _solve(A: np.ndarray, b: np.ndarray, free: list, damped: list, prior: np.ndarray):
    """LS of the whitened system with the ``free`` columns unconstrained and the ``damped``
    ones as random effects (zero mean, sigma ``prior``), appended as prior rows: the GLS of the
    free coefficients with the damped ones marginalized into the noise.

    The damped ones are eliminated first (QR with their columns leading: their prior rows keep
    them independent, whatever the data's scale), so the rank and null space are those of what
    is left for the free ones alone.  Returns (x, cov, null, rank, condition, J) of the free
    coefficients (null: rows = free coefficients) and J the minimized objective (the marginal
    chi^2).
    """
    nf, nd = len(free), len(damped)
    M = np.vstack([A[:, damped + free],
                   np.hstack([np.diag(1.0 / prior[damped]), np.zeros((nd, nf))])])
    rhs = np.concatenate([b, np.zeros(nd)])
    if nf + nd == 0:
        return np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0)), 0, float("nan"), float(b @ b)
    c = np.linalg.norm(M, axis=0)
    c[c == 0] = 1.0
    Q, Rm = np.linalg.qr(M / c)
    qb = Q.T @ rhs
    xs = np.zeros(nd + nf)
    cov_f, null, r, cond = np.zeros((nf, nf)), np.zeros((nf, 0)), 0, float("nan")
    if nf:
        Rff = Rm[nd:, nd:]
        cf = np.linalg.norm(Rff, axis=0)
        cf[cf == 0] = 1.0
        U, S, Vt = np.linalg.svd(Rff / cf)
        r = int(np.sum(S > S[0] * RANK_RTOL)) if S[0] > 0 else 0
        V = Vt.T
        Vr = V[:, :r]
        xs[nd:] = Vr @ ((U[:, :r].T @ qb[nd:]) / S[:r]) / cf
        cov_f = (Vr / S[:r] ** 2) @ Vr.T / np.outer(cf, cf)
        null = V[:, r:]
        cond = float(S[0] / S[r - 1]) if r else float("inf")
    if nd:
        xs[:nd] = solve_triangular(Rm[:nd, :nd], qb[:nd] - Rm[:nd, nd:] @ xs[nd:], check_finite=False)
    res = rhs - (M / c) @ xs
    cf_c = c[nd:]
    return xs[nd:] / cf_c, cov_f / np.outer(cf_c, cf_c), null, r, cond, float(res @ res)


def _fit_sensor(sensor: str, truth_inc: dict, meas_inc: dict, flags: np.ndarray, sched, groups,
                spec, grade, procedure: str):
    """Fit the three axes of one sensor: the noise covariance of the observations (shared by
    the axes: one triad's figures, the white noise pooled), then :func:`_fit_axis` each."""
    dt = truth_inc["dt_s"]
    err_inc = meas_inc[sensor] - truth_inc[sensor]
    N = _white_noise(err_inc, sched, spec.lsb)
    bit0 = 3 if sensor == "accel" else 0
    sat = (flags >> bit0) & 7 != 0                 # supports with a clipped sample are left out
    csat = np.concatenate([[0], np.cumsum(sat)])
    groups = [g for g in groups if csat[g.e + 1] == csat[g.s]]
    where = f"{grade.path or grade.name}: {sensor}"
    if not groups:          # a range below the table's rates and 1 g, or noise beyond the range
        key, shown = (("range_dps", math.degrees(spec.range)) if sensor == "gyro"
                      else ("range_g", spec.range / G0_MPS2))
        raise InputError(f"{where}.{key}: every {procedure} observation saturates ({key} {shown:g}) "
                         f"(allowed: a range above the procedure's rates and gravity, the noise "
                         f"well inside it)")
    floor = REL_FLOOR * np.abs(truth_inc[sensor]).max() / dt
    try:
        L, _ = cho_factor(_noise_cov(groups, spec, N, dt, floor), lower=True, check_finite=False)
    except np.linalg.LinAlgError as e:
        raise InputError(f"{where}: the grade's noise figures give a singular noise covariance for "
                         f"{procedure} ({e}) (allowed: finite, positive noise figures)") from None
    cols = [co.axis_coefficients(sensor, i) for i in range(3)]
    union = list(dict.fromkeys((c.kind, c.j, c.k) for cs in cols for c in cs))
    X = np.column_stack([co.regressors(co.Coefficient("", sensor, kind, 0, j, k), truth_inc["gyro"],
                                       truth_inc["accel"], dt) for kind, j, k in union]
                        + [err_inc / dt])
    P = np.vstack([g.W.T @ X[g.s:g.e + 1] for g in groups])     # every observation of every column
    P = solve_triangular(L, P, lower=True, check_finite=False)
    fits, out = [], []
    for i in range(3):
        A = P[:, [union.index((c.kind, c.j, c.k)) for c in cols[i]]]
        fit, res = _fit_axis(sensor, i, cols[i], A, P[:, len(union) + i], spec, grade, procedure)
        fit.white_noise = N
        fits.append(fit)
        out.extend(res)
    return fits, out


def _fit_axis(sensor: str, i: int, cols: list, A: np.ndarray, b: np.ndarray, spec, grade,
              procedure: str):
    """Fit one sensor axis from its whitened design ``A`` and data ``b``: which coefficients
    the procedure determines, their estimates and sigmas.

    Coefficients are dropped one at a time until the rest are all estimable and informative:
    first, while the design is rank-deficient, the confounded coefficient whose plausible
    effect on the data (whitened column norm x the grade's spread) is least; then the one
    whose sigma most exceeds its spread.  A dropped coefficient stays in the model as a random
    effect of that spread, so what it may do to the data is in the sigmas of the others
    (honest).  One with no spread (the grade has no such term) is held at 0 from the start:
    any estimate would be worse than knowing it is 0.
    """
    prior = np.array([co.prior_sigma(c, grade) for c in cols])
    effect = np.linalg.norm(A, axis=0) * prior
    reasons = {k: "held at 0: the grade has no such term (its spread is 0), so no estimate can improve on it"
               for k in range(len(cols)) if prior[k] == 0}
    free, dropped = [k for k in range(len(cols)) if k not in reasons], list(reasons)
    weak_sd = {}
    while free:
        damped = [k for k in dropped if prior[k] > 0]
        x, cov, null, r, cond, J = _solve(A, b, free, damped, prior)
        nf = len(free)
        proj = np.linalg.norm(null, axis=1) if null.shape[1] else np.zeros(nf)
        bad = [m for m in range(nf) if proj[m] > ESTIMABLE_TOL]
        if bad:
            m = min(bad, key=lambda m: (effect[free[m]], -free[m]))
            tied = [cols[free[l]].name for l in bad if l != m and abs(float(null[l] @ null[m])) > ESTIMABLE_TOL]
            reasons[free[m]] = (f"not separable by {procedure} from {', '.join(tied) or 'the others'} "
                                f"(the data fix only combinations of them)")
        else:
            sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
            ratio = [(sd[m] / prior[free[m]], m) for m in range(nf) if prior[free[m]] > 0 and sd[m] >= prior[free[m]]]
            if not ratio:
                break
            _, m = max(ratio)
            weak_sd[free[m]] = float(sd[m])
            u = "" if cols[free[m]].unit == "-" else f" {cols[free[m]].unit}"
            reasons[free[m]] = (f"too weak in {procedure}: sigma {sd[m]:.3g}{u} from the data is not "
                                f"below the grade's spread {prior[free[m]]:.3g}{u} (compensating with it "
                                f"would add error)")
        dropped.append(free.pop(m))
    x, cov, _, _, cond, J = _solve(A, b, free, [k for k in dropped if prior[k] > 0], prior)
    fit = AxisFit(sensor, co.AXES[i], len(b), len(free), len(cols), cond, J, len(b) - len(free), 0.0)
    out = []
    for m, cf in enumerate(cols):
        if m in reasons:
            out.append((cf, None, None, False, reasons[m], prior[m], weak_sd.get(m)))
            continue
        f = free.index(m)
        sd = math.sqrt(max(cov[f, f], 0.0))
        sigma = math.hypot(sd, spec.bias_rtr) if cf.kind == "bias" else sd
        out.append((cf, float(x[f]), sigma, True, None, prior[m], sd))
    return fit, out


def _modelled(spec, sensor: str, disabled: set):
    """The figures the noise model uses: the grade's, less the terms switched off in the run
    (the white noise is measured, so it follows by itself)."""
    import dataclasses

    def off(term):
        return term in disabled or f"{sensor}.{term}" in disabled
    kw = {}
    if off("bias_instability"):
        kw["bias_instability"] = 0.0
    if off("rate_random_walk"):
        kw["rate_random_walk"] = 0.0
    if off("bias_rtr"):
        kw["bias_rtr"] = 0.0
    if off("quantization"):
        kw["lsb"] = 0.0
    return dataclasses.replace(spec, **kw) if kw else spec


@functools.lru_cache(maxsize=4)
def _table(procedure: str, rate_hz: float, table_rate: float, lat_rad: float, alt_m: float):
    """Schedule and truth of a procedure, kept: a study calibrates many parts on the same table
    (simulate_imu only reads the truth)."""
    sched = schedule(procedure, rate_hz, table_rate, lat_rad, alt_m)
    return sched, table_truth(sched)


def calibrate(grade, procedure: str = "full", unit_seed: int = 1, seed: int | None = None,
              lat_rad: float = DEFAULT_LAT_RAD, alt_m: float = DEFAULT_ALT_M,
              rate_hz: float | None = None, disabled=()) -> CalibrationResult:
    """Simulate ``procedure`` on part ``unit_seed`` of ``grade`` and estimate eq. 7.1.

    grade : :class:`~testbed.sensors.grades.Grade` or a grade name/path
    unit_seed : the part (its eq. 7.1 coefficients); seed : the calibration run (turn-on
    bias, in-run drift, noise; default :func:`calibration_run_seed`); lat_rad, alt_m : the
    table's place; rate_hz : IMU output rate (default: the grade's, else 100 Hz);
    disabled : IMU error terms to switch off (``simulate_imu``'s ``disabled``).
    """
    from testbed.earth import gravity_j2_n
    from testbed.sensors.grades import load_grade
    from testbed.sensors.imu import simulate_imu

    if procedure not in PROCEDURES:
        raise InputError(f"procedure: unknown {procedure!r} (allowed: {', '.join(PROCEDURES)})")
    if not isinstance(unit_seed, (int, np.integer)) or unit_seed < 0:
        raise InputError(f"unit_seed: {unit_seed!r} is not allowed (allowed: an integer >= 0)")
    if isinstance(grade, str):
        grade = load_grade(grade)
    seed = calibration_run_seed(unit_seed) if seed is None else int(seed)
    rate = float(rate_hz or grade.output_rate_hz or DEFAULT_RATE_HZ)
    sched, truth = _table(procedure, rate, table_rate_radps(grade), float(lat_rad), float(alt_m))
    run = simulate_imu(truth, grade, seed=seed, unit_seed=int(unit_seed), disabled=disabled)
    # the interval as simulate_imu takes it (the median step of the float times: 0.01 to ~1e-12)
    truth_inc = {"gyro": truth[DTHETA_COLS].to_numpy(), "accel": truth[DV_COLS].to_numpy(),
                 "dt_s": float(np.median(np.diff(truth["t_s"].to_numpy())))}
    meas_inc = {"gyro": run.imu[DTHETA_COLS].to_numpy(), "accel": run.imu[DV_COLS].to_numpy()}
    flags = run.imu["sat_flags"].to_numpy()
    groups = _groups(sched)
    res = CalibrationResult(procedure, grade.name, seed, int(unit_seed), rate, sched.duration_s,
                            float(lat_rad), float(alt_m),
                            float(np.linalg.norm(gravity_j2_n(lat_rad, alt_m))), errors=run.errors)
    results = {}
    for sensor in co.SENSORS:
        spec = _modelled(grade.accel if sensor == "accel" else grade.gyro, sensor, set(disabled))
        fits, out = _fit_sensor(sensor, truth_inc, meas_inc, flags, sched, groups, spec, grade, procedure)
        res.fits.extend(fits)
        for cf, est, sig, ok, reason, prior, sd in out:
            results[cf.name] = CoefficientResult(
                cf.name, cf.unit, co.true_value(cf, run.errors), est, sig, ok, reason, prior, sd,
                co.run_to_run(cf, run.errors))
    res.coefficients = [results[n] for n in co.NAMES]
    return res
