"""bench/pyins_compare.py's mapping onto pyins's conventions (issue 13, point 6).

With a perfect IMU and GNSS aiding, pyins's feedback filter fed by the bench must stay on
truth: a wrong frame, Euler order, sign or degree/radian slip shows as tens of degrees in the
first turns (the stretch holds a 45 deg right turn to 180 deg and a 60 deg left turn back).
Skipped without pyins (the ``bench`` extra)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyins")

REPO = Path(__file__).resolve().parents[1]
STRETCH_S = 120.0           # from the alignment (t = 7 s) on: straight, two turns, straight


def _bench():
    spec = importlib.util.spec_from_file_location("pyins_compare", REPO / "bench" / "pyins_compare.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def perfect_run():
    from testbed.pipeline import run_mission
    pc = _bench()
    r = run_mission("maneuvering", imu="perfect", seed=1)
    t1 = float(r.run.t_s[int(r.run.row0)]) + STRETCH_S
    with pc.object_strings():
        traj = pc.run_pyins(r, t_end_s=t1)
    return pc, r, traj, t1


def test_object_strings_is_scoped():
    """The pandas option pyins runs under is put back: the tests after this module (in the same
    worker) compare tables with the default string columns."""
    import pandas as pd
    pc = _bench()
    before = pd.DataFrame(columns=["a"]).columns.dtype
    with pc.object_strings():
        assert pd.DataFrame(columns=["a"]).columns.dtype == object
    assert pd.DataFrame(columns=["a"]).columns.dtype == before


def test_pyins_starts_on_the_ekf_state(perfect_run):
    """pyins's first row, mapped back (degrees, Euler 3-2-1 -> q_nb), is the ekf's row0 state."""
    pc, r, traj, _ = perfect_run
    k = int(r.run.row0)
    s = r.run.solutions["ekf"]
    t, lat, lon, alt, v, q = pc.trajectory_arrays(traj)
    assert t[0] == r.run.t_s[k]
    assert abs(lat[0] - s.lat_rad[k]) < 1e-12 and abs(lon[0] - s.lon_rad[k]) < 1e-12
    assert abs(alt[0] - s.alt_m[k]) < 1e-9
    np.testing.assert_allclose(v[0], s.v_n_mps[k], atol=1e-12)
    q_ekf = np.asarray(s.q_nb, float)[k]
    assert 1.0 - abs(float(np.dot(q[0], q_ekf))) < 1e-12     # the same rotation (q or -q)


def test_pyins_tracks_truth_with_a_perfect_imu(perfect_run):
    """The first 120 s after alignment, perfect grade, standalone GNSS ("single": 2.5 m white +
    1.5 m Gauss-Markov per axis, so the position cannot go far below ~1.5 m): level and heading
    at the hundredths-of-a-degree level once the turns made heading observable."""
    pc, r, traj, t1 = perfect_run
    rms = pc.pyins_rms(r, traj, t1)
    # measured 0.0149 and 0.0249 deg (pyins 1.0.1, 2026-12-21); the ekf 0.0070, 0.0039
    assert rms["roll_rms_deg"] < 0.04 and rms["pitch_rms_deg"] < 0.04
    # measured 1.14 deg: pyins wanders to ~3.5 deg in the first straight 30 s (heading not yet
    # observable; the alignment's heading sigma is 10.6 deg) and converges in the first turn;
    # a sign or axis slip gives tens of degrees in the turns
    assert rms["heading_rms_deg"] < 2.0
    # measured 0.088 m/s and 1.44 m (the ekf 0.031 m/s and 1.59 m)
    assert rms["vel_rms_mps"] < 0.15
    assert rms["pos_h_rms_m"] < 2.0
    # after the turns (the last second of the stretch): measured heading 0.0063 deg, level
    # 0.0007 / 0.0108 deg
    end = pc.solution_rms(r.truth, *pc.trajectory_arrays(traj), t1 - 1.0, t1)
    assert end["heading_rms_deg"] < 0.02
    assert max(end["roll_rms_deg"], end["pitch_rms_deg"]) < 0.03


def test_error_computation_is_the_scores(perfect_run):
    """The bench's RMS of the ekf's solution is score.json's overall figure (same arithmetic)."""
    pc, r, _, _ = perfect_run
    mine = pc.platform_rms(r, "ekf")
    for m in pc.METRICS:
        assert mine[m] == pytest.approx(r.score["overall"]["ekf"][m], rel=pc.SCORE_CHECK_REL, abs=0.0)


def test_summary_counts_the_ekf_against_pyins():
    """The summary's counts: a run where pyins alone failed keeps the ekf's figures and is
    counted apart; a run whose testbed stage failed counts nowhere."""
    pc = _bench()

    def rec(ekf, pyins, status="ok", stage=None):
        keys = ("roll_rms_deg", "pitch_rms_deg", "heading_rms_deg", "vel_rms_mps", "pos_h_rms_m")
        rms = {"ekf": dict(zip(keys, ekf)), "master": dict(zip(keys, ekf))}
        if pyins is not None:
            rms["pyins"] = dict(zip(keys, pyins))
        return {"mission": "m", "imu": "g", "seed": 1, "outages": [], "status": status,
                "stage": stage, "error": None if status == "ok" else "E", "rms": rms,
                "wall_s": {"testbed": 1.0, "pyins": 2.0}}
    runs = [rec((0.1, 0.1, 1, 0.1, 2), (0.2, 0.2, 1, 0.2, 2)),      # ekf better in both
            rec((0.3, 0.1, 1, 0.1, 2), (0.2, 0.2, 1, 0.2, 2)),      # roll worse: level no
            rec((0.1, 0.1, 1, 0.3, 2), (0.2, 0.2, 1, 0.2, 2)),      # velocity worse
            rec((0.1, 0.1, 1, 0.1, 2), None, "failed", "pyins"),
            {**rec((0, 0, 0, 0, 0), None, "failed", "testbed"), "rms": {}}]
    s = pc.summarize(runs)
    assert (s["runs"], s["ok"], s["failed"], s["pyins_failed"]) == (5, 3, 2, 1)
    assert (s["ekf_level_le_pyins"], s["ekf_vel_le_pyins"], s["ekf_level_and_vel_le_pyins"]) == (2, 2, 1)
    assert (s["ekf_level_le_pyins_or_pyins_failed"], s["ekf_vel_le_pyins_or_pyins_failed"]) == (3, 3)
    assert "pyins FAILED" in pc.format_table(runs)
