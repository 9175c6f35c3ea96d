"""Motion-mode labels on the scored rows: their order, the time each row owns, the rows of
each mode (built once per score from integer codes), and the truth label -> detected class
mappings the mode detection is scored with."""

from __future__ import annotations

import numpy as np
import pandas as pd

from testbed.io.schema import MODES


def sample_intervals(t_s) -> np.ndarray:
    """Time owned by each sample, s: row k owns (t_{k-1}, t_k]; row 0 owns the median step."""
    t = np.asarray(t_s, dtype=float)
    if t.size < 2:
        return np.zeros(t.size)
    dt = np.diff(t)
    return np.concatenate([[np.median(dt)], dt])


def _mode_labels(modes, n: int) -> np.ndarray:
    m = np.asarray(modes)
    if m.shape != (n,):
        raise ValueError(f"modes has shape {m.shape}, expected ({n},)")
    if np.issubdtype(m.dtype, np.integer):      # integer codes in the order of MODES
        m = np.asarray(MODES, dtype=object)[m]
    return m.astype(str)


def _order_modes(present) -> list[str]:
    """Mode labels (a set of str) in the order of :data:`MODES`, unknown ones after, sorted."""
    return [m for m in MODES if m in present] + sorted(set(present) - set(MODES))


def _ordered_modes(labels) -> list[str]:
    return _order_modes({str(x) for x in pd.unique(np.asarray(labels).ravel())})


class _ModeGroups:
    """The rows of each present mode label, in :func:`_ordered_modes` order, then ``"all"``
    (every row): group g is rows ``rows[bounds[g]:bounds[g + 1]]``, ascending, so a
    statistic over a group sees the values of a boolean row mask, in the same order.

    Built once per score from integer mode codes (``codes`` (n,) into ``names``), not from
    string comparisons per mode and platform."""

    def __init__(self, codes, names):
        codes = np.asarray(codes, dtype=np.intp)
        n = codes.size
        counts = np.bincount(codes, minlength=len(names))
        code_of = {names[c]: c for c in range(len(names)) if counts[c] > 0}
        self.modes = _order_modes(set(code_of)) + ["all"]
        self.codes = codes
        self.n_codes = len(names)
        self.code_of = code_of
        order = np.argsort(codes, kind="stable")
        start = np.concatenate([[0], np.cumsum(counts)])
        parts = [order[start[code_of[m]]:start[code_of[m] + 1]] for m in self.modes[:-1]]
        parts.append(np.arange(n, dtype=np.intp))
        self.rows = np.concatenate(parts).astype(np.intp, copy=False)
        self.bounds = np.concatenate([[0], np.cumsum([len(x) for x in parts])]).astype(np.intp)

    @classmethod
    def of_labels(cls, labels):
        """From mode label strings (hashed: pd.factorize, not sorted)."""
        codes, uniq = pd.factorize(np.asarray(labels))
        return cls(codes, [str(u) for u in uniq])

    def group(self, g: int) -> np.ndarray:
        return self.rows[self.bounds[g]:self.bounds[g + 1]]

    def sums(self, x) -> list[float]:
        """float(x[mask].sum()) per group (numpy's summation over the same values)."""
        return [float(x[self.group(g)].sum()) for g in range(len(self.modes))]


#: Truth label -> the master filter's class (:data:`testbed.nav.master.CLASSES`): the class
#: a detector that sees only the sensors should report while the aircraft flies that label.
#:
#: * ``cruise``, ``climb``, ``descent`` -> ``smooth``: steady flight, whatever the vertical
#:   speed (1.5 m/s climbs and descents are as calm as level flight for the platforms);
#: * ``turn`` (bank > 10 deg or turn rate > 3 deg/s) and ``maneuver`` (bank > 35 deg, roll
#:   rate > 30 deg/s, load factor off the level-turn value, pull-ups, push-overs, rolls) ->
#:   ``maneuver``: sustained horizontal apparent acceleration, which is what tilts the
#:   acceleration-damped platform and makes the master change its policy;
#: * ``ground`` (weight on wheels outside the takeoff and landing segments: the hold, taxi,
#:   stopped after landing) -> ``ground``;
#: * ``takeoff`` and ``landing`` -> ``smooth``.  In :mod:`testbed.flight.modes` these labels
#:   cover the whole terminal phase below 150 m AGL: brake release, ground run, rotation
#:   *and the climb-out* for ``takeoff``; *the final approach*, flare, touchdown and roll-out
#:   for ``landing``.  Most of that time is airborne steady flight (full-flight on c172x:
#:   takeoff 84 s of which 26 s on the runway, landing 97 s of which 13 s on the runway), so
#:   a label-level mapping to ``ground`` would demand "ground" from a detector during a
#:   steady approach at 100 m AGL, which no sensor-only detector can honestly give.  The
#:   runway seconds inside these labels (a detector that calls them ``ground`` is right in
#:   fact) count against the accuracy here; :func:`score_run`'s confusion matrix is keyed by
#:   the raw truth label, so they stay visible there.
MASTER_MODE_MAPPING = {
    "cruise": "smooth", "climb": "smooth", "descent": "smooth",
    "turn": "maneuver", "maneuver": "maneuver",
    "ground": "ground", "takeoff": "smooth", "landing": "smooth",
}

#: By flight phase rather than by what a detector can sense: the terminal phases
#: (``takeoff``, ``landing``) count as ``ground``.  The default of :func:`mode_confusion`
#: (kept for its callers); the master is scored with :data:`MASTER_MODE_MAPPING`.
DEFAULT_MODE_MAPPING = {**MASTER_MODE_MAPPING, "takeoff": "ground", "landing": "ground"}
