"""testbed run: score_run's JSON contract and its figures on constructed runs, the CLI's input
errors, and one end-to-end run (fly cached -> sense -> navigate -> score -> files)."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pandas as pd
import pytest

from testbed import cli, earth
from testbed.nav.navigator import NavRun
from testbed.nav.strapdown import NavSolution
from testbed.rotations import quat_from_euler, quat_mult, rotvec_to_quat
from testbed.scoring import format_score, score_run, truth_at

#: the score.json contract, spelled out (not imported: the test is the contract's second copy)
TOP_KEYS = {"mission", "aircraft", "imu", "seed", "platforms", "modes", "overall",
            "mode_detection", "outages", "nees"}
OPTIONAL_TOP_KEYS = {"consistency", "fault_detection", "wind"}
ENTRY_KEYS = {"duration_s",
              "roll_rms_deg", "roll_p95_deg", "roll_max_deg",
              "pitch_rms_deg", "pitch_p95_deg", "pitch_max_deg",
              "heading_rms_deg", "heading_p95_deg", "heading_max_deg",
              "vel_rms_mps", "vel_p95_mps", "vel_max_mps",
              "pos_h_rms_m", "pos_h_p95_m", "pos_h_max_m",
              "pos_v_rms_m", "pos_v_p95_m", "pos_v_max_m"}
PLATFORMS = ["schuler", "self_damped", "gnss_damped", "ekf", "scalar", "master"]
ROW0 = 200          # 1 s at 200 Hz: the constructed navigator "starts" there


@pytest.fixture(scope="module")
def truth(flights):
    return flights.get("maneuvering")[0]


def _solution(truth, d_ned_m=None, d_rpy_rad=(0.0, 0.0, 0.0), d_v_mps=None, eps_rad=None):
    """A NavSolution on the truth rows, off by an exact NED position error d_ned_m (n, 3) or
    (3,) [m] (through ECEF), velocity error d_v_mps, Euler offsets d_rpy_rad, and/or a small
    attitude error eps_rad (n, 3) with C_nav = C(eps) C_true; NaN before ROW0."""
    n = len(truth)
    lat, lon, alt = (truth[c].to_numpy() for c in ("lat_rad", "lon_rad", "alt_m"))
    v = truth[["vn_mps", "ve_mps", "vd_mps"]].to_numpy().copy()
    if d_ned_m is not None:
        d = np.broadcast_to(np.asarray(d_ned_m, float), (n, 3))
        r = earth.geodetic_to_ecef(lat, lon, alt) + np.einsum("nij,nj->ni", earth.C_ne(lat, lon), d)
        lat, lon, alt = earth.ecef_to_geodetic(r)
    if d_v_mps is not None:
        v = v + d_v_mps
    r_, p_, y_ = (truth[c].to_numpy() + d for c, d in zip(("roll_rad", "pitch_rad", "yaw_rad"), d_rpy_rad))
    q = np.asarray(quat_from_euler(r_, p_, y_)) if any(d_rpy_rad) else truth[["qw", "qx", "qy", "qz"]].to_numpy()
    if eps_rad is not None:
        q = quat_mult(rotvec_to_quat(np.asarray(eps_rad, float)), q)
    sol = NavSolution(truth["t_s"].to_numpy(), np.array(lat, float), np.array(lon, float),
                      np.array(alt, float), np.array(v, float), np.array(q, float))
    for x in (sol.lat_rad, sol.lon_rad, sol.alt_m, sol.v_n_mps, sol.q_nb):
        x[:ROW0] = np.nan
    return sol


def _run(truth, solutions, sigmas=None, mode=None, covariances=None):
    n = len(truth)
    sigmas = sigmas or {p: np.full((n, 9), np.nan) for p in solutions}
    return NavRun(truth["t_s"].to_numpy(), ROW0, solutions, sigmas, None, None, None, None,
                  np.zeros(0), np.zeros(0), covariances or {}, mode)


def _score(truth, run, outages=()):
    return score_run(truth, run, outages, mission="maneuvering", aircraft="c172x", imu="test", seed=7)


def test_contract_keys_offsets_and_durations(truth):
    """+10 m north on one platform, +0.5 deg roll on another, perfect elsewhere: exact figures,
    exactly the contract's keys, per-mode durations that add up to the scored time."""
    sols = {"gnss_damped": _solution(truth, d_ned_m=(10.0, 0.0, 0.0)),
            "schuler": _solution(truth, d_rpy_rad=(math.radians(0.5), 0.0, 0.0)),
            "ekf": _solution(truth)}
    s = _score(truth, _run(truth, sols))
    assert TOP_KEYS <= set(s) <= TOP_KEYS | OPTIONAL_TOP_KEYS
    assert s["platforms"] == ["schuler", "gnss_damped", "ekf"]          # the contract's order
    assert (s["mission"], s["aircraft"], s["imu"], s["seed"]) == ("maneuvering", "c172x", "test", 7)
    labels = set(truth["mode"].astype(str).iloc[ROW0:])
    assert set(s["modes"]) == labels and len(labels) >= 4
    for per in list(s["modes"].values()) + [s["overall"]]:
        assert set(per) == set(s["platforms"])
        for p, e in per.items():
            assert set(e) == ENTRY_KEYS, p
            assert all(isinstance(v, float) and math.isfinite(v) for v in e.values()), (p, e)
    o = s["overall"]
    assert o["gnss_damped"]["pos_h_rms_m"] == pytest.approx(10.0, abs=1e-6)
    assert o["gnss_damped"]["pos_h_max_m"] == pytest.approx(10.0, abs=1e-6)
    assert o["gnss_damped"]["pos_v_max_m"] < 1e-6 and o["gnss_damped"]["roll_max_deg"] < 1e-6
    for m in s["modes"]:
        assert s["modes"][m]["gnss_damped"]["pos_h_rms_m"] == pytest.approx(10.0, abs=1e-6)
        assert s["modes"][m]["schuler"]["roll_rms_deg"] == pytest.approx(0.5, abs=1e-9)
    assert o["schuler"]["roll_p95_deg"] == pytest.approx(0.5, abs=1e-9)
    assert o["schuler"]["pitch_max_deg"] < 1e-9 and o["schuler"]["heading_max_deg"] < 1e-9
    assert o["schuler"]["pos_h_max_m"] < 1e-6 and o["ekf"]["vel_max_mps"] == 0.0
    # durations: every mode's seconds add up to the scored time, within one sample
    t = truth["t_s"].to_numpy()
    dt = float(np.median(np.diff(t)))
    for p in s["platforms"]:
        total = sum(s["modes"][m][p]["duration_s"] for m in s["modes"])
        assert total == pytest.approx(t[-1] - t[ROW0], abs=dt)
        assert total == pytest.approx(o[p]["duration_s"], abs=1e-9)
    # no master: no mode detection, no covariance: no NEES; the JSON is plain JSON
    assert s["mode_detection"] is None and s["nees"] == {} and s["outages"] == []
    json.loads(json.dumps(s, allow_nan=False))
    text = format_score(s)
    assert "all" in text and all(p in text for p in s["platforms"])


def test_outage_drift_linear_growth(truth):
    """Horizontal error growing at 1 m/s from t = 100 s: 10/30/60/120 m after an outage starting
    there; null beyond the outage's duration or the flight's end."""
    t = truth["t_s"].to_numpy()
    ramp = np.maximum(t - 100.0, 0.0)
    d = np.column_stack([0.6 * ramp, -0.8 * ramp, 0.0 * ramp])     # 1 m/s, heading south-east
    s = _score(truth, _run(truth, {"schuler": _solution(truth, d_ned_m=d + [3.0, 4.0, 0.0]),
                                   "ekf": _solution(truth)}),
               outages=[(100.0, 150.0), (600.0, 50.0), (t[-1] - 15.0, 100.0)])
    o = s["outages"]
    assert [(x["start_s"], x["duration_s"]) for x in o] == [(100.0, 150.0), (600.0, 50.0), (t[-1] - 15.0, 100.0)]
    for x in o:
        assert set(x) == {"start_s", "duration_s", "drift_h_m"}
        assert set(x["drift_h_m"]) == {"schuler", "ekf"}
        assert list(x["drift_h_m"]["schuler"]) == ["10", "30", "60", "120"]
    got = o[0]["drift_h_m"]["schuler"]
    for k, v in got.items():
        assert v == pytest.approx(float(k), abs=1e-6), got      # from the 5 m error at the start
    assert o[0]["drift_h_m"]["ekf"] == pytest.approx({"10": 0.0, "30": 0.0, "60": 0.0, "120": 0.0}, abs=1e-9)
    assert o[1]["drift_h_m"]["schuler"]["10"] == pytest.approx(10.0, abs=1e-6)
    assert o[1]["drift_h_m"]["schuler"]["60"] is None and o[1]["drift_h_m"]["schuler"]["120"] is None
    assert o[2]["drift_h_m"]["schuler"]["10"] == pytest.approx(10.0, abs=1e-6)
    assert o[2]["drift_h_m"]["schuler"]["30"] is None              # after the flight's end


def test_outage_drift_from_a_hand_over(truth):
    """A platform re-seeded 2.5 s into an outage (self_damped takes the ekf's state): a 500 m
    error that drops to 1 m at the hand-over and then grows at 1 m/s drifts 10 - 2.5 m by 10 s,
    not the 490 m jump; a platform without a hand-over is measured from the start as before."""
    t = truth["t_s"].to_numpy()
    t_h = 102.5
    k_h = int(np.searchsorted(t, t_h, side="right"))        # first sample after the hand-over
    n_err = np.where(t <= t_h, 500.0, 1.0 + (t - t[k_h]))
    d = np.column_stack([n_err, 0.0 * t, 0.0 * t])
    run = _run(truth, {"self_damped": _solution(truth, d_ned_m=d), "schuler": _solution(truth, d_ned_m=d)})
    run.info = {"handovers_s": {"self_damped": [t_h]}}
    o = _score(truth, run, outages=[(100.0, 60.0)])["outages"][0]["drift_h_m"]
    assert o["self_damped"]["10"] == pytest.approx(110.0 - t[k_h], abs=1e-6)
    assert o["self_damped"]["60"] == pytest.approx(160.0 - t[k_h], abs=1e-6)
    assert o["schuler"]["10"] == pytest.approx(500.0 - (1.0 + 110.0 - t[k_h]), abs=1e-6)


def _random_cov(rng):
    """A 9x9 covariance over [dr m, dv m/s, eps rad] with realistic scales and correlations."""
    s = np.array([3.0, 3.0, 5.0, 0.1, 0.1, 0.15, 1e-3, 1e-3, 5e-3])
    A = rng.standard_normal((9, 9))
    C = A @ A.T + 9.0 * np.eye(9)
    R = C / np.sqrt(np.outer(np.diag(C), np.diag(C)))
    return R * np.outer(s, s)


def test_nees_of_gaussian_errors_near_dof(truth):
    """Errors drawn N(0, P) at 2000 epochs: mean NEES 9 (dof) within 5 standard errors; a
    covariance 4x too small reads about 36."""
    rng = np.random.default_rng(20)
    n = len(truth)
    rows = np.linspace(ROW0 + 10, n - 1, 2000).astype(int)
    P = _random_cov(rng)
    e = rng.standard_normal((rows.size, 9)) @ np.linalg.cholesky(P).T
    d_pos, d_vel, eps = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    d_pos[rows], d_vel[rows], eps[rows] = e[:, :3], e[:, 3:6], e[:, 6:]
    sol = _solution(truth, d_ned_m=d_pos, d_v_mps=d_vel, eps_rad=eps)
    t = truth["t_s"].to_numpy()[rows]
    cov = {"ekf": {"t_s": t, "P": np.broadcast_to(P, (rows.size, 9, 9)).copy()},
           "scalar": {"t_s": t, "P": np.broadcast_to(P / 4.0, (rows.size, 9, 9)).copy()}}
    s = _score(truth, _run(truth, {"ekf": sol, "scalar": sol}, covariances=cov))
    assert set(s["nees"]) == {"ekf", "scalar"}
    assert s["nees"]["ekf"] == pytest.approx(9.0, abs=5 * math.sqrt(2 * 9 / rows.size))
    assert s["nees"]["scalar"] == pytest.approx(36.0, rel=0.06)
    c = s["consistency"]["nees"]["ekf"]
    assert c["n"] == rows.size and c["dof"] == 9
    assert all(v > 0.99 for v in c["inside_3sigma"].values()), c["inside_3sigma"]


def test_mode_detection_and_sigma_consistency(truth):
    """The master's classes against MASTER_MODE_MAPPING: seconds per (truth label, class) and
    the accuracy; the share inside 3 sigma of a 10 m north error: 0 with sigma_n 3 m, 1 with
    sigma_e 1 m (east error 0) and for the roll; no key where the sigma is NaN."""
    n = len(truth)
    labels = truth["mode"].astype(str).to_numpy()
    mapped = np.where(np.isin(labels, ["turn", "maneuver"]), "maneuver", "smooth")
    mode = mapped.astype(object)
    wrong = np.zeros(n, bool)
    wrong[ROW0 + 1000:ROW0 + 3000] = True                # 10 s called "ground"
    mode[wrong] = "ground"
    mode[:ROW0] = "none"
    sig = np.full((n, 9), np.nan)
    sig[:, 6], sig[:, 7] = 3.0, 1.0
    sig[:, 0] = math.radians(0.1)
    sols = {"gnss_damped": _solution(truth, d_ned_m=(10.0, 0.0, 0.0)), "master": _solution(truth)}
    s = _score(truth, _run(truth, sols, sigmas={"gnss_damped": sig, "master": sig}, mode=mode.astype(str)))
    md = s["mode_detection"]
    assert set(md) == {"accuracy", "confusion"}
    t = truth["t_s"].to_numpy()
    scored = t[-1] - t[ROW0] + (t[1] - t[0])
    assert md["accuracy"] == pytest.approx(1.0 - 10.0 / scored, abs=1e-9)
    assert set(md["confusion"]) == set(s["modes"])
    for m, row in md["confusion"].items():
        assert list(row)[:3] == ["smooth", "maneuver", "ground"]
        assert sum(row.values()) == pytest.approx(s["modes"][m]["master"]["duration_s"], abs=1e-9)
    assert sum(r["ground"] for r in md["confusion"].values()) == pytest.approx(10.0, abs=1e-9)
    inside = s["consistency"]["inside_3sigma"]["all"]
    assert inside["gnss_damped"]["n"] == 0.0 and inside["gnss_damped"]["e"] == 1.0
    assert inside["gnss_damped"]["roll"] == 1.0 and inside["master"]["n"] == 1.0
    assert set(inside["gnss_damped"]) == {"roll", "n", "e"}            # only the finite sigmas


def test_truth_at_rows_and_between(truth):
    t = truth["t_s"].to_numpy()
    k = np.array([ROW0, ROW0 + 1, len(t) - 1])
    at = truth_at(truth, t[k])
    for c in ("lat_rad", "alt_m", "vn_mps", "qx", "roll_rad", "yaw_rad"):
        np.testing.assert_array_equal(at[c].to_numpy(), truth[c].to_numpy()[k])
    assert list(at["mode"]) == list(truth["mode"].astype(str).to_numpy()[k])
    mid = truth_at(truth, 0.5 * (t[k[:2]] + t[k[:2] + 1]))
    v = truth["alt_m"].to_numpy()
    np.testing.assert_allclose(mid["alt_m"], 0.5 * (v[k[:2]] + v[k[:2] + 1]), rtol=0, atol=1e-9)
    assert np.isnan(truth_at(truth, [t[-1] + 1.0])["lat_rad"].iloc[0])


@pytest.mark.parametrize("args, message", [
    (["--outage", "300-60"], "START:DURATION"),
    (["--outage", "300:0"], "duration"),
    (["--imu", "navigation-grade"], "book-mems, consumer-mems"),
    (["--gnss", "dgps"], "sbas, single, rtk"),
    (["--nav-rate", "30"], "--nav-rate: 30 Hz is not the run's IMU rate 200 Hz divided by a whole number"),
    (["--nav-rate", "400"], "--nav-rate: 400 Hz is not the run's IMU rate 200 Hz"),
    (["--nav-rate", "fast"], "--nav-rate: 'fast' is not a rate (allowed: HZ"),
    (["--nav-rate", "0"], "--nav-rate: 0 Hz is out of range (allowed: > 0 Hz)"),
])
def test_run_bad_input_exits_2(args, message, capsys, tmp_path):
    rc = cli.main(["run", "missions/maneuvering.toml", "--out", str(tmp_path / "r"), *args])
    assert rc == cli.EXIT_BAD_INPUT
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.fixture(scope="module")
def end_to_end(flights, tmp_path_factory):
    """One `testbed run --json` with the defaults (book-mems, single, seed 1) and an outage; the
    mission has no turbulence, so the flight is the session's seed-0 truth, from the cache."""
    flights.get("maneuvering")
    out = tmp_path_factory.mktemp("run") / "maneuvering"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["run", "missions/maneuvering.toml", "--outage", "300:60", "--json",
                       "--out", str(out)])
    return rc, buf.getvalue(), out


def test_end_to_end_json_and_files(end_to_end):
    rc, text, out = end_to_end
    assert rc == 0
    s = json.loads(text)
    assert s == json.loads((out / "score.json").read_text())
    assert TOP_KEYS <= set(s) <= TOP_KEYS | OPTIONAL_TOP_KEYS
    assert (s["mission"], s["aircraft"], s["imu"], s["seed"]) == ("maneuvering", "c172x", "book-mems", 1)
    for p in s["platforms"]:
        for m in s["modes"]:
            assert set(s["modes"][m][p]) == ENTRY_KEYS
        assert all(v is not None and math.isfinite(v) for v in s["overall"][p].values()), p
    assert [(o["start_s"], o["duration_s"]) for o in s["outages"]] == [(300.0, 60.0)]
    assert all(o["drift_h_m"][p]["10"] is not None for o in s["outages"] for p in s["platforms"])
    assert s["platforms"] == [p for p in PLATFORMS if p in s["platforms"]]
    nav = pd.read_parquet(out / "nav.parquet")
    for p in s["platforms"]:
        for c in ("lat_rad", "vd_mps", "qz", "yaw_rad", "sigma_roll_rad", "sigma_d_m"):
            assert f"{p}.{c}" in nav.columns
    for f in ("errors.png", "modes.png", "summary.png"):
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob("satellites.*"))          # a PV receiver: no satellites figure
    assert s["platforms"] == PLATFORMS
    assert "master.mode" in nav.columns
    md = s["mode_detection"]
    assert md is not None and 0.0 <= md["accuracy"] <= 1.0
    # the master is scored like every platform; its horizontal error over the flight, most of
    # it from coasting book-mems through the 60 s outage: measured 63.1 m RMS (445 m at the
    # outage's end; ekf 51.0 m, scalar 38.6 m), bound 1.25x
    assert s["overall"]["master"]["pos_h_rms_m"] < 79.0


def test_nav_table_decimation(truth):
    """nav.parquet's rows at a stride: every stride-th full-rate row itself, from the first,
    the last the full-rate row at its time; mode and sigmas along; stride 1 the full table."""
    from testbed.pipeline import nav_table
    n = len(truth)
    sig = {p: np.random.default_rng(3).random((n, 9)) for p in ("ekf", "schuler")}
    mode = np.where(np.arange(n) < n // 2, "smooth", "maneuver")
    run = _run(truth, {"ekf": _solution(truth, d_ned_m=(3.0, -1.0, 2.0)),
                       "schuler": _solution(truth, d_rpy_rad=(0.01, 0.0, -0.02))}, sig, mode)
    full = nav_table(run)
    assert len(full) == n
    for stride in (20, 7):
        dec = nav_table(run, stride)
        assert len(dec) == -(-n // stride) and list(dec.columns) == list(full.columns)
        np.testing.assert_array_equal(dec["t_s"].to_numpy(), truth["t_s"].to_numpy()[::stride])
        for k, r in ((0, 0), (len(dec) - 1, (len(dec) - 1) * stride), (ROW0 // stride + 1,
                                                                          (ROW0 // stride + 1) * stride)):
            a, b = dec.iloc[k], full.iloc[r]
            for c in full.columns:
                if c == "master.mode":
                    assert a[c] == b[c]
                else:
                    np.testing.assert_array_equal(a[c], b[c], err_msg=f"{c} row {k}")
        assert dec["master.mode"].iloc[-1] == "maneuver" and dec["master.mode"].iloc[0] == "smooth"
        assert dec["ekf.lat_rad"].dtype == np.float64 and dec["ekf.sigma_n_m"].dtype == np.float32
        assert np.isnan(dec["ekf.lat_rad"].iloc[0]) and np.isfinite(dec["ekf.lat_rad"].iloc[-1])


def test_nav_stride():
    """IMU samples per nav.parquet row: the default 10 Hz, or the highest rate below it that
    divides the IMU rate; full; an explicit rate exactly or an error naming the option."""
    from testbed.errors import InputError
    from testbed.pipeline import nav_stride
    assert [nav_stride(r) for r in (200.0, 250.0, 75.0, 50.0, 1000.0, 8.0)] == [20, 25, 8, 5, 100, 1]
    assert nav_stride(200.0, "full") == nav_stride(200.0, None) == 1
    assert nav_stride(200.0, 50.0) == 4 and nav_stride(200.0, 200.0) == 1
    with pytest.raises(InputError, match="--nav-rate: 30 Hz is not the run's IMU rate 200 Hz"):
        nav_stride(200.0, 30.0)


def test_climb_outage_air_data_holds_the_lateral_velocity(end_to_end):
    """The end-to-end run's 60 s outage (300:60) falls in maneuvering's climb, where the ekf
    takes no zero-sideslip update with GNSS (P-factor sideslip) but does in the outage, its
    claim widened (EkfPlatform sideslip_climb_sigma_mps, _tau_s): book-mems seed 1, the ekf's
    drift at 60 s 17 m (443 m without it), and the wind it keeps through the outage's end
    0.19 m/s RMS in steady flight, all inside 3 sigma (1.54 m/s, 77 %, without it: the
    velocity error went into the wind at GNSS return)."""
    s = json.loads(end_to_end[1])
    assert s["outages"][0]["drift_h_m"]["ekf"]["60"] < 35.0
    w = s["wind"]["ekf"]
    assert w["rms_mps"] < 0.4 and w["inside_3sigma"] > 0.95
    assert s["nees"]["ekf"] < 12.0


def test_nav_parquet_rate(end_to_end):
    """testbed run writes nav.parquet at 10 Hz by default: every 20th IMU row of 200 Hz from
    the first, the rate and stride in its schema metadata; the stream reads it."""
    import pyarrow.parquet as pq

    from testbed.stream.source import load_run
    _, _, out = end_to_end
    nav = pd.read_parquet(out / "nav.parquet")
    imu = pd.read_parquet(out / "imu.parquet")
    np.testing.assert_array_equal(nav["t_s"].to_numpy(), imu["t_s"].to_numpy()[::20])
    meta = pq.read_schema(out / "nav.parquet").metadata
    assert (meta[b"nav_rate_hz"], meta[b"nav_stride"], meta[b"imu_rate_hz"]) == (b"10", b"20", b"200")
    assert int(meta[b"row0"]) > 0
    assert load_run(out).nav_stride == 20


def test_long_flight_truth_is_let_go_while_navigating(end_to_end, flights, monkeypatch, tmp_path):
    """A long flight's truth (here any: the threshold at 0) is not held while the navigator
    runs; its scoring columns are read again from the cache: the same score and files."""
    from testbed import pipeline
    from testbed.io.rundir import read_truth
    from testbed.scoring import SCORED_TRUTH_COLS
    _, text, out = end_to_end
    monkeypatch.setattr(pipeline, "_RELEASE_TRUTH_B", 0)
    r = pipeline.run_mission("missions/maneuvering.toml", outages=["300:60"], seed=1)
    assert r.score == json.loads(text)
    assert r.run.dtheta_rad is None and r.run.yaw_ref is None        # nothing after reads them
    assert list(r.truth.columns) == list(SCORED_TRUTH_COLS)
    want, _ = flights.get("maneuvering")
    pd.testing.assert_frame_equal(r.truth, want[list(SCORED_TRUTH_COLS)])
    pd.testing.assert_frame_equal(r.full_truth(), want)
    pipeline.write_run(r, tmp_path / "long")
    pd.testing.assert_frame_equal(read_truth(tmp_path / "long")[0], want)
    for f in ("nav.parquet", "score.json", "imu.parquet"):
        assert (tmp_path / "long" / f).read_bytes() == (out / f).read_bytes(), f


def test_run_directory_holds_truth_and_streams(end_to_end, flights):
    """What the run saw is in its directory: the truth (as testbed fly writes it) and the sensed
    streams (as testbed sense writes them), the GNSS stream with the outage applied."""
    from testbed.io.rundir import read_truth
    _, _, out = end_to_end
    truth, meta = read_truth(out)
    want, _ = flights.get("maneuvering")
    pd.testing.assert_frame_equal(truth, want)
    imu = pd.read_parquet(out / "imu.parquet")
    assert np.array_equal(imu["t_s"].to_numpy(), truth["t_s"].to_numpy())
    gnss = pd.read_parquet(out / "gnss.parquet")
    during = gnss[(gnss["t_s"] >= 300.0) & (gnss["t_s"] < 360.0)]
    assert len(during) == 60 and (during["fix_type"] == 0).all() and during["lat_rad"].isna().all()
    assert (gnss.loc[gnss["t_s"] < 300.0, "fix_type"] == 3).mean() > 0.9
    assert {"imu", "gnss", "baro"} <= set(json.loads((out / "errors.json").read_text()))


def test_demo_prints_the_table(capsys, tmp_path):
    """The demo: testbed run on maneuvering, c172x, book-mems, single GNSS, seed 1."""
    rc = cli.main(["demo", "--out", str(tmp_path / "demo")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert out.startswith("maneuvering on c172x, IMU book-mems, seed 1")
    assert "mode detection: accuracy" in out
    assert out.rstrip().splitlines()[-1] == cli.DEMO_NOTE and "kilometres" in cli.DEMO_NOTE
    assert (tmp_path / "demo" / "summary.png").exists()
    s = json.loads((tmp_path / "demo" / "score.json").read_text())
    assert s["imu"] == "book-mems" and s["seed"] == 1 and s["outages"] == []


def test_errors_figure_shows_the_best_and_clips_the_predicted_sigma():
    """errors.png shows the master and the two platforms with the smallest overall horizontal
    RMS (all with --all-platforms); a platform's predicted 3-sigma far above every error does
    not set the panel's range (the errors do), so 1-degree errors are not squeezed flat."""
    from testbed.plots import errors_figure, shown_platforms
    overall = {"schuler": {"pos_h_rms_m": 6e4}, "self_damped": {"pos_h_rms_m": 7e3},
               "gnss_damped": {"pos_h_rms_m": 15.0}, "ekf": {"pos_h_rms_m": 1.74},
               "scalar": {"pos_h_rms_m": float("nan")}, "master": {"pos_h_rms_m": 1.70}}
    names = list(overall)
    assert shown_platforms(overall, names) == ["gnss_damped", "ekf", "master"]       # NaN ranks last
    assert shown_platforms(overall, names, all_platforms=True) == names
    assert shown_platforms({k: v for k, v in overall.items() if k != "master"}, names[:-1]) == [
        "self_damped", "gnss_damped", "ekf"]
    n = 2000
    t = np.arange(n) * 0.1
    rng = np.random.default_rng(3)
    from testbed.scoring import MAGNITUDES
    errs = {p: {k: np.abs(rng.normal(0.0, 1.0, n)) * (2.0 if p == "ekf" else 1.0) for k in MAGNITUDES}
            for p in ("ekf", "master")}
    sig = np.full((n, 9), np.radians(25.0))             # a 3-sigma of 75 deg against errors of ~3 deg
    sig[:, 3:] = 100.0
    fig = errors_figure(t, errs, {"ekf": sig}, np.array(["cruise"] * n))
    assert len(MAGNITUDES) == len(fig.axes) == 6
    panels = np.array(fig.axes).reshape(3, 2).T.ravel()          # attitude left, velocity/position right
    for ax, k in zip(panels, MAGNITUDES):
        top = max(errs[p][k].max() for p in errs)
        lo, hi = ax.get_ylim()
        assert ax.get_yscale() == "linear" and lo == 0.0 and hi == pytest.approx(top * 1.05)
        assert sum(line.get_linestyle() == "--" for line in ax.get_lines()) == 1      # the band is drawn, clipped
