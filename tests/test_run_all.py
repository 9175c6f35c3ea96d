"""`testbed run` on every mission and every IMU grade (slow: 20 runs, about 2-3 minutes).

Sanity bounds on the whole flight, from the navigator's start (1 Hz standalone GNSS,
2.5 m white + 1.5 m Gauss-Markov per axis): the EKF's horizontal position RMS under 5 m;
the master's roll and pitch RMS within 1.2 x the EKF's (measured 0.9-1.11 x at seed 1); the
mode detection at least 85 % of the time (measured 91-99 %); every JSON figure finite.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from testbed.pipeline import run_mission

REPO = Path(__file__).resolve().parents[1]
MISSIONS = ["maneuvering", "smooth-cruise", "full-flight", "aerobatic"]
GRADES = ["book-mems", "consumer-mems", "industrial-mems", "tactical", "perfect"]


@pytest.mark.slow
@pytest.mark.parametrize("grade", GRADES)
@pytest.mark.parametrize("mission", MISSIONS)
def test_run_every_mission_and_grade(mission, grade):
    r = run_mission(str(REPO / "missions" / f"{mission}.toml"), imu=grade, seed=1)
    o = r.score["overall"]
    assert o["ekf"]["pos_h_rms_m"] < 5.0
    for axis in ("roll", "pitch"):
        assert o["master"][f"{axis}_rms_deg"] <= 1.2 * o["ekf"][f"{axis}_rms_deg"]
    assert r.score["mode_detection"]["accuracy"] >= 0.85
    for p, row in o.items():
        assert all(math.isfinite(v) for v in row.values()), p
