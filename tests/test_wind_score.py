"""The wind estimate's record, its nav.parquet columns and its score (testbed.scoring.wind)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from testbed.io.navfile import nav_table
from testbed.scoring.wind import KNOWN_SIGMA_MPS, truth_mean_wind, wind_scores


def _truth(t, wind_ne, modes):
    return pd.DataFrame({"t_s": t, "wind_n_mps": wind_ne[:, 0], "wind_e_mps": wind_ne[:, 1],
                         "mode": pd.Categorical(modes)})


def test_truth_mean_wind_is_a_centred_window_mean():
    """A 10 s centred mean: a constant stays, a 1 Hz +-1 m/s square wave averages out to the
    half-sample of an odd count, a step is a ramp over the window."""
    t = np.arange(0.0, 100.0, 0.1)
    w = np.column_stack([np.where(t < 50.0, 0.0, 4.0), np.full(len(t), -2.0)])
    tt, m = truth_mean_wind(_truth(t, w, ["cruise"] * len(t)))
    assert np.all(m[:, 1] == pytest.approx(-2.0, abs=1e-12))
    k = np.searchsorted(t, [30.0, 50.0, 70.0])
    assert m[k, 0] == pytest.approx([0.0, 2.0, 4.0], abs=0.21)


def test_wind_scores_exact_figures():
    """Truth wind (3, -2) m/s throughout; the estimate 0.5 m/s north of it with sigma 0.3 in
    cruise, unknown (sigma 5) for the first 20 ticks, and 3 m/s off in a turn (not steady):
    RMS 0.5, known share 80/100 of the steady ticks, inside 3 sigma 1.0; steady 100 s."""
    t = np.arange(0.0, 130.0, 0.05)
    modes = np.where((t >= 100.0) & (t < 130.0), "turn", "cruise")
    truth = _truth(t, np.tile([3.0, -2.0], (len(t), 1)), modes)
    tk = np.arange(0.5, 130.0, 1.0)                    # 130 ticks, 100 of them in cruise
    est = np.tile([3.5, -2.0], (len(tk), 1))
    est[tk >= 100.0] = [6.0, -2.0]
    sig = np.full((len(tk), 2), 0.3)
    sig[:20] = 5.0
    run = SimpleNamespace(winds={"ekf": {"t_s": tk, "wind_ne_mps": est, "sigma_ne_mps": sig}})
    s = wind_scores(truth, run)["ekf"]
    assert s["steady_s"] == pytest.approx(100.0)
    assert s["known_share"] == pytest.approx(0.8)
    assert s["rms_mps"] == pytest.approx(0.5, abs=1e-12)
    assert s["max_mps"] == pytest.approx(0.5, abs=1e-12)
    assert s["inside_3sigma"] == 1.0
    # 0.5 m/s is outside 3 x 0.1: the share follows the sigma
    run.winds["ekf"]["sigma_ne_mps"] = np.where(sig == 0.3, 0.1, sig)
    assert wind_scores(truth, run)["ekf"]["inside_3sigma"] == 0.0
    # nothing known: no figures, the share 0
    run.winds["ekf"]["sigma_ne_mps"] = np.full((len(tk), 2), KNOWN_SIGMA_MPS)
    s = wind_scores(truth, run)["ekf"]
    assert s["known_share"] == 0.0 and s["rms_mps"] is None
    assert wind_scores(truth, SimpleNamespace(winds={})) is None


def test_nav_table_holds_each_ticks_wind_until_the_next():
    from testbed.nav.strapdown import NavSolution
    t = np.arange(0.0, 3.0, 0.25)
    n = len(t)
    nan = np.full(n, np.nan)
    sol = NavSolution(t, nan, nan, nan, np.full((n, 3), np.nan), np.tile([1.0, 0, 0, 0], (n, 1)))
    run = SimpleNamespace(t_s=t, solutions={"ekf": sol}, sigmas={}, mode=None,
                          winds={"ekf": {"t_s": np.array([0.5, 1.5]),
                                         "wind_ne_mps": np.array([[1.0, 2.0], [3.0, 4.0]]),
                                         "sigma_ne_mps": np.array([[0.5, 0.6], [0.7, 0.8]])}})
    df = nav_table(run)
    assert list(df.columns[-4:]) == ["ekf.wind_n_mps", "ekf.wind_e_mps", "ekf.sigma_wind_n_mps",
                                     "ekf.sigma_wind_e_mps"]
    w = df["ekf.wind_e_mps"].to_numpy()
    assert np.isnan(w[t < 0.5]).all()
    assert np.all(w[(t >= 0.5) & (t < 1.5)] == 2.0) and np.all(w[t >= 1.5] == 4.0)
    assert np.all(df["ekf.sigma_wind_n_mps"].to_numpy()[t >= 1.5] == np.float32(0.7))


@pytest.mark.parametrize("grade", ["industrial-mems", "book-mems"])
def test_flown_wind_estimate_on_a_calm_mission(navigated, grade):
    """maneuvering has no wind: with the airspeed stream the ekf's estimate, once its turns have
    fixed it, stays within the claim (RMS <= 1 m/s in steady flight; measured 0.41 and
    0.18 m/s, known 95 % of the steady time, inside 3 sigma 1.0); from sideslip alone the
    trim sideslip of the c172x (0.3 m/s in cruise, ~1 m/s in its maneuvers) reads as wind
    (1.5 m/s on industrial-mems)."""
    truth, run, score = navigated.get("maneuvering", grade, air_data=True)
    s = score["wind"]["ekf"]
    assert s["known_share"] > 0.9
    assert s["rms_mps"] < 0.6
    assert s["inside_3sigma"] > 0.95
    assert s["max_mps"] < 1.0
