"""Health of an aiding source a filter leans on (magnetometer, airspeed): when to refuse it
and when to take it back.

A filter's chi-square gate cannot refuse a source whose errors its measurement variance
is sized to cover: the ``ekf``'s magnetometer variance (8 uT) covers the soft iron and the
field model's error that the filter does not hold as states, so a 20 uT disturbance on
one axis passes the gate at a NIS of 6 (3 dof) while the innovations were 0.3 uT before
it, and the filter turns its heading 9 deg RMS towards it.  What betrays the fault is the
*change*: the innovation's power against what that source's innovations have shown.

:class:`InnovationMonitor` keeps, per source, the running mean power per row of the
innovations it admitted (time constant ``tau_s``, never below ``floor``: the errors the
source may show that its recent past did not, e.g. soft iron in a steep turn), and a
capped CUSUM of ``g - k``, g the innovation's power per row over that baseline plus the
filter's own predicted share ``H P H^T``.  Above ``h`` the source is refused.  A refused
source is readmitted when ``clear_ticks`` ticks in a row fall below ``k`` again (a passing
disturbance), or after ``relearn_s`` of refusal by the caller re-learning the source's own
error states (a lasting one: a new hard iron is learned again in the turns, as the first
one was).

:func:`frozen` is the other test: a reading that stays bit-identical while the sensor's
noise would move it every sample (an airspeed sensor at 20 Hz with 0.3 m/s of noise) has
stopped, however plausible its value.
"""

from __future__ import annotations

import numpy as np


class InnovationMonitor:
    """Refuse-and-readmit test of one aiding source on its innovations.

    ``floor`` is in the source's units squared (uT^2 for a magnetometer); ``k`` and ``h``
    are in units of that baseline power (k: the power ratio a healthy source may reach;
    h: the CUSUM's threshold); ``cap`` bounds the CUSUM so that a long healthy stretch
    after a fault is not needed to bring it back down."""

    def __init__(self, floor: float, k: float = 4.0, h: float = 20.0, cap: float = 40.0,
                 tau_s: float = 60.0, clear_ticks: int = 3, relearn_s: float = 20.0):
        self.floor = float(floor)
        self.k = float(k)
        self.h = float(h)
        self.cap = float(cap)
        self.tau_s = float(tau_s)
        self.clear_ticks = int(clear_ticks)
        self.relearn_s = float(relearn_s)
        #: running mean power per row of the admitted innovations, source units^2
        self.power = self.floor
        self.cusum = 0.0
        #: time [s] the source was refused, None while it is admitted
        self.refused_since: float | None = None
        self._clear = 0
        self._last_t: float | None = None

    def ratio(self, nu: np.ndarray, hph: np.ndarray) -> float:
        """g: the innovation's power per row over the baseline plus the filter's predicted
        share (``hph``, the diagonal of H P H^T)."""
        return float(nu @ nu) / (len(nu) * self.power + float(hph.sum()))

    def admit(self, t_s: float, nu: np.ndarray, hph: np.ndarray) -> bool:
        """Whether the filter may use this tick's rows (innovation ``nu``, predicted
        ``hph``) at ``t_s`` [s], after updating the test; the caller re-learns the source
        when :meth:`relearn_due` says so."""
        dt_s = 0.0 if self._last_t is None else t_s - self._last_t
        self._last_t = float(t_s)
        g = self.ratio(nu, hph)
        if self.refused_since is not None:
            self._clear = self._clear + 1 if g < self.k else 0
            if self._clear < self.clear_ticks:
                return False
            self.readmit()
        self.cusum = min(self.cap, max(0.0, self.cusum + g - self.k))
        if self.cusum > self.h:
            self.refused_since = float(t_s)
            self._clear = 0
            return False
        if g < self.k:      # a fault's build-up does not teach the baseline
            a = min(1.0, max(dt_s, 0.0) / self.tau_s)
            p = float(nu @ nu) / len(nu)
            self.power = max(self.floor, self.power + a * (p - self.power))
        return True

    def relearn_due(self, t_s: float) -> bool:
        """Whether the source has been refused for ``relearn_s``: the caller re-learns its
        error states and calls :meth:`readmit`."""
        return self.refused_since is not None and t_s - self.refused_since >= self.relearn_s

    def readmit(self) -> None:
        """Take the source back with a clear test."""
        self.refused_since = None
        self.cusum = 0.0
        self._clear = 0


def frozen(values: np.ndarray, min_count: int = 5) -> bool:
    """Whether a sensor's readings (finite, non-zero ones only: a zero is a sensor's
    'below range') are all identical over at least ``min_count`` samples."""
    v = values[np.isfinite(values) & (values != 0.0)]
    return v.size >= min_count and bool(np.all(v == v[0]))
