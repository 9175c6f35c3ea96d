"""Flights: closure against truth, tracking, motion modes, truth consistency, determinism, cache."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import closure_bound
from testbed.closure import closure_summary
from testbed.io.schema import DTHETA_COLS, DV_COLS, FORCE_COLS, MODES, RATE_COLS, TRUTH_COLS

# The floor; each mission is bounded near its own measured closure (conftest's
# CLOSURE_MEASURED: 0.2-23 mm horizontal, 200-23000x below the floor).
FLOOR = dict(att_err_deg=0.005, vel_err_mps=0.05, pos_err_h_m=5.0, pos_err_v_m=5.0)


def _check_closure(truth, meta, bound):
    r = closure_summary(truth, meta)
    for k, b in bound.items():
        assert r[k] <= b, f"{meta['mission']} on {meta['aircraft']}: {k} = {r[k]:.3e} > {b:.3e}"
    return r


def test_closure_maneuvering_c172x(flights):
    truth, meta = flights.get("maneuvering", "c172x")
    assert 590.0 < meta["duration_s"] < 780.0          # "about 10 min"
    r = _check_closure(truth, meta, FLOOR)
    _check_closure(truth, meta, closure_bound("maneuvering", "c172x"))
    assert r["duration_s"] == pytest.approx(meta["duration_s"])


def test_closure_maneuvering_uav(flights):
    truth, meta = flights.get("maneuvering", "tb-uav")
    _check_closure(truth, meta, closure_bound("maneuvering", "tb-uav"))


def test_closure_aerobatic(flights):
    """Rolls at 180-240 deg/s: coning and sculling at their hardest."""
    truth, meta = flights.get("aerobatic", "tb-aero")
    rate = np.degrees(np.linalg.norm(truth[RATE_COLS].to_numpy(), axis=1))
    assert rate.max() > 180.0
    _check_closure(truth, meta, closure_bound("aerobatic", "tb-aero"))


def test_closure_full_flight_with_ground_roll(flights):
    truth, meta = flights.get("full-flight", "c172x")
    _check_closure(truth, meta, closure_bound("full-flight", "c172x"))


def test_gravity_model_mismatch_is_a_visible_error_source(flights):
    """Somigliana in the INS against JSBSim's J2 world: metres, not millimetres (DESIGN.md 3)."""
    truth, meta = flights.get("maneuvering", "c172x")
    j2 = closure_summary(truth, meta, gravity="j2")
    normal = closure_summary(truth, meta, gravity="normal")
    assert normal["pos_err_v_m"] > 1.0 and normal["pos_err_h_m"] > 0.5
    assert normal["pos_err_v_m"] > 100 * j2["pos_err_v_m"]


@pytest.mark.parametrize("mission, aircraft", [("maneuvering", "c172x"), ("maneuvering", "tb-uav"),
                                               ("full-flight", "c172x"), ("aerobatic", "tb-aero")])
def test_tracking(flights, mission, aircraft):
    """Guidance flies what the mission commands (errors where a quantity is commanded)."""
    truth, meta = flights.get(mission, aircraft)
    limits = {"max_alt_err_m": 15.0, "max_heading_err_deg": 5.0, "max_bank_err_deg": 5.0,
              "max_airspeed_err_mps": 6.0, "max_load_factor_err": 0.35}
    if mission != "aerobatic":          # steep 70-75 deg reversals trade height for a few s
        limits["max_alt_err_m"] = 5.0
    for row in meta["tracking"]:
        for k, lim in limits.items():
            v = row[k]
            assert v is None or v <= lim, f"{row['segment']}: {k} = {v:.2f} > {lim}"
    assert [r["segment"] for r in meta["tracking"]] == [s["name"] for s in meta["segments"]]


def test_motion_modes_maneuvering(flights):
    truth, meta = flights.get("maneuvering", "c172x")
    mode = truth["mode"].astype(str).to_numpy()
    seg = truth["segment"].to_numpy()
    types = [s["type"] for s in meta["segments"]]
    assert set(mode) <= set(MODES)
    for k, typ in enumerate(types):
        m = mode[seg == k]
        share = {x: np.mean(m == x) for x in set(m)}
        if typ in ("pullup", "pushover"):
            assert share == {"maneuver": 1.0}
        if typ == "climb":
            assert share.get("climb", 0) > 0.8
        if typ == "descent":
            assert share.get("descent", 0) > 0.8
        if typ == "straight":
            assert share.get("cruise", 0) > 0.7
        if typ in ("turn", "orbit"):
            # 45-60 deg banks are aggressive: maneuver dominates; the heading capture at the
            # end flies at < 10 deg bank and is cruise
            assert share.get("maneuver", 0) > 0.5
            assert share.get("maneuver", 0) + share.get("turn", 0) > 0.6
        if typ == "s_turns":      # continuous reversals
            assert share.get("maneuver", 0) + share.get("turn", 0) > 0.8


def test_motion_modes_full_flight(flights):
    truth, meta = flights.get("full-flight", "c172x")
    mode = truth["mode"].astype(str).to_numpy()
    t = truth["t_s"].to_numpy()
    assert np.all(mode[t < 60.0] == "ground")           # the 60 s hold at rest
    assert mode[np.searchsorted(t, 61.0)] == "takeoff"
    assert mode[-1] == "ground"             # stopped on the runway
    # at rest: the aircraft is settled on its gear before t = 0
    hold = truth[t < 59.0]
    assert np.max(np.hypot(hold["vn_mps"], hold["ve_mps"])) < 1e-3
    for m in ("takeoff", "climb", "cruise", "turn", "descent", "landing"):
        assert np.sum(mode == m) / 200.0 > 10.0, m
    assert truth["agl_m"].iloc[-1] < 2.0
    assert math.hypot(truth["vn_mps"].iloc[-1], truth["ve_mps"].iloc[-1]) < 1.0


def test_truth_columns_consistent(flights):
    """Increments agree with the instantaneous rate and specific force columns."""
    truth, _ = flights.get("maneuvering", "tb-uav")
    assert list(truth.columns) == TRUTH_COLS
    dt = np.diff(truth["t_s"].to_numpy())
    assert np.allclose(dt, 1 / 200.0, rtol=0, atol=1e-12)
    w, f = truth[RATE_COLS].to_numpy(), truth[FORCE_COLS].to_numpy()
    rate = truth[DTHETA_COLS].to_numpy()[1:] / dt[:, None]
    sf = truth[DV_COLS].to_numpy()[1:] / dt[:, None]
    # mid-interval rate/force vs the interval averages: second-order close on average
    assert np.mean(np.abs(rate - 0.5 * (w[1:] + w[:-1]))) < 2e-4
    assert np.mean(np.abs(sf - 0.5 * (f[1:] + f[:-1]))) < 2e-3
    assert np.all(np.abs(np.mean(sf - 0.5 * (f[1:] + f[:-1]), axis=0)) < 1e-4)
    q = truth[["qw", "qx", "qy", "qz"]].to_numpy()
    assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1)) < 1e-12
    assert np.min(np.sum(q[1:] * q[:-1], axis=1)) > 0.99     # sign kept continuous
    assert np.array_equal(truth[DTHETA_COLS].to_numpy()[0], np.zeros(3))


SHORT = """
name = "short"
aircraft = "tb-uav"
imu_rate_hz = {rate}
[start]
lat_deg = -33.0
lon_deg = 151.0
heading_deg = 270.0
ground_alt_m = 20.0
alt_m = 500.0
[wind]
east_mps = 3.0
turbulence = "{turb}"
turbulence_wind_mps = 6.0
[[wind.gusts]]
start_s = 5.0
duration_s = 4.0
down_mps = 3.0
[[segments]]
type = "straight"
duration_s = 10.0
[[segments]]
type = "turn"
to_heading_deg = 0.0
bank_deg = 40.0
direction = "right"
[[segments]]
type = "straight"
duration_s = 10.0
"""


def _short(tmp_path, rate=200, turb="none"):
    from testbed.flight.missions import load_mission
    p = tmp_path / f"short-{rate}-{turb}.toml"
    p.write_text(SHORT.format(rate=rate, turb=turb))
    return load_mission(p)


def test_flight_is_deterministic_and_seeded(tmp_path):
    from testbed.flight.fly import fly
    m = _short(tmp_path, turb="moderate")
    a = fly(m, seed=1).truth
    b = fly(m, seed=1).truth
    c = fly(m, seed=2).truth
    assert a.equals(b)
    assert not np.array_equal(a["wind_n_mps"].to_numpy(), c["wind_n_mps"].to_numpy())
    assert a["wind_e_mps"].abs().max() > 0


def test_wind_and_gust(tmp_path):
    """Mean wind and a 1-cosine gust reach the aircraft as commanded (truth wind columns)."""
    from testbed.flight.fly import fly
    tr = fly(_short(tmp_path)).truth
    t = tr["t_s"].to_numpy()
    wd = tr["wind_d_mps"].to_numpy()
    assert np.allclose(tr["wind_e_mps"], 3.0, atol=1e-9)
    assert np.max(np.abs(wd[(t < 5.0) | (t > 9.0)])) < 1e-9
    k = np.argmax(wd)
    assert abs(t[k] - 7.0) < 0.05 and abs(wd[k] - 3.0) < 0.01


@pytest.mark.parametrize("rate, pos_m, att_deg", [
    (50, 5e-3, 1e-4),      # the third-order algorithm error grows as (1/rate)^3: 64x at 50 Hz
    (1000, 1e-4, 1e-7),
])
def test_imu_rate_range(tmp_path, rate, pos_m, att_deg):
    from testbed.flight.fly import fly
    from testbed.closure import closure_summary
    fl = fly(_short(tmp_path, rate=rate))
    assert np.allclose(np.diff(fl.truth["t_s"].to_numpy()), 1.0 / rate)
    assert fl.meta["sim_rate_hz"] >= 1000.0
    r = closure_summary(fl.truth, fl.meta)
    assert r["pos_err_h_m"] < pos_m and r["att_err_deg"] < att_deg


def test_truth_cache(tmp_path, monkeypatch):
    from testbed.flight.cache import fly_cached, truth_key
    monkeypatch.setenv("TESTBED_CACHE_DIR", str(tmp_path / "cache"))
    m = _short(tmp_path)
    t1, meta1, cached1 = fly_cached(m, seed=0)
    t2, meta2, cached2 = fly_cached(m, seed=0)
    assert (cached1, cached2) == (False, True)
    assert t1.drop(columns="mode").equals(t2.drop(columns="mode"))
    assert list(t1["mode"].astype(str)) == list(t2["mode"].astype(str))
    assert truth_key(m, 200, 0) != truth_key(m, 200, 1)
    assert truth_key(m, 200, 0) != truth_key(m, 100, 0)


def test_truth_memo_holds_what_was_read_and_hands_out_copies(tmp_path, monkeypatch):
    """The process's truth memo (testbed.flight.memo, used by pipeline.fly_truth): a truth
    just flown is not held, one read from the cache is; each caller gets a copy that nothing
    done to it changes the memo through; a replaced cache entry is read again."""
    import os

    from testbed.flight import memo
    from testbed.flight.cache import truth_key
    from testbed.pipeline import fly_truth
    monkeypatch.setenv("TESTBED_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(memo, "_MEMO", {})
    m = _short(tmp_path)
    assert memo.recall(m, None, 0) is None                        # no entry yet
    t0, meta0, cached = fly_truth(m)
    assert not cached and memo.recall(m, None, 0) is None          # flown: not held
    t1, meta1, cached = fly_truth(m)                               # read from the cache: held
    assert cached and t1.drop(columns="mode").equals(t0.drop(columns="mode"))
    t2, meta2, cached = fly_truth(m)                               # from the memo
    assert cached and t2.equals(t1) and meta2 == meta1 and t2 is not t1
    t2.loc[t2.index[0], "alt_m"] = -1e6                             # the caller's copy only
    t2["lat_rad"] = 0.0
    meta2["cache_key"] = "changed"
    t3, meta3 = memo.recall(m, None, 0)
    assert t3.equals(t1) and meta3 == meta1 and float(t3["alt_m"].iloc[0]) != -1e6
    f = tmp_path / "cache" / "truth" / truth_key(m, 200, 0) / "truth.parquet"
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # the entry replaced
    assert memo.recall(m, None, 0) is None


def test_a_corrupt_truth_cache_entry_is_reported_and_flown_again(tmp_path, monkeypatch, capsys):
    """An entry records its row count and its files' SHA-256 when written; one that no longer
    matches (a truncated table, an edited run.json, no check record) is named on stderr and
    flown again, and the new entry is whole."""
    from testbed.flight.cache import check_entry, fly_cached, truth_key
    monkeypatch.setenv("TESTBED_CACHE_DIR", str(tmp_path / "cache"))
    m = _short(tmp_path)
    t0, _, cached = fly_cached(m, seed=0)
    entry = tmp_path / "cache" / "truth" / truth_key(m, 200, 0)
    assert not cached and check_entry(entry)[1] is None
    capsys.readouterr()

    def damaged(damage, why):
        damage()
        t, _, cached = fly_cached(m, seed=0)
        err = capsys.readouterr().err
        assert not cached and f"truth cache entry {entry} is corrupt (" in err and why in err, err
        assert err.rstrip().endswith(": re-flying")
        assert t.equals(t0) and check_entry(entry)[1] is None       # flown again, whole
        assert [p.name for p in entry.parent.iterdir()] == [entry.name]  # nothing left aside

    tp = entry / "truth.parquet"
    damaged(lambda: tp.write_bytes(tp.read_bytes()[: tp.stat().st_size // 2]),
            "truth.parquet does not match its checksum")
    rj = entry / "run.json"
    damaged(lambda: rj.write_text(rj.read_text().replace('"seed": 0', '"seed": 1')),
            "run.json does not match its checksum")
    damaged(lambda: (entry / "check.json").unlink(), "no check.json")
    assert fly_cached(m, seed=0)[2] is True and capsys.readouterr().err == ""


def test_unflyable_command_names_the_segment(tmp_path):
    """An orbit at 60 deg bank below the banked stall speed cannot hold altitude."""
    from testbed.flight.fly import fly
    from testbed.flight.guidance import FlightError
    from testbed.flight.missions import load_mission
    p = tmp_path / "stall.toml"
    p.write_text("""
name = "stall"
aircraft = "c172x"
[start]
lat_deg = 47.0
lon_deg = 8.0
heading_deg = 0.0
alt_m = 1500.0
[[segments]]
type = "straight"
duration_s = 5.0
[[segments]]
type = "orbit"
name = "slow-orbit"
bank_deg = 60.0
turns = 5.0
airspeed_mps = 34.5
""")
    with pytest.raises(FlightError, match=r"stall.toml: segment slow-orbit: (altitude not held|stall)"):
        fly(load_mission(p))


@pytest.mark.slow
@pytest.mark.parametrize("mission, aircraft", [("smooth-cruise", "c172x"), ("smooth-cruise", "tb-uav"),
                                               ("full-flight", "tb-uav"), ("maneuvering", "tb-aero"),
                                               ("full-flight", "tb-aero")])
def test_every_mission_every_airframe(flights, mission, aircraft):
    truth, meta = flights.get(mission, aircraft)
    _check_closure(truth, meta, closure_bound(mission, aircraft))
    if mission == "smooth-cruise":
        assert meta["duration_s"] >= 1800.0


def test_the_cache_key_covers_the_code_that_flies_not_the_code_that_stores(monkeypatch):
    """An edit of a module that produces truth (fly.py, rotations.py) changes the code hash
    of the cache key; an edit of the cache, the memo or the mission generator does not (it
    would re-fly every cached flight for nothing; a generated mission that changes changes
    its own content hash)."""
    from pathlib import Path

    from testbed.flight import cache

    base = cache._code_hash()
    real = Path.read_bytes

    def edited(name):
        def read_bytes(self):
            data = real(self)
            return data + b"\n# edited\n" if self.name == name else data
        return read_bytes
    for name, moves in (("fly.py", True), ("rotations.py", True), ("cache.py", False), ("memo.py", False),
                        ("generator.py", False)):
        monkeypatch.setattr(Path, "read_bytes", edited(name))
        assert (cache._code_hash() != base) is moves, name
    monkeypatch.setattr(Path, "read_bytes", real)
    assert cache._code_hash() == base
