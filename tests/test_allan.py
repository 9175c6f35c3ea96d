"""Tests for testbed.sensors.allan: estimator, noise-model curves, constants, fit, plot.

Every tolerance comes from the statistics of the estimate it checks:

* single records of white rate noise: the overlapping-ADEV standard error from its
  equivalent degrees of freedom (NIST SP 1065, white FM:
  edf = [3(Np-1)/(2m) - 2(Np-2)/Np] 4m^2/(4m^2+5), Np = N+1 phase points), relative
  standard error of the ADEV 1/sqrt(2 edf);
* coloured processes (Gauss-Markov, random walk, quantization error): R independent
  realizations as columns, the mean Allan VARIANCE (the overlapping estimator is unbiased
  for it) and its standard error std/sqrt(R) from their spread;
* the noise-term fit: the spread of the fitted terms over a Monte Carlo of 20 seeds x 3
  axes of the same synthetic signal (numbers quoted at each test).

All comparisons are at 3 standard errors unless stated.  The synthetic signals follow
testbed.sensors.imu's model: exact first-order Gauss-Markov discretization started in the
stationary distribution, rate held over each sample (increment = rate dt), random walks as
cumulative sums, quantization with the remainder carried (cumulative sum rounded).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, optimize

from testbed.sensors import allan as A

DEG = math.pi / 180.0
G0 = 9.80665

# MEMS gyro of the brief (SI): N = 0.3 deg/sqrt(h), B = 5 deg/h with T = 100 s, K = 0 or 2 deg/h/sqrt(h)
ARW = 0.3 * DEG / 60.0              # rad/sqrt(s)
BI = 5.0 * DEG / 3600.0             # rad/s
RRW = 2.0 * DEG / 3600.0 / 60.0     # rad/s/sqrt(s)
T_GM = 100.0                        # s
LSB = 1.0e-5                        # rad; chosen so quantization is visible at the shortest taus
DT = 0.005                          # 200 Hz
N_2H = 1_440_000                    # 2 h at 200 Hz
RRW_UNIT = DEG / 3600.0 / 60.0      # 1 deg/h/sqrt(h) in rad/s/sqrt(s)


# --- synthetic signals -----------------------------------------------------------------

def _gm_rate(rng, n, k, dt, sigma_b, T):
    """(n, k) first-order Gauss-Markov rate, exact discretization, stationary start."""
    from scipy.signal import lfilter      # here, not at the top: collecting does not load it

    phi = math.exp(-dt / T)
    w = rng.standard_normal((n + 1, k))
    return lfilter([1.0], [1.0, -phi], sigma_b * math.sqrt(1.0 - phi * phi) * w[1:], axis=0,
                   zi=phi * sigma_b * w[:1])[0]


def _quantize(x, q):
    """Remainder-carrying quantizer, vectorized: differences of the rounded cumulative sum."""
    c = np.cumsum(x, axis=0)
    qc = q * np.floor(c / q + 0.5)
    return np.diff(np.concatenate([np.zeros((1,) + x.shape[1:]), qc]), axis=0)


def _quantize_loop(x, q):
    """The same quantizer written as the hardware does it: output whole LSBs, carry the residual."""
    out = np.empty_like(x)
    r = 0.0
    for k, v in enumerate(x):
        acc = v + r
        out[k] = q * math.floor(acc / q + 0.5)
        r = acc - out[k]
    return out


def _imu_axis_signal(rng, n, k, dt, N=0.0, B=0.0, T=1.0, K=0.0, q=0.0):
    """(n, k) increments: white rate noise N, GM bias for datasheet B, RRW K, quantization q."""
    x = rng.standard_normal((n, k)) * N * math.sqrt(dt)
    rate = np.zeros((n, k))
    if B > 0:
        rate += _gm_rate(rng, n, k, dt, A.gm_sigma_from_bias_instability(B), T)
    if K > 0:
        rate += np.cumsum(K * math.sqrt(dt) * rng.standard_normal((n, k)), axis=0)
    x += rate * dt
    return _quantize(x, q) if q > 0 else x


def _edf_white(n_inc, m):
    """Equivalent degrees of freedom of the overlapping AVAR, white rate noise (NIST SP 1065)."""
    npn = n_inc + 1.0
    m = np.asarray(m, dtype=np.float64)
    return (3.0 * (npn - 1.0) / (2.0 * m) - 2.0 * (npn - 2.0) / npn) * 4.0 * m ** 2 / (4.0 * m ** 2 + 5.0)


def _gm_avar_discrete(m, dt, sigma_b, T):
    """Exact AVAR of the sampled GM rate held over each sample (what _gm_rate * dt gives).

    With D(n) = var(sum of n consecutive rates) = sigma^2 [n(1+phi)/(1-phi) - 2phi(1-phi^n)/(1-phi)^2]:
    AVAR(m) = (4 D(m) - D(2m)) / (2 m^2).
    """
    phi = math.exp(-dt / T)
    m = np.asarray(m, dtype=np.float64)

    def D(n):
        return sigma_b ** 2 * (n * (1 + phi) / (1 - phi) - 2 * phi * (1 - phi ** n) / (1 - phi) ** 2)
    return (4.0 * D(m) - D(2.0 * m)) / (2.0 * m ** 2)


def _mean_avar(adev):
    """Mean AVAR over realizations (columns) and its standard error."""
    av = adev ** 2
    return av.mean(axis=1), av.std(axis=1, ddof=1) / math.sqrt(av.shape[1])


# --- estimator -------------------------------------------------------------------------

def _adev_reference(inc, dt, m):
    """Textbook loop over the overlapping formula (slow; small inputs only)."""
    th = np.concatenate([[0.0], np.cumsum(inc)])
    n = inc.size
    s = sum((th[k + 2 * m] - 2 * th[k + m] + th[k]) ** 2 for k in range(n + 1 - 2 * m))
    tau = m * dt
    return math.sqrt(s / (2.0 * tau ** 2 * (n + 1 - 2 * m)))


def test_overlapping_adev_matches_reference_formula():
    rng = np.random.default_rng(11)
    dt = 0.01
    x = rng.standard_normal((501, 3)) * 1e-3 + 2e-4        # with a constant rate (cancels)
    taus, adev, ncl = A.overlapping_adev(x, dt, taus_s=[0.01, 0.02, 0.05, 0.5, 2.5, 2.5001])
    np.testing.assert_array_equal(np.round(taus / dt), [1, 2, 5, 50, 250])   # rounded, deduplicated
    np.testing.assert_array_equal(ncl, 501 // np.array([1, 2, 5, 50, 250]))
    assert adev.shape == (5, 3)
    for i, tau in enumerate(taus):
        m = int(round(tau / dt))
        for c in range(3):
            assert adev[i, c] == pytest.approx(_adev_reference(x[:, c], dt, m), rel=1e-10)
    t1, a1, n1 = A.overlapping_adev(x[:, 1], dt, taus_s=taus)           # 1-D input, same column
    assert a1.shape == (5,)
    np.testing.assert_allclose(a1, adev[:, 1], rtol=1e-12)


def test_default_taus_log_spaced_to_tenth_of_record():
    n = 123_456
    taus, adev, ncl = A.overlapping_adev(np.zeros(n) + 1.0, 0.1)
    m = np.round(taus / 0.1).astype(int)
    assert m[0] == 1 and m[-1] == n // 10
    assert np.all(np.diff(m) > 0)
    decades = math.log10(n // 10)
    assert abs(m.size - 10 * decades) <= 10           # ~10 per decade (fewer at small m: unique ints)
    np.testing.assert_array_equal(adev, 0.0)          # a constant rate has zero Allan deviation
    np.testing.assert_array_equal(ncl, n // m)


def test_white_noise_adev_is_n_over_sqrt_tau():
    """ADEV of white rate noise N vs N/sqrt(tau) at 1 ms .. 5 min, 3 axes, 3 standard errors."""
    rng = np.random.default_rng(1)
    n = 400_000
    x = rng.standard_normal((n, 3)) * ARW * math.sqrt(DT)
    m = np.array([1, 3, 10, 100, 1000, 10_000])
    taus, adev, ncl = A.overlapping_adev(x, DT, taus_s=m * DT)
    rel_se = 1.0 / np.sqrt(2.0 * _edf_white(n, m))
    z = (adev / (ARW / np.sqrt(taus))[:, None] - 1.0) / rel_se[:, None]
    assert np.all(np.abs(z) < 3.0), z
    # the simple cluster-count error of adev_rel_error is within 25 % of the edf-based one
    ratio = A.adev_rel_error(ncl) / rel_se
    assert np.all((ratio > 0.75) & (ratio < 1.25)), ratio


# --- Gauss-Markov ----------------------------------------------------------------------

def test_gm_closed_form_equals_autocovariance_integral():
    """AVAR = (4 D(tau) - D(2 tau)) / (2 tau^2), D(t) = 2 int_0^t (t-u) R(u) du, R(u) = s^2 e^{-u/T}."""
    sigma_b, T = 1.7, 3.0

    def D(t):
        return 2.0 * integrate.quad(lambda u: (t - u) * sigma_b ** 2 * math.exp(-u / T), 0.0, t,
                                    epsabs=0.0, epsrel=1e-13, limit=200)[0]
    for x in (0.05, 0.3, 1.0, A.GM_PEAK_TAU, 7.0, 60.0):
        tau = x * T
        ref = (4.0 * D(tau) - D(2.0 * tau)) / (2.0 * tau ** 2)
        assert A.avar_gauss_markov(tau, sigma_b, T) == pytest.approx(ref, rel=1e-9)


def test_gm_small_tau_series_and_limits():
    x = np.array([1e-8, 1e-5, 1e-3, 1e-2])
    series = 2.0 / 3.0 * x - 0.5 * x ** 2 + 7.0 / 30.0 * x ** 3 - x ** 4 / 12.0
    np.testing.assert_allclose(A.avar_gauss_markov(x, 1.0, 1.0), series, rtol=1e-9)
    # continuity at the series / closed-form switch (x = 0.1)
    a, b = A.avar_gauss_markov(np.array([0.1 - 1e-12, 0.1]), 1.0, 1.0)
    assert a == pytest.approx(b, rel=1e-10)
    # long tau: white with N^2 = 2 s^2 T;  short tau: RRW with K^2 = 2 s^2 / T
    assert A.avar_gauss_markov(1e7, 2.0, 5.0) == pytest.approx(2 * 4.0 * 5.0 / 1e7, rel=1e-5)
    assert A.avar_gauss_markov(1e-4, 2.0, 5.0) == pytest.approx((2 * 4.0 / 5.0) * 1e-4 / 3, rel=1e-4)


def test_gm_peak_constants():
    """max ADEV_GM / sigma_b and its tau / T, by maximizing the closed form."""
    r = optimize.minimize_scalar(lambda lx: -A.avar_gauss_markov(math.exp(lx), 1.0, 1.0),
                                 bracket=(0.0, 1.0), tol=1e-12)
    assert math.exp(r.x) == pytest.approx(A.GM_PEAK_TAU, rel=1e-6)
    assert math.sqrt(-r.fun) == pytest.approx(A.GM_PEAK, rel=1e-12)
    assert A.GM_PEAK == pytest.approx(0.617364, abs=5e-7)
    assert A.GM_PEAK_TAU == pytest.approx(1.892618, abs=5e-7)
    # a spec B realized as a GM has its ADEV peak at 0.664 B
    B, T = 5.0 * DEG / 3600, 100.0
    s = A.gm_sigma_from_bias_instability(B)
    assert math.sqrt(A.avar_gauss_markov(A.GM_PEAK_TAU * T, s, T)) == pytest.approx(0.664 * B, rel=1e-12)
    assert A.bias_instability_from_gm_sigma(s) == pytest.approx(B, rel=1e-15)


def test_gm_simulation_matches_closed_form():
    """64 realizations of 655 T: mean AVAR vs the exact sampled-process AVAR and the closed form.

    The simulated rate is held over each sample, so at tau of a few samples its AVAR is the
    discrete one (50 % above the continuous closed form at m = 1); the closed form is checked
    within 3 standard errors plus that (computed) discretization difference, which is < 1e-3
    relative from 30 samples on.
    """
    rng = np.random.default_rng(7)
    dt, T, sigma_b, n, R = 0.01, 1.0, 2.0e-3, 1 << 16, 64
    b = _gm_rate(rng, n, R, dt, sigma_b, T)
    x_T = np.array([0.01, 0.1, 0.5, A.GM_PEAK_TAU, 5.0, 20.0, 60.0])
    taus, adev, _ = A.overlapping_adev(b * dt, dt, taus_s=x_T * T)
    m = np.round(taus / dt)
    mean, se = _mean_avar(adev)
    disc = _gm_avar_discrete(m, dt, sigma_b, T)
    cont = A.avar_gauss_markov(taus, sigma_b, T)
    assert np.all(np.abs(mean - disc) < 3.0 * se), (mean - disc) / se
    assert np.all(np.abs(mean - cont) < 3.0 * se + np.abs(disc - cont)), (mean - cont) / se
    assert np.all(np.abs(disc / cont - 1.0)[m >= 30] < 1e-3)
    # the peak: ADEV at 1.8926 T is GM_PEAK sigma_b (3 standard errors of the ADEV)
    ip = 3
    peak, peak_se = math.sqrt(mean[ip]), se[ip] / (2.0 * math.sqrt(mean[ip]))
    assert abs(peak / sigma_b - A.GM_PEAK) < 3.0 * peak_se / sigma_b


# --- rate random walk ------------------------------------------------------------------

def test_rate_random_walk_level_and_half_slope():
    """32 realizations: AVAR level K^2 (tau/3 + dt^2/(6 tau)) (exact for a held, sampled random
    walk) within 3 SE, and the log-log ADEV slope over 10 .. n/10 samples = that curve's (+1/2
    to 1e-3), 3 jackknife standard errors."""
    rng = np.random.default_rng(5)
    dt, K, n, R = 1.0, 1.0e-4, 1 << 16, 32
    rate = np.cumsum(K * math.sqrt(dt) * rng.standard_normal((n, R)), axis=0)
    m = A.default_cluster_sizes(n)
    m = m[m >= 10]
    taus, adev, _ = A.overlapping_adev(rate * dt, dt, taus_s=m * dt)
    mean, se = _mean_avar(adev)
    exact = K ** 2 * (taus / 3.0 + dt ** 2 / (6.0 * taus))
    sel = np.searchsorted(taus, [10, 100, 1000, 6000])
    assert np.all(np.abs(mean[sel] - exact[sel]) < 3.0 * se[sel]), (mean[sel] - exact[sel]) / se[sel]
    assert np.all(np.abs(exact / A.avar_rate_random_walk(taus, K) - 1.0) <= (1 + 1e-9) / (2 * 10 ** 2))

    lt = np.log(taus)

    def slope(avar_mean):
        return np.polyfit(lt, 0.5 * np.log(avar_mean), 1)[0]
    s_all = slope(mean)
    av = adev ** 2
    jack = np.array([slope(np.delete(av, r, axis=1).mean(axis=1)) for r in range(R)])
    se_slope = math.sqrt((R - 1) / R * np.sum((jack - jack.mean()) ** 2))
    s_exact = slope(exact)
    assert abs(s_exact - 0.5) < 1e-3
    assert abs(s_all - s_exact) < 3.0 * se_slope, (s_all, se_slope)


# --- quantization ----------------------------------------------------------------------

def test_quantizer_carries_remainder():
    """The vectorized quantizer equals the carry loop; outputs are whole LSBs; |error| <= q/2."""
    rng = np.random.default_rng(2)
    q = 1e-5
    x = rng.standard_normal(5000) * 0.7 * q + 0.013 * q
    y = _quantize(x, q)
    np.testing.assert_allclose(y, _quantize_loop(x, q), rtol=0, atol=1e-9 * q)
    np.testing.assert_allclose(y / q, np.round(y / q), rtol=0, atol=1e-6)
    err = np.cumsum(y) - np.cumsum(x)
    assert np.all(np.abs(err) <= 0.5 * q * (1 + 1e-9))


@pytest.mark.parametrize("step_over_q", [1.0, 3.0])
def test_quantization_constant(step_over_q):
    """Remainder-carrying quantizer: AVAR of its error = 3 Qn^2 / tau^2 with Qn = q/sqrt(12).

    The error of the integrated signal is e_k = sum(quantized) - sum(true) in [-q/2, q/2];
    when the signal moves by >= q/2 per sample it is uniform and white, so
    AVAR = 6 var(e) / (2 tau^2) = 3 (q^2/12) / tau^2.  Measured on the error alone
    (16 realizations), Qn^2 = AVAR tau^2 / 3 against q^2 / 12 within 3 SE at 1 .. 1000 samples.
    (Slower signals have correlated errors and a lower ADEV at the shortest taus: with a
    per-sample step std of 0.5 q, Qn^2 is 0.8 % low at m = 1; at 0.05 q it is 80 % low at m = 1
    and reaches q^2/12 only at m ~ 100, where the signal has moved q/2.)
    """
    rng = np.random.default_rng(3)
    q, dt, n, R = 1.0e-5, 0.005, 100_000, 16
    x = rng.standard_normal((n, R)) * step_over_q * q + 0.0123 * q
    e_inc = _quantize(x, q) - x
    m = np.array([1, 2, 5, 10, 100, 1000])
    taus, adev, _ = A.overlapping_adev(e_inc, dt, taus_s=m * dt)
    mean, se = _mean_avar(adev)
    qn2, qn2_se = mean * taus ** 2 / 3.0, se * taus ** 2 / 3.0
    assert np.all(np.abs(qn2 - q ** 2 / 12.0) < 3.0 * qn2_se), (qn2 - q ** 2 / 12) / qn2_se
    assert A.quantization_coefficient(q) == pytest.approx(q / math.sqrt(12.0), rel=1e-15)
    np.testing.assert_allclose(A.avar_quantization(taus, A.quantization_coefficient(q)),
                               q ** 2 / 4.0 / taus ** 2, rtol=1e-14)


# --- fit -------------------------------------------------------------------------------

#: Monte Carlo of the fit on the 2 h, 200 Hz signal below (20 seeds x 3 axes = 60 fits each for
#: K = 0 and K = 2 deg/h/sqrt(h), T known):  relative error of N: mean 0.0 %, std 0.1 %;
#: Q: std 0.3 %;  B: mean -4 %, std 10 %, largest |error| 26 % (1 of 120 fits above 25 %).
#: K is not resolvable in 2 h next to a B = 5 deg/h, T = 100 s Gauss-Markov: fitted K - true K
#: has mean +1.5 .. +3.3 and std 4.1 deg/h/sqrt(h) (K = 2 is well inside that).  With T fitted:
#: B mean -5 %, std 14 %, largest 34 %; T std 33 %.
#: Tolerances: N, Q +-10 % (brief; > 30 sigma); B +-25 % (brief; ~2.4 sigma: ~1.5 % of single-axis
#: fits exceed it, so a new seed can fail it); K within K_RES_2H (mean + 3 sigma); B with T
#: fitted +-45 % (3 sigma about the mean).
K_RES_2H = 16.0 * RRW_UNIT


@pytest.fixture(scope="module", params=[0.0, RRW], ids=["K=0", "K=2dph/rth"])
def gyro_2h(request):
    K = request.param
    rng = np.random.default_rng(2024 if K == 0 else 2025)
    x = _imu_axis_signal(rng, N_2H, 3, DT, N=ARW, B=BI, T=T_GM, K=K, q=LSB)
    return K, A.overlapping_adev(x, DT)


def test_fit_recovers_mems_gyro_terms_T_known(gyro_2h):
    K, (taus, adev, ncl) = gyro_2h
    Q = A.quantization_coefficient(LSB)
    for c in range(3):
        r = A.fit_noise_terms(taus, adev[:, c], ncl, T=T_GM)
        assert r["T"] == T_GM
        assert r["N"] == pytest.approx(ARW, rel=0.10)
        assert r["Q"] == pytest.approx(Q, rel=0.10)
        assert r["B"] == pytest.approx(BI, rel=0.25)
        assert r["sigma_b"] == pytest.approx(A.gm_sigma_from_bias_instability(r["B"]), rel=1e-12)
        assert abs(r["K"] - K) < K_RES_2H


def test_fit_recovers_mems_gyro_terms_T_fitted(gyro_2h):
    K, (taus, adev, ncl) = gyro_2h
    for c in range(3):
        r = A.fit_noise_terms(taus, adev[:, c], ncl)
        assert taus[0] <= r["T"] <= taus[-1]
        assert r["N"] == pytest.approx(ARW, rel=0.10)
        assert r["B"] == pytest.approx(BI, rel=0.45)


def test_fit_recovers_rate_random_walk_long_record():
    """K = 2 deg/h/sqrt(h) becomes measurable when the record is long: 90 days at 0.25 Hz.

    Monte Carlo (12 seeds x 3 axes): K relative error mean +0.7 %, std 2.7 % (largest 5.4 %), so
    +-10 % is 3.7 sigma; N and B are then within ~0.1 % and ~0.3 % (std).
    """
    rng = np.random.default_rng(77)
    dt = 4.0
    n = int(90 * 86400 / dt)
    x = _imu_axis_signal(rng, n, 1, dt, N=ARW, B=BI, T=T_GM, K=RRW)
    taus, adev, ncl = A.overlapping_adev(x[:, 0], dt)
    r = A.fit_noise_terms(taus, adev, ncl, model=("N", "B", "K"), T=T_GM)
    assert r["K"] == pytest.approx(RRW, rel=0.10)
    assert r["N"] == pytest.approx(ARW, rel=0.10)
    assert r["B"] == pytest.approx(BI, rel=0.25)
    assert r["Q"] == 0.0


def test_fit_model_subset_white_only():
    """Only N fitted on white noise: the others are 0, T is nan, N within 3 SE of the first point."""
    rng = np.random.default_rng(9)
    n = 200_000
    x = rng.standard_normal(n) * ARW * math.sqrt(DT)
    taus, adev, ncl = A.overlapping_adev(x, DT)
    r = A.fit_noise_terms(taus, adev, ncl, model=("N",))
    assert r["B"] == r["sigma_b"] == r["K"] == r["Q"] == 0.0 and math.isnan(r["T"])
    # the N estimate averages many taus; it is at least as good as the best single point (m = 1)
    assert abs(r["N"] / ARW - 1.0) < 3.0 / math.sqrt(2.0 * _edf_white(n, 1))
    with pytest.raises(ValueError):
        A.fit_noise_terms(taus, adev, ncl, model=("N", "X"))


def test_fit_exact_model_curve_is_recovered():
    """Noise-free curve of the model: the fit returns the generating terms (T known and fitted).

    (Cluster counts made huge so the fit's chi-square log-bias correction, which is for noisy
    curves, vanishes.)"""
    taus = np.logspace(-2.3, 3.5, 60)
    sb = A.gm_sigma_from_bias_instability(BI)
    truth = dict(N=ARW, sigma_b=sb, T=T_GM, K=RRW, Q=A.quantization_coefficient(LSB))
    adev = A.adev_model(taus, **truth)
    ncl = (1e12 / taus).astype(np.int64)
    for T in (T_GM, None):
        r = A.fit_noise_terms(taus, adev, ncl, T=T)
        for k in ("N", "sigma_b", "T", "K", "Q"):
            assert r[k] == pytest.approx(truth[k], rel=1e-4), k


# --- classic read-offs -----------------------------------------------------------------

def test_classic_estimators_on_pure_slopes():
    taus = np.logspace(-2, 3, 40)
    assert A.arw_from_adev(taus, ARW / np.sqrt(taus)) == pytest.approx(ARW, rel=1e-12)
    assert A.rrw_from_adev(taus, RRW * np.sqrt(taus / 3.0)) == pytest.approx(RRW, rel=1e-12)
    assert A.bias_instability_from_adev(taus, np.full(taus.size, 0.664 * BI)) == pytest.approx(BI, rel=1e-12)
    assert math.isnan(A.rrw_from_adev(taus, ARW / np.sqrt(taus)))       # no +1/2 region


def test_classic_estimators_on_mems_gyro(gyro_2h):
    """The read-offs on noisy curves agree with the same read-offs on the exact model curve.

    The classic read-offs are biased by the other terms (on this gyro's exact curve: ARW +2 %
    from quantization and the GM, B -21 % because the GM curve falls again past its peak),
    so they are compared with their value on the model curve, within 3 standard errors of
    the ADEV point they rest on (tau = 1 s for ARW, the minimum for B).
    """
    K, (taus, adev, ncl) = gyro_2h
    model = A.adev_model(taus, N=ARW, sigma_b=A.gm_sigma_from_bias_instability(BI), T=T_GM, K=K,
                         Q=A.quantization_coefficient(LSB))
    arw_m = A.arw_from_adev(taus, model)
    bi_m = A.bias_instability_from_adev(taus, model)
    assert 0.0 < arw_m / ARW - 1.0 < 0.03 and -0.25 < bi_m / BI - 1.0 < -0.15
    se1 = A.adev_rel_error(ncl[np.searchsorted(taus, 1.0)])
    for c in range(3):
        assert abs(A.arw_from_adev(taus, adev[:, c]) / arw_m - 1.0) < 3.0 * se1
        se_min = A.adev_rel_error(ncl[np.argmin(adev[:, c])])
        assert abs(A.bias_instability_from_adev(taus, adev[:, c]) / bi_m - 1.0) < 3.0 * se_min


# --- plot ------------------------------------------------------------------------------

def test_plot_allan_png(tmp_path, gyro_2h):
    from matplotlib.image import imread

    K, (taus, adev, ncl) = gyro_2h
    curves = {f"gyro {a}": (taus, adev[:, i], ncl) for i, a in enumerate("xyz")}
    curves["accel x"] = (taus, adev[:, 0] * 1e-2)
    specs = {"gyro": {"N": ARW, "B": BI, "K": RRW}, "accel": {"N": 0.037 / 60, "B": 13e-6 * G0}}
    p = A.plot_allan(curves, specs, tmp_path / "sub" / "allan.png", "test")
    img = imread(p)
    assert img.shape[:2] == (1400, 2800)              # 1400 x 700 px at 200 dpi
