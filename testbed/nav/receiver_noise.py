"""The receiver's velocity noise, learned by a filter from its own innovations.

Before a run the navigator knows the GNSS velocity noise only from the stream itself
(:func:`testbed.nav.alignment.gnss_velocity_noise`: the second difference of three fixes),
and at 1 Hz the aircraft's own motion is in that difference: the phugoid, the autopilot's
altitude hold, turbulence and turn entries.  On the 1 Hz single-frequency stream of six
runs (committed and battery missions, three airframes) it read 0.055-0.113 m/s horizontally
and 0.074-0.172 m/s vertically where the noise was 0.05 and 0.08 m/s, and a filter
weighting its velocity fixes by that was pessimistic in every velocity component (NEES 0.5
per component on a battery run) and learned less than it could from them.

A filter can take the motion out, since it has just predicted it.  For consecutive fixes
k, k + 1 with velocity rows ``z = H x_true + n``, the prior innovation of the next fix and
the posterior residual of this one,

    nu_{k+1} = z_{k+1} - H x^-_{k+1},      rho_k = z_k - H x^+_k,

differ by ``D_k = n_{k+1} - n_k + H w_k + H (Phi - I) e^+_k`` (w the process noise over the
interval, e^+ the estimation error after fix k).  The aircraft's motion is not in D: only
the noise and what the filter could not predict of its own error, which over one second
of aided flight is small beside the noise (a 0.1 deg tilt error grows 0.017 m/s, against
the noise difference's 0.07 m/s).  So ``Var(D) / 2`` is the noise variance, slightly over: an
estimate that errs on the safe side (tuning seed 101: 0.050-0.063 m/s horizontally and
0.075-0.088 m/s vertically where the noise was 0.05 and 0.08 m/s).  For a consistent filter
the excess is exactly ``H (P^-_{k+1} - P^+_k) H^T``, the predicted variance's growth over
the interval; subtracting it went below the noise wherever the filter's heading variance is
pessimistic (maneuvering, book-mems: 0.056 m/s vertically against 0.08), so it stays in.
A manoeuvre the model does not follow puts outliers into D; the median absolute deviation
bounds what they do (a tenth of the differences far off moves it up by about 15 %, never
down).  :class:`VelocityNoise` keeps the last ``window`` differences per axis and
answers that scale once it has ``min_count`` of them, never above the navigator's figure (a
noise the stream's own differences do not show is not there) nor below ``floor_mps``.
"""

from __future__ import annotations

import math

import numpy as np

#: 1.4826 MAD is the standard deviation of a normal distribution
_MAD_TO_SIGMA = 1.4826
#: new differences between two estimates
REFRESH = 10


class VelocityNoise:
    """Per-axis (N, E, D) GNSS velocity noise from innovation-minus-residual differences.

    ``sigma0_mps`` (3,) the navigator's figure [m/s] (the answer until there are
    ``min_count`` differences, and the cap after); ``window`` the differences kept;
    ``max_gap_s`` the longest fix interval whose difference counts [s]; ``floor_mps`` the
    smallest sigma answered [m/s].  Feed :meth:`prior` with a fix's velocity innovation
    before the tick's updates and :meth:`posterior` with its residual after them;
    :meth:`broken` when something other than the filter's model moved the state between
    them (a reset)."""

    def __init__(self, sigma0_mps, window: int = 300, min_count: int = 60,
                 max_gap_s: float = 2.5, floor_mps: float = 0.01):
        self.sigma0 = np.asarray(sigma0_mps, float).reshape(3).copy()
        self.window = int(window)
        self.min_count = int(min_count)
        self.max_gap_s = float(max_gap_s)
        self.floor = float(floor_mps)
        self._d = np.empty((self.window, 3))    # a ring of the last differences
        self._n = 0                              # differences seen
        self._rho = None                 # (t_s, rho (3,)) of the last fix, or None
        self._sigma = self.sigma0.copy()
        self._fresh = 0                          # differences since the last estimate

    @property
    def count(self) -> int:
        """Differences held (at most ``window``)."""
        return min(self._n, self.window)

    def sigma_mps(self) -> np.ndarray:
        """The per-axis sigma (3,) [m/s] for the next fix."""
        # every REFRESH new differences: a 300-sample scale moves slowly, and the medians
        # cost more than the rest of the filter's update
        if self._fresh >= REFRESH or (self._fresh and self.count == self.min_count):
            self._fresh = 0
            if self.count >= self.min_count:
                d = self._d[:self.count]
                mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
                self._sigma = np.clip(_MAD_TO_SIGMA * mad / math.sqrt(2.0), self.floor,
                                      self.sigma0)
        return self._sigma

    def prior(self, t_s: float, nu) -> None:
        """A fix's velocity innovation ``nu`` (3,) [m/s] at its valid time ``t_s`` [s], before
        the tick's updates: with the last fix's residual, one sample."""
        last, self._rho = self._rho, None
        if last is None or not 0.0 < t_s - last[0] <= self.max_gap_s:
            return
        nu = np.asarray(nu, float)
        if np.all(np.isfinite(nu)):
            self._d[self._n % self.window] = nu - last[1]
            self._n += 1
            self._fresh += 1

    def posterior(self, t_s: float, rho) -> None:
        """The same fix's residual ``rho`` (3,) [m/s] after the tick's updates."""
        rho = np.asarray(rho, float)
        self._rho = (float(t_s), rho.copy()) if np.all(np.isfinite(rho)) else None

    def broken(self) -> None:
        """The state was moved outside the model since the last residual: no difference."""
        self._rho = None
