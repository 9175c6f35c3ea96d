"""The per-run ANEES band from the filter's own model of its error correlation.

One run's NEES epochs are correlated over the error's time scale; a band taken with the
run's own autocorrelation (:func:`testbed.scoring.effective_sample_count`) is too narrow for
an error as slow as the run (the receiver's 600 s error), so a consistent filter falls
outside it in ~30 % of runs.  The EKF carries its estimation error's transition Psi over
each tick (``testbed.kernels.ekf``: ``propagate``, ``update``, ``nees_cov_step``) and records
each tick's predicted NEES correlation with the ticks before it;
:func:`testbed.scoring.model_sample_count` turns that into the band's sample count.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from testbed.kernels import ekf as KE
from testbed.kernels import strapdown as KS
from testbed.scoring import effective_sample_count, model_sample_count, nees_stats


def _spd(rng, n, scale):
    A = rng.standard_normal((n, n)) * 0.3
    return (A @ A.T + np.eye(n)) * np.outer(scale, scale)


def _block(rng, m=101, rate=100.0):
    """A turning, accelerating second of IMU rows and the solution along it."""
    t = 50.0 + np.arange(m) / rate
    dth = np.tile(np.array([0.3, 0.05, 0.2]) / rate, (m, 1)) + 1e-5 * rng.standard_normal((m, 3))
    dv = np.tile(np.array([0.8, 0.5, -9.6]) / rate, (m, 1)) + 1e-4 * rng.standard_normal((m, 3))
    ang = 0.2 + 0.3 * (t - t[0])
    q = np.stack([np.cos(ang / 2), np.sin(ang / 2) * 0.6, 0.0 * ang, np.sin(ang / 2) * 0.8], 1)
    lat = np.full(m, np.radians(47.2))
    h = np.full(m, 1500.0)
    v = np.tile([55.0, 12.0, -2.0], (m, 1))
    return t, dth, dv, q, lat, h, v


N = KE.NX + 3 + 9 + 3             # the default state: GNSS error, gyro matrix, accel scale
SCALE = np.r_[np.full(3, 5.0), np.full(3, 0.3), np.full(3, 0.01), np.full(3, 1e-3),
              np.full(3, 0.05), 3.0, np.full(3, 1.5), np.full(12, 1e-3)]


def test_psi_maps_the_error_through_propagation_and_update():
    """Psi is the transition of the estimation error: with no input the mean goes as
    x <- Phi x, and an update as x <- (I - K H) x + K z with K independent of x, so the
    propagated x is Psi x0 and the updated one's part that depends on x is Psi x."""
    rng = np.random.default_rng(3)
    blk = _block(rng)
    P0 = _spd(rng, N, SCALE)
    x0 = 0.1 * SCALE * rng.standard_normal(N)
    Qc, tau, u = (0.01 * SCALE) ** 2, np.full(N, np.inf), np.zeros(N)
    x, P, psi = x0.copy(), P0.copy(), np.eye(N)
    KE.propagate(*blk, x, P, Qc, tau, np.array([2e-3, 1e-3]), u, 0.1, KS.GRAVITY_J2,
                 19, 9, 28, 0.7, psi)
    assert np.max(np.abs(psi - np.eye(N))) > 1e-2          # it moved
    assert np.allclose(x, psi @ x0, rtol=0.0, atol=1e-12 * np.abs(x0).max())
    # the same propagation without Psi leaves x and P bit-identical
    x2, P2 = x0.copy(), P0.copy()
    KE.propagate(*blk, x2, P2, Qc, tau, np.array([2e-3, 1e-3]), u, 0.1, KS.GRAVITY_J2,
                 19, 9, 28, 0.7, np.zeros((0, 0)))
    assert np.array_equal(x, x2) and np.array_equal(P, P2)

    H = np.zeros((4, N))
    H[:3, :3] = np.eye(3)
    H[:3, 16:19] = -np.eye(3)
    H[3, 3] = 1.0
    z, r = rng.standard_normal(4), np.array([4.0, 4.0, 9.0, 0.01])
    est = np.ones(N)
    est[19:] = 0.0                                        # consider states: no gain
    xa, Pa, psi_u = x.copy(), P.copy(), np.eye(N)
    xb, Pb = np.zeros(N), P.copy()
    acc = np.zeros(4, np.bool_)
    KE.update(xa, Pa, H, z, r, np.inf, acc, est, psi_u)
    KE.update(xb, Pb, H, z, r, np.inf, acc, est, np.zeros((0, 0)))
    assert acc.all() and np.array_equal(Pa, Pb)
    assert np.allclose(xa - xb, psi_u @ x, rtol=0.0, atol=1e-12 * np.abs(x).max())
    assert np.array_equal(psi_u[19:], np.eye(N)[19:])    # consider states are not corrected


def test_nees_cov_step_matches_the_direct_sum():
    """The recursion gives v_k = sum_j<k tr(W_k C_kj W_j C_kj^T), C_kj the nav block of
    Psi_k...Psi_j+1 P_j, W the inverse of the recorded second moment: against the sum
    formed directly over 7 ticks of random transitions and covariances."""
    rng = np.random.default_rng(8)
    n, k, m = 14, 9, 7
    Ps = [_spd(rng, n, np.ones(n)) for _ in range(m)]
    Ms = []
    for P in Ps:
        xk = 0.3 * rng.standard_normal(k)
        Ms.append(P[:k, :k] + np.outer(xk, xk))
    psis = [np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(m)]
    S, G, psi = np.zeros((n, n)), np.zeros((n, n)), np.eye(n)
    got = []
    for j in range(m):
        psi[:] = psis[j]                                  # the transition into tick j
        got.append(KE.nees_cov_step(psi, S, G, Ms[j], Ps[j], k))
        assert np.array_equal(psi, np.eye(n))
    W = [np.linalg.inv(M) for M in Ms]
    want = []
    for kk in range(m):
        v = 0.0
        for j in range(kk):
            T = np.eye(n)
            for i in range(j + 1, kk + 1):
                T = psis[i] @ T
            C = (T @ Ps[j])[:k, :k]
            v += np.trace(W[kk] @ C @ W[j] @ C.T)
        want.append(v)
    assert got[0] == 0.0
    assert np.allclose(got, want, rtol=1e-10, atol=0.0)
    # a second moment that is not positive definite: NaN, and nothing carried from it
    psi[:] = psis[1]
    assert np.isnan(KE.nees_cov_step(psi, S, G, -np.eye(k), Ps[0], k)) and not G.any()


def _gauss_markov(rng, n, tau_s):
    """Stationary unit-variance first-order Gauss-Markov at 1 Hz (bench/anees_band.py's)."""
    a = np.exp(-1.0 / tau_s)
    w = rng.standard_normal(n) * np.sqrt(1.0 - a * a)
    w[0] = rng.standard_normal()
    return lfilter([1.0], [1.0, -a], w)


@pytest.mark.parametrize("taus", [[600.0] * 3 + [30.0] * 6, [600.0] * 9, [5.0] * 9],
                         ids=["3x600s+6x30s", "9x600s", "9x5s"])
def test_model_band_holds_a_consistent_filter_95_percent(taus):
    """Synthetic consistent filters, 9 whitened Gauss-Markov error components, 300 runs of
    600 epochs: with the model's count (c_k = sum_j<k sum_i rho_i^2(k-j), which is what the
    EKF's recursion gives for a diagonal transition) the "95 %" band holds them in 95 %
    (measured 0.960, 0.970, 0.957; bound: 3 binomial sigmas, 0.912..0.988).  The run's own
    autocorrelation's band holds the slow ones in ~70 % (measured 0.700, 0.717; bound
    0.85): why the model is needed."""
    rng = np.random.default_rng(100)
    T, runs, dof = 600, 300, len(taus)
    lag = np.arange(1, T)
    rho2 = sum(np.exp(-2.0 * lag / t) for t in taus)       # ||R_kj||_F^2 at each lag
    c = np.array([rho2[:k][::-1].sum() for k in range(T)])  # sum over j < k
    model = sample = 0
    for _ in range(runs):
        z = np.array([_gauss_markov(rng, T, t) for t in taus])
        x = (z * z).sum(axis=0)
        n_model = model_sample_count(x, c, dof)
        model += nees_stats(x, dof, n_eff=n_model)["inside"]
        sample += nees_stats(x, dof, n_eff=effective_sample_count(x))["inside"]
    print(f"inside: model {model / runs:.3f}, sample {sample / runs:.3f}; model n_eff {n_model:.1f}")
    assert 0.912 <= model / runs <= 0.988
    if max(taus) >= 600.0:
        assert sample / runs < 0.85


def test_model_sample_count_limits():
    """Uncorrelated epochs are worth all of them; the count never falls below 1; NaN epochs
    do not count."""
    x = np.full(100, 9.0)
    assert model_sample_count(x, np.zeros(100), 9) == 100.0
    assert model_sample_count(x, np.full(100, 1e9), 9) == 1.0
    x[:10] = np.nan
    assert model_sample_count(x, np.zeros(100), 9) == 90.0
    # c = dof / 2 at every epoch doubles the variance: half the count
    assert model_sample_count(np.full(100, 9.0), np.full(100, 4.5), 9) == pytest.approx(50.0)
