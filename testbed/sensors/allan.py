"""Allan deviation of IMU increments, the noise-model curves, a noise-term fit and a plot.

Signals are RATE signals given as per-sample INCREMENTS (package convention): gyro
``dtheta`` [rad] or accelerometer ``dv`` [m/s] over each sample interval ``dt_s`` [s].
The Allan deviation (ADEV) is then in rate units (rad/s, m/s^2) and the noise
coefficients in the units below, with ``u`` = rad (gyro) or m/s (accel):

=====  ====================================  =============  ============================
term   Allan variance sigma^2(tau)            coefficient    unit (gyro / accel)
=====  ====================================  =============  ============================
N      N^2 / tau                              random walk    rad/sqrt(s) / m/s/sqrt(s)
GM     (s_b^2 T^2/tau^2)(2x-3+4e^-x-e^-2x),   sigma_b, T     rad/s, s / m/s^2, s
       x = tau/T
K      K^2 tau / 3                            rate r.w.      rad/s/sqrt(s) / m/s^2/sqrt(s)
Q      3 Q^2 / tau^2                          quantization   rad / m/s
=====  ====================================  =============  ============================

Constants (computed in this module's tests, see ``tests/test_allan.py``)
    * Gauss-Markov peak: max_tau ADEV_GM = :data:`GM_PEAK` sigma_b = 0.617364 sigma_b, at
      tau = :data:`GM_PEAK_TAU` T = 1.892618 T (from the closed form; simulation agrees).
      The sensor model's grades realize their in-run bias with these constants.
    * Bias instability B (datasheet, flicker convention) = ADEV floor / :data:`BI_FACTOR`
      (0.664).  A spec B is realized by a GM process with
      ``sigma_b = 0.664 B / GM_PEAK`` (:func:`gm_sigma_from_bias_instability`), so its
      ADEV peak equals 0.664 B.
    * Quantization of the increments to multiples of q with the remainder carried
      (equivalently: the cumulative sum is rounded to a multiple of q): the error of the
      integrated signal is e_k in [-q/2, q/2], uniform and white when the signal's random
      part moves by >= q per sample, so Q^2 = var(e) = q^2/12, ``Q = q / sqrt(12)`` =
      :data:`QUANT_FACTOR` q = 0.288675 q (:func:`quantization_coefficient`); measured
      Q/q = 0.2887 at 1..1000 samples.  Slower signals have correlated errors and a lower
      ADEV at short tau (Q^2 0.8 % low at m = 1 for a per-sample std of q/2, 80 % low for
      q/20); the curve reaches 3 Q^2/tau^2 once the signal has moved ~q/2 within tau.

The estimator is the overlapping Allan variance of the integrated signal
theta_k = sum_{j<=k} increment_j (theta_0 = 0, N increments -> N+1 values)::

    sigma^2(tau = m dt) = sum_{k=0}^{N-2m} (theta_{k+2m} - 2 theta_{k+m} + theta_k)^2
                          / (2 tau^2 (N - 2m + 1))

A note on the IMU stream convention: row 0 of an IMU stream holds zeros (no interval);
pass ``stream[1:]``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import numpy as np

from testbed.earth import G0_MPS2
from testbed.rotations import DEG

__all__ = [
    "GM_PEAK", "GM_PEAK_TAU", "BI_FACTOR", "QUANT_FACTOR",
    "overlapping_adev", "adev_rel_error", "default_cluster_sizes",
    "avar_white", "avar_gauss_markov", "avar_rate_random_walk", "avar_quantization",
    "avar_model", "adev_model",
    "gm_sigma_from_bias_instability", "bias_instability_from_gm_sigma", "quantization_coefficient",
    "fit_noise_terms", "arw_from_adev", "bias_instability_from_adev", "rrw_from_adev",
    "plot_allan",
]

#: max over tau of ADEV_GM(tau) / sigma_b (closed form, maximized numerically).
GM_PEAK = 0.6173642831444414
#: tau at that maximum, in units of the correlation time T.
GM_PEAK_TAU = 1.8926178302604637
#: Datasheet bias instability B = ADEV floor / BI_FACTOR (flicker-noise convention, sqrt(2 ln2 / pi) rounded).
BI_FACTOR = 0.664
#: Quantization coefficient per quantization step: Q = QUANT_FACTOR * q (remainder-carrying quantizer).
QUANT_FACTOR = 1.0 / math.sqrt(12.0)

_TERMS = ("N", "B", "K", "Q")


# --------------------------------------------------------------------------------------
# estimator
# --------------------------------------------------------------------------------------

def default_cluster_sizes(n: int, per_decade: int = 10, max_fraction: float = 0.1) -> np.ndarray:
    """Cluster sizes m (samples, unique ints): log-spaced, ~``per_decade`` per decade, 1 .. n*max_fraction."""
    m_max = max(1, int(n * max_fraction))
    if m_max == 1:
        return np.array([1], dtype=np.int64)
    k = int(math.ceil(per_decade * math.log10(m_max))) + 1
    return np.unique(np.round(np.logspace(0.0, math.log10(m_max), k)).astype(np.int64))


def overlapping_adev(increments, dt_s: float, taus_s=None):
    """Overlapping Allan deviation of a rate signal given as per-sample increments.

    Parameters
    ----------
    increments : array (N,) or (N, k)
        Increment over each sample interval (rad, m/s, ...); the rate is ``increments / dt_s``.
        Columns are independent signals (e.g. the three axes).
    dt_s : float
        Sample interval, s.
    taus_s : array, optional
        Averaging times, s; each is rounded to a whole number of samples m (1 <= m <= N/2),
        duplicates dropped.  Default: ~10 per decade, m from 1 to N/10
        (:func:`default_cluster_sizes`).

    Returns
    -------
    taus_s : (M,) float
        Averaging times actually used, m dt_s, s.
    adev : (M,) or (M, k) float
        Overlapping Allan deviation, rate units (increment unit per s: rad/s, m/s^2).
    n_clusters : (M,) int
        N // m, the number of non-overlapping clusters of length tau in the record.  The
        overlapping sum has N - 2m + 1 strongly correlated terms; its confidence is about that
        of n_clusters independent clusters: relative standard error of the ADEV
        ~ 1/sqrt(2 (n_clusters - 1)) (:func:`adev_rel_error`; for white rate noise the
        overlapping estimator does ~18 % better than that for m >= 3, 22 % worse at m = 1).

    Notes
    -----
    Works on the cumulative sum theta_k (theta_0 = 0) of the increments, after removing each
    column's mean increment (the second difference cancels a constant rate exactly; removing
    it keeps theta small and the differences accurate).  Per column and cluster size: two
    vectorized passes (window sums D = theta[m:] - theta[:-m], then D[m:] - D[:-m]) and a BLAS
    dot; 1.44 M x 3 samples, 50 taus: ~0.4 s.
    """
    x = np.asarray(increments, dtype=np.float64)
    one_d = x.ndim == 1
    if one_d:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"increments must be (N,) or (N, k), got shape {np.shape(increments)}")
    n = x.shape[0]
    if n < 2:
        raise ValueError("need at least 2 increments")
    dt_s = float(dt_s)
    if not dt_s > 0:
        raise ValueError("dt_s must be > 0")
    if taus_s is None:
        ms = default_cluster_sizes(n)
    else:
        ms = np.unique(np.round(np.atleast_1d(np.asarray(taus_s, float)) / dt_s).astype(np.int64))
        ms = ms[(ms >= 1) & (ms <= n // 2)]
        if ms.size == 0:
            raise ValueError(f"no tau in 1..{n // 2} samples of {dt_s} s")
    # theta: (k, N+1), one contiguous row per signal
    theta = np.zeros((x.shape[1], n + 1))
    np.cumsum((x - x.mean(axis=0)).T, axis=1, out=theta[:, 1:])
    ssq = np.empty((ms.size, x.shape[1]))
    win = np.empty(n)          # window sums theta[k+m] - theta[k]
    d2 = np.empty(n)           # second differences
    for c in range(theta.shape[0]):
        th = theta[c]
        for i, m in enumerate(ms):
            nw = n + 1 - m
            w = win[:nw]
            np.subtract(th[m:], th[:nw], out=w)
            nd = nw - m                     # = N - 2m + 1 terms
            d = d2[:nd]
            np.subtract(w[m:], w[:nd], out=d)
            ssq[i, c] = np.dot(d, d)
    taus = ms * dt_s
    nterms = (n + 1 - 2 * ms).astype(np.float64)
    # ssq in (increment unit)^2, tau^2 in s^2 -> adev in increment unit / s
    adev = np.sqrt(ssq / (2.0 * (taus ** 2)[:, None] * nterms[:, None]))
    adev = adev[:, 0] if one_d else adev
    return taus, adev, (n // ms).astype(np.int64)


def adev_rel_error(n_clusters) -> np.ndarray:
    """Approximate relative (1-sigma) standard error of an ADEV point: 1/sqrt(2 (n_clusters - 1)).

    ``n_clusters`` as returned by :func:`overlapping_adev` (N // m).  Exact for the
    non-overlapping estimator and white rate noise.  For the overlapping estimator and white
    rate noise the true error is 1/sqrt(2 edf), edf = 1.5 (N/m) 4m^2/(4m^2+5) (NIST SP 1065):
    ~18 % smaller than this for m >= 3, 22 % larger at m = 1 -- good enough for weights.
    """
    n = np.asarray(n_clusters, dtype=np.float64)
    return 1.0 / np.sqrt(2.0 * np.maximum(n - 1.0, 1.0))


# --------------------------------------------------------------------------------------
# model curves (Allan VARIANCE, rate units squared)
# --------------------------------------------------------------------------------------

def avar_white(taus_s, N: float) -> np.ndarray:
    """Allan variance of white rate noise (angle / velocity random walk) N [u/sqrt(s)]: N^2/tau."""
    t = np.asarray(taus_s, dtype=np.float64)
    return N ** 2 / t


def _gm_shape(x: np.ndarray) -> np.ndarray:
    """(2x - 3 + 4 e^-x - e^-2x) / x^2, accurate for small x (series below x = 0.1)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    small = x < 0.1
    xs = x[small]
    # 4 e^-x - e^-2x - 3 + 2x = sum_{n>=3} (-1)^n (4 - 2^n) x^n / n!
    acc = np.zeros_like(xs)
    for k in range(20, 2, -1):
        acc = acc * xs + (-1) ** k * (4.0 - 2.0 ** k) / math.factorial(k)
    out[small] = acc * xs            # x^3 series / x^2
    xl = x[~small]
    out[~small] = (2.0 * xl - 3.0 + 4.0 * np.exp(-xl) - np.exp(-2.0 * xl)) / xl ** 2
    return out


def avar_gauss_markov(taus_s, sigma_b: float, T_s: float) -> np.ndarray:
    """Allan variance of a first-order Gauss-Markov rate b (stationary std sigma_b [u/s], correlation time T_s [s]).

    b' = -b/T + sigma_b sqrt(2/T) w:
    sigma^2(tau) = (sigma_b^2 T^2/tau^2) (2 tau/T - 3 + 4 e^{-tau/T} - e^{-2 tau/T}).
    Limits: 2 sigma_b^2 tau / (3T) (a rate random walk with K^2 = 2 sigma_b^2/T) for tau << T,
    2 sigma_b^2 T / tau (white, N^2 = 2 sigma_b^2 T) for tau >> T; peak GM_PEAK sigma_b at
    GM_PEAK_TAU T.
    """
    t = np.asarray(taus_s, dtype=np.float64)
    if sigma_b == 0.0:
        return np.zeros_like(t)
    return sigma_b ** 2 * _gm_shape(t / T_s)


def avar_rate_random_walk(taus_s, K: float) -> np.ndarray:
    """Allan variance of a rate random walk K [u/s/sqrt(s)]: K^2 tau / 3."""
    t = np.asarray(taus_s, dtype=np.float64)
    return K ** 2 * t / 3.0


def avar_quantization(taus_s, Q: float) -> np.ndarray:
    """Allan variance of quantization noise Q [u] (of the integrated signal): 3 Q^2 / tau^2."""
    t = np.asarray(taus_s, dtype=np.float64)
    return 3.0 * Q ** 2 / t ** 2


def avar_model(taus_s, N: float = 0.0, sigma_b: float = 0.0, T: float = 1.0, K: float = 0.0,
               Q: float = 0.0) -> np.ndarray:
    """Sum of the four model Allan variances (independent terms add), rate units squared."""
    return (avar_white(taus_s, N) + avar_gauss_markov(taus_s, sigma_b, T)
            + avar_rate_random_walk(taus_s, K) + avar_quantization(taus_s, Q))


def adev_model(taus_s, **terms) -> np.ndarray:
    """sqrt(:func:`avar_model`), rate units."""
    return np.sqrt(avar_model(taus_s, **terms))


def gm_sigma_from_bias_instability(B: float) -> float:
    """GM stationary std [u/s] whose ADEV peak equals 0.664 B (B: datasheet bias instability, u/s)."""
    return BI_FACTOR * B / GM_PEAK


def bias_instability_from_gm_sigma(sigma_b: float) -> float:
    """Datasheet bias instability B [u/s] of a GM process: its ADEV peak / 0.664."""
    return GM_PEAK * sigma_b / BI_FACTOR


def quantization_coefficient(q: float) -> float:
    """Quantization coefficient Q [u] of a remainder-carrying quantizer with step q [u]: q / sqrt(12)."""
    return QUANT_FACTOR * q


# --------------------------------------------------------------------------------------
# fit
# --------------------------------------------------------------------------------------

def _design(taus: np.ndarray, T: float, terms: Sequence[str]) -> np.ndarray:
    cols = []
    for t in terms:
        if t == "N":
            cols.append(1.0 / taus)
        elif t == "B":
            cols.append(_gm_shape(taus / T))
        elif t == "K":
            cols.append(taus / 3.0)
        elif t == "Q":
            cols.append(3.0 / taus ** 2)
    return np.column_stack(cols)


def fit_noise_terms(taus, adev, n_clusters, model=("N", "B", "K", "Q"), T=None) -> dict:
    """Weighted least-squares fit of the four-term noise model to a measured ADEV curve.

    Model: sigma^2(tau) = N^2/tau + GM(sigma_b, T) + K^2 tau/3 + 3 Q^2/tau^2 (see the module
    table).  Residuals are in log Allan variance, each divided by its standard error
    2/sqrt(2 (n_clusters - 1)) (:func:`adev_rel_error`, doubled for the variance), with the
    first-order bias of the log of a chi-square variable (-2 s^2) corrected.  The model is
    linear in the squared coefficients, which are fitted non-negative: for a given T a
    non-negative linear LS gives the start, then ``scipy.optimize.least_squares`` (bounds
    >= 0, and on log T when T is fitted) polishes in log space.  With T fitted (``T=None``
    and "B" in model) T is searched over [tau_min, tau_max] of the curve (outside that range
    a GM is indistinguishable from white noise or a rate random walk).

    Parameters
    ----------
    taus, adev, n_clusters : as returned by :func:`overlapping_adev` (1-D: one axis)
        taus [s], adev [u/s], n_clusters (N // m).
    model : terms to fit, subset of ("N", "B", "K", "Q"); terms not listed are fixed to 0.
    T : GM correlation time [s] if known; None = fit it.

    Returns
    -------
    dict with N [u/sqrt(s)], B [u/s] (datasheet bias instability, 0.664 convention:
    GM_PEAK sigma_b / 0.664), sigma_b [u/s], T [s] (nan if "B" not fitted), K [u/s/sqrt(s)],
    Q [u].
    """
    from scipy.optimize import least_squares, minimize_scalar, nnls

    taus = np.asarray(taus, dtype=np.float64).ravel()
    adev = np.asarray(adev, dtype=np.float64).ravel()
    ncl = np.asarray(n_clusters, dtype=np.float64).ravel()
    if not (taus.shape == adev.shape == ncl.shape):
        raise ValueError("taus, adev and n_clusters must be 1-D arrays of one length (fit one axis at a time)")
    bad = set(model) - set(_TERMS)
    if bad:
        raise ValueError(f"unknown model terms {sorted(bad)} (allowed: {_TERMS})")
    terms = [t for t in _TERMS if t in model]
    if not terms:
        raise ValueError("model has no terms")
    ok = np.isfinite(adev) & (adev > 0) & (taus > 0) & (ncl >= 2)
    taus, adev, ncl = taus[ok], adev[ok], ncl[ok]
    if taus.size < len(terms) + (1 if ("B" in terms and T is None) else 0):
        raise ValueError("too few usable ADEV points for the model")

    s = adev_rel_error(ncl)                      # rel. std of ADEV
    s_av = 2.0 * s                               # rel. std of AVAR (= std of its log)
    # AVAR estimate ~ sigma^2 chi2_nu / nu with nu = 2 / s_av^2: E[ln] ~ ln sigma^2 - 1/nu
    y = np.log(adev ** 2) + 0.5 * s_av ** 2
    meas = np.exp(y)

    fit_T = "B" in terms and T is None
    tmin, tmax = float(taus.min()), float(taus.max())

    # column scales: each term's largest amplitude that stays under the measured curve
    def scales(Tv):
        A = _design(taus, Tv, terms)
        return A, np.min(meas[:, None] / A, axis=0)

    def linear_start(Tv):
        A, c = scales(Tv)
        W = (A * c) / (meas * s_av)[:, None]      # relative residual, weighted
        z, _ = nnls(W, 1.0 / s_av)
        return z, c

    def log_resid(z, c, Tv):
        A = _design(taus, Tv, terms)
        mod = A @ (z * c)
        return (np.log(np.maximum(mod, 1e-300)) - y) / s_av

    def polish(z0, c, Tv):
        """least_squares in log space on (z[, ln T]), bounds z >= 0, ln T in [ln tau_min, ln tau_max].

        The column scales c stay those of the start (they only condition the problem).
        Returns (z, T, cost).
        """
        nz = len(terms)
        z0 = np.maximum(z0, 1e-6)                 # strictly positive start
        if fit_T:
            lt_lo, lt_hi = math.log(tmin), math.log(tmax)
            x0 = np.concatenate([z0, [min(max(math.log(Tv), lt_lo), lt_hi)]])
            lb = np.concatenate([np.zeros(nz), [lt_lo]])
            ub = np.concatenate([np.full(nz, np.inf), [lt_hi]])

            def fun(p):
                return log_resid(p[:nz], c, math.exp(p[nz]))
        else:
            x0, lb, ub = z0, np.zeros(nz), np.full(nz, np.inf)

            def fun(p):
                return log_resid(p, c, Tv)
        xs = np.maximum(np.abs(x0), 1e-3)
        if fit_T:
            xs[-1] = 1.0
        r = least_squares(fun, x0, bounds=(lb, ub), x_scale=xs, method="trf",
                          xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
        T_out = math.exp(r.x[nz]) if fit_T else Tv
        return r.x[:nz], T_out, 2.0 * r.cost

    if fit_T:
        grid = np.exp(np.linspace(math.log(tmin), math.log(tmax), 41))
        costs = []
        for Tv in grid:
            z, c = linear_start(Tv)
            z = np.maximum(z, 1e-6)                # log residual needs a positive model
            costs.append(float(np.sum(log_resid(z, c, Tv) ** 2)))
        best = None
        for j in np.argsort(costs)[:3]:
            # profile refinement of T with the linear solve, then the joint polish
            lo = grid[max(j - 1, 0)]
            hi = grid[min(j + 1, grid.size - 1)]

            def prof(lt):
                z, c = linear_start(math.exp(lt))
                return float(np.sum(log_resid(np.maximum(z, 1e-6), c, math.exp(lt)) ** 2))
            if hi > lo:
                rr = minimize_scalar(prof, bounds=(math.log(lo), math.log(hi)), method="bounded",
                                     options={"xatol": 1e-4})
                T0 = math.exp(rr.x)
            else:
                T0 = float(grid[j])
            z0, c0 = linear_start(T0)
            z1, T1, cost = polish(z0, c0, T0)
            if best is None or cost < best[3]:
                best = (z1, c0, T1, cost)
        z, c, Tfit, _ = best
    else:
        Tfit = float(T) if T is not None else 1.0
        if "B" in terms and not Tfit > 0:
            raise ValueError("T must be > 0")
        z0, c = linear_start(Tfit)
        z, Tfit, _ = polish(z0, c, Tfit)

    a = dict(zip(terms, z * c))                   # squared coefficients
    sig_b = math.sqrt(a.get("B", 0.0))
    return {
        "N": math.sqrt(a.get("N", 0.0)),
        "B": bias_instability_from_gm_sigma(sig_b),
        "sigma_b": sig_b,
        "T": float(Tfit) if "B" in terms else math.nan,
        "K": math.sqrt(a.get("K", 0.0)),
        "Q": math.sqrt(a.get("Q", 0.0)),
    }


# --------------------------------------------------------------------------------------
# classic read-offs
# --------------------------------------------------------------------------------------

def _local_slopes(taus: np.ndarray, adev: np.ndarray) -> np.ndarray:
    return np.gradient(np.log(adev), np.log(taus))


def _line_value(taus, adev, slope: float, tau_eval: float, region: str, tol: float) -> float:
    taus = np.asarray(taus, dtype=np.float64).ravel()
    adev = np.asarray(adev, dtype=np.float64).ravel()
    ok = np.isfinite(adev) & (adev > 0)
    taus, adev = taus[ok], adev[ok]
    if taus.size < 2:
        return math.nan
    sl = _local_slopes(taus, adev)
    i_min = int(np.argmin(adev))
    idx = np.arange(taus.size)
    side = idx <= i_min if region == "short" else idx >= i_min
    mask = side & (np.abs(sl - slope) <= tol)
    if mask.any():
        # the first contiguous run of such points seen from the short (long) end: scattered
        # points nearer the minimum, where other terms lift the curve, are not used
        hits = np.flatnonzero(mask) if region == "short" else np.flatnonzero(mask)[::-1]
        step = 1 if region == "short" else -1
        run = [hits[0]]
        for h in hits[1:]:
            if h != run[-1] + step:
                break
            run.append(h)
        mask = np.zeros_like(mask)
        mask[run] = True
    else:
        if region == "long":
            return math.nan
        cand = np.flatnonzero(side)
        mask = np.zeros_like(side)
        mask[cand[np.argmin(np.abs(sl[cand] - slope))]] = True
    # fixed-slope LS line through the selected points: log adev = c + slope log tau
    c = np.mean(np.log(adev[mask]) - slope * np.log(taus[mask]))
    return float(math.exp(c + slope * math.log(tau_eval)))


def arw_from_adev(taus, adev, tol: float = 0.1) -> float:
    """Angle/velocity random walk N [u/sqrt(s)]: the -1/2 line fitted to the curve, read at tau = 1 s.

    Fitted (fixed slope, LS in log) over the first contiguous run, from the short-tau end, of
    points left of the ADEV minimum whose local log-log slope is within ``tol`` of -1/2 (if
    none, the point with the slope nearest -1/2).  Quantization (short tau) and the bias
    terms (long tau) lift the curve near the ends of that run: the read-off is biased high by
    a few percent when they are strong.
    """
    return _line_value(taus, adev, -0.5, 1.0, "short", tol)


def bias_instability_from_adev(taus, adev) -> float:
    """Datasheet bias instability B [u/s]: the ADEV minimum / 0.664.

    The flicker-floor convention.  For a Gauss-Markov bias the curve has a peak, not a floor,
    and falls again beyond it: with a record extending well past ~2T the minimum lies at the
    longest taus and this read-off underestimates the spec B (white noise near the peak lifts
    it).  Use :func:`fit_noise_terms` for the model's B.
    """
    a = np.asarray(adev, dtype=np.float64)
    return float(np.nanmin(a) / BI_FACTOR)


def rrw_from_adev(taus, adev, tol: float = 0.1) -> float:
    """Rate random walk K [u/s/sqrt(s)]: the +1/2 line fitted to the curve, read at tau = 3 s.

    Fitted over the first contiguous run, from the long-tau end, of points right of the ADEV
    minimum whose local slope is within ``tol`` of +1/2; nan if there are none (no
    rate-random-walk region in the curve).  Long-tau slopes are noisy: a crude figure.
    """
    return _line_value(taus, adev, 0.5, 3.0, "long", tol)


# --------------------------------------------------------------------------------------
# plot
# --------------------------------------------------------------------------------------

#: display units: (ADEV scale from SI, ADEV label, N scale/label, B scale/label, K scale/label)
_UNITS = {
    "gyro": dict(adev=(3600.0 / DEG, "deg/h"), N=(60.0 / DEG, "deg/√h"), N_name="ARW",
                 B=(3600.0 / DEG, "deg/h"), K=(3600.0 * 60.0 / DEG, "deg/h/√h"),
                 title="gyro"),
    "accel": dict(adev=(1e6 / G0_MPS2, "µg"), N=(60.0, "m/s/√h"), N_name="VRW", B=(1e6 / G0_MPS2, "µg"),
                  K=(3600.0 * 60.0, "m/s/h/√h"), title="accelerometer"),
}
_AXIS_COLORS = {"x": "tab:blue", "y": "tab:orange", "z": "tab:green"}
_GUIDE_COLORS = {"N": "#6a3d9a", "B": "#b15928", "K": "#e31a1c"}


def _sensor_of(key: str) -> str | None:
    k = key.lower()
    if k.startswith("gyro") or k.startswith("g_") or k.startswith("dtheta"):
        return "gyro"
    if k.startswith("acc") or k.startswith("a_") or k.startswith("dv"):
        return "accel"
    return None


def plot_allan(curves: Mapping[str, tuple], specs: Mapping[str, Mapping[str, float]] | None,
               path, title: str = "Allan deviation") -> str:
    """Log-log ADEV plot, gyro (deg/h) and accelerometer (µg) panels, with spec slope guides.

    Parameters
    ----------
    curves : {name: (taus_s, adev[, n_clusters])}, SI (adev in rad/s or m/s^2).  Names
        starting with "gyro" go to the left panel, "acc" to the right; a name ending in
        x/y/z gets that axis' colour.  With n_clusters given, a ±1 standard-error band
        (:func:`adev_rel_error`) is shaded.
    specs : {"gyro": {"N":..., "B":..., "K":...}, "accel": {...}}, SI (N [u/sqrt(s)],
        B [u/s] datasheet bias instability, K [u/s/sqrt(s)]); missing or zero terms are not
        drawn.  Guides (dashed): -1/2 line through N at tau = 1 s, flat line at 0.664 B,
        +1/2 line through K at tau = 3 s; the anchor points are marked.
    path : PNG path (parent created).  title : figure title.

    Returns the path written (str).  1400 x 700 px; matplotlib Agg canvas, no pyplot.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import LogLocator, NullFormatter

    specs = specs or {}
    fig = Figure(figsize=(14, 7), dpi=100)
    FigureCanvasAgg(fig)
    axs = fig.subplots(1, 2)
    fig.subplots_adjust(left=0.06, right=0.985, top=0.90, bottom=0.10, wspace=0.16)
    fig.suptitle(title, fontsize=14)

    for ax, sensor in zip(axs, ("gyro", "accel")):
        u = _UNITS[sensor]
        sa, ua = u["adev"]
        mine = [(k, v) for k, v in curves.items() if _sensor_of(k) == sensor]
        ymin, ymax, tmin, tmax = math.inf, 0.0, math.inf, 0.0
        for name, cur in mine:
            taus = np.asarray(cur[0], float)
            adev = np.asarray(cur[1], float) * sa
            col = _AXIS_COLORS.get(name.strip()[-1:].lower())
            (line,) = ax.loglog(taus, adev, "-", color=col, lw=1.8, label=name)
            if len(cur) > 2 and cur[2] is not None:
                se = adev_rel_error(cur[2])
                ax.fill_between(taus, adev * (1 - se), adev * (1 + se), color=line.get_color(),
                                alpha=0.15, lw=0)
            good = np.isfinite(adev) & (adev > 0)
            if good.any():
                ymin, ymax = min(ymin, adev[good].min()), max(ymax, adev[good].max())
                tmin, tmax = min(tmin, taus[good].min()), max(tmax, taus[good].max())
        sp = specs.get(sensor, {}) or {}
        seen = tmax > 0                  # a curve with a positive ADEV (not an error-free sensor)
        if not seen:
            ax.text(0.5, 0.5, "no data" if not mine else "no noise", transform=ax.transAxes,
                    ha="center", va="center", fontsize=14, color="0.5")
            tmin, tmax = 1e-2, 1e4
        t_line = np.logspace(math.log10(tmin) - 0.3, math.log10(tmax) + 0.3, 50)
        guides = []
        N, B, K = (float(sp.get(k) or 0.0) for k in ("N", "B", "K"))
        if N > 0:
            v = N * u["N"][0]
            guides.append(("N", t_line, N * sa / np.sqrt(t_line), (1.0, N * sa),
                           f"{u['N_name']} {v:.3g} {u['N'][1]}  (slope −½, through N at τ = 1 s)"))
        if B > 0:
            v = B * u["B"][0]
            guides.append(("B", t_line, np.full_like(t_line, BI_FACTOR * B * sa), None,
                           f"0.664·B, B = {v:.3g} {u['B'][1]}  (bias instability, slope 0)"))
        if K > 0:
            v = K * u["K"][0]
            guides.append(("K", t_line, K * sa * np.sqrt(t_line / 3.0), (3.0, K * sa),
                           f"RRW {v:.3g} {u['K'][1]}  (slope +½, through K at τ = 3 s)"))
        for key, tl, yl, anchor, label in guides:
            ax.loglog(tl, yl, "--", color=_GUIDE_COLORS[key], lw=1.4, label=label)
            if anchor is not None:
                ax.plot(*anchor, "o", color=_GUIDE_COLORS[key], ms=6, mfc="white", mew=1.6)
        if seen:
            lo, hi = ymin, ymax
            for key, tl, yl, anchor, label in guides:   # keep flat guide and anchors visible
                if key == "B":
                    lo, hi = min(lo, yl[0]), max(hi, yl[0])
                elif tmin <= anchor[0] <= tmax:
                    lo, hi = min(lo, anchor[1]), max(hi, anchor[1])
            ax.set_xlim(tmin / 1.5, tmax * 1.5)
            ax.set_ylim(lo / 2.0, hi * 2.0)
        ax.set_xlabel("averaging time τ [s]", fontsize=11)
        ax.set_ylabel(f"Allan deviation [{ua}]", fontsize=11)
        ax.set_title(u["title"], fontsize=12)
        ax.grid(True, which="major", color="0.75", lw=0.8)
        ax.grid(True, which="minor", color="0.9", lw=0.5)
        ax.yaxis.set_minor_locator(LogLocator(base=10, subs=np.arange(2, 10)))
        ax.yaxis.set_minor_formatter(NullFormatter())
        if mine or guides:
            ax.legend(loc="upper right", fontsize=9, framealpha=0.92)

    from testbed.plots import save_figure
    return os.fspath(save_figure(fig, path))
