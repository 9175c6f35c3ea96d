"""Satellite-level GNSS (issue 15): ephemerides against gnss-lib-py, the bundled navigation file,
signals, airframe masking in a bank, the receiver solution, fault exclusion, the tight-coupling
interface and the RINEX export read back by georinex.  Synthetic truths (no flight): seconds."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from testbed import earth
from testbed.errors import InputError
from testbed.rotations import quat_from_euler
from testbed.sensors.gnss_sat import SAT_SPECS, load_nav, simulate_satellite_gnss
from testbed.sensors.gnss_sat import interface, receiver, signals
from testbed.sensors.gnss_sat.ephemeris import (C_MPS, FIELDS, klobuchar_s, read_rinex_nav, sat_state,
                                                select, write_rinex_nav)
from testbed.sensors.gnss_sat.nominal import NOMINAL_FILE, write_nominal
from testbed.sensors.gnss_sat.spec import AntennaSpec, SatGnssSpec, Shadow, load_antenna, parse_antenna

DATA = Path(__file__).parent / "data" / "gnss_sat"
LAT, LON, ALT = math.radians(47.1), math.radians(8.0), 1500.0


def synthetic_truth(duration_s=120.0, rate_hz=10.0, roll_deg=None, heading_deg=0.0, speed=55.0):
    """A straight level flight north-ish at 55 m/s: the antenna model needs position, velocity,
    attitude and body rates only.  ``roll_deg(t)`` gives the bank (attitude only)."""
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    hd = math.radians(heading_deg)
    vn, ve = speed * math.cos(hd), speed * math.sin(hd)
    R_N, R_E = earth.radii(LAT)
    lat = LAT + vn * t / (R_N + ALT)
    lon = LON + ve * t / ((R_E + ALT) * math.cos(LAT))
    roll = np.radians(roll_deg(t)) if roll_deg else np.zeros_like(t)
    q = quat_from_euler(roll, np.zeros_like(t), np.full_like(t, hd))
    z = np.zeros_like(t)
    return pd.DataFrame({"t_s": t, "lat_rad": lat, "lon_rad": lon, "alt_m": ALT + z, "vn_mps": vn + z,
                         "ve_mps": ve + z, "vd_mps": z, "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2],
                         "qz": q[:, 3], "wx_radps": z, "wy_radps": z, "wz_radps": z})


def horizontal_errors(pv, truth, lever=(0.0, 0.0, 0.0)):
    ant = signals.antenna_truth(truth, pv["t_s"].to_numpy(float), lever)
    R_N, R_E = earth.radii(ant.lat)
    dn = (pv["lat_rad"].to_numpy() - ant.lat) * (R_N + ant.alt)
    de = (pv["lon_rad"].to_numpy() - ant.lon) * (R_E + ant.alt) * np.cos(ant.lat)
    dd = -(pv["alt_m"].to_numpy() - ant.alt)
    return dn, de, dd


# ---------------------------------------------------------------------------- ephemeris
def test_satellite_states_match_gnss_lib_py_to_1cm_and_1mmps():
    nav = read_rinex_nav(NOMINAL_FILE)
    ref = json.loads((DATA / "reference_gnss_lib_py.json").read_text())
    assert len(ref["states"]) == 672
    dp, dv, dc = [], [], []
    for s in ref["states"]:
        j = np.flatnonzero((nav.sat == s["sat"]) & (nav["toe"] == s["toe_sow"]))
        assert j.size == 1
        st = sat_state(nav, j, np.array([s["sow"]]))
        clock = st.clock_s[0] * C_MPS + (nav["iodc"][j[0]] * C_MPS if s["sat"][0] == "E" else 0.0)
        dp.append(np.max(np.abs(st.pos_m[0] - s["pos_m"])))
        dv.append(np.max(np.abs(st.vel_mps[0] - s["vel_mps"])))
        dc.append(abs(clock - s["clock_m"]))
    assert max(dp) <= 0.01 and max(dv) <= 1e-3 and max(dc) <= 1e-3
    assert max(dp) > 0.0            # a real comparison (their harmonic-term iteration differs by mm)


def test_velocity_and_clock_drift_are_the_derivatives_and_records_join():
    nav = read_rinex_nav(NOMINAL_FILE)
    sats = nav.satellites
    t0 = 3 * 86400.0 + 5 * 3600.0                  # a record boundary (toe 04:00 / 06:00)
    r1, r2 = select(nav, sats, np.array([t0 - 1.0]))[0], select(nav, sats, np.array([t0 + 1.0]))[0]
    assert np.all(r1 != r2)
    a, b = sat_state(nav, r1, t0), sat_state(nav, r2, t0)
    assert np.max(np.abs(a.pos_m - b.pos_m)) < 1e-3 and np.max(np.abs(a.clock_s - b.clock_s)) * C_MPS < 1e-3
    h = 0.05
    p1, p2 = sat_state(nav, r1, t0 - h), sat_state(nav, r1, t0 + h)
    assert np.max(np.abs((p2.pos_m - p1.pos_m) / (2 * h) - a.vel_mps)) < 1e-3
    assert np.max(np.abs((p2.clock_s - p1.clock_s) / (2 * h) - a.clock_drift_sps)) * C_MPS < 1e-6
    r = np.linalg.norm(a.pos_m, axis=1)
    gps = np.char.startswith(np.asarray(sats), "G")
    assert np.all(np.abs(r[gps] - 26559.7e3) < 450e3) and np.all(np.abs(r[~gps] - 29599.8e3) < 100e3)


def test_bundled_navigation_file_rebuilds_byte_identical_and_round_trips(tmp_path):
    p = write_nominal(tmp_path / "nav.rnx")
    assert p.read_bytes() == NOMINAL_FILE.read_bytes()
    nav = read_rinex_nav(NOMINAL_FILE)
    assert len(nav.satellites) == 48 and len(nav.sat) == 48 * 12
    assert nav.span_s() == (3 * 86400.0 - 7200.0, 4 * 86400.0)
    back = read_rinex_nav(write_rinex_nav(tmp_path / "again.rnx", nav))
    for f in FIELDS:
        np.testing.assert_allclose(back[f], nav[f], rtol=1e-11, atol=1e-20)
    assert read_rinex_nav(NOMINAL_FILE, "G").satellites == [f"G{k:02d}" for k in range(1, 25)]


def test_bad_navigation_file_is_named(tmp_path):
    p = tmp_path / "x.rnx"
    p.write_text("not rinex\n")
    with pytest.raises(InputError, match=r"x\.rnx: line 1: not a RINEX 3 navigation file"):
        read_rinex_nav(p)


def test_epoch_mapping_keeps_the_time_of_day():
    nav = load_nav(SAT_SPECS["satellites"])
    m = signals.epoch_mapping(nav, 2400, 302400.0, 0.0, 3600.0)
    assert m["shift_s"] == 0.0 and m["whole_days"] and m["gps_sow_s"] == 302400.0
    m = signals.epoch_mapping(nav, 2300, 100000.0 + 86400.0, 0.0, 3600.0)
    assert m["whole_days"] and m["shift_s"] % 86400.0 == 0.0 and m["gps_sow_s"] % 86400.0 == 100000.0 % 86400.0
    m = signals.epoch_mapping(nav, 2400, 3 * 86400.0 + 23.5 * 3600.0, 0.0, 2 * 3600.0)
    assert m["whole_days"] and m["shift_s"] == 86400.0          # into the previous evening's records
    m = signals.epoch_mapping(nav, 2400, 3 * 86400.0 + 21 * 3600.0, 0.0, 4 * 3600.0)  # past the file's end
    assert not m["whole_days"] and m["t0_ref_s"] + 4 * 3600.0 == nav.span_s()[1]
    with pytest.raises(InputError, match="longer than the span"):
        signals.epoch_mapping(nav, 2400, 302400.0, 0.0, 30 * 3600.0)


def test_atmosphere_models():
    # zenith Saastamoinen at sea level ~2.4 m, less with height; mapping ~ 1/sin(el)
    z0, z3 = tropo_z = signals.tropo_zenith_m(np.array([0.0, 3000.0]), LAT)
    assert 2.2 < z0 < 2.6 and 0.6 * z0 < z3 < 0.75 * z0, tropo_z
    assert signals.tropo_mapping(math.radians(90.0)) == pytest.approx(1.0, abs=2e-3)
    assert 9.0 < signals.tropo_mapping(math.radians(5.0)) < 11.5
    nav = load_nav(SAT_SPECS["satellites"])
    day = klobuchar_s(nav.ion_alpha, nav.ion_beta, LAT, LON, 0.0, math.pi / 2, 14 * 3600.0 - LON / math.pi * 43200)
    night = klobuchar_s(nav.ion_alpha, nav.ion_beta, LAT, LON, 0.0, math.pi / 2, 2 * 3600.0)
    assert night * C_MPS == pytest.approx(5e-9 * C_MPS * (1 + 16 * (0.53 - 0.5) ** 3), rel=1e-6)
    assert 2.0 < day * C_MPS < 15.0
    low = klobuchar_s(nav.ion_alpha, nav.ion_beta, LAT, LON, 0.0, math.radians(5.0), 2 * 3600.0)
    F = lambda e_sc: 1 + 16 * (0.53 - e_sc) ** 3  # noqa: E731  (obliquity factor, E in semicircles)
    assert low / night == pytest.approx(F(5 / 180) / F(0.5), rel=1e-9)


def test_receiver_clock_follows_its_allan_coefficients():
    spec = SatGnssSpec(clock_h0=2e-19, clock_h_2=2e-20)
    b, d = signals.receiver_clock(np.random.default_rng(3), 200001, 1.0, spec)
    Q = signals.clock_q(1.0, spec.clock_h0, spec.clock_h_2)
    wd = np.diff(d)
    wb = np.diff(b) - d[:-1]
    assert np.var(wd) == pytest.approx(Q[1, 1], rel=0.03)
    assert np.var(wb) == pytest.approx(Q[0, 0], rel=0.03)
    assert np.mean(wb * wd) == pytest.approx(Q[0, 1], rel=0.1)
    assert abs(b[0]) <= spec.clock_bias0_max_s


# ---------------------------------------------------------------------------- receiver and masking
@pytest.fixture(scope="module")
def open_sky():
    truth = synthetic_truth(300.0, rate_hz=2.0)
    pv, obs = simulate_satellite_gnss(truth, SAT_SPECS["satellites"], np.random.default_rng(7))
    return truth, pv, obs


def spp_samples(spec, n_runs=40, seed=100):
    """(dn, de, dd, pv rows) of the first epoch of n_runs independent 10-s runs, their starts
    spread over the day (independent geometry, atmosphere and error draws)."""
    truth = synthetic_truth(10.0, rate_hz=2.0)
    rows, errs = [], []
    for i in range(n_runs):
        sow = 3 * 86400.0 + i * 86400.0 / n_runs
        pv, _ = simulate_satellite_gnss(truth, spec, np.random.default_rng(seed + i), gps_sow_s=sow)
        dn, de, dd = horizontal_errors(pv.iloc[:1], truth)
        rows.append(pv.iloc[0])
        errs.append((dn[0], de[0], dd[0]))
    return np.array(errs), pd.DataFrame(rows)


def test_open_sky_solution_within_published_single_frequency_figures():
    """Single-frequency code solutions in open sky, 40 independent epochs over the day:
    horizontal 95 % of a few metres (GPS SPS PS 2008, section 3.8: <= 9 m horizontal 95 %,
    global average, for a single-frequency receiver's position; measured SPS figures are
    2-4 m), GPS + Galileo better than GPS alone; the receiver's own sigmas describe its
    errors (RMS of error / sigma within 0.5..1.6 per axis)."""
    out = {}
    for name in ("satellites", "satellites-gps"):
        e, pv = spp_samples(SAT_SPECS[name])
        assert (pv["fix_type"] == 3).all()
        h = np.hypot(e[:, 0], e[:, 1])
        out[name] = np.percentile(h, 95)
        assert 0.8 < out[name] < 9.0, (name, out[name])
        z = e / pv[["sigma_n_m", "sigma_e_m", "sigma_d_m"]].to_numpy(float)
        assert np.all((np.sqrt(np.mean(z**2, axis=0)) > 0.5) & (np.sqrt(np.mean(z**2, axis=0)) < 1.6)), z
    assert out["satellites"] < out["satellites-gps"]


def test_open_sky_stream(open_sky):
    truth, pv, obs = open_sky
    assert (pv["fix_type"] == 3).all() and pv["num_sats"].min() >= 10
    assert pv["hdop"].between(0.5, 1.5).all()
    v_err = pv[["vn_mps", "ve_mps", "vd_mps"]].to_numpy() - truth[["vn_mps", "ve_mps", "vd_mps"]].to_numpy()[::2]
    assert np.percentile(np.linalg.norm(v_err, axis=1), 95) < 0.2
    assert list(pv.columns) == ["t_s", "t_avail_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps",
                                "vd_mps", "fix_type", "num_sats", "hdop", "vdop", "sigma_n_m", "sigma_e_m",
                                "sigma_d_m", "glitch"]
    assert (pv["t_avail_s"] - pv["t_s"]).round(9).eq(0.11).all()


def test_obs_table_schema_and_interface_model(open_sky):
    """The interface's measurement model reproduces the corrected observables at the true
    antenna state and clock, to within what the broadcast models leave (the truth columns)."""
    from testbed.io.gnss_obs import GNSS_OBS_COLS
    truth, pv, obs = open_sky
    assert list(obs.columns) == GNSS_OBS_COLS
    assert obs["visible"].all() and not (obs["tracked"] & obs["masked"]).any()
    oa = interface.obs_arrays(obs)
    ant = signals.antenna_truth(truth, oa.t_s, (0.0, 0.0, 0.0))
    clock = obs.groupby("t_s")["true_rx_clock_m"].first().to_numpy()
    drift = obs.groupby("t_s")["true_rx_drift_mps"].first().to_numpy()
    pr, prr, los = interface.predict(np.nan_to_num(oa.sat_pos), np.nan_to_num(oa.sat_vel), ant.r_e, ant.v_e,
                                     clock, drift)
    res = (oa.pr_corr - pr)[oa.tracked]
    g = obs[obs["tracked"]].sort_values(["t_s"], kind="stable")
    left = (g["true_iono_m"] - g["iono_m"] + g["true_tropo_m"] - g["tropo_m"] + g["true_sisre_m"]
            + g["true_multipath_m"]).to_numpy(float)
    assert np.sqrt(np.mean(res**2)) < 5.0
    assert np.sqrt(np.mean((oa.pr_corr - pr)[oa.tracked] ** 2)) == pytest.approx(
        np.sqrt(np.mean(left**2)), rel=0.15)
    assert np.percentile(np.abs((oa.prr_corr - prr)[oa.tracked]), 99) < 0.3
    assert np.all(np.abs((oa.pr_corr - pr)[oa.tracked] / oa.sigma_pr[oa.tracked]) < 6.0)
    Q = interface.clock_q_m(1.0, 2e-19, 2e-20)
    assert Q[1, 1] == pytest.approx(C_MPS**2 * 2 * math.pi**2 * 2e-20)


def test_bank_drops_the_high_wing_side_and_raises_hdop():
    """60 deg right bank (attitude only) for a minute between two level minutes, the c172x's
    roof antenna: the satellites lost in the bank are on the raised (left) wing's side, the
    outside of the turn (the antenna's plane tilts toward the low wing), the count falls, HDOP
    rises; the lost ones come back after the reacquisition time."""
    bank = lambda t: np.where((t >= 60.0) & (t < 120.0), 60.0, 0.0)  # noqa: E731
    truth = synthetic_truth(180.0, rate_hz=10.0, roll_deg=bank, heading_deg=30.0)
    ant = load_antenna("c172x")
    spec = dataclasses.replace(SAT_SPECS["satellites"], lock_loss_rate_per_s=0.0)
    pv, obs = simulate_satellite_gnss(truth, spec, np.random.default_rng(2), antenna=ant)
    per = obs.groupby("t_s")[["tracked", "masked"]].sum()
    level = per.loc[(per.index >= 5) & (per.index < 60)]
    banked = per.loc[(per.index >= 65) & (per.index < 120)]
    assert banked["tracked"].mean() <= level["tracked"].mean() - 2
    assert banked["masked"].min() >= level["masked"].max() + 2
    m = obs[obs["masked"] & (obs["t_s"] >= 65) & (obs["t_s"] < 120)]
    rel_az = np.mod(m["az_rad"].to_numpy(float) - math.radians(30.0), 2 * math.pi)
    below = m["el_body_rad"].to_numpy(float) < 0
    assert below.mean() > 0.9 and np.all(rel_az[below] > math.pi)        # the high-wing (left) side
    assert not obs.loc[obs["el_body_rad"] < 0, "tracked"].any()
    h = pv.set_index("t_s")["hdop"]
    assert h.loc[65:119].mean() > 1.2 * h.loc[5:59].mean()
    back = per.loc[(per.index >= 125)]
    assert back["tracked"].mean() >= level["tracked"].mean() - 1
    # C/N0 falls with body elevation
    t = obs[obs["tracked"]]
    hi, lo = t[t["el_body_rad"] > math.radians(60)], t[t["el_body_rad"] < math.radians(20)]
    assert hi["cn0_dbhz"].mean() > lo["cn0_dbhz"].mean() + 3.0


def test_same_seed_same_streams_other_seed_other_errors():
    truth = synthetic_truth(60.0, rate_hz=5.0)
    a = simulate_satellite_gnss(truth, SAT_SPECS["satellites"], np.random.default_rng(11))
    b = simulate_satellite_gnss(truth, SAT_SPECS["satellites"], np.random.default_rng(11))
    c = simulate_satellite_gnss(truth, SAT_SPECS["satellites"], np.random.default_rng(12))
    pd.testing.assert_frame_equal(a[0], b[0])
    pd.testing.assert_frame_equal(a[1], b[1])
    assert not np.allclose(a[1]["pr_m"], c[1]["pr_m"], equal_nan=True)
    np.testing.assert_array_equal(a[1]["true_range_m"], c[1]["true_range_m"])


def test_outages_partial_outage_and_reacquisition():
    truth = synthetic_truth(200.0, rate_hz=5.0)
    spec = dataclasses.replace(SAT_SPECS["satellites"], partial_outages=((120.0, 40.0, 2),),
                               lock_loss_rate_per_s=0.0, reacquisition_s=3.0)
    pv, obs = simulate_satellite_gnss(truth, spec, np.random.default_rng(5), outages=[(40.0, 30.0)])
    p = pv.set_index("t_s")
    assert (p.loc[40:69, "fix_type"] == 0).all() and p.loc[40:69, "lat_rad"].isna().all()
    assert (p.loc[40:69, "num_sats"] == 0).all()
    # every satellite needs 3 s above the acquisition threshold after the outage
    assert (p.loc[70:72, "fix_type"] == 0).all() and (p.loc[73:119, "fix_type"] == 3).all()
    per = obs.groupby("t_s")["tracked"].sum()
    assert (per.loc[120:159] == 2).all() and (p.loc[120:159, "fix_type"] == 0).all()
    assert (p.loc[120:159, "num_sats"] == 2).all()
    assert (p.loc[163:, "fix_type"] == 3).all()
    assert obs.loc[(obs["t_s"] == 75.0) & obs["tracked"], "lock_s"].max() <= 2.0 + 1e-6


def test_fault_exclusion_removes_a_bad_satellite():
    truth = synthetic_truth(60.0, rate_hz=1.0)
    spec = SAT_SPECS["satellites"]
    nav = load_nav(spec)
    mp = signals.epoch_mapping(nav, 2400, 302400.0, 0.0, 60.0)
    sig = signals.simulate_signals(truth, spec, AntennaSpec(), nav, mp["t0_ref_s"], np.random.default_rng(4))
    j = int(np.argmax(sig["tracked"].sum(axis=0) * (sig["el"].mean(axis=0) > math.radians(30))))
    clean, made0 = receiver.solve(nav, sig, spec)
    sig["pr"][:, j] += 80.0
    pv, made = receiver.solve(nav, sig, spec)
    assert made0["used"][:, j].all() and not made["used"][:, j].any()
    dn, de, _ = horizontal_errors(pv, truth)
    dn0, de0, _ = horizontal_errors(clean, truth)
    assert np.max(np.hypot(dn, de)) < np.max(np.hypot(dn0, de0)) + 5.0


def test_three_satellites_give_a_2d_fix_with_the_height_held():
    truth = synthetic_truth(100.0, rate_hz=2.0)
    spec = dataclasses.replace(SAT_SPECS["satellites"], partial_outages=((50.0, 20.0, 3),),
                               lock_loss_rate_per_s=0.0)
    pv, _ = simulate_satellite_gnss(truth, spec, np.random.default_rng(9))
    p = pv.set_index("t_s")
    assert (p.loc[50:69.5, "fix_type"] == 2).all() and (p.loc[50:69.5, "num_sats"] == 3).all()
    dn, de, dd = horizontal_errors(pv, truth)
    two = (pv["t_s"] >= 50) & (pv["t_s"] < 70)
    assert np.max(np.abs(dd[two])) < 20.0 and np.max(np.hypot(dn, de)[two]) < 100.0


# ---------------------------------------------------------------------------- specs and files
def test_spec_names_and_files(tmp_path):
    from testbed.sensors.sense import gnss_spec
    assert gnss_spec("satellites") is SAT_SPECS["satellites"] and gnss_spec("satellites-gps").systems == "G"
    p = tmp_path / "rx.toml"
    p.write_text('preset = "satellites-gps"\nrate_hz = 2\nclock_h0 = 1e-20\n')
    s = gnss_spec(str(p))
    assert isinstance(s, SatGnssSpec) and s.rate_hz == 2.0 and s.systems == "G" and s.clock_h0 == 1e-20
    p.write_text('preset = "satellites"\nrate_hz = 50\nbogus = 1\n')
    with pytest.raises(InputError) as e:
        gnss_spec(str(p))
    assert "rx.toml: rate_hz: 50 is out of range" in str(e.value) and "rx.toml: bogus: unknown key" in str(e.value)
    with pytest.raises(InputError, match="satellites, satellites-gps"):
        gnss_spec("satelites")


def test_antenna_files_and_their_errors():
    ant = load_antenna("c172x")
    assert ant.lever_arm_b_m == (-0.4, 0.0, -1.2) and {s.name for s in ant.shadows} >= {"right wing", "fin"}
    assert load_antenna("no-such-airframe").shadows == ()
    with pytest.raises(InputError, match=r"f\.toml: gnss_antenna\.shadow\[0\]\.el_deg: expected \[from, to\]"):
        parse_antenna({"shadow": [{"az_deg": [0, 10], "el_deg": [5]}]}, "f.toml")
    with pytest.raises(InputError, match=r"f\.toml: gnss_antenna\.gain_db: expected"):
        parse_antenna({"gain_db": [[10, 0], [5, 0]]}, "f.toml")
    from testbed.sensors.gnss_sat.masking import shadowed
    wrap = AntennaSpec(shadows=(Shadow("fin", (170.0, -170.0), (-90.0, 20.0)),))
    el, az = np.radians([10.0, 10.0, 30.0, -1.0]), np.radians([180.0, 90.0, 180.0, 90.0])
    assert shadowed(el, az, wrap).tolist() == [True, False, False, True]


@pytest.mark.filterwarnings("ignore::FutureWarning")
def test_rinex_export_reads_back_with_georinex(tmp_path, open_sky):
    """RINEX 3 observation + navigation files of the sensed signals: georinex reads them, the
    values are the run's, and a point solution from the files alone (epoch tags, C1C and the
    exported ephemerides, nothing else) lands where the receiver's did."""
    gr = pytest.importorskip("georinex")
    from testbed.io.rinex import export_rinex
    truth, pv, obs = open_sky
    obs, pv = obs[obs["t_s"] < 40.0], pv[pv["t_s"] < 40.0].copy()      # georinex reads ~10 epochs/s
    pv.attrs = open_sky[1].attrs
    run = tmp_path / "run"
    run.mkdir()
    obs.to_parquet(run / "gnss_obs.parquet")
    pv.to_parquet(run / "gnss.parquet")
    attrs = json.loads(json.dumps({"gnss": {"epoch_mapping": pv.attrs["epoch_mapping"],
                                            "nav_file": pv.attrs["nav_file"]}}))
    (run / "errors.json").write_text(json.dumps(attrs))
    o_path, n_path = export_rinex(run, tmp_path / "out")
    ro = gr.load(o_path)
    tr = obs[obs["tracked"]]
    assert set(ro.sv.values) == set(tr["sat"].astype(str))
    assert len(ro.time) == obs["t_s"].nunique()
    first = tr[tr["t_s"] == tr["t_s"].min()]
    for _, row in first.iterrows():
        assert float(ro["C1C"].sel(sv=row["sat"]).isel(time=0)) == pytest.approx(row["pr_m"], abs=1e-3)
        assert float(ro["D1C"].sel(sv=row["sat"]).isel(time=0)) == pytest.approx(row["doppler_hz"], abs=1e-3)
    rn = gr.load(n_path)
    assert set(rn.sv.values) >= set(tr["sat"].astype(str))
    # a point solution from the files alone, at one epoch
    nav = read_rinex_nav(n_path)
    t_obs = ro.time.values[10]
    sec = (t_obs - np.datetime64("1980-01-06T00:00:00")) / np.timedelta64(1, "ns") * 1e-9
    t_rcv = sec - nav.ref_week * 604800.0
    ep = ro.sel(time=t_obs)
    sv = [s for s in ep.sv.values if np.isfinite(float(ep["C1C"].sel(sv=s)))]
    P = np.array([float(ep["C1C"].sel(sv=s)) for s in sv])
    rec = select(nav, sv, np.array([t_rcv]))[0]
    t_sv = t_rcv - P / C_MPS
    st = sat_state(nav, rec, t_sv - sat_state(nav, rec, t_sv).clock_s)
    ant = signals.antenna_truth(truth, np.array([pv["t_s"].iloc[10]]), (0.0, 0.0, 0.0))
    # broadcast corrections from the exported header's Klobuchar set and the tropo model, at a
    # first uncorrected fix
    x0, _, _ = receiver._gn(st.pos_m[None], (P + C_MPS * st.clock_s)[None], np.ones((1, len(sv))),
                            np.zeros((1, 4)), 30)
    la, lo, h = earth.ecef_to_geodetic(x0[0, :3])
    los_n = earth.C_en(la, lo) @ ((st.pos_m - x0[0, :3]).T / np.linalg.norm(st.pos_m - x0[0, :3], axis=1))
    el, az = np.arcsin(-los_n[2]), np.arctan2(los_n[1], los_n[0])
    corr = (C_MPS * klobuchar_s(nav.ion_alpha, nav.ion_beta, la, lo, az, el, t_rcv)
            + signals.tropo_zenith_m(h, la) * signals.tropo_mapping(el))
    x, _, _ = receiver._gn(st.pos_m[None], (P + C_MPS * st.clock_s - corr)[None], np.ones((1, len(sv))), x0, 30)
    assert nav.ion_alpha == load_nav(SAT_SPECS["satellites"]).ion_alpha
    assert np.linalg.norm(x[0, :3] - ant.r_e[0]) < 15.0
    assert np.linalg.norm(x[0, :3] - ant.r_e[0]) < 0.5 * np.linalg.norm(x0[0, :3] - ant.r_e[0])
    assert x[0, 3] == pytest.approx(obs["true_rx_clock_m"][obs["t_s"] == pv["t_s"].iloc[10]].iloc[0], abs=15.0)


def test_rinex_export_refuses_a_run_without_observations(tmp_path):
    from testbed.io.rinex import export_rinex
    with pytest.raises(InputError, match="no gnss_obs.parquet.*--gnss satellites"):
        export_rinex(tmp_path, tmp_path / "out")


# ---------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def sat_run(flights, tmp_path_factory):
    """`testbed run maneuvering --gnss satellites` (c172x, its roof antenna), then
    `testbed export --format rinex` of it."""
    import contextlib
    import io

    from testbed import cli
    flights.get("maneuvering")
    out = tmp_path_factory.mktemp("satrun") / "run"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["run", "missions/maneuvering.toml", "--gnss", "satellites", "--json", "--out", str(out)])
    score = json.loads(buf.getvalue())
    with contextlib.redirect_stdout(io.StringIO()):
        rc_x = cli.main(["export", str(out), "--format", "rinex", "--out", str(out / "rinex")])
    return rc, rc_x, score, out


def test_run_with_satellites_end_to_end(sat_run):
    rc, rc_x, score, out = sat_run
    assert rc == 0 and rc_x == 0
    gnss = pd.read_parquet(out / "gnss.parquet")
    obs = pd.read_parquet(out / "gnss_obs.parquet")
    errors = json.loads((out / "errors.json").read_text())
    assert errors["gnss"]["kind"] == "satellites" and errors["gnss"]["lever_arm_b_m"] == [-0.4, 0.0, -1.2]
    assert errors["gnss"]["epoch_mapping"]["shift_s"] == 0.0
    assert (gnss["fix_type"] == 3).mean() > 0.95 and obs["masked"].any()
    # the loosely coupled EKF navigates on the receiver's own solution, the tightly coupled
    # ekf_tc on the pseudoranges and Doppler behind it (scored beside the others)
    assert score["overall"]["ekf"]["pos_h_rms_m"] < 10.0
    # (measured 0.51 m and 0.66 m; ekf_tc's mean NEES 7.4, 9 when consistent)
    assert "ekf_tc" in score["platforms"] and score["overall"]["ekf_tc"]["pos_h_rms_m"] < 2.0
    assert 2.0 < score["nees"]["ekf_tc"] < 30.0
    assert (out / "rinex" / "gnss_obs.rnx").is_file() and (out / "rinex" / "gnss_nav.rnx").is_file()
    first = (out / "rinex" / "gnss_obs.rnx").read_text().splitlines()[0]
    assert first.startswith("     3.04") and "OBSERVATION DATA" in first


def test_satellites_figure_of_the_run_tracked_and_hdop_against_bank(sat_run, tmp_path):
    """satellites.png: the run's own epochs (the receiver's HDOP, the observation table's
    counts, the truth's bank at each epoch); in maneuvering's steep turns the airframe masks
    the raised wing's sky: fewer satellites, a higher HDOP than in level flight."""
    from testbed.satellite_plot import plot_satellites, satellites_by_epoch, satellites_figure
    _, _, _, out = sat_run
    assert (out / "satellites.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    truth = pd.read_parquet(out / "truth.parquet", columns=["t_s", "roll_rad"])
    gnss = pd.read_parquet(out / "gnss.parquet")
    obs = pd.read_parquet(out / "gnss_obs.parquet")
    tab = satellites_by_epoch(truth, gnss, obs)
    assert len(tab) == len(gnss) and np.array_equal(tab["hdop"], gnss["hdop"])
    assert np.array_equal(tab["tracked"], obs.groupby("t_s")["tracked"].sum())
    r = truth.set_index("t_s")["roll_rad"]
    assert np.allclose(tab["bank_deg"], np.degrees(r.reindex(tab["t_s"]).to_numpy()), atol=1e-9)
    steep = tab["abs_bank_deg"] >= tab["abs_bank_deg"].quantile(0.9)
    level = tab["abs_bank_deg"] < 5.0
    # measured (seed 1): HDOP median 1.36 in the steepest decile (|bank| >= 45 deg), 0.71 level;
    # 11.0 satellites tracked there against 15.6
    assert tab.loc[steep, "hdop"].median() > 1.5 * tab.loc[level, "hdop"].median()
    assert tab.loc[steep, "tracked"].mean() < tab.loc[level, "tracked"].mean() - 3.0
    assert tab["abs_bank_deg"].max() > 55.0
    # the figure draws those epochs: tracked (jittered < 0.2) and HDOP against |bank|
    ax_n, ax_h = satellites_figure(tab).axes
    xy_n, xy_h = ax_n.collections[0].get_offsets(), ax_h.collections[0].get_offsets()
    assert np.array_equal(xy_n[:, 0], tab["abs_bank_deg"]) and np.array_equal(xy_h[:, 0], tab["abs_bank_deg"])
    assert np.max(np.abs(xy_n[:, 1] - tab["tracked"])) < 0.2 and np.array_equal(xy_h[:, 1], tab["hdop"])
    assert plot_satellites(tab, tmp_path / "s.pdf").read_bytes()[:5] == b"%PDF-"


def test_export_rinex_of_a_pv_run_exits_2(flights, tmp_path, capsys):
    from testbed import cli
    from testbed.io.rundir import write_truth
    truth, meta = flights.get("maneuvering")
    write_truth(tmp_path, truth, meta)
    assert cli.main(["export", str(tmp_path), "--format", "rinex", "--out", str(tmp_path / "x")]) == 2
    assert "--gnss satellites" in capsys.readouterr().err
