"""Attitude representations and conversions (vectorized numpy).

Conventions follow :mod:`testbed`: DCM ``C_nb`` takes body vectors to NED
(``v_n = C_nb @ v_b``); quaternions are scalar-first Hamilton ``[w, x, y, z]``
with ``v_n = q_nb * v_b * conj(q_nb)``; Euler angles are 3-2-1
``(roll, pitch, yaw)`` with ``C_nb = Rz(yaw) Ry(pitch) Rx(roll)``; rotation
vectors are axis * angle [rad].

Every function broadcasts over leading dimensions: vectors are ``(..., 3)``,
quaternions ``(..., 4)``, matrices ``(..., 3, 3)``.  Functions that interpret
a quaternion as a rotation check that it is unit (:func:`check_quat_norm`)
and raise ``ValueError`` otherwise, so a forgotten normalization surfaces
instead of silently scaling vectors.
"""

from __future__ import annotations

import math

import numpy as np

#: one degree [rad]: the one definition of the degree-to-radian factor (SI inside, degrees at
#: the edges)
DEG = math.pi / 180.0

#: Largest | |q| - 1 | accepted where a quaternion is interpreted as a rotation.
QUAT_NORM_TOL = 1e-6

# Below this angle [rad] the sin/cos ratios are evaluated by series: the
# closed forms divide 0 by 0 at zero and lose digits to cancellation nearby,
# while the first omitted series term (~x^6/5040) is < 1e-22 here.
_SMALL_ANGLE_RAD = 1e-3


def _last(a, n, name):
    a = np.asarray(a, dtype=float)
    if a.ndim < 1 or a.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}), got {a.shape}")
    return a


def _mat(C):
    C = np.asarray(C, dtype=float)
    if C.ndim < 2 or C.shape[-2:] != (3, 3):
        raise ValueError(f"DCM must have shape (..., 3, 3), got {C.shape}")
    return C


def check_quat_norm(q, tol: float = QUAT_NORM_TOL):
    """Raise ``ValueError`` unless every quaternion in ``q`` (..., 4) is unit.

    Returns ``q`` as a float array so it can be used inline.
    """
    q = _last(q, 4, "quaternion")
    err = np.abs(np.linalg.norm(q, axis=-1) - 1.0)
    if not np.all(err <= tol):          # also catches NaN
        worst = np.max(np.where(np.isnan(err), np.inf, err))
        raise ValueError(f"quaternion not unit: max | |q| - 1 | = {worst:.3e} > {tol:.1e}")
    return q


# ---------------------------------------------------------------------------
# Angle wrapping.  Four forms, each keeping the arithmetic (and so the bits) of the code it
# replaced: they differ in where +-pi lands and in rounding -- the modulo forms round a to
# (a + pi) - pi (up to an ulp of pi, 4.4e-16 rad, off a), the remainder and floor forms
# return |a| < pi untouched.  New code: wrap_pi (arrays) or wrap_pi_remainder (exact).
# ---------------------------------------------------------------------------

def wrap_pi(a):
    """Angle(s) [rad] wrapped to [-pi, pi): ``(a + pi) mod 2 pi - pi`` (numpy's and Python's
    float remainder), any shape: a float ndarray (np.float64 for a scalar).

    ``wrap_pi(pi) == wrap_pi(-pi) == -pi``.  The remainder rounds: the float just below -pi
    gives +pi (the remainder of a hair below zero rounds up to 2 pi), and values off the
    boundary move by up to an ulp of pi.  NaN stays NaN.  The compiled twin of one value
    is ``testbed.kernels.scoring._wrap``."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def wrap_pi_upper(a):
    """Angle(s) [rad] wrapped to (-pi, pi]: ``pi - (pi - a) mod 2 pi``, any shape: a float
    ndarray (np.float64 for a scalar).

    ``wrap_pi_upper(pi) == wrap_pi_upper(-pi) == pi``.  Rounding as :func:`wrap_pi`'s,
    mirrored: the float just above pi gives -pi."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


def wrap_pi_remainder(a: float) -> float:
    """One angle [rad] wrapped to [-pi, pi], exactly: the IEEE remainder of a by 2 pi
    (``math.remainder``), the nearest equivalent angle, no rounding.

    A tie keeps its sign (the quotient rounds to even): ``wrap_pi_remainder(pi) == pi``,
    ``wrap_pi_remainder(-pi) == -pi``; |a| <= pi is returned unchanged."""
    return math.remainder(a, 2.0 * math.pi)


def wrap_pi_floor(a: float) -> float:
    """One angle [rad] wrapped to [-pi, pi): ``a - 2 pi floor((a + pi) / (2 pi))``.

    ``wrap_pi_floor(pi) == wrap_pi_floor(-pi) == -pi``; -pi <= a < pi is returned unchanged
    except the float just below pi, which gives the float just below -pi (a + pi rounds to
    2 pi)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


def dcm_orthonormality_error(C):
    """Largest element of ``|C^T C - I|`` per matrix, shape (...) [-]."""
    C = _mat(C)
    E = np.swapaxes(C, -1, -2) @ C - np.eye(3)
    return np.max(np.abs(E), axis=(-2, -1))


def cross3(a, b) -> np.ndarray:
    """a x b of two 3-vectors, (3,): the products and differences of ``np.cross``, without
    its axis handling (20 us a call, and the filters take several per tick)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def skew(v):
    """Cross-product matrix: ``skew(v) @ u == cross(v, u)``, (..., 3, 3)."""
    v = _last(v, 3, "vector")
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    return np.stack((np.stack((o, -z, y), -1),
                     np.stack((z, o, -x), -1),
                     np.stack((-y, x, o), -1)), -2)


def dcm_from_euler(roll, pitch, yaw):
    """C_nb = Rz(yaw) Ry(pitch) Rx(roll) from Euler angles [rad], (..., 3, 3)."""
    r, p, y = np.broadcast_arrays(*(np.asarray(a, float) for a in (roll, pitch, yaw)))
    sr, cr = np.sin(r), np.cos(r)
    sp, cp = np.sin(p), np.cos(p)
    sy, cy = np.sin(y), np.cos(y)
    return np.stack((
        np.stack((cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy), -1),
        np.stack((cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy), -1),
        np.stack((-sp, sr * cp, cr * cp), -1)), -2)


def euler_from_dcm(C_nb):
    """Euler angles (roll, pitch, yaw) [rad] of C_nb (..., 3, 3).

    roll and yaw in (-pi, pi], pitch in [-pi/2, pi/2].  Pitch comes from
    atan2 rather than asin so it stays accurate near +/-90 deg.  At exact
    gimbal lock only roll +/- yaw is defined; roll is then set to 0.
    """
    C = _mat(C_nb)
    return _euler_from_entries(C[..., 0, 0], C[..., 0, 1], C[..., 1, 0], C[..., 1, 1],
                               C[..., 2, 0], C[..., 2, 1], C[..., 2, 2])


def _euler_from_entries(c00, c01, c10, c11, c20, c21, c22):
    """:func:`euler_from_dcm` from the seven DCM entries it reads (so that
    :func:`euler_from_quat` need not build the whole matrix)."""
    c_p = np.hypot(c21, c22)
    pitch = np.arctan2(-c20, c_p)
    lock = c_p < 1e-12
    roll = np.where(lock, 0.0, np.arctan2(c21, c22))
    yaw = np.where(lock, np.arctan2(-c01, c11), np.arctan2(c10, c00))
    # atan2 returns -pi for a -0.0 numerator; fold it to keep (-pi, pi].
    roll = np.where(roll <= -np.pi, roll + 2 * np.pi, roll)
    yaw = np.where(yaw <= -np.pi, yaw + 2 * np.pi, yaw)
    return roll, pitch, yaw


def dcm_from_quat(q):
    """DCM C_nb (..., 3, 3) of the unit quaternion q_nb (..., 4)."""
    q = check_quat_norm(q)
    w, x, y, z = (q[..., i] for i in range(4))
    return np.stack((
        np.stack((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)), -1),
        np.stack((2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)), -1),
        np.stack((2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)), -1)),
        -2)


def quat_from_dcm(C_nb):
    """Unit quaternion q_nb (..., 4), w >= 0, from a DCM (Shepperd's method).

    Each row of the symmetric matrix M below equals 4 q_i q; the row with the
    largest diagonal has |q_i| >= 1/2, so dividing by its norm never loses
    precision, whatever the rotation angle.  Normalizing the row also gives a
    unit quaternion for a slightly non-orthonormal C.
    """
    C = _mat(C_nb)
    c = lambda i, j: C[..., i, j]  # noqa: E731
    tr = c(0, 0) + c(1, 1) + c(2, 2)
    M = np.stack((
        np.stack((1 + tr, c(2, 1) - c(1, 2), c(0, 2) - c(2, 0), c(1, 0) - c(0, 1)), -1),
        np.stack((c(2, 1) - c(1, 2), 1 + 2 * c(0, 0) - tr, c(0, 1) + c(1, 0), c(0, 2) + c(2, 0)), -1),
        np.stack((c(0, 2) - c(2, 0), c(0, 1) + c(1, 0), 1 + 2 * c(1, 1) - tr, c(1, 2) + c(2, 1)), -1),
        np.stack((c(1, 0) - c(0, 1), c(0, 2) + c(2, 0), c(1, 2) + c(2, 1), 1 + 2 * c(2, 2) - tr), -1)),
        -2)
    k = np.argmax(np.diagonal(M, axis1=-2, axis2=-1), axis=-1)
    row = np.take_along_axis(M, k[..., None, None], axis=-2)[..., 0, :]
    q = row / np.linalg.norm(row, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_mult(p, q):
    """Hamilton product p * q (..., 4): the rotation q followed by p."""
    p = _last(p, 4, "quaternion")
    q = _last(q, 4, "quaternion")
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate((w, v), axis=-1)


def quat_conj(q):
    """Conjugate [w, -x, -y, -z] (..., 4); the inverse of a unit quaternion."""
    q = _last(q, 4, "quaternion")
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q):
    """q / |q| (..., 4); raises ValueError on a zero or non-finite quaternion."""
    q = _last(q, 4, "quaternion")
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n) & (n > 0.0)):
        raise ValueError("cannot normalize a zero or non-finite quaternion")
    return q / n


def quat_rotate(q, v):
    """Rotate v (..., 3) by the unit quaternion q: q * v * conj(q).

    With q = q_nb and v = v_b this returns v_n.
    """
    q = check_quat_norm(q)
    v = _last(v, 3, "vector")
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_from_euler(roll, pitch, yaw):
    """q_nb (..., 4) = q_z(yaw) * q_y(pitch) * q_x(roll), angles in rad."""
    r, p, y = np.broadcast_arrays(*(0.5 * np.asarray(a, float) for a in (roll, pitch, yaw)))
    sr, cr = np.sin(r), np.cos(r)
    sp, cp = np.sin(p), np.cos(p)
    sy, cy = np.sin(y), np.cos(y)
    return np.stack((cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy), -1)


def yaw_from_quat(q) -> float:
    """The yaw (heading) [rad] of one unit quaternion q_nb (4,), scalar-first: the
    per-tick form the platforms use (no norm check, plain floats)."""
    return math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] ** 2 + q[3] ** 2))


def euler_from_quat(q):
    """Euler angles (roll, pitch, yaw) [rad] of the unit quaternion q_nb.

    The DCM entries Euler needs, formed as :func:`dcm_from_quat` forms them (the same
    values), without stacking the nine into a matrix: the master and the scoring convert
    every row of every platform."""
    q = check_quat_norm(q)
    w, x, y, z = (q[..., i] for i in range(4))
    return _euler_from_entries(1 - 2 * (y * y + z * z), 2 * (x * y - w * z),
                               2 * (x * y + w * z), 1 - 2 * (x * x + z * z),
                               2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def rotvec_to_quat(rv):
    """Unit quaternion (..., 4) of the rotation vector rv (..., 3) [rad]."""
    rv = _last(rv, 3, "rotation vector")
    th = np.linalg.norm(rv, axis=-1, keepdims=True)
    small = th < _SMALL_ANGLE_RAD
    t2 = th * th
    safe = np.where(small, 1.0, th)
    # sin(th/2)/th
    k = np.where(small, 0.5 - t2 / 48.0 + t2 * t2 / 3840.0, np.sin(0.5 * safe) / safe)
    return np.concatenate((np.cos(0.5 * th), k * rv), axis=-1)


def quat_to_rotvec(q):
    """Rotation vector (..., 3) [rad], angle in [0, pi], of a unit quaternion.

    The angle comes from atan2(|v|, w), accurate both near 0 (where acos(w)
    loses half the digits) and near pi (where asin(|v|) does).
    """
    q = check_quat_norm(q)
    q = np.where(q[..., :1] < 0, -q, q)  # q and -q: same rotation; take th <= pi
    w, v = q[..., :1], q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    small = s < _SMALL_ANGLE_RAD
    safe_s = np.where(small, 1.0, s)
    safe_w = np.where(small, w, 1.0)  # w ~ 1 wherever s is small
    x2 = (s / safe_w) ** 2
    # th/s = 2 atan(s/w)/s, expanded in s/w for small s
    k = np.where(small, 2.0 / safe_w * (1 - x2 / 3 + x2 * x2 / 5),
                 2.0 * np.arctan2(safe_s, w) / safe_s)
    return k * v


def rotvec_to_dcm(rv):
    """DCM (..., 3, 3) of the rotation vector rv (..., 3) [rad] (Rodrigues)."""
    rv = _last(rv, 3, "rotation vector")
    th = np.linalg.norm(rv, axis=-1)[..., None, None]
    small = th < _SMALL_ANGLE_RAD
    t2 = th * th
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1 - t2 / 6 + t2 * t2 / 120, np.sin(safe) / safe)
    # 2 sin^2(th/2)/th^2 rather than (1 - cos th)/th^2, which cancels
    b = np.where(small, 0.5 - t2 / 24 + t2 * t2 / 720,
                 2 * np.sin(0.5 * safe) ** 2 / (safe * safe))
    K = skew(rv)
    return np.eye(3) + a * K + b * (K @ K)


def dcm_to_rotvec(C):
    """Rotation vector (..., 3) [rad], angle in [0, pi], of a DCM.

    Goes through Shepperd's quaternion, which stays accurate at every angle
    (the trace/antisymmetric-part formula fails near pi).
    """
    return quat_to_rotvec(quat_from_dcm(C))
