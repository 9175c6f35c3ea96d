"""Tests for testbed.rotations against scipy.spatial.transform.Rotation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from testbed import rotations as R

N = 1000
DEG = np.pi / 180.0


def _to_scipy(q):
    """Our scalar-first [w, x, y, z] -> scipy's scalar-last [x, y, z, w]."""
    return np.concatenate((q[..., 1:], q[..., :1]), axis=-1)


def _from_scipy(q):
    return np.concatenate((q[..., 3:], q[..., :3]), axis=-1)


def _same_rotation(q1, q2, atol):
    """q and -q are the same rotation: compare up to sign."""
    s = np.sign(np.sum(q1 * q2, axis=-1, keepdims=True))
    np.testing.assert_allclose(q1, s * q2, rtol=0, atol=atol)


def _random_euler(rng, n=N):
    roll = rng.uniform(-np.pi, np.pi, n)
    pitch = rng.uniform(-np.pi / 2, np.pi / 2, n)
    yaw = rng.uniform(-np.pi, np.pi, n)
    return roll, pitch, yaw


def _random_quat(rng, n=N):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


# --- basic helpers -----------------------------------------------------------

def test_skew():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, N, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R.skew(a), b), np.cross(a, b), atol=1e-14)
    S = R.skew(a)
    np.testing.assert_array_equal(S, -np.swapaxes(S, -1, -2))


def test_shape_errors():
    with pytest.raises(ValueError):
        R.skew(np.zeros(4))
    with pytest.raises(ValueError):
        R.quat_mult(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError):
        R.euler_from_dcm(np.eye(4))


def test_non_unit_quaternion_raises():
    q = np.array([1.0, 0.01, 0.0, 0.0])   # | |q| - 1 | = 5e-5
    for f in (R.dcm_from_quat, R.euler_from_quat, R.quat_to_rotvec, R.check_quat_norm):
        with pytest.raises(ValueError, match="not unit"):
            f(q)
    with pytest.raises(ValueError):
        R.quat_rotate(q, np.ones(3))
    with pytest.raises(ValueError):
        R.check_quat_norm(np.array([np.nan, 0, 0, 0]))
    # a batch with one bad member fails as a whole
    good = _random_quat(np.random.default_rng(2), 10)
    with pytest.raises(ValueError):
        R.check_quat_norm(np.vstack((good, 2 * good[:1])))
    R.check_quat_norm(good)
    R.check_quat_norm(good * (1 + 1e-9))        # within tolerance
    with pytest.raises(ValueError):
        R.quat_normalize(np.zeros(4))
    np.testing.assert_allclose(R.quat_normalize(q), q / np.linalg.norm(q))


def test_dcm_orthonormality_error():
    rng = np.random.default_rng(3)
    C = R.dcm_from_euler(*_random_euler(rng))
    assert R.dcm_orthonormality_error(C).shape == (N,)
    assert R.dcm_orthonormality_error(C).max() < 1e-15
    C_bad = C.copy()
    C_bad[:, 0, 0] += 1e-6
    assert R.dcm_orthonormality_error(C_bad).min() > 1e-7


# --- Euler -------------------------------------------------------------------

def test_dcm_from_euler_matches_scipy():
    rng = np.random.default_rng(10)
    roll, pitch, yaw = _random_euler(rng)
    C = R.dcm_from_euler(roll, pitch, yaw)
    C_sp = Rotation.from_euler("ZYX", np.stack((yaw, pitch, roll), -1)).as_matrix()
    np.testing.assert_allclose(C, C_sp, rtol=0, atol=1e-15)


def test_dcm_convention_is_body_to_ned():
    # Yaw 90 deg: body forward points east, so C_nb @ x_b = e_n.
    np.testing.assert_allclose(R.dcm_from_euler(0, 0, np.pi / 2) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-16)
    # Pitch up 30 deg: forward axis climbs, i.e. has a negative down component.
    f_n = R.dcm_from_euler(0, 30 * DEG, 0) @ [1, 0, 0]
    np.testing.assert_allclose(f_n, [np.cos(30 * DEG), 0, -0.5], atol=1e-16)
    # Roll right 90 deg: right wing points down.
    np.testing.assert_allclose(R.dcm_from_euler(np.pi / 2, 0, 0) @ [0, 1, 0], [0, 0, 1],
                               atol=1e-16)


def test_euler_round_trip_and_scipy():
    rng = np.random.default_rng(11)
    roll, pitch, yaw = _random_euler(rng)
    r2, p2, y2 = R.euler_from_dcm(R.dcm_from_euler(roll, pitch, yaw))
    for a, b in ((roll, r2), (pitch, p2), (yaw, y2)):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    C = Rotation.from_euler("ZYX", np.stack((yaw, pitch, roll), -1)).as_matrix()
    y_sp, p_sp, r_sp = Rotation.from_matrix(C).as_euler("ZYX").T
    r3, p3, y3 = R.euler_from_dcm(C)
    np.testing.assert_allclose(np.stack((r3, p3, y3)), np.stack((r_sp, p_sp, y_sp)), atol=1e-12)


def test_yaw_range():
    _, _, yaw = R.euler_from_dcm(R.dcm_from_euler(0.0, 0.0, np.array([np.pi, -np.pi])))
    np.testing.assert_allclose(yaw, np.pi, atol=1e-15)
    rng = np.random.default_rng(12)
    _, _, yaw = R.euler_from_dcm(R.dcm_from_euler(*_random_euler(rng)))
    assert np.all((yaw > -np.pi) & (yaw <= np.pi))


@pytest.mark.parametrize("pitch_deg", [89.999, -89.999])
def test_near_gimbal_lock(pitch_deg):
    rng = np.random.default_rng(13)
    roll = rng.uniform(-np.pi, np.pi, N)
    yaw = rng.uniform(-np.pi, np.pi, N)
    pitch = np.full(N, pitch_deg * DEG)
    C = R.dcm_from_euler(roll, pitch, yaw)
    r2, p2, y2 = R.euler_from_dcm(C)
    # cos(pitch) = 1.7e-5 amplifies 1e-16 DCM rounding to ~1e-11 rad
    np.testing.assert_allclose(p2, pitch, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (r2 - roll))), 0, atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (y2 - yaw))), 0, atol=1e-9)
    r3, p3, y3 = R.euler_from_quat(R.quat_from_euler(roll, pitch, yaw))
    np.testing.assert_allclose(p3, pitch, atol=1e-11)
    np.testing.assert_allclose(np.angle(np.exp(1j * (r3 - roll))), 0, atol=1e-9)


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_exact_gimbal_lock_gives_same_dcm(pitch):
    C = R.dcm_from_euler(0.4, pitch, -1.1)
    r, p, y = R.euler_from_dcm(C)
    assert r == 0.0 and p == pytest.approx(pitch, abs=1e-15)
    np.testing.assert_allclose(R.dcm_from_euler(r, p, y), C, atol=1e-14)


# --- quaternions -------------------------------------------------------------

def test_quat_dcm_against_scipy():
    rng = np.random.default_rng(20)
    q = _random_quat(rng)
    C = R.dcm_from_quat(q)
    np.testing.assert_allclose(C, Rotation.from_quat(_to_scipy(q)).as_matrix(), atol=1e-15)
    q_back = R.quat_from_dcm(C)
    assert np.all(q_back[:, 0] >= 0)
    _same_rotation(q_back, q, atol=1e-15)
    _same_rotation(q_back, _from_scipy(Rotation.from_matrix(C).as_quat()), atol=1e-15)


def test_quat_from_dcm_all_shepperd_branches():
    # 180 deg about each axis zeroes w (and two of x, y, z), forcing each branch.
    for axis in np.eye(3):
        C = R.rotvec_to_dcm(np.pi * axis)
        np.testing.assert_allclose(R.quat_from_dcm(C), np.r_[0.0, axis], atol=1e-15)
    q = R.quat_from_dcm(np.eye(3))
    np.testing.assert_array_equal(q, [1, 0, 0, 0])


def test_quat_from_dcm_projects_slightly_non_orthonormal():
    rng = np.random.default_rng(21)
    C = R.dcm_from_quat(_random_quat(rng)) + 1e-9 * rng.normal(size=(N, 3, 3))
    q = R.quat_from_dcm(C)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)
    assert np.abs(R.dcm_from_quat(q) - C).max() < 1e-8


def test_quat_euler_against_scipy():
    rng = np.random.default_rng(22)
    roll, pitch, yaw = _random_euler(rng)
    q = R.quat_from_euler(roll, pitch, yaw)
    q_sp = _from_scipy(Rotation.from_euler("ZYX", np.stack((yaw, pitch, roll), -1)).as_quat())
    _same_rotation(q, q_sp, atol=1e-15)
    np.testing.assert_allclose(R.dcm_from_quat(q), R.dcm_from_euler(roll, pitch, yaw), atol=1e-15)
    r2, p2, y2 = R.euler_from_quat(q)
    np.testing.assert_allclose(np.stack((r2, p2, y2)), np.stack((roll, pitch, yaw)), atol=1e-12)


def test_quat_mult_is_composition():
    rng = np.random.default_rng(23)
    q1, q2 = _random_quat(rng), _random_quat(rng)
    q12 = R.quat_mult(q1, q2)
    R12 = Rotation.from_quat(_to_scipy(q1)) * Rotation.from_quat(_to_scipy(q2))
    _same_rotation(q12, _from_scipy(R12.as_quat()), atol=1e-15)
    np.testing.assert_allclose(R.dcm_from_quat(q12), R.dcm_from_quat(q1) @ R.dcm_from_quat(q2),
                               atol=1e-14)
    # q_nb = q_na * q_ab chains frames the way C_nb = C_na C_ab does
    ident = R.quat_mult(q1, R.quat_conj(q1))
    np.testing.assert_allclose(ident, np.broadcast_to([1.0, 0, 0, 0], ident.shape), atol=1e-15)


def test_quat_rotate():
    rng = np.random.default_rng(24)
    q = _random_quat(rng)
    v = rng.normal(size=(N, 3))
    expected = np.einsum("nij,nj->ni", R.dcm_from_quat(q), v)
    np.testing.assert_allclose(R.quat_rotate(q, v), expected, atol=1e-14)
    np.testing.assert_allclose(R.quat_rotate(q, v), Rotation.from_quat(_to_scipy(q)).apply(v),
                               atol=1e-14)
    # explicit q * v * conj(q)
    qv = np.concatenate((np.zeros((N, 1)), v), axis=-1)
    sandwich = R.quat_mult(R.quat_mult(q, qv), R.quat_conj(q))
    np.testing.assert_allclose(sandwich[:, 1:], expected, atol=1e-14)
    np.testing.assert_allclose(sandwich[:, 0], 0.0, atol=1e-14)


def test_broadcasting():
    q = _random_quat(np.random.default_rng(25), 6).reshape(2, 3, 4)
    assert R.dcm_from_quat(q).shape == (2, 3, 3, 3)
    assert R.quat_from_dcm(R.dcm_from_quat(q)).shape == (2, 3, 4)
    assert R.quat_rotate(q, np.ones(3)).shape == (2, 3, 3)
    assert R.quat_mult(q, q[0, 0]).shape == (2, 3, 4)
    assert R.dcm_from_euler(np.zeros((2, 3)), 0.1, 0.2).shape == (2, 3, 3, 3)
    assert R.rotvec_to_dcm(np.zeros((5, 3))).shape == (5, 3, 3)
    assert R.euler_from_dcm(np.eye(3))[0].shape == ()


# --- rotation vectors --------------------------------------------------------

def test_rotvec_against_scipy():
    rng = np.random.default_rng(30)
    axis = rng.normal(size=(N, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    rv = axis * rng.uniform(0, np.pi, N)[:, None]
    rot = Rotation.from_rotvec(rv)
    q = R.rotvec_to_quat(rv)
    _same_rotation(q, _from_scipy(rot.as_quat()), atol=1e-15)
    np.testing.assert_allclose(R.rotvec_to_dcm(rv), rot.as_matrix(), atol=1e-15)
    np.testing.assert_allclose(R.quat_to_rotvec(q), rv, atol=1e-14)
    np.testing.assert_allclose(R.dcm_to_rotvec(rot.as_matrix()), rv, atol=1e-14)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-8, 9.99e-4, 1.001e-3, 0.1])
def test_small_rotvec(angle):
    rng = np.random.default_rng(31)
    axis = rng.normal(size=(N, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    rv = angle * axis
    q = R.rotvec_to_quat(rv)
    # relative accuracy on the vector part, not just absolute
    np.testing.assert_allclose(q[:, 1:], axis * np.sin(angle / 2), rtol=1e-15, atol=1e-300)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=2e-16)
    np.testing.assert_allclose(R.quat_to_rotvec(q), rv, rtol=1e-14, atol=1e-300)
    C = R.rotvec_to_dcm(rv)
    np.testing.assert_allclose(C, Rotation.from_rotvec(rv).as_matrix(), rtol=0, atol=3e-16)
    # The diagonal's 1 - O(angle^2) cannot be stored better than 1 ulp, but the
    # antisymmetric part sin(angle) * skew(axis) must keep full relative precision.
    A = 0.5 * (C - np.swapaxes(C, -1, -2))
    np.testing.assert_allclose(np.stack((A[:, 2, 1], A[:, 0, 2], A[:, 1, 0]), -1),
                               np.sin(angle) * axis, rtol=0, atol=1e-15 * max(angle, 1e-300))
    np.testing.assert_allclose(R.dcm_to_rotvec(C), rv, rtol=1e-9, atol=1e-17)


@pytest.mark.parametrize("delta", [0.0, 1e-12, 1e-8, 1e-4])
def test_near_pi_rotvec(delta):
    rng = np.random.default_rng(32)
    axis = rng.normal(size=(N, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    rv = (np.pi - delta) * axis
    q = R.rotvec_to_quat(rv)
    C = R.rotvec_to_dcm(rv)
    np.testing.assert_allclose(C, Rotation.from_rotvec(rv).as_matrix(), atol=1e-15)
    for back in (R.quat_to_rotvec(q), R.dcm_to_rotvec(C)):
        if delta == 0.0:
            # exactly pi: +axis and -axis are the same rotation
            back = back * np.sign(np.sum(back * rv, axis=-1, keepdims=True))
        np.testing.assert_allclose(back, rv, atol=1e-14)
    # slightly past pi folds to the short way round
    rv_long = (np.pi + 1e-6) * axis
    np.testing.assert_allclose(R.quat_to_rotvec(R.rotvec_to_quat(rv_long)),
                               -(np.pi - 1e-6) * axis, atol=1e-14)


# --- angle wrapping: each form's convention at +-pi exactly, its docstring's edge cases ---

_PI = np.pi
_BELOW_PI = np.nextafter(np.pi, 0.0)
_ABOVE_PI = np.nextafter(np.pi, 4.0)


@pytest.mark.parametrize("f, at_pi, at_minus_pi", [
    (R.wrap_pi, -_PI, -_PI),               # [-pi, pi)
    (R.wrap_pi_floor, -_PI, -_PI),         # [-pi, pi)
    (R.wrap_pi_upper, _PI, _PI),           # (-pi, pi]
    (R.wrap_pi_remainder, _PI, -_PI),      # [-pi, pi], a tie keeps its sign
])
def test_wrap_at_plus_minus_pi(f, at_pi, at_minus_pi):
    assert float(f(_PI)) == at_pi
    assert float(f(-_PI)) == at_minus_pi
    # odd multiples of pi land where pi does (3 pi is not a tie for the remainder's quotient
    # rounding: 3 pi / 2 pi = 1.5 rounds to 2, so it gives -pi)
    assert float(f(3 * _PI)) == (-_PI if f is R.wrap_pi_remainder else at_pi)


def test_wrap_edge_ulps_as_documented():
    """The rounding corners the docstrings name."""
    assert float(R.wrap_pi(np.nextafter(-_PI, -4.0))) == _PI
    assert float(R.wrap_pi(_BELOW_PI)) == -_PI
    assert float(R.wrap_pi_upper(_ABOVE_PI)) == -_PI
    assert R.wrap_pi_floor(_BELOW_PI) == np.nextafter(-_PI, -4.0)
    assert R.wrap_pi_remainder(_BELOW_PI) == _BELOW_PI


def test_wrap_inside_and_outside():
    rng = np.random.default_rng(3)
    a = rng.uniform(-20.0, 20.0, 2000)
    for f in (R.wrap_pi, R.wrap_pi_upper):
        w = f(a)
        assert w.shape == a.shape and w.dtype == float
        k = (a - w) / (2 * np.pi)
        np.testing.assert_allclose(k, np.round(k), atol=1e-14)       # a multiple of 2 pi off
        assert np.all(np.abs(w) <= np.pi)
    assert np.all(R.wrap_pi(a) < np.pi) and np.all(R.wrap_pi_upper(a) > -np.pi)
    for x in a[:200]:
        for f in (R.wrap_pi_floor, R.wrap_pi_remainder):
            w = f(float(x))
            assert -np.pi <= w <= np.pi
            assert abs((x - w) / (2 * np.pi) - round((x - w) / (2 * np.pi))) < 1e-14
    # the exact forms leave |a| < pi untouched; the modulo forms move it by at most an ulp of pi
    inside = a[np.abs(a) < 3.0]
    assert all(R.wrap_pi_floor(float(x)) == x and R.wrap_pi_remainder(float(x)) == x for x in inside)
    assert np.max(np.abs(R.wrap_pi(inside) - inside)) <= np.spacing(np.pi)
    assert np.max(np.abs(R.wrap_pi_upper(inside) - inside)) <= np.spacing(np.pi)
    assert np.isnan(R.wrap_pi(np.nan)) and np.isnan(R.wrap_pi_upper(np.nan))
