"""Filter consistency (DESIGN.md section 6): NEES and its chi-square band, the effective
number of independent epochs of a correlated series, the share inside 3 sigma, and the NEES
of a platform's recorded covariance against truth."""

from __future__ import annotations

import numpy as np
import pandas as pd

from testbed.scoring.errors import (_interp_solution, _solution_rows, nav_errors, scored_rows,
                                    state_errors, truth_at)


def nees(err_vec, cov) -> np.ndarray:
    """Normalized estimation error squared e^T P^-1 e per sample, (n,).

    ``err_vec`` (n, k) estimate minus truth; ``cov`` (n, k, k) or (k, k) the filter's
    covariance of it, in the same units.  Dimensionless; chi-square with k dof if consistent.
    NaN for a sample whose covariance is singular or whose error is not finite.
    """
    e = np.asarray(err_vec, dtype=float)
    P = np.broadcast_to(np.asarray(cov, dtype=float), e.shape + e.shape[-1:])
    try:
        return np.einsum("ni,ni->n", e, np.linalg.solve(P, e[..., None])[..., 0])
    except np.linalg.LinAlgError:       # a singular epoch: NaN there, the others as usual
        out = np.full(len(e), np.nan)
        for k in range(len(e)):
            try:
                out[k] = e[k] @ np.linalg.solve(P[k], e[k])
            except np.linalg.LinAlgError:
                pass
        return out


def effective_sample_count(x) -> float:
    """How many independent samples a time-correlated series is worth, n / tau: tau = 1 +
    2 sum_k rho_k the integrated autocorrelation time in samples, the sum of the sample
    autocorrelations rho_k over lags until the first that is not positive (Geyer's initial
    positive sequence, simplified).  At least 1, at most n; finite samples only."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    if n < 3:
        return float(n)
    d = x - x.mean()
    var = float(d @ d)
    if var <= 0.0:
        return float(n)
    m = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(d, m)
    acf = np.fft.irfft(f * np.conj(f), m)[:n] / var
    neg = np.flatnonzero(acf[1:] <= 0.0)
    k = int(neg[0]) + 1 if neg.size else n
    tau = 1.0 + 2.0 * float(acf[1:k].sum())
    return float(min(max(n / max(tau, 1.0), 1.0), n))


def model_sample_count(nees_values, nees_cov, dof: int) -> float:
    """How many independent samples one run's NEES epochs are worth by the filter's own
    model of their correlation: with Var(sum_k NEES_k) = 2 dof m + 4 sum_k c_k (Gaussian
    errors; ``nees_cov`` c_k = sum_j<k tr(W_k C_kj W_j C_kj^T), the filter's predicted
    cross-covariance of the whitened errors, as
    :meth:`~testbed.nav.platforms.ekf.EkfPlatform.covariance_record` records it), the
    count whose chi-square band has that variance, 2 dof m^2 / Var.  Over the epochs whose
    NEES and c_k are finite; between 1 and m.  A c_k still counts its correlation with
    epochs left out before it (a slight overstatement of the variance: a wider band)."""
    x = np.asarray(nees_values, dtype=float)
    c = np.asarray(nees_cov, dtype=float)
    ok = np.isfinite(x) & np.isfinite(c)
    m = int(ok.sum())
    if m == 0:
        return 1.0
    var = 2.0 * dof * m + 4.0 * float(np.clip(c[ok], 0.0, None).sum())
    return float(min(max(2.0 * dof * m * m / var, 1.0), m))


def nees_stats(nees_values, dof: int, alpha: float = 0.05, n_eff: float | None = None) -> dict:
    """ANEES and its two-sided (1 - alpha) chi-square band.

    For n independent samples of a consistent filter, n * ANEES ~ chi2(n * dof), so the band
    for the mean is chi2.ppf([alpha/2, 1 - alpha/2], n * dof) / n.  Filter errors are
    time-correlated: one run's NEES epochs are worth far fewer independent samples, and the
    band must be taken with that count, ``n_eff`` (:func:`effective_sample_count`; None: the
    samples are independent, e.g. one value per Monte Carlo run).
    Returns ``{"anees", "lo", "hi", "inside", "n", "n_eff", "dof", "alpha"}``.
    """
    from scipy.stats import chi2

    x = np.asarray(nees_values, dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    k = float(n if n_eff is None else min(max(n_eff, 1.0), n)) if n else 0.0
    lo, hi = chi2.ppf([alpha / 2, 1 - alpha / 2], k * dof) / k if n else (np.nan, np.nan)
    anees = float(x.mean()) if n else np.nan
    return {"anees": anees, "lo": float(lo), "hi": float(hi), "inside": bool(lo <= anees <= hi),
            "n": int(n), "n_eff": float(k), "dof": int(dof), "alpha": float(alpha)}


def share_inside_3sigma(err, sigma) -> np.ndarray:
    """Share of samples with |err| <= 3 sigma, per component, (k,).

    ``err`` (n, k); ``sigma`` (n, k) or (k,) the 1-sigma of each component (the square
    root of the covariance diagonal), same units.  0.9973 for a consistent Gaussian filter.
    """
    e = np.asarray(err, dtype=float)
    s = np.broadcast_to(np.asarray(sigma, dtype=float), e.shape)
    return np.mean(np.abs(e) <= 3.0 * s, axis=0)


def covariance_nees(truth: pd.DataFrame, run, name: str, dof: int = 9) -> dict | None:
    """Consistency of a platform's recorded covariance ``run.covariances[name]`` =
    {"t_s": (m,), "P": (m, 9, 9)} over [dr NED m, dv NED m/s, eps NED rad].

    The epochs inside the scored rows' span (:func:`~testbed.scoring.errors.scored_rows`)
    count; the platform's solution and the truth are interpolated to them (linear; attitude by normalized quaternion interpolation); the error-state vector is
    :func:`state_errors`.  Returns :func:`nees_stats` (``anees`` the mean NEES, chi-square
    band for the effective number of independent epochs: :func:`model_sample_count` where
    the record has "nees_cov", else :func:`effective_sample_count`; ``n_eff_source``
    "model" or "sample") plus ``inside_3sigma`` {component: share of epochs with
    |error| <= 3 sqrt(P_ii)} (components dr_n, dr_e, dr_d, dv_n, dv_e, dv_d, eps_n, eps_e,
    eps_d), or None when there is no usable record.
    """
    rec = (run.covariances or {}).get(name)
    if not rec or name not in run.solutions:
        return None
    tc = np.asarray(rec["t_s"], dtype=float).reshape(-1)
    P = np.asarray(rec["P"], dtype=float)
    if tc.size == 0 or P.shape != (tc.size, dof, dof):
        return None
    cov = rec.get("nees_cov")
    cov = None if cov is None or np.shape(cov) != tc.shape else np.asarray(cov, dtype=float)
    t_nav = np.asarray(run.t_s, dtype=float)
    r0 = int(run.row0)
    # the epochs inside the scored rows' span: after row0, none past the truth's end
    rows = scored_rows(truth, run)
    keep = (tc >= t_nav[rows.start]) & (tc <= t_nav[rows.stop - 1])
    tc, P = tc[keep], P[keep]
    if tc.size == 0:
        return None
    if cov is not None:
        cov = cov[keep]
    sol = run.solutions[name]
    T = truth_at(truth, tc, with_mode=False)
    nav = _interp_solution(t_nav[r0:], *_solution_rows(sol, slice(r0, None)), tc)
    e = state_errors(nav_errors(T, *nav))
    x = nees(e, P)
    # one run's epochs are correlated over the error's time scale: the band of its mean is
    # that of the independent samples they are worth, by the filter's own model of the
    # correlation where it recorded one (the run's own autocorrelation cannot show an error
    # as slow as the run: bench/anees_band.py)
    if cov is not None:
        out = nees_stats(x, dof, n_eff=model_sample_count(x, cov, dof))
        out["n_eff_source"] = "model"
    else:
        out = nees_stats(x, dof, n_eff=effective_sample_count(x))
        out["n_eff_source"] = "sample"
    sig = np.sqrt(np.clip(np.diagonal(P, axis1=1, axis2=2), 0.0, None))
    ok = np.isfinite(e) & np.isfinite(sig)
    comps = ("dr_n", "dr_e", "dr_d", "dv_n", "dv_e", "dv_d", "eps_n", "eps_e", "eps_d")
    out["inside_3sigma"] = {c: (float(np.mean(np.abs(e[ok[:, i], i]) <= 3.0 * sig[ok[:, i], i]))
                                if ok[:, i].any() else np.nan) for i, c in enumerate(comps)}
    return out
