"""Plain-numpy references of the compiled kernels that had none (the strapdown's and the EKF's
are in test_strapdown.py and test_ekf.py): ``kernels/compensation``, ``kernels/aiding``,
``kernels/scoring`` and the master's helpers in ``kernels/master`` (rotate, hysteresis,
rate_limited, interp_rows, nan_to_num_flat, track_attitude, track_nav).

Each kernel is run on seeded random inputs (with NaN rows, infinities and boundary values
where the kernel treats them) against the same quantity written with numpy and
``testbed.earth`` / ``testbed.rotations``.  Where a kernel says it repeats numpy's operations
(compensation, the scoring's wraps, degrees and norms, interp_rows, nan_to_num_flat, the
group gathering) the figures are equal to the bit; elsewhere the tolerance beside each check
is the measured difference times a stated margin, and says where the difference comes from.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed import earth
from testbed.kernels import aiding as KA
from testbed.kernels import compensation as KC
from testbed.kernels import master as KM
from testbed.kernels import scoring as KS
from testbed.kernels.strapdown import GRAVITY_J2, GRAVITY_NORMAL
from testbed.rotations import (dcm_from_quat, euler_from_quat, quat_conj, quat_mult, quat_rotate,
                               quat_to_rotvec, rotvec_to_quat, wrap_pi)

LAT0, LON0, ALT0 = math.radians(47.4), math.radians(8.5), 900.0


def _rng(seed):
    return np.random.default_rng(seed)


def _unit_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# ---------------------------------------------------------------------------
# kernels/compensation.py
# ---------------------------------------------------------------------------

def test_compensate_is_numpys_outer_subtraction():
    rng = _rng(1)
    m = 37
    dt = 0.005 + 1e-4 * rng.random(m)
    dth, dv = rng.normal(0, 1e-3, (m, 3)), rng.normal(0, 5e-2, (m, 3))
    b_g, b_a = rng.normal(0, 1e-4, 3), rng.normal(0, 1e-2, 3)
    out_th, out_v = np.empty((m, 3)), np.empty((m, 3))
    KC.compensate(dt, dth, dv, b_g, b_a, out_th, out_v)
    np.testing.assert_array_equal(out_th, dth - np.outer(dt, b_g))
    np.testing.assert_array_equal(out_v, dv - np.outer(dt, b_a))


# ---------------------------------------------------------------------------
# kernels/aiding.py
# ---------------------------------------------------------------------------

def _aiding_rows(rng, n=50):
    t = np.cumsum(0.005 + 1e-4 * rng.random(n))
    lat = LAT0 + np.cumsum(rng.normal(0, 1e-7, n))
    lon = LON0 + np.cumsum(rng.normal(0, 1e-7, n))
    alt = ALT0 + np.cumsum(rng.normal(0, 0.2, n))
    v = rng.normal(0, 30.0, (n, 3))
    return t, lat, lon, alt, v, _unit_quats(rng, n)


def antenna_error_reference(t, lat, lon, alt, v, q, k, t_fix, lever, w_b, f_lat, f_lon, f_alt, f_v):
    """INS at the antenna minus the fix, written with numpy: position and velocity linear
    between rows k-1 and k, the nearer row's attitude, dr in NED through earth.radii."""
    w = float(np.clip((t_fix - t[k - 1]) / (t[k] - t[k - 1]), 0.0, 1.0))
    la, lo, h = ((1 - w) * x[k - 1] + w * x[k] for x in (lat, lon, alt))
    vi = (1 - w) * v[k - 1] + w * v[k]
    C = dcm_from_quat(q[k if w >= 0.5 else k - 1])
    R_N, R_E = earth.radii(la)
    dr = np.array([(la - f_lat) * (R_N + h), (lo - f_lon) * (R_E + h) * math.cos(la), -(h - f_alt)]) + C @ lever
    dv = vi + C @ np.cross(w_b, lever) - f_v
    return dr, dv, C


def test_antenna_error_matches_numpy():
    rng = _rng(2)
    t, lat, lon, alt, v, q = _aiding_rows(rng)
    lever = np.array([0.8, -0.3, -1.1])
    worst = np.zeros(3)
    for k, w in [(1, 0.0), (7, 0.3), (7, 0.5), (20, 0.99), (49, 1.0), (30, -0.2), (30, 1.4)]:
        t_fix = t[k - 1] + w * (t[k] - t[k - 1])        # w outside [0, 1]: clipped to the ends
        w_b = rng.normal(0, 0.3, 3)
        f_lat, f_lon = lat[k] + 3e-7, lon[k] - 2e-7
        f_alt, f_v = alt[k] + 4.0, v[k] + rng.normal(0, 0.5, 3)
        got = KA.antenna_error(t, lat, lon, alt, v, q, k, t_fix, lever, w_b, f_lat, f_lon, f_alt, f_v)
        want = antenna_error_reference(t, lat, lon, alt, v, q, k, t_fix, lever, w_b, f_lat, f_lon,
                                       f_alt, f_v)
        for i, (g, r) in enumerate(zip(got, want)):
            worst[i] = max(worst[i], float(np.max(np.abs(g - r))))
    # measured 4.4e-16 m (|dr| ~ 4 m), 7.1e-15 m/s (|dv| ~ 40 m/s), DCM equal: the radii's and
    # the lever arm's operations in another order; bounds ~20x
    assert worst[0] < 1e-14 and worst[1] < 1.5e-13 and worst[2] == 0.0, worst


def test_antenna_error_at_finds_the_fix_rows():
    """The block search (row k in a..b covering t_fix) and the run's rate row (the interval
    holding t_fix, its increments over its length) as numpy's searchsorted and clip, then
    the kernel itself: equal to the bit."""
    rng = _rng(3)
    t, lat, lon, alt, v, q = _aiding_rows(rng)
    dtheta = rng.normal(0, 1e-3, (t.size, 3))
    lever = np.array([0.5, 0.2, -0.9])
    f_v = np.array([30.0, -4.0, 1.0])
    for a, b, t_fix in [(10, 20, t[14] - 1e-4), (10, 20, t[10]), (10, 20, t[20] + 1.0),
                        (10, 20, t[0] - 1.0), (0, 49, t[25]), (30, 31, t[30] + 1e-3)]:
        got = KA.antenna_error_at(t, a, b, lat, lon, alt, v, q, t_fix, lever, dtheta, lat[a], lon[a],
                                  alt[a], f_v)
        k = int(np.clip(np.searchsorted(t[a:b + 1], t_fix, side="left"), 1, b - a)) + a
        kr = int(np.clip(np.searchsorted(t, t_fix), 1, t.size - 1))
        w_b = dtheta[kr] / (t[kr] - t[kr - 1])
        want = KA.antenna_error(t, lat, lon, alt, v, q, k, t_fix, lever, w_b, lat[a], lon[a], alt[a], f_v)
        for g, r in zip(got, want):
            np.testing.assert_array_equal(g, r)


# ---------------------------------------------------------------------------
# kernels/scoring.py
# ---------------------------------------------------------------------------

def _pos_error_reference(lat, lon, alt, lat_t, lon_t, alt_t):
    d_e = earth.geodetic_to_ecef(lat, lon, alt) - earth.geodetic_to_ecef(lat_t, lon_t, alt_t)
    return np.einsum("nij,nj->ni", earth.C_en(lat_t, lon_t), d_e)


def _score_inputs(rng, n=400):
    lat_t = LAT0 + np.cumsum(rng.normal(0, 1e-6, n))
    lon_t = LON0 + np.cumsum(rng.normal(0, 1e-6, n))
    alt_t = ALT0 + np.cumsum(rng.normal(0, 0.5, n))
    lat = lat_t + rng.normal(0, 1e-5, n)
    lon = lon_t + rng.normal(0, 1e-5, n)
    alt = alt_t + rng.normal(0, 20.0, n)
    return lat, lon, alt, lat_t, lon_t, alt_t


def test_position_error_ned_matches_ecef_numpy():
    rng = _rng(4)
    args = _score_inputs(rng)
    got = KS.position_error_ned(*args)
    want = _pos_error_reference(*args)
    # errors up to 167 m from differences of ECEF coordinates of 6.4e6 m, rotated by other
    # operations: measured 2.8e-14 m, bound ~10x
    assert np.max(np.abs(got - want)) < 3e-13
    assert np.max(np.abs(got)) > 10.0


def test_wrap_is_pythons_remainder():
    """The compiled wrap is testbed.rotations.wrap_pi, Python's float remainder, bit for bit."""
    vals = [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi, 3 * math.pi, 1e-300,
            math.nextafter(math.pi, 0.0), math.nextafter(-math.pi, 0.0),
            math.nextafter(-math.pi, -4.0), 7.5, -7.5, 1e6, -1e6]
    vals += list(_rng(5).uniform(-20.0, 20.0, 200))
    for a in vals:
        want = (a + math.pi) % (2.0 * math.pi) - math.pi
        assert float(wrap_pi(a)) == want
        got = KS._wrap(a)
        assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want), a
    assert math.isnan(KS._wrap(math.nan))


def test_attitude_errors_match_rotations():
    rng = _rng(6)
    n = 300
    q_t = _unit_quats(rng, n)
    q = quat_mult(rotvec_to_quat(rng.normal(0, 0.05, (n, 3))), q_t)
    q[::7] *= -1.0                                           # the same rotation, other sign
    q[5] = q_t[5]                                            # no error at all
    q[10:13] = np.nan                                        # a platform not yet started
    att, rpy = KS.attitude_errors(q, q_t)
    ok = np.isfinite(q).all(axis=1)
    want_att = quat_to_rotvec(quat_mult(q[ok], quat_conj(q_t[ok])))
    # the rotation vector: 2 atan2(|v|, w) / |v| of the same product (its terms in another
    # order, libm's atan2 against numpy's): measured 1.7e-16 rad, bound ~10x
    assert np.max(np.abs(att[ok] - want_att)) < 2e-15
    assert np.isnan(att[~ok]).all() and np.isnan(rpy[~ok]).all() and np.all(att[5] == 0.0)
    # Euler angles: the same DCM entries; the kernel's atan2 and hypot are libm's, numpy's
    # are its SIMD loops (AVX-512 here), which differ from libm by up to 1 ulp (7 % of random
    # atan2 arguments): measured max 1 ulp in roll and yaw, 1 ulp in pitch; bound 2 ulp
    np.testing.assert_array_max_ulp(rpy[ok], np.column_stack(euler_from_quat(q[ok])), maxulp=2)


def test_score_series_matches_numpy():
    """The fused pass: roll/pitch/heading errors (wrapped twice, in degrees), |velocity
    error|, horizontal and |down| position error, the NED position error, and per mode code
    the counts of finite positive sigmas with a finite error and of those inside 3 sigma."""
    rng = _rng(7)
    n = 400
    lat, lon, alt, lat_t, lon_t, alt_t = _score_inputs(rng, n)
    q_t = _unit_quats(rng, n)
    q = quat_mult(rotvec_to_quat(rng.normal(0, 0.1, (n, 3))), q_t)
    q[50:60] = np.nan
    rpy_t = np.column_stack(euler_from_quat(q_t))
    v_t = rng.normal(0, 40.0, (n, 3))
    v = v_t + rng.normal(0, 0.3, (n, 3))
    v[70] = np.inf
    codes = np.repeat(rng.permutation([0, 2, 1, 2, 0, 3]), [70, 60, 80, 50, 90, 50])
    sigma = np.abs(rng.normal(0, 1.0, (n, 9))) * np.r_[[0.05] * 3, [0.3] * 3, [20.0] * 3]
    sigma[100:120, 3] = np.nan
    sigma[130:135, 6] = 0.0
    sigma[140, 7] = np.inf
    series, pos, n_ok, n_in = KS.score_series(lat, lon, alt, lat_t, lon_t, alt_t, v, v_t[:, 0].copy(),
                                              v_t[:, 1].copy(), v_t[:, 2].copy(), q,
                                              rpy_t[:, 0].copy(), rpy_t[:, 1].copy(), rpy_t[:, 2].copy(),
                                              sigma, codes, 4)

    def wrap(a):
        return (a + np.pi) % (2.0 * np.pi) - np.pi
    # the Euler angles of attitude_errors (against rotations: test_attitude_errors_match_rotations)
    rpy = KS.attitude_errors(q, q_t)[1]
    e_rpy = np.column_stack([wrap(wrap(rpy[:, 0] - rpy_t[:, 0])), rpy[:, 1] - rpy_t[:, 1],
                             wrap(wrap(rpy[:, 2] - rpy_t[:, 2]))])
    dv = v - v_t
    np.testing.assert_array_equal(series[:3], np.degrees(e_rpy).T)
    np.testing.assert_array_equal(series[3], np.linalg.norm(dv, axis=1))
    # the position error: as position_error_ned's (the same arithmetic), numpy's within
    # the ECEF rounding (see test_position_error_ned_matches_ecef_numpy)
    np.testing.assert_array_equal(pos.T, KS.position_error_ned(lat, lon, alt, lat_t, lon_t, alt_t))
    assert np.max(np.abs(pos.T - _pos_error_reference(lat, lon, alt, lat_t, lon_t, alt_t))) < 3e-13
    np.testing.assert_array_equal(series[4], np.hypot(pos[0], pos[1]))
    np.testing.assert_array_equal(series[5], np.abs(pos[2]))
    e = np.column_stack([e_rpy, dv, pos.T])
    good = np.isfinite(sigma) & (sigma > 0) & np.isfinite(e)
    inside = good & (np.abs(e) <= 3.0 * sigma)
    for c in range(4):
        np.testing.assert_array_equal(n_ok[c], good[codes == c].sum(axis=0))
        np.testing.assert_array_equal(n_in[c], inside[codes == c].sum(axis=0))
    assert 0 < n_in.sum() < n_ok.sum() < 9 * n
    # no sigma: no counts
    _, _, n_ok0, n_in0 = KS.score_series(lat, lon, alt, lat_t, lon_t, alt_t, v, v_t[:, 0].copy(),
                                         v_t[:, 1].copy(), v_t[:, 2].copy(), q, rpy_t[:, 0].copy(),
                                         rpy_t[:, 1].copy(), rpy_t[:, 2].copy(), np.empty((0, 9)), codes, 4)
    assert not n_ok0.any() and not n_in0.any()


def test_group_abs_gathers_each_groups_finite_values():
    rng = _rng(8)
    x = rng.normal(0, 3.0, 500)
    x[::11] = np.nan
    x[3] = np.inf
    x[4] = -np.inf
    groups = [np.sort(rng.choice(500, size=s, replace=False)) for s in (120, 0, 260, 37)]
    groups.append(np.arange(500))
    rows = np.concatenate(groups).astype(np.intp)
    bounds = np.concatenate([[0], np.cumsum([g.size for g in groups])]).astype(np.intp)
    count, a, sq = KS.group_abs(x, rows, bounds)
    for g, r in enumerate(groups):
        xg = x[r]
        want = np.abs(xg[np.isfinite(xg)])
        b0 = bounds[g]
        assert count[g] == want.size
        np.testing.assert_array_equal(a[b0:b0 + count[g]], want)
        np.testing.assert_array_equal(sq[b0:b0 + count[g]], want ** 2)


# ---------------------------------------------------------------------------
# kernels/master.py: the master's helpers
# ---------------------------------------------------------------------------

def test_rotate_is_quat_rotate():
    rng = _rng(9)
    q, v = _unit_quats(rng, 200), rng.normal(0, 9.0, (200, 3))
    # the same formula (v + w t + u x t, t = 2 u x v) term for term: to the bit
    np.testing.assert_array_equal(KM.rotate(q, v), quat_rotate(q, v))
    # and the DCM's product within rounding (measured 7.1e-15 of |v| ~ 9), bound ~10x
    assert np.max(np.abs(KM.rotate(q, v) - np.einsum("nij,nj->ni", dcm_from_quat(q), v))) < 7e-14


def hysteresis_reference(raw, t, enter_s, exit_s, start):
    """The debounced class, from the runs of equal raw classes: at row k the class becomes
    raw[k] when it differs from the current one and its run (consecutive rows of that raw
    class, counted from ``start``) has lasted enter_s (maneuver, 1) or exit_s (the others)."""
    n = raw.size
    out = np.full(n, -1, np.int8)
    if start >= n:
        return out
    new_run = np.r_[True, raw[start + 1:] != raw[start:-1]]
    run_start = start + np.maximum.accumulate(np.where(new_run, np.arange(n - start), 0))
    cur = raw[start]
    for k in range(start, n):
        hold = enter_s if raw[k] == 1 else exit_s
        if raw[k] != cur and t[k] - t[run_start[k - start]] >= hold:
            cur = raw[k]
        out[k] = cur
    return out


@pytest.mark.parametrize("seed", [10, 11, 12])
def test_hysteresis_matches_runs_of_raw_classes(seed):
    rng = _rng(seed)
    n = 3000
    # runs of random classes and lengths: flickers shorter than the holds, long stretches
    lengths = rng.integers(1, 400, 60)
    raw = np.repeat(rng.integers(0, 3, lengths.size), lengths)[:n].astype(np.int8)
    raw = np.pad(raw, (0, n - raw.size), mode="edge")
    t = np.cumsum(np.full(n, 0.01) + 1e-5 * rng.random(n))
    for start in (0, 17, n - 1, n):
        got = KM.hysteresis(raw, t, 0.5, 2.0, start)
        np.testing.assert_array_equal(got, hysteresis_reference(raw, t, 0.5, 2.0, start))
    got = KM.hysteresis(raw, t, 0.5, 2.0, 0)
    assert 2 < np.count_nonzero(np.diff(got)) < np.count_nonzero(np.diff(raw))     # it debounces


def test_rate_limited_matches_numpy():
    rng = _rng(13)
    n, m = 500, 4
    target = np.cumsum(rng.normal(0, 1.0, (n, m)), axis=0)
    target[50:80, 1] = np.nan
    target[200, :] = np.nan
    target[0, 2] = np.nan                      # a column that starts without a value
    limit = np.array([0.1, 0.5, 2.0, 0.3])
    start = 5
    want = np.full((n, m), np.nan)
    want[start] = target[start]
    for k in range(start + 1, n):
        p, tg = want[k - 1], target[k]
        step = p + np.clip(tg - p, -limit, limit)
        want[k] = np.where(np.isnan(tg), p, np.where(np.isnan(p), tg, step))
    np.testing.assert_array_equal(KM.rate_limited(target, limit, start), want)


def test_capped_cusum_is_the_recursion():
    rng = _rng(15)
    inc = rng.normal(0.0, 3.0, 2000)
    want, S = np.empty_like(inc), 0.0
    for j, x in enumerate(inc):
        S = min(max(S + x, 0.0), 20.0)
        want[j] = S
    np.testing.assert_array_equal(KM.capped_cusum(inc, 20.0), want)


def test_interp_rows_is_numpys_interp():
    rng = _rng(14)
    n = 300
    xp = np.sort(rng.choice(np.arange(-20.0, 320.0, 0.5), 90, replace=False))
    xp[10] = xp[9] + 1e-9                        # a near-duplicate abscissa
    fp = rng.normal(0, 100.0, (90, 5))
    fp[20, 1] = np.nan
    fp[30:32, 2] = np.inf                        # equal infinities: NaN slope, the value kept
    fp[40, 3] = -np.inf
    got = KM.interp_rows(n, xp, fp)
    want = np.column_stack([np.interp(np.arange(n, dtype=float), xp, fp[:, j]) for j in range(5)])
    np.testing.assert_array_equal(got, want)
    assert np.isnan(KM.interp_rows(4, np.zeros(0), np.zeros((0, 2)))).all()


def test_nan_to_num_flat_is_numpys():
    x = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1.5, -1e308, 5e-324, -np.nan])
    x = np.concatenate([x, _rng(15).normal(0, 1e3, 100)])
    got = KM.nan_to_num_flat(x)
    want = np.nan_to_num(x)
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))


def track_attitude_reference(q_tgt, dth, start, limit_rad):
    """q[k] = exp(c) q[k-1] exp(dth[k]), c the rotation to the target clipped to limit_rad,
    with testbed.rotations."""
    n = q_tgt.shape[0]
    out = np.full((n, 4), np.nan)
    if start >= n:
        return out
    q = q_tgt[start]
    out[start] = q
    for k in range(start + 1, n):
        p = quat_mult(q, rotvec_to_quat(dth[k]))
        if np.isfinite(q_tgt[k, 0]):
            e = quat_to_rotvec(quat_mult(q_tgt[k], quat_conj(p)))
            ang = np.linalg.norm(e)
            if ang > 0.0:
                p = quat_mult(rotvec_to_quat(e * min(1.0, limit_rad / ang)), p)
        q = p / np.linalg.norm(p)
        out[k] = q
    return out


def test_track_attitude_matches_rotations():
    rng = _rng(16)
    n = 600
    dth = rng.normal(0, 2e-3, (n, 3))
    q_true = np.empty((n, 4))
    q_true[0] = _unit_quats(rng, 1)[0]
    for k in range(1, n):
        q_true[k] = quat_mult(q_true[k - 1], rotvec_to_quat(dth[k]))
    # targets off the true attitude by a slowly varying error, a jump (clipped pull), NaN rows
    err = np.cumsum(rng.normal(0, 1e-4, (n, 3)), axis=0)
    err[300:] += [0.05, -0.02, 0.1]
    q_tgt = quat_mult(rotvec_to_quat(err), q_true)
    q_tgt[100:150] = np.nan
    limit = math.radians(0.02)
    got = KM.track_attitude(q_tgt, dth, 3, limit)
    want = track_attitude_reference(q_tgt, dth, 3, limit)
    assert np.isnan(got[:3]).all() and np.isnan(want[:3]).all()
    d = quat_to_rotvec(quat_mult(got[3:], quat_conj(want[3:])))
    # measured 2.5e-15 rad over 600 rows (sin(th/2)/th and atan2 against the small-angle
    # series of rotations, the products in another order), bound ~10x
    assert np.max(np.linalg.norm(d, axis=1)) < 3e-14
    # within the limit the target is taken (measured 2e-17 rad off before the jump); the
    # 0.11 rad jump is not: the output moves toward it by the limit per row
    def off(k):
        return np.linalg.norm(quat_to_rotvec(quat_mult(q_tgt[k], quat_conj(got[k]))))
    assert off(299) < 1e-12 and off(301) > 0.1


def track_nav_reference(q, dv, t, lat_t, lon_t, alt_t, v_t, gravity, lim_v, lim_p, start):
    """The master's velocity and position, with testbed.earth and testbed.rotations."""
    n = t.size
    lat, lon, alt, v = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan), np.full((n, 3), np.nan)
    lat[start], lon[start], alt[start], v[start] = lat_t[start], lon_t[start], alt_t[start], v_t[start]
    for k in range(start + 1, n):
        dt = t[k] - t[k - 1]
        f_n = quat_rotate(q[k], dv[k]) if np.isfinite(q[k]).all() else np.zeros(3)
        g = gravity(lat[k - 1], alt[k - 1])
        pv = v[k - 1] + f_n + g * np.array([1.0, 0.0, 1.0]) * dt
        v[k] = pv + np.where(np.isnan(v_t[k]), 0.0, np.clip(v_t[k] - pv, -lim_v, lim_v))
        R_N, R_E = earth.radii(lat[k - 1])
        vm = 0.5 * (v[k - 1] + v[k])
        la = lat[k - 1] + vm[0] * dt / (R_N + alt[k - 1])
        lo = lon[k - 1] + vm[1] * dt / ((R_E + alt[k - 1]) * math.cos(lat[k - 1]))
        al = alt[k - 1] - vm[2] * dt
        if np.isfinite(lat_t[k]):
            d = np.clip([(lat_t[k] - la) * (R_N + al), (lon_t[k] - lo) * (R_E + al) * math.cos(la),
                         -(alt_t[k] - al)], -lim_p, lim_p)
            la = la + d[0] / (R_N + al)
            lo = lo + d[1] / ((R_E + al) * math.cos(la))
            al = al - d[2]
        lat[k], lon[k], alt[k] = la, lo, al
    return lat, lon, alt, v


LIM_V, LIM_P = 1e-4, 1e-3          # the master's pulls per row [m/s], [m]


@pytest.mark.parametrize("model, gravity", [(GRAVITY_J2, earth.gravity_j2_n),
                                            (GRAVITY_NORMAL, earth.normal_gravity_n)],
                         ids=["j2", "normal"])
def test_track_nav_matches_earth(model, gravity):
    rng = _rng(17)
    n = 800
    t = np.cumsum(np.full(n, 0.005) + 1e-6 * rng.random(n))
    q = quat_mult(rotvec_to_quat(rng.normal(0, 0.05, (n, 3))),
                  np.tile([math.cos(0.3), 0.0, 0.0, math.sin(0.3)], (n, 1)))
    q[40] = np.nan                                  # a row without attitude: no increment
    q_ok = np.where(np.isfinite(q), q, [1.0, 0.0, 0.0, 0.0])
    g_b = -np.einsum("nji,nj->ni", dcm_from_quat(q_ok), gravity(LAT0, ALT0)[None, :].repeat(n, 0))
    dv = (g_b + rng.normal(0, 0.5, (n, 3))) * 0.005
    # targets that the accelerometer noise (a 0.07 m/s random walk) takes the integration
    # away from by more than the pulls' limits: the integration is what is compared
    v_t = np.array([50.0, 10.0, -1.0]) + np.cumsum(rng.normal(0, 0.02, (n, 3)), axis=0)
    lat_t = LAT0 + np.cumsum(v_t[:, 0] * 0.005 / 6.37e6)
    lon_t = LON0 + np.cumsum(v_t[:, 1] * 0.005 / (6.39e6 * math.cos(LAT0)))
    alt_t = ALT0 - np.cumsum(v_t[:, 2] * 0.005) + 3.0 * (np.arange(n) > 400)     # a 3 m jump
    v_t[200:260] = np.nan                           # no target: the integration alone
    lat_t[200:260] = lon_t[200:260] = alt_t[200:260] = np.nan
    out = [np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan), np.full((n, 3), np.nan)]
    KM.track_nav(q, dv, t, lat_t, lon_t, alt_t, v_t, model, LIM_V, LIM_P, 2, *out)
    want = track_nav_reference(q, dv, t, lat_t, lon_t, alt_t, v_t, gravity, LIM_V, LIM_P, 2)
    lat, lon, alt, v = out
    assert np.isnan(lat[:2]).all()
    R_N, R_E = earth.radii(LAT0)
    d_n = np.max(np.abs(lat[2:] - want[0][2:])) * R_N
    d_e = np.max(np.abs(lon[2:] - want[1][2:])) * R_E * math.cos(LAT0)
    d_d = np.max(np.abs(alt[2:] - want[2][2:]))
    d_v = np.max(np.abs(v[2:] - want[3][2:]))
    # measured over 800 rows (j2 / normal): position equal to the bit, velocity 8.9e-16 / 0
    # m/s (the kernel's closed-form J2 gravity against earth's through ECEF; the same scalar
    # operations otherwise); bounds: one ulp of the latitude (7e-10 m), 1e-14 m/s
    assert max(d_n, d_e, d_d) < 7e-10 and d_v < 1e-14, (d_n, d_e, d_d, d_v)
    # the pulls are what limits the output: the velocity is off its target by more than the
    # limit most of the time (measured up to 1.2 m/s), the 3 m jump is followed at 1 mm per row
    assert np.nanmax(np.abs(v - v_t)) > 100 * LIM_V
    assert 2.99 < alt_t[402] - alt[402] < 3.6
