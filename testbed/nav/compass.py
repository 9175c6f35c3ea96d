"""A shared compass: the magnetometer's hard iron learned in flight, and a heading for any
platform's attitude.

Why: the fixed-law platforms (``gnss_damped``, ``scalar``) see heading only through the
shared GNSS-velocity reference (:mod:`testbed.nav.yaw_gsf`), which is confident only after
turns; in long steep banks and after an air start their heading runs free.  A magnetometer
gives heading at every attitude, once its hard iron is known.  Like the yaw reference this is
a sensor-level object (the navigator's, not a platform): it uses no filter's state, so a
filter that has lost itself cannot take it along.

**The hard iron, attitude-independent** (the classical in-flight sphere fit; Alonso and
Shuster's TWOSTEP solves the same constraint).  Whatever the attitude, a reading
m = S C_bn B + h + n lies on a sphere of radius |B| about h (soft iron S = I + E makes it an
ellipsoid; E is carried as an error, not estimated).  Per reading

    |m|^2 = 2 m . h + c,      c = |B|^2 - |h|^2

is linear in theta = (h, c).  A Kalman filter on theta (prior h ~ N(0, hard_iron_sigma_uT^2 I))
takes every reading of a block, each with the equation variance of the soft iron and the noise,
(2 |B|)^2 (sigma_E^2 |B|^2 + noise_sigma_uT^2), times the block's reading count: the
readings of one block share one attitude, and so one soft-iron error.  Turns and banks make h
observable; a straight leg leaves it at its prior, and the heading sigma says so.  A
``hard_iron_walk_uT_rts`` random walk lets it follow a slow change.

**Disturbances** (a magnetized payload, a current switched on: the sensor model's
``mag_disturbance``): a block whose readings, hard iron removed and levelled with the heading
reference's AHRS tilt (heading plays no part), do not match the Earth field's horizontal and
vertical parts within ``gate_sigmas`` is left out of the fit, and the compass gives no heading
for ``hold_s`` after it.

**Heading for a platform** (:meth:`Compass.reference`): the block's last ``window_s`` of
readings, hard iron removed, turned into n with the platform's own attitude; the azimuth of
their horizontal part against the declination is the platform's heading error.  Its 1-sigma:
the hard iron's uncertainty and the soft iron and noise across the horizontal field, the
declination's, and the platform's level sigma times tan(inclination) (a tilt carries the
vertical field into the horizontal).
"""

from __future__ import annotations

import math

import numpy as np

from testbed.rotations import dcm_from_quat


class Compass:
    """The compass over one run.

    Parameters
    ----------
    field_n_uT : (3,) the Earth's field the run assumes, NED [uT] (the navigator's
        ``mag_declination_deg``/``mag_inclination_deg``/``mag_intensity_uT``)
    hard_iron_sigma_uT : the hard iron's prior 1-sigma per body axis [uT]
    soft_iron_diag_sigma, soft_iron_offdiag_sigma : the soft iron's 1-sigma (E's diagonal and
        off-diagonal elements, S = I + E symmetric) [-]
    noise_sigma_uT : a reading's white noise 1-sigma per axis [uT]
    declination_sigma_deg : the assumed declination's 1-sigma [deg]
    hard_iron_walk_uT_rts : the hard iron's random walk [uT/sqrt(s)]
    window_s : the readings a heading is formed from: the block's last window_s [s]
    gate_sigmas : a block off the Earth field by more than this many sigmas is a disturbance
    hold_s : no heading for this long after a disturbed block [s]
    """

    def __init__(self, field_n_uT, hard_iron_sigma_uT: float = 10.0, soft_iron_diag_sigma: float = 0.03,
                 soft_iron_offdiag_sigma: float = 0.01,
                 noise_sigma_uT: float = 0.3, declination_sigma_deg: float = 0.5,
                 hard_iron_walk_uT_rts: float = 0.01, window_s: float = 0.25,
                 gate_sigmas: float = 4.0, hold_s: float = 10.0):
        B = np.asarray(field_n_uT, float)
        if B.shape != (3,) or not np.all(np.isfinite(B)) or np.linalg.norm(B) <= 0:
            raise ValueError("compass: field_n_uT must be a finite, non-zero (3,) vector [uT]")
        self.B = B
        self.F = float(np.linalg.norm(B))
        self.B_h = float(math.hypot(B[0], B[1]))
        self.decl = math.atan2(B[1], B[0])
        self.tan_inc = abs(B[2]) / max(self.B_h, 1e-9)
        self.si_d2 = float(soft_iron_diag_sigma) ** 2
        self.si_o2 = float(soft_iron_offdiag_sigma) ** 2
        self.noise2 = float(noise_sigma_uT) ** 2
        bd2 = 4.0 * self.B[2] ** 2
        self.alias2 = np.array([bd2 * self.si_o2, bd2 * self.si_o2, bd2 * self.si_d2])
        #: a reading's error beyond the hard iron, per axis [uT^2], at most: soft iron and noise
        self.s_read2 = max(self.si_d2, self.si_o2) * self.F ** 2 + self.noise2
        self.r_eq = (2.0 * self.F) ** 2 * self.s_read2
        self.s_decl2 = math.radians(declination_sigma_deg) ** 2
        self.q_walk = float(hard_iron_walk_uT_rts) ** 2
        self.window = float(window_s)
        self.gate = float(gate_sigmas)
        self.hold = float(hold_s)
        s0 = float(hard_iron_sigma_uT)
        #: theta = (h_x, h_y, h_z [uT], c [uT^2]) and its covariance
        self.theta = np.array([0.0, 0.0, 0.0, self.F ** 2])
        self.P = np.diag([s0 ** 2, s0 ** 2, s0 ** 2, (2.0 * self.F * s0) ** 2 + s0 ** 4])
        self.t_last = None
        self.t_bad = -math.inf
        #: what the fit did: blocks taken, blocks left out as disturbed
        self.info = {"blocks_used": 0, "blocks_disturbed": 0}
        #: (t_s, h (3,) [uT], h 1-sigma (3,) [uT]) after each block taken
        self.history: list = []

    @property
    def hard_iron_uT(self) -> np.ndarray:
        """The current hard-iron estimate, body FRD [uT]."""
        return self.theta[:3].copy()

    @property
    def hard_iron_sigma_uT(self) -> np.ndarray:
        """Its 1-sigma per body axis [uT]: the fit's own, and what the soft iron moves its
        centre by.  An aircraft's attitudes cannot tell the soft iron's E_xz B_D (E_yz B_D)
        from a hard iron along x (y), nor, while the roll and pitch stay moderate,
        E_zz B_D from one along z: the centre moves by twice each (about 2.6 uT along z at
        3 %).  The heading's sigma carries the soft iron once, since the heading error that
        move leaves is as large as the one it removes (:meth:`reference`)."""
        return np.sqrt(np.diag(self.P)[:3] + self.alias2)

    def _rows(self, blk):
        """The block's rows (after its first) with a reading: indices into the block."""
        m = blk.mag_uT
        if m is None:
            return np.zeros(0, int)
        return np.flatnonzero(np.isfinite(m[1:, 0])) + 1

    def _window(self, blk, rows):
        """Those of ``rows`` in the block's last ``window_s``."""
        return rows[blk.t_s[rows] >= float(blk.t_s[-1]) - self.window]

    def _field_misfit(self, m_n_mean) -> float:
        """How far a levelled mean reading (n, hard iron removed) [uT] is from the Earth
        field's horizontal and vertical parts, in sigmas of a reading."""
        s = math.sqrt(self.s_read2 + float(np.trace(self.P[:3, :3])) / 3.0)
        e_h = math.hypot(m_n_mean[0], m_n_mean[1]) - self.B_h
        e_v = m_n_mean[2] - self.B[2]
        return max(abs(e_h), abs(e_v)) / s

    def advance(self, blk, q_nb_end=None) -> None:
        """Take the block's readings into the hard-iron fit.  ``q_nb_end`` (4,): an attitude at
        the block's last row whose tilt is good to a few degrees (the yaw reference's AHRS;
        its heading plays no part), for the disturbance test; None: no test."""
        t_end = float(blk.t_s[-1])
        if self.t_last is not None:
            self.P[:3, :3] += np.eye(3) * self.q_walk * max(t_end - self.t_last, 0.0)
        self.t_last = t_end
        rows = self._rows(blk)
        if rows.size == 0:
            return
        M = blk.mag_uT[rows]
        if q_nb_end is not None:
            last = self._window(blk, rows)
            if last.size:
                C = dcm_from_quat(np.asarray(q_nb_end, float))
                m_n = C @ (blk.mag_uT[last].mean(axis=0) - self.theta[:3])
                if self._field_misfit(m_n) > self.gate:
                    self.t_bad = t_end
                    self.info["blocks_disturbed"] += 1
                    return
        k = len(rows)
        H = np.empty((k, 4))
        H[:, :3] = 2.0 * M
        H[:, 3] = 1.0
        y = np.einsum("ij,ij->i", M, M)
        # information form: every reading, the block's equations counted as one attitude's
        r = self.r_eq * k
        Lam = np.linalg.inv(self.P) + H.T @ H / r
        P = np.linalg.inv(Lam)
        self.theta = self.theta + P @ (H.T @ (y - H @ self.theta)) / r
        self.P = 0.5 * (P + P.T)
        self.info["blocks_used"] += 1
        self.history.append((t_end, self.theta[:3].copy(), self.hard_iron_sigma_uT))

    def reference(self, blk, q_nb_rows, tilt_sigma_rad: float):
        """(heading error [rad], its 1-sigma [rad]) of a platform whose attitude over the
        block's rows is ``q_nb_rows`` ((len(blk.t_s), 4), scalar-first): the platform's heading
        less the magnetic one.  None when the block has no reading in the window, the
        compass is held after a disturbance, or the levelled readings do not match the
        Earth field (a disturbance, or the platform's tilt is far off)."""
        t_end = float(blk.t_s[-1])
        if t_end - self.t_bad < self.hold:
            return None
        rows = self._window(blk, self._rows(blk))
        if rows.size == 0:
            return None
        C = dcm_from_quat(np.asarray(q_nb_rows, float)[rows])
        m_n = np.einsum("kij,kj->i", C, blk.mag_uT[rows] - self.theta[:3]) / rows.size
        if not np.all(np.isfinite(m_n)) or self._field_misfit(m_n) > self.gate:
            return None
        psi = math.remainder(math.atan2(m_n[1], m_n[0]) - self.decl, 2.0 * math.pi)
        # the errors across the horizontal field (u, in b at the last row): the hard iron's
        # uncertainty, the soft iron's u.E.B (and so its part the fit's centre took: in level
        # flight the fit cannot tell E_xz B_D from h_x, and the heading error that leaves is
        # as large as the one it removes), the noise of the window's mean
        Cb = C[-1]
        u = Cb.T @ np.array([-math.sin(self.decl), math.cos(self.decl), 0.0])
        Bb = Cb.T @ self.B
        s_h2 = float(u @ self.P[:3, :3] @ u)
        ub = u * Bb
        cross = (u[0] * Bb[1] + u[1] * Bb[0]) ** 2 + (u[0] * Bb[2] + u[2] * Bb[0]) ** 2 \
            + (u[1] * Bb[2] + u[2] * Bb[1]) ** 2
        s_si2 = self.si_d2 * float(ub @ ub) + self.si_o2 * cross
        var = ((s_h2 + s_si2 + self.noise2 / rows.size) / self.B_h ** 2 + self.s_decl2
               + (self.tan_inc * float(tilt_sigma_rad)) ** 2)
        return psi, math.sqrt(var)
