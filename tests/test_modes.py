"""Truth motion-mode labels (testbed.flight.modes) on synthetic kinematics: the vertical
labels hold through a commanded climb's phugoid instead of flickering at one threshold."""

import numpy as np
import pandas as pd

from testbed.flight.modes import VERTICAL_EXIT_MPS, VERTICAL_MPS, label_modes

RATE_HZ = 20.0


def _table(hdot_mps: np.ndarray, segment: np.ndarray) -> pd.DataFrame:
    """Wings-level, straight, 1 g flight at 50 m/s north with the vertical speed given."""
    n = len(hdot_mps)
    z = np.zeros(n)
    return pd.DataFrame({"t_s": np.arange(n) / RATE_HZ, "segment": segment, "roll_rad": z,
                         "yaw_rad": z, "wx_radps": z, "vd_mps": -hdot_mps,
                         "fz_mps2": np.full(n, -9.80665), "agl_m": np.full(n, 1000.0),
                         "vn_mps": np.full(n, 50.0), "ve_mps": z})


def _runs(mode: np.ndarray) -> list[tuple[str, int]]:
    edges = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [len(mode)]))
    return [(str(mode[a]), int(b - a)) for a, b in zip(starts, ends)]


def test_commanded_climb_with_phugoid_is_one_climb():
    # 60 s level, a 200 s climb segment at 1.5 m/s with a +-0.4 m/s, 30 s phugoid (crossing
    # 1.5 m/s 13 times), 60 s level
    t = np.arange(0, 320.0, 1.0 / RATE_HZ)
    seg = np.where(t < 60, 0, np.where(t < 260, 1, 2))
    hdot = np.where(seg == 1, 1.5 + 0.4 * np.sin(2 * np.pi * (t - 60) / 30.0), 0.0)
    mode = label_modes(_table(hdot, seg), np.zeros(len(t), bool), ["straight", "climb", "straight"])
    assert _runs(mode) == [("cruise", 1200), ("climb", 4000), ("cruise", 1200)]


def test_descent_segment_enters_at_the_exit_threshold():
    # a descent segment at 1.0 m/s: below the 1.5 m/s entry, above the 0.75 m/s exit
    t = np.arange(0, 100.0, 1.0 / RATE_HZ)
    seg = (t >= 20).astype(int)
    hdot = np.where(seg == 1, -1.0, 0.0)
    mode = label_modes(_table(hdot, seg), np.zeros(len(t), bool), ["straight", "descent"])
    assert _runs(mode) == [("cruise", 400), ("descent", 1600)]


def test_straight_segment_needs_the_entry_threshold_and_holds_to_the_exit():
    # on a straight segment: 1.0 m/s is cruise; a gust to 1.8 m/s enters climb, which holds
    # while the vertical speed stays above 0.75 m/s and ends below it
    t = np.arange(0, 100.0, 1.0 / RATE_HZ)
    hdot = np.select([t < 20, t < 25, t < 60, t < 70], [1.0, 1.8, 1.0, 0.5], 0.0)
    assert 0.75 < 1.0 < VERTICAL_MPS and VERTICAL_EXIT_MPS == 0.75
    mode = label_modes(_table(hdot, np.zeros(len(t), int)), np.zeros(len(t), bool), ["straight"])
    assert _runs(mode) == [("cruise", 400), ("climb", 800), ("cruise", 800)]
