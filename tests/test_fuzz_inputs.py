"""Fuzz corpus (issue 12, points 7 and 8): malformed input to every command ends in one message
naming the file, field or option and exit 2 -- never a traceback, never an "internal error".

The corpus is generated from tables of mutations applied to the committed files (a mission, a
campaign, a grade, the regression baseline), to a hand-made calibration file and GNSS spec, and
to tiny synthetic run and campaign directories built in ``tmp_path`` (truncated, non-UTF-8,
wrong types, NaN/inf, huge values, corrupted Parquet and JSON), plus tables of bad options,
unwritable output paths and an unreachable scheduler.  Every case runs in-process through
:func:`testbed.cli.main` and must be refused at parse/validation time: nothing is flown (the
truth cache is pointed at an empty directory, so a case that reached a flight would be slow and
would fail its exit-code check).  ``test_corpus_size`` keeps the corpus at >= 200 cases; the
subprocess tests at the end prove the same of the real ``testbed`` entry point.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import pytest

from testbed import cli

REPO = Path(__file__).resolve().parents[1]
MISSION = REPO / "missions" / "maneuvering.toml"
CAMPAIGN = REPO / "campaigns" / "regression.toml"
BASELINE = REPO / "campaigns" / "regression-baseline.json"
GRADE = REPO / "testbed" / "sensors" / "grades" / "book-mems.toml"
GNSS = 'preset = "single"\nrate_hz = 5.0\nlatency_s = 0.1\npos_white_sigma_m = [1.5, 3.0]\n'
CALIBRATION = {
    "format": "testbed-calibration", "version": 1, "grade": "book-mems", "procedure": "six-position",
    "seed": 7, "unit_seed": 1, "date": "2026-01-31T12:00:00Z", "site": {"lat_rad": 0.8, "alt_m": 0.0},
    "duration_s": 600.0, "rate_hz": 100.0,
    "coefficients": [{"name": "alpha_x", "unit": "m/s^2", "estimate": 0.1, "sigma": 0.01},
                     {"name": "beta_xx", "unit": "-", "estimate": None, "sigma": None, "reason": "too weak"}],
}


# ---------------------------------------------------------------------------
# the world the cases use: synthetic run and campaign directories (no flight)
# ---------------------------------------------------------------------------

@dataclass
class World:
    root: Path
    run: Path           # truth.parquet + run.json (testbed sense / export input)
    full: Path          # + nav, imu, gnss, baro, airspeed, errors.json (testbed stream input)
    camp: Path          # manifest.json + results/<id>.parquet (testbed summarize input)
    afile: Path         # an existing plain file (as --out it must be refused)


def _synthetic_run(d: Path) -> pd.DataFrame:
    from helpers import synthetic_truth
    from testbed.io.rundir import write_truth
    df, meta = synthetic_truth(8.0, 50.0)
    write_truth(d, df, meta)
    return df


def _stream_files(d: Path, truth: pd.DataFrame) -> None:
    """The sensed streams and nav.parquet of a run, just well-formed enough for the stream."""
    from testbed.stream.source import _COLUMNS, NAV_COLS
    t = truth["t_s"].to_numpy()
    for name in ("imu.parquet", "gnss.parquet", "baro.parquet", "airspeed.parquet"):
        cols = {c: (t if c == "t_s" else np.zeros(len(t))) for c in _COLUMNS[name]}
        pd.DataFrame(cols).to_parquet(d / name, index=False)
    nav = {"t_s": t}
    for p in ("master", "ekf"):
        nav.update({f"{p}.{c}": np.zeros(len(t)) for c in NAV_COLS})
    pd.DataFrame(nav).to_parquet(d / "nav.parquet", index=False)
    (d / "errors.json").write_text(json.dumps({"imu": {"output_rate_hz": 50.0}}))


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> World:
    from testbed.campaign import store
    from testbed.campaign.spec import load_campaign
    root = tmp_path_factory.mktemp("fuzz-world")
    run, full, camp = root / "run", root / "full", root / "camp"
    truth = _synthetic_run(run)
    _synthetic_run(full)
    _stream_files(full, truth)
    c = load_campaign(CAMPAIGN)
    store.open_store(camp, c.manifest())
    r = c.runs[0]
    store.write_result(camp, r.run_id, store.failure_row(r.run_id, r.params(), "boom", 1.0))
    afile = root / "afile"
    afile.write_text("x")
    return World(root, run, full, camp, afile)


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch):
    """An empty truth cache (nothing may fly) and tmp_path as the working directory."""
    from testbed.campaign import executors
    monkeypatch.setenv("TESTBED_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(executors, "SCHEDULER_TIMEOUT_S", 1.0)       # the unreachable scheduler


# ---------------------------------------------------------------------------
# the corpus
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    id: str
    argv: Callable          # (world, tmp_path) -> argv list
    names: str | None       # a regex the message must match (the file, field or option)
    code: int = 2


CASES: list[Case] = []
_DUMMY = World(*(Path("x"),) * 5)          # for naming a case by its command


def add(id_: str, argv: Callable, names: str | None, code: int = 2) -> None:
    CASES.append(Case(id_, argv, names, code))


def sub(text: str, key: str, value: str, nth: int = 0) -> str:
    """``text`` with the nth ``key = ...`` line set to ``key = value``."""
    lines = text.splitlines()
    hits = [i for i, line in enumerate(lines) if re.match(rf"\s*{re.escape(key)}\s*=", line)]
    assert len(hits) > nth, (key, nth)
    lines[hits[nth]] = f"{key} = {value}"
    return "\n".join(lines) + "\n"


def put(tmp: Path, name: str, data) -> str:
    p = tmp / name
    p.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, bytes):
        p.write_bytes(data)
    else:
        p.write_text(data, encoding="utf-8")
    return str(p)


def truncations(text: str, n: int) -> list[str]:
    """n deterministic truncations of a TOML text, each cut just after a ``key = ``, so that
    every one is a syntax error (not a shorter valid file)."""
    cuts = [m.end() for m in re.finditer(r"^\s*\w+\s*=\s*", text, flags=re.M)]
    picks = [cuts[int(i * (len(cuts) - 1) / max(n - 1, 1))] for i in range(n)]
    return [text[:c] for c in sorted(set(picks))]


def not_utf8(text: str) -> list[bytes]:
    """Three ways a file is not UTF-8: a stray byte, Latin-1 text, UTF-16."""
    return [text.encode() + b"\n# \xff\xfe\x00\n", ("# caf\u00e9 d\u00e9j\u00e0\n" + text).encode("latin-1"),
            text.encode("utf-16")]


GARBAGE = [b"", b"\x00" * 64, bytes(range(256)) * 4, b"PAR1" + b"\x00" * 40 + b"PAR1"]

# -- mission files ----------------------------------------------------------
MISSION_TEXT = MISSION.read_text()
MISSION_CMDS = (
    lambda m, w, t: ["fly", m, "--out", str(t / "o")],
    lambda m, w, t: ["closure", m],
    lambda m, w, t: ["run", m, "--out", str(t / "o")],
    lambda m, w, t: ["stream", m, "--speed", "0", "--tlog", str(t / "x.tlog")],
)
MISSION_FIELDS = [("lat_deg", 0), ("lon_deg", 0), ("heading_deg", 0), ("ground_alt_m", 0), ("alt_m", 0),
                  ("duration_s", 0), ("to_heading_deg", 0), ("bank_deg", 1), ("turns", 0),
                  ("heading_change_deg", 0), ("to_alt_m", 0), ("rate_mps", 0), ("load_factor", 0)]
BAD_NUMBERS = ["nan", "inf", "-inf", "1e300", '"12"', "true", "[1, 2]", "10" + "0" * 400]
BAD_INTEGERS = [("imu_rate_hz", v) for v in ("nan", "200.5", "0", "-200", "99999999999999999999", '"200"')]
BAD_INTEGERS += [("count", v) for v in ("0", "-3", "2.5", "nan", "1" + "0" * 30, "1" + "0" * 400)]


def _mission_case(id_, text_or_bytes, names=None):
    k = len(CASES)
    cmd = MISSION_CMDS[k % len(MISSION_CMDS)]
    add(f"mission {id_} ({cmd(0, 0, Path())[0]})",
        lambda w, t, d=text_or_bytes, c=cmd: c(put(t, "m.toml", d), w, t), names or r"m\.toml")


for key, nth in MISSION_FIELDS:
    for v in BAD_NUMBERS:
        _mission_case(f"{key}={v[:12]}", sub(MISSION_TEXT, key, v, nth), rf"m\.toml: .*{key}")
for key, v in BAD_INTEGERS:
    _mission_case(f"{key}={v[:12]}", sub(MISSION_TEXT, key, v), rf"m\.toml: .*{key}")
for i, text in enumerate(truncations(MISSION_TEXT, 8)):
    _mission_case(f"truncated #{i}", text, r"m\.toml: .*TOML syntax error")
for i, data in enumerate(not_utf8(MISSION_TEXT)):
    _mission_case(f"not UTF-8 #{i}", data, r"m\.toml: not a UTF-8 text file")
for i, data in enumerate(GARBAGE):
    _mission_case(f"garbage #{i}", data)
EXTRA_TABLES = {
    "wind nan": "[wind]\nnorth_mps = nan\n",
    "wind huge": "[wind]\nturbulence = \"severe\"\nturbulence_wind_mps = 1e9\n",
    "gust start huge": "[[wind.gusts]]\nstart_s = 1e12\nduration_s = 5.0\n",
    "gust inf": "[[wind.gusts]]\nstart_s = 10.0\nduration_s = inf\n",
    "outage negative": "[[gnss_outages]]\nstart_s = -5.0\nduration_s = 10.0\n",
    "outage zero": "[[gnss_outages]]\nstart_s = 5.0\nduration_s = 0.0\n",
    "outage nan": "[[gnss_outages]]\nstart_s = nan\nduration_s = 10.0\n",
    "outage huge": "[[gnss_outages]]\nstart_s = 10.0\nduration_s = 1e12\n",
    "outage list": "gnss_outages = [1, 2]\n",
    "unknown key": "colour = \"red\"\n",
}
for id_, extra in EXTRA_TABLES.items():
    body = MISSION_TEXT if not extra.startswith(("colour", "gnss_outages =")) else extra + MISSION_TEXT
    _mission_case(id_, body + ("\n" + extra if body is MISSION_TEXT else ""))
HEAD = MISSION_TEXT[:MISSION_TEXT.index("[[segments]]")]
_mission_case("duration 1e12", HEAD + "[[segments]]\ntype = \"straight\"\nduration_s = 1e12\n", r"duration_s")
_mission_case("orbit turns 1e9", HEAD + "[[segments]]\ntype = \"orbit\"\nbank_deg = 30.0\nturns = 1e9\n", r"turns")
_mission_case("s-turns count 1e9", HEAD + "[[segments]]\ntype = \"s_turns\"\nbank_deg = 30.0\ncount = 1000000000\n",
              r"segments\[\d+\]\.count: the segments plan at least")
_mission_case("five 1 h legs", HEAD + "[[segments]]\ntype = \"straight\"\nduration_s = 3600.0\n" * 5,
              r"segments\[0\]\.duration_s: the segments plan at least 18000 s")
_mission_case("climb at 1 mm/s", HEAD + "[[segments]]\ntype = \"climb\"\nto_alt_m = 2500.0\nrate_mps = 0.001\n",
              r"plan at least")
_mission_case("501 segments", HEAD + "[[segments]]\ntype = \"straight\"\nduration_s = 1.0\n" * 501, r"segments: 501")
_mission_case("201 waypoints", HEAD + "[[segments]]\ntype = \"waypoints\"\nbank_deg = 25.0\npoints = ["
              + ", ".join("[47.01, 8.0, 1500.0]" for _ in range(201)) + "]\n", r"points: 201")
_mission_case("waypoint nan", HEAD + "[[segments]]\ntype = \"waypoints\"\nbank_deg = 25.0\n"
              "points = [[47.01, nan, 1500.0]]\n", r"points\[0\]")
_mission_case("segments not tables", HEAD + "segments = [1, 2]\n", r"segments")
add("mission is a directory", lambda w, t: ["fly", str(w.root), "--out", str(t / "o")], r"fuzz-world")
add("mission missing", lambda w, t: ["run", str(t / "nope.toml")], r"nope\.toml")

# -- campaign files ---------------------------------------------------------
CAMPAIGN_TEXT = CAMPAIGN.read_text()
CAMPAIGN_MUTATIONS = [
    ("draws", "0"), ("draws", "-1"), ("draws", "1e9"), ("draws", "100001"), ("draws", "nan"), ("draws", '"8"'),
    ("base_seed", "-1"), ("base_seed", "18446744073709551616"), ("base_seed", '"x"'), ("base_seed", "inf"),
    ("name", "5"), ("missions", '"maneuvering"'), ("missions", "[]"), ("missions", '["nope"]'), ("missions", "[1]"),
    ("missions", '["maneuvering", "maneuvering"]'), ("imu", '["nope"]'), ("imu", "[nan]"), ("gnss", '["nope"]'),
    ("outages", '["-5:10"]'), ("outages", '["nan:10"]'), ("outages", '["10:0"]'), ("outages", '["10:inf"]'),
    ("outages", '["x"]'), ("outages", "[[1]]"), ("outages", '"300:60"'), ("outages", '["1e9:10"]'),
    ("outage_start_sigma_s", "nan"), ("outage_start_sigma_s", "-1"), ("outage_start_sigma_s", "1e9"),
    ("flight", '"sometimes"'),
]


def _campaign_case(id_, data, names=r"c\.toml"):
    k = len(CASES)
    if k % 3 == 2:
        add(f"campaign {id_} (regress)", lambda w, t, d=data: ["regress", "--campaign", put(t, "c.toml", d)], names)
    else:
        add(f"campaign {id_}", lambda w, t, d=data: ["campaign", put(t, "c.toml", d), "--out", str(t / "o")], names)


for key, v in CAMPAIGN_MUTATIONS:
    _campaign_case(f"{key}={v[:14]}", sub(CAMPAIGN_TEXT, key, v), rf"c\.toml: .*(matrix|campaign|outage|dispersions)")
_campaign_case("calibration unknown", CAMPAIGN_TEXT.replace('gnss = ["single"]', 'gnss = ["single"]\ncalibration = ["nope"]'))
_campaign_case("unknown key", CAMPAIGN_TEXT + "\n[extra]\nx = 1\n", r"extra: unknown key")
for i, text in enumerate(truncations(CAMPAIGN_TEXT, 4)):
    _campaign_case(f"truncated #{i}", text, r"c\.toml: .*TOML syntax error")
for i, data in enumerate(not_utf8(CAMPAIGN_TEXT)):
    _campaign_case(f"not UTF-8 #{i}", data, r"c\.toml: not a UTF-8 text file")
for i, data in enumerate(GARBAGE[:2]):
    _campaign_case(f"garbage #{i}", data)
add("campaign with a bad mission", lambda w, t: [
    "campaign", put(t, "c.toml", sub(CAMPAIGN_TEXT, "missions", json.dumps([put(t, "bad.toml", sub(
        MISSION_TEXT, "bank_deg", "nan", 1))]))), "--out", str(t / "o")], r"bad\.toml.*bank_deg")

# -- grade files ------------------------------------------------------------
GRADE_TEXT = GRADE.read_text()
GRADE_CMDS = (
    lambda g, w, t: ["allan", g, "--out", str(t / "o")],
    lambda g, w, t: ["calibrate", g],
    lambda g, w, t: ["sense", str(w.run), "--imu", g, "--out", str(t / "o")],
    lambda g, w, t: ["run", str(MISSION), "--imu", g, "--out", str(t / "o")],
)
GRADE_MUTATIONS = [("range_dps", "nan"), ("range_dps", "-1"), ("range_dps", '"x"'), ("arw_dpsh", "inf"),
                   ("bias_tau_s", "0"), ("range_g", "1e999"), ("vrw_mpsh", "-0.1"),
                   ("bias_instability_ug", "nan"), ("lsb_rad", "[1]"), ("scale_factor_ppm", "true"),
                   ("name", "1"), ("misalignment_mrad", "1" + "0" * 400)]


def _grade_case(id_, data, names=r"g\.toml"):
    cmd = GRADE_CMDS[len(CASES) % len(GRADE_CMDS)]
    add(f"grade {id_} ({cmd('', _DUMMY, Path())[0]})", lambda w, t, d=data, c=cmd: c(put(t, "g.toml", d), w, t), names)


for key, v in GRADE_MUTATIONS:
    _grade_case(f"{key}={v[:10]}", sub(GRADE_TEXT, key, v), rf"g\.toml: .*{key}")
_grade_case("bias_model pink", GRADE_TEXT.replace("[gyro]\n", '[gyro]\nbias_model = "pink"\n'), r"bias_model")
_grade_case("output_rate_hz 0", GRADE_TEXT.replace('description =', 'output_rate_hz = 0\ndescription ='), r"output_rate_hz")
_grade_case("gyro not a table", GRADE_TEXT.replace("[gyro]", "gyro_x = 1\n[gyro_]"), r"unknown key")
for i, text in enumerate(truncations(GRADE_TEXT, 3)):
    _grade_case(f"truncated #{i}", text, r"TOML syntax error")
for i, data in enumerate(not_utf8(GRADE_TEXT)[:2]):
    _grade_case(f"not UTF-8 #{i}", data, r"not a UTF-8 text file")

# -- GNSS spec files --------------------------------------------------------
for i, (key, v) in enumerate([("rate_hz", "nan"), ("rate_hz", "0"), ("latency_s", "inf"), ("latency_s", "1e9"),
                              ("pos_white_sigma_m", "[1, nan]"), ("pos_white_sigma_m", '"x"'),
                              ("preset", '"galileo"')]):
    text = sub(GNSS, key, v)
    if i % 2:
        add(f"gnss spec {key}={v}", lambda w, t, d=text: ["run", str(MISSION), "--gnss", put(t, "s.toml", d)], key)
    else:
        add(f"gnss spec {key}={v} (sense)", lambda w, t, d=text: [
            "sense", str(w.run), "--imu", "book-mems", "--gnss", put(t, "s.toml", d), "--out", str(t / "o")], key)
for i, data in enumerate(not_utf8(GNSS)[:2] + [GNSS[:20]]):
    add(f"gnss spec broken #{i}", lambda w, t, d=data: ["sense", str(w.run), "--imu", "book-mems", "--gnss",
                                                          put(t, "s.toml", d), "--out", str(t / "o")], r"s\.toml")

# -- calibration files ------------------------------------------------------


def _cal(**change):
    d = json.loads(json.dumps(CALIBRATION))
    for k, v in change.items():
        if k.startswith("c0_"):
            d["coefficients"][0][k[3:]] = v
        elif v is ...:
            d.pop(k)
        else:
            d[k] = v
    return json.dumps(d)


CAL_TEXT = _cal()
CAL_CASES = {
    "a list": "[1, 2]", "a string": '"x"', "null": "null", "a number": "5",
    "format": _cal(format="other"), "version 2": _cal(version=2), "grade empty": _cal(grade=""),
    "procedure": _cal(procedure="x"), "seed -1": _cal(seed=-1), "seed 2^64": _cal(seed=2**64),
    "seed 1.5": _cal(seed=1.5), "unit_seed str": _cal(unit_seed="1"), "date": _cal(date="yesterday"),
    "site list": _cal(site=[1]), "site lat": _cal(site={"lat_rad": 9.0}), "duration 0": _cal(duration_s=0),
    "rate str": _cal(rate_hz="x"), "coefficients object": _cal(coefficients={}),
    "coefficients [5]": _cal(coefficients=[5]), "no coefficients": _cal(coefficients=...),
    "coefficient name": _cal(c0_name="nope"), "coefficient unit": _cal(c0_unit="m"),
    "estimate str": _cal(c0_estimate="0.1"), "sigma -1": _cal(c0_sigma=-1.0), "fits list": _cal(fits=[1]),
    "estimate NaN": CAL_TEXT.replace('"estimate": 0.1', '"estimate": NaN'),
    "estimate Infinity": CAL_TEXT.replace('"estimate": 0.1', '"estimate": -Infinity'),
    "estimate 1e400": CAL_TEXT.replace('"estimate": 0.1', '"estimate": 1e400'),
    "estimate 5000 digits": CAL_TEXT.replace('"estimate": 0.1', '"estimate": 1' + "0" * 5000),
    "deeply nested": "[" * 100000 + "]" * 100000, "truncated": CAL_TEXT[:len(CAL_TEXT) // 2],
    "not UTF-8": CAL_TEXT.encode("utf-16"), "empty": b"", "binary": bytes(range(256)),
    "other grade": _cal(grade="tactical"),
}
for i, (id_, data) in enumerate(CAL_CASES.items()):
    if i % 4 == 3:
        add(f"calibration {id_} (campaign)", lambda w, t, d=data: [
            "campaign", str(CAMPAIGN), "--calibration", put(t, "cal.json", d), "--out", str(t / "o")], r"cal\.json")
    else:
        add(f"calibration {id_}", lambda w, t, d=data: [
            "run", str(MISSION), "--calibration", put(t, "cal.json", d), "--out", str(t / "o")], r"cal\.json")

# -- run directories (testbed sense, export, stream) ------------------------


def _copy_run(src: Path, dst: Path) -> Path:
    import shutil
    shutil.copytree(src, dst)
    return dst


def _parquet_bytes(p: Path) -> bytes:
    return p.read_bytes()


def _rewrite_truth(d: Path, change: Callable) -> None:
    import pyarrow.parquet as pq
    df = pq.read_table(d / "truth.parquet").to_pandas()
    change(df)
    df.to_parquet(d / "truth.parquet", index=False)


def _nan_lat(df):
    df.loc[5, "lat_rad"] = np.nan


def _back_in_time(df):
    df.loc[7, "t_s"] = 0.0


def _bad_mode(df):
    df["mode"] = df["mode"].astype(str)
    df.loc[3, "mode"] = "barrel-roll"


def _float_segment(df):
    df["segment"] = df["segment"].astype(float) + 0.5


def _no_lat(df):
    del df["lat_rad"]


def json_corruptions(name: str) -> dict:
    """Six ways a run directory's JSON file ``name`` is broken, by id."""
    def f(d):
        return d / name

    def to_dir(d):
        f(d).unlink()
        f(d).mkdir()
    return {f"{name} missing": lambda d: f(d).unlink(), f"{name} garbage": lambda d: f(d).write_text("{not json"),
            f"{name} a list": lambda d: f(d).write_text("[1, 2]"),
            f"{name} not UTF-8": lambda d: f(d).write_bytes(b'{"mission": "\xff"}'),
            f"{name} a directory": to_dir,
            f"{name} deep": lambda d: f(d).write_text("[" * 100000 + "]" * 100000)}


RUN_CORRUPTIONS = {
    "truth truncated": lambda d: (d / "truth.parquet").write_bytes(_parquet_bytes(d / "truth.parquet")[:1000]),
    "truth garbage": lambda d: (d / "truth.parquet").write_bytes(b"PAR1" + bytes(range(256)) + b"PAR1"),
    "truth empty": lambda d: (d / "truth.parquet").write_bytes(b""),
    "truth missing": lambda d: (d / "truth.parquet").unlink(),
    "truth a directory": lambda d: ((d / "truth.parquet").unlink(), (d / "truth.parquet").mkdir()),
    "truth NaN": lambda d: _rewrite_truth(d, _nan_lat),
    "truth time backwards": lambda d: _rewrite_truth(d, _back_in_time),
    "truth bad mode": lambda d: _rewrite_truth(d, _bad_mode),
    "truth float segment": lambda d: _rewrite_truth(d, _float_segment),
    "truth missing column": lambda d: _rewrite_truth(d, _no_lat),
    **json_corruptions("run.json"),
}
RUN_CMDS = (
    lambda d, t: ["export", str(d), "--format", "csv", "--out", str(t / "o")],
    lambda d, t: ["sense", str(d), "--imu", "book-mems", "--out", str(t / "o")],
    lambda d, t: ["stream", str(d), "--speed", "0", "--tlog", str(t / "x.tlog")],
    lambda d, t: ["export", str(d), "--format", "kfgins", "--out", str(t / "o")],
)


def _run_case(id_, corrupt, cmd, full=False):
    def argv(w, t):
        d = _copy_run(w.full if full else w.run, t / "rd")
        corrupt(d)
        return cmd(d, t)
    add(id_, argv, r"rd")


for i, (id_, corrupt) in enumerate(RUN_CORRUPTIONS.items()):
    for j in (0, 1):
        cmd = RUN_CMDS[(i + j) % len(RUN_CMDS)]
        _run_case(f"run dir {id_} ({cmd(Path('x'), Path())[0]} {j})", corrupt, cmd, full=cmd is RUN_CMDS[2])


def _write_parquet(path: Path, df: pd.DataFrame) -> None:
    df.to_parquet(path, index=False)


STREAM_CORRUPTIONS = {
    "nav garbage": lambda d: (d / "nav.parquet").write_bytes(b"PAR1xxxxPAR1"),
    "nav truncated": lambda d: (d / "nav.parquet").write_bytes((d / "nav.parquet").read_bytes()[:300]),
    "imu garbage": lambda d: (d / "imu.parquet").write_bytes(b"garbage"),
    "gnss empty": lambda d: _write_parquet(d / "gnss.parquet", pd.read_parquet(d / "gnss.parquet").iloc[:0]),
    "imu missing column": lambda d: _write_parquet(d / "imu.parquet", pd.read_parquet(d / "imu.parquet").drop(
        columns="dvx_mps")),
    "imu time backwards": lambda d: _write_parquet(d / "imu.parquet", pd.read_parquet(d / "imu.parquet").iloc[::-1]),
    "nav other times": lambda d: _write_parquet(d / "nav.parquet", pd.read_parquet(d / "nav.parquet").iloc[:-3]),
    "nav without master": lambda d: _write_parquet(d / "nav.parquet", pd.read_parquet(d / "nav.parquet").drop(
        columns=[c for c in pd.read_parquet(d / "nav.parquet").columns if c.startswith("master.")])),
    "errors.json garbage": lambda d: (d / "errors.json").write_text("{"),
    "errors.json not UTF-8": lambda d: (d / "errors.json").write_bytes(b'{"x": "\xff"}'),
    "errors.json a list": lambda d: (d / "errors.json").write_text("[]"),
    "baro missing": lambda d: (d / "baro.parquet").unlink(),
}
def _meta(d: Path, **change) -> None:
    m = json.loads((d / "run.json").read_text())
    m.update(change)
    (d / "run.json").write_text(json.dumps(m))


for key, v in (("gps_week", 1e300), ("gps_week", "x"), ("gps_week", -1), ("gps_sow_s", float("inf")),
               ("gps_sow_s", None), ("gps_sow_s", 604800.0)):
    _run_case(f"run.json {key}={v} (export kfgins)", lambda d, k=key, v=v: _meta(d, **{k: v}), RUN_CMDS[3])

for id_, corrupt in STREAM_CORRUPTIONS.items():
    _run_case(f"stream dir {id_}", corrupt, RUN_CMDS[2], full=True)

# -- campaign directories (testbed summarize, campaign --out) ---------------


def _camp_case(id_, corrupt, command: str, names=r"cd", code=2):
    def argv(w, t):
        d = _copy_run(w.camp, t / "cd")
        corrupt(d)
        return ["summarize", str(d), "--no-plots"] if command == "summarize" else ["campaign", str(CAMPAIGN),
                                                                                  "--out", str(d)]
    add(f"campaign dir {id_} ({command})", argv, names, code=code)


def _result(d: Path) -> Path:
    return next((d / "results").glob("*.parquet"))


CAMP_CORRUPTIONS = {
    **json_corruptions("manifest.json"),
    "result garbage": lambda d: _result(d).write_bytes(b"PAR1garbagePAR1"),
    "result truncated": lambda d: _result(d).write_bytes(_result(d).read_bytes()[:200]),
    "result empty": lambda d: _result(d).write_bytes(b""),
    "result other table": lambda d: _write_parquet(_result(d), pd.DataFrame({"a": [1.0]})),
    "second result garbage": lambda d: (d / "results" / "0123456789ab.parquet").write_bytes(b"\x00" * 100),
}
for id_, corrupt in CAMP_CORRUPTIONS.items():
    # an unreadable or foreign result file is named and skipped, the rest summarized (exit 0)
    _camp_case(id_, corrupt, "summarize", names=r"results.*skipped" if "result" in id_ else r"cd",
               code=0 if "result" in id_ else 2)
    # testbed campaign --out reads the manifest (the results only by name: a missing manifest
    # or a corrupt result there is a campaign to run or resume, not a malformed input)
    if id_.startswith("manifest") and id_ != "manifest.json missing":
        _camp_case(id_, corrupt, "campaign")
add("summarize a missing dir", lambda w, t: ["summarize", str(t / "nope")], r"nope")
add("summarize a file", lambda w, t: ["summarize", str(w.afile)], r"afile")
add("summarize /proc", lambda w, t: ["summarize", "/proc"], r"/proc")

# -- regression baselines ---------------------------------------------------
BASE = json.loads(BASELINE.read_text())


def _base(change: Callable) -> str:
    d = json.loads(json.dumps(BASE))
    change(d)
    return json.dumps(d)


BASELINE_CASES = {
    "garbage": "{x", "a list": "[]", "version 2": _base(lambda d: d.update(version=2)),
    "figures empty": _base(lambda d: d.update(figures=[])), "figures [5]": _base(lambda d: d.update(figures=[5])),
    "figures object": _base(lambda d: d.update(figures={"a": 1})),
    "figure missing field": _base(lambda d: d["figures"][0].pop("center")),
    "direction": _base(lambda d: d["figures"][0].update(direction="up")),
    "scale": _base(lambda d: d["figures"][0].update(scale="cubic")),
    "center str": _base(lambda d: d["figures"][0].update(center="1")),
    "spread -1": _base(lambda d: d["figures"][0].update(spread=-1.0)),
    "n 0": _base(lambda d: d["figures"][0].update(n=0)),
    "center NaN": _base(lambda d: d["figures"][0].update(center=0.5)).replace('"center": 0.5', '"center": NaN', 1),
    "tolerance str": _base(lambda d: d.update(tolerance="x")),
    "k_sigma str": _base(lambda d: d["tolerance"].update(k_sigma="3")),
    "not UTF-8": b'{"version": 1, "x": "\xff"}', "missing": None,
}
for id_, data in BASELINE_CASES.items():
    add(f"baseline {id_}", lambda w, t, d=data: ["regress", "--workers", "1", "--baseline",
                                                   put(t, "b.json", d) if d is not None else str(t / "b.json")],
        r"b\.json")

# -- options ---------------------------------------------------------------
M = str(MISSION)
OPTION_CASES = [
    # (id, argv(world, tmp), names)
    ("fly --seed -1", lambda w, t: ["fly", M, "--seed", "-1"], r"--seed"),
    ("fly --seed 2^64", lambda w, t: ["fly", M, "--seed", str(2**64)], r"--seed"),
    ("fly --seed x", lambda w, t: ["fly", M, "--seed", "x"], r"--seed"),
    ("fly --seed 1.5", lambda w, t: ["fly", M, "--seed", "1.5"], r"--seed"),
    ("fly --imu-rate 0", lambda w, t: ["fly", M, "--imu-rate", "0"], r"--imu-rate"),
    ("fly --imu-rate nan", lambda w, t: ["fly", M, "--imu-rate", "nan"], r"--imu-rate"),
    ("fly --imu-rate inf", lambda w, t: ["fly", M, "--imu-rate", "inf"], r"--imu-rate"),
    ("fly --imu-rate -5", lambda w, t: ["fly", M, "--imu-rate=-5"], r"--imu-rate"),
    ("fly --imu-rate 2000", lambda w, t: ["fly", M, "--imu-rate", "2000"], r"imu_rate_hz: 2000"),
    ("fly --aircraft", lambda w, t: ["fly", M, "--aircraft", "concorde"], r"aircraft.*concorde"),
    ("closure --gravity", lambda w, t: ["closure", M, "--gravity", "flat"], r"--gravity"),
    ("closure --imu-rate 1e9", lambda w, t: ["closure", M, "--imu-rate", "1e9"], r"--imu-rate"),
    ("sense --seed -1", lambda w, t: ["sense", str(w.run), "--imu", "book-mems", "--seed", "-1"], r"--seed"),
    ("sense --unit-seed -1", lambda w, t: ["sense", str(w.run), "--imu", "book-mems", "--unit-seed", "-1"],
     r"--unit-seed"),
    ("sense --imu-rate 0", lambda w, t: ["sense", str(w.run), "--imu", "book-mems", "--imu-rate", "0"], r"--imu-rate"),
    ("sense --imu-rate nan", lambda w, t: ["sense", str(w.run), "--imu", "book-mems", "--imu-rate", "nan"],
     r"--imu-rate"),
    ("sense --imu-rate 7", lambda w, t: ["sense", str(w.run), "--imu", "book-mems", "--imu-rate", "7",
                                         "--out", str(t / "o")], r"output_rate_hz: 7"),
    *[(f"sense --lever-arm {v}", lambda w, t, v=v: ["sense", str(w.run), "--imu", "book-mems", "--lever-arm", v,
                                                    "--out", str(t / "o")], r"--lever-arm")
      for v in ("nan,0,0", "0,inf,0", "1e9,0,0", "1,2", "x,y,z", "0,0,0,0")],
    *[(f"sense --outage {v}", lambda w, t, v=v: ["sense", str(w.run), "--imu", "book-mems", f"--outage={v}",
                                                 "--out", str(t / "o")], r"--outage")
      for v in ("-5:10", "10:-5", "nan:10", "10:inf", "100:10", "0:100", "x", "1:2:3", "1e9:1", "5:0")],
    ("sense two outages over the whole flight", lambda w, t: [
        "sense", str(w.run), "--imu", "book-mems", "--outage", "0:4", "--outage", "3:10", "--out", str(t / "o")],
     r"--outage: outages\[0\] 0:4, outages\[1\] 3:10 cover the whole flight"),
    ("sense --outage -5:10 as two words", lambda w, t: ["sense", str(w.run), "--imu", "book-mems", "--outage",
                                                        "-5:10"], r"--outage.*--outage=-5:10"),
    ("sense --disable", lambda w, t: ["sense", str(w.run), "--imu", "book-mems", "--disable", "gravity",
                                      "--out", str(t / "o")], r"disabled terms"),
    ("sense --imu", lambda w, t: ["sense", str(w.run), "--imu", "nope"], r"nope"),
    ("sense --gnss", lambda w, t: ["sense", str(w.run), "--imu", "book-mems", "--gnss", "nope"], r"nope"),
    ("sense not a run", lambda w, t: ["sense", str(t), "--imu", "book-mems"], r"truth\.parquet"),
    ("allan --hours 0", lambda w, t: ["allan", "book-mems", "--hours", "0"], r"--hours"),
    ("allan --hours nan", lambda w, t: ["allan", "book-mems", "--hours", "nan"], r"--hours"),
    ("allan --hours inf", lambda w, t: ["allan", "book-mems", "--hours", "inf"], r"--hours"),
    ("allan --hours 100", lambda w, t: ["allan", "book-mems", "--hours", "100"], r"--hours"),
    ("allan --seed -1", lambda w, t: ["allan", "book-mems", "--seed", "-1"], r"--seed"),
    ("allan grade", lambda w, t: ["allan", "nope"], r"nope"),
    ("run --seed -1", lambda w, t: ["run", M, "--seed", "-1"], r"--seed"),
    ("run --unit-seed 2^64", lambda w, t: ["run", M, "--unit-seed", str(2**64)], r"--unit-seed"),
    *[(f"run --outage {v}", lambda w, t, v=v: ["run", M, f"--outage={v}", "--out", str(t / "o")], r"outage")
      for v in ("-5:10", "nan:1", "1e6:10", "10:1e6", "10")],
    ("run --imu", lambda w, t: ["run", M, "--imu", "nope"], r"nope"),
    ("run --gnss", lambda w, t: ["run", M, "--gnss", "nope.toml"], r"nope"),
    ("run --calibration", lambda w, t: ["run", M, "--calibration", "nope.json"], r"nope\.json"),
    ("run --aircraft", lambda w, t: ["run", M, "--aircraft", "x"], r"aircraft"),
    ("demo --seed -1", lambda w, t: ["demo", "--seed", "-1"], r"--seed"),
    ("campaign --workers 0", lambda w, t: ["campaign", str(CAMPAIGN), "--out", str(t / "o"), "--workers", "0"],
     r"--workers"),
    ("campaign --workers 1000", lambda w, t: ["campaign", str(CAMPAIGN), "--out", str(t / "o"), "--workers", "1000"],
     r"--workers"),
    ("campaign --workers x", lambda w, t: ["campaign", str(CAMPAIGN), "--out", str(t / "o"), "--workers", "x"],
     r"--workers"),
    ("campaign --engine", lambda w, t: ["campaign", str(CAMPAIGN), "--out", str(t / "o"), "--engine", "spark"],
     r"--engine"),
    ("campaign --scheduler without dask", lambda w, t: ["campaign", str(CAMPAIGN), "--out", str(t / "o"),
                                                        "--scheduler", "tcp://127.0.0.1:1"], r"--scheduler"),
    ("campaign --calibration", lambda w, t: ["campaign", str(CAMPAIGN), "--out", str(t / "o"), "--calibration",
                                             "nope.json"], r"nope\.json"),
    ("campaign without --out", lambda w, t: ["campaign", str(CAMPAIGN)], r"--out"),
    ("campaign in another campaign's dir", lambda w, t: [
        "campaign", str(REPO / "campaigns" / "example.toml"), "--out", str(w.camp)], r"different campaign"),
    ("regress --workers 0", lambda w, t: ["regress", "--workers", "0"], r"--workers"),
    ("regress --campaign", lambda w, t: ["regress", "--campaign", "nope.toml"], r"nope\.toml"),
    ("regress --out with results", lambda w, t: ["regress", "--out", str(w.camp), "--workers", "1"], r"--out"),
    ("stream --speed nan", lambda w, t: ["stream", str(w.full), "--speed", "nan"], r"--speed"),
    ("stream --speed -1", lambda w, t: ["stream", str(w.full), "--speed=-1"], r"--speed"),
    ("stream --speed inf", lambda w, t: ["stream", str(w.full), "--speed", "inf"], r"--speed"),
    ("stream --speed x", lambda w, t: ["stream", str(w.full), "--speed", "x"], r"--speed"),
    ("stream --duration 0", lambda w, t: ["stream", str(w.full), "--duration", "0"], r"--duration"),
    ("stream --duration nan", lambda w, t: ["stream", str(w.full), "--duration", "nan"], r"--duration"),
    ("stream --imu-rate 0", lambda w, t: ["stream", str(w.full), "--imu-rate", "0"], r"--imu-rate"),
    ("stream --imu-rate nan", lambda w, t: ["stream", str(w.full), "--imu-rate", "nan"], r"--imu-rate"),
    ("stream --nav-rate inf", lambda w, t: ["stream", str(w.full), "--nav-rate", "inf"], r"--nav-rate"),
    ("stream --nav-rate 7", lambda w, t: ["stream", str(w.full), "--speed", "0", "--tlog", str(t / "x.tlog"),
                                          "--nav-rate", "7"], r"--nav-rate"),
    ("stream --to", lambda w, t: ["stream", str(w.full), "--to", "carrier-pigeon"], r"--to"),
    ("stream --to port", lambda w, t: ["stream", str(w.full), "--to", "udpout:127.0.0.1:99999"], r"--to|port"),
    ("stream --platform", lambda w, t: ["stream", str(w.full), "--speed", "0", "--tlog", str(t / "x.tlog"),
                                        "--platform", "kalman"], r"--platform"),
    ("stream --hil-eph", lambda w, t: ["stream", str(w.full), "--hil-eph", "m"], r"--hil-eph"),
    ("stream source", lambda w, t: ["stream", str(t / "nope")], r"nope"),
    ("calibrate --seed -1", lambda w, t: ["calibrate", "book-mems", "--seed", "-1"], r"--seed"),
    ("calibrate --seed 2^64", lambda w, t: ["calibrate", "book-mems", "--seed", str(2**64)], r"--seed"),
    ("calibrate --seed x", lambda w, t: ["calibrate", "book-mems", "--seed", "x"], r"--seed"),
    ("calibrate --procedure", lambda w, t: ["calibrate", "book-mems", "--procedure", "sixteen"], r"--procedure"),
    ("calibrate grade", lambda w, t: ["calibrate", "nope"], r"nope"),
    ("export --format", lambda w, t: ["export", str(w.run), "--format", "xls", "--out", str(t / "o")], r"--format"),
    ("export not a run", lambda w, t: ["export", str(t), "--format", "csv", "--out", str(t / "o")], r"truth"),
    ("no command", lambda w, t: [], None),
    ("unknown command", lambda w, t: ["teleport"], r"teleport"),
    ("unknown option", lambda w, t: ["fly", M, "--colour", "red"], r"--colour"),
]
for id_, argv, names in OPTION_CASES:
    add(f"option {id_}", argv, names)

# -- flight logs (testbed replay) ------------------------------------------
# Small logs in their real formats, written by our own exporters from the analytic truth of
# tests.test_io (no flight): each is refused while it is read, before any navigation.

def _made(w: World, fmt: str, **kw) -> Path:
    """The directory of a synthetic run and its log (``run/``, ``log/``), made once per world."""
    from helpers import synthetic_log
    d = w.root / "logs" / "-".join([fmt, *(f"{k}={v}" for k, v in sorted(kw.items()))])
    if not d.is_dir():
        synthetic_log(d, fmt, **kw)
    return d


def _log(w: World, t: Path, fmt: str, **kw) -> Path:
    """A synthetic log in ``t``: a copy of the one made once per world (cases cut it), or,
    with tables changed by callables, made for the case."""
    from helpers import LOG_NAMES, synthetic_log
    if any(callable(v) for v in kw.values()):
        return synthetic_log(t / "mk", fmt, **kw)
    (t / "mk").mkdir(exist_ok=True)
    return Path(shutil.copy(_made(w, fmt, **kw) / "log" / LOG_NAMES[fmt], t / "mk"))


def _cut(p: Path, n: int) -> Path:
    p.write_bytes(p.read_bytes()[:n])
    return p


def _ulog_without(w: World, t: Path, keep: tuple) -> Path:
    """The synthetic ULog rewritten with only the topics of ``keep`` (values unchanged)."""
    import warnings
    from pyulog import ULog
    from testbed.io.ulog_writer import ULogWriter
    src = _log(w, t, "ulog")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = ULog(str(src))
    w = ULogWriter(u.start_timestamp)
    for d in u.data_list:
        if d.name in keep:
            fields = [(f.type_str, f.field_name, 1) for f in d.field_data]
            w.topic(d.name, fields)
            w.add(d.name, d.multi_id, **{f.field_name: d.data[f.field_name] for f in d.field_data})
    return w.write(t / "only.ulg")


def _bin_without(w: World, t: Path, drop: tuple) -> Path:
    """The synthetic DataFlash log with every message of the types ``drop`` removed."""
    from helpers import bin_without
    return bin_without(_log(w, t, "ardupilot-bin"), drop, t / "without.bin")


def _prior_file(t: Path, text: str) -> str:
    return put(t, "prior.json", text)


R = lambda w, t: str(_log(w, t, "ulog"))                 # noqa: E731  a good log, for the option cases
LOG_CASES = [
    ("no such file", lambda w, t: ["replay", t / "none.ulg"], r"none\.ulg: no such file"),
    ("an empty file", lambda w, t: ["replay", put(t, "empty.bin", b"")], r"empty\.bin"),
    ("random bytes", lambda w, t: ["replay", put(t, "noise.bin", np.random.default_rng(5).bytes(4096))],
     r"noise\.bin: not a recognized flight log"),
    ("not UTF-8 text", lambda w, t: ["replay", put(t, "latin.txt", "1 2 3\n\xe9\xe8".encode("latin-1"))],
     r"latin\.txt"),
    ("a directory without streams", lambda w, t: ["replay", w.root], r"fuzz-world"),
    ("ulog cut in the magic", lambda w, t: ["replay", _cut(_log(w, t, "ulog"), 5)], r"run\.ulg"),
    ("ulog cut in the definitions", lambda w, t: ["replay", _cut(_log(w, t, "ulog"), 300)], r"run\.ulg"),
    ("ulog cut after a few data", lambda w, t: ["replay", _cut(_log(w, t, "ulog"), 20000)], r"run\.ulg"),
    ("bin cut in the first FMT", lambda w, t: ["replay", _cut(_log(w, t, "ardupilot-bin"), 50)], r"run\.bin"),
    ("bin cut after a few data", lambda w, t: ["replay", _cut(_log(w, t, "ardupilot-bin"), 9000)], r"run\.bin"),
    ("ulog without IMU", lambda w, t: ["replay", _ulog_without(w, t, ("vehicle_gps_position", "vehicle_attitude"))],
     r"only\.ulg: no IMU topic"),
    ("bin without IMU", lambda w, t: ["replay", _bin_without(w, t, ("IMU", "IMT"))], r"without\.bin: .*IMU"),
    ("ulog IMU at 10 Hz", lambda w, t: ["replay", _log(w, t, "ulog", rate_hz=10.0)], r"run\.ulg: .*too slow"),
    ("bin IMU at 10 Hz", lambda w, t: ["replay", _log(w, t, "ardupilot-bin", rate_hz=10.0)], r"run\.bin: .*too slow"),
    ("ulog of 2 s", lambda w, t: ["replay", _log(w, t, "ulog", duration_s=2.0)], r"run\.ulg: .*too short"),
    ("bin of 2 s", lambda w, t: ["replay", _log(w, t, "ardupilot-bin", duration_s=2.0)], r"run\.bin: .*too short"),
    ("ulog IMU all NaN", lambda w, t: ["replay", _log(w, t, "ulog", imu=lambda im: im.assign(dvx_mps=np.nan))],
     r"run\.ulg: .*IMU samples"),
    ("bin IMU z up", lambda w, t: ["replay", _log(w, t, "ardupilot-bin",
                                                  imu=lambda im: im.assign(dvz_mps=-im["dvz_mps"]))],
     r"run\.bin: .*forward-right-down"),
    ("--format ulog on a DataFlash log", lambda w, t: ["replay", _log(w, t, "ardupilot-bin"), "--format", "ulog"],
     r"run\.bin"),
    ("--format ardupilot on a ULog", lambda w, t: ["replay", R(w, t), "--format", "ardupilot"], r"run\.ulg"),
    ("--format unknown", lambda w, t: ["replay", R(w, t), "--format", "px3"], r"--format"),
    ("--imu-instance absent", lambda w, t: ["replay", R(w, t), "--imu-instance", "3"], r"--imu-instance 3"),
    ("--imu-instance out of range", lambda w, t: ["replay", R(w, t), "--imu-instance", "99"], r"--imu-instance"),
    ("--imu-instance on a stream directory", lambda w, t: ["replay", _made(w, "ulog") / "run",
                                                            "--imu-instance", "0"], r"--imu-instance"),
    ("--imu-grade unknown", lambda w, t: ["replay", R(w, t), "--imu-grade", "navigation-grade"], r"navigation-grade"),
    ("--imu-prior missing", lambda w, t: ["replay", R(w, t), "--imu-prior", t / "nope.json"], r"nope\.json"),
    ("--imu-prior not JSON", lambda w, t: ["replay", R(w, t), "--imu-prior", _prior_file(t, "{oops")], r"prior\.json"),
    ("--imu-prior unknown field", lambda w, t: ["replay", R(w, t), "--imu-prior",
                                                _prior_file(t, '{"gyro_bias_colour": 1}')], r"prior\.json"),
    ("--imu-prior with a grade", lambda w, t: ["replay", R(w, t), "--imu-prior", _prior_file(t, "{}"),
                                               "--imu-grade", "book-mems"], r"--imu-grade|--imu-prior"),
    ("--reference missing", lambda w, t: ["replay", R(w, t), "--reference", t / "truth.parquet"], r"truth\.parquet"),
    ("--reference not a table", lambda w, t: ["replay", R(w, t), "--reference", put(t, "ref.csv", "a,b\n1,2\n")],
     r"ref\.csv"),
    ("--start after the end of the log", lambda w, t: ["replay", R(w, t), "--start", "500"], r"--start"),
    ("--end before --start", lambda w, t: ["replay", R(w, t), "--start", "8", "--end", "4"], r"--end|--start"),
    ("--start not a number", lambda w, t: ["replay", R(w, t), "--start", "soon"], r"--start"),
    ("--initial-heading not a number", lambda w, t: ["replay", R(w, t), "--initial-heading", "north"],
     r"--initial-heading"),
    ("--gnss-latency NaN", lambda w, t: ["replay", R(w, t), "--gnss-latency", "nan"], r"--gnss-latency"),
    ("--vehicle unknown", lambda w, t: ["replay", R(w, t), "--vehicle", "blimp"], r"--vehicle"),
    ("--align unknown", lambda w, t: ["replay", R(w, t), "--align", "sideways"], r"--align"),
]
for id_, argv, names in LOG_CASES:
    add(f"replay {id_}", argv, names)


# -- output paths that cannot be written ------------------------------------
OUT_CMDS = {
    "fly": lambda w: ["fly", M, "--out"],
    "run": lambda w: ["run", M, "--out"],
    "demo": lambda w: ["demo", "--out"],
    "allan": lambda w: ["allan", "perfect", "--hours", "0.01", "--out"],
    "sense": lambda w: ["sense", str(w.run), "--imu", "book-mems", "--out"],
    "export": lambda w: ["export", str(w.run), "--format", "csv", "--out"],
    "campaign": lambda w: ["campaign", str(CAMPAIGN), "--out"],
    "regress": lambda w: ["regress", "--workers", "1", "--out"],
    "replay": lambda w: ["replay", str(w.afile), "--out"],
}
OUT_PATHS = {
    "under /proc": lambda w, t: "/proc/testbed-fuzz/out",
    "an existing file": lambda w, t: str(w.afile),
    "under a file": lambda w, t: str(w.afile / "sub"),
}
for cmd, head in OUT_CMDS.items():
    for where, path in OUT_PATHS.items():
        add(f"--out {where} ({cmd})", lambda w, t, h=head, p=path: [*h(w), p(w, t)], r"--out")
for where, path in OUT_PATHS.items():            # files: under /proc, under a file (twice)
    add(f"calibrate --out {where}", lambda w, t, p=path: ["calibrate", "perfect", "--procedure", "six-position",
                                                          "--out", p(w, t) + "/cal.json"], r"--out")
    add(f"stream --tlog {where}", lambda w, t, p=path: ["stream", str(w.full), "--speed", "0", "--tlog",
                                                        p(w, t) + "/x.tlog"], r"--tlog")
add("calibrate --out a directory", lambda w, t: ["calibrate", "perfect", "--procedure", "six-position",
                                                 "--out", str(w.root)], r"--out")
add("regress --update --baseline under /proc", lambda w, t: ["regress", "--update", "--workers", "1", "--baseline",
                                                             "/proc/testbed-fuzz/b.json"], r"--baseline")
add("summarize an unwritable campaign dir", lambda w, t: ["summarize", str(_proc_campaign(w, t))], r"summary\.json")


def _proc_campaign(w: World, t: Path) -> Path:
    """A campaign directory whose summary cannot be written: summary.json is a directory."""
    d = _copy_run(w.camp, t / "cd")
    (d / "summary.json").mkdir()
    return d


# -- an unreachable scheduler -----------------------------------------------
add("campaign --scheduler unreachable", lambda w, t: [
    "campaign", str(CAMPAIGN), "--out", str(t / "o"), "--engine", "dask", "--scheduler", "tcp://127.0.0.1:1"],
    r"--scheduler: cannot connect to 'tcp://127\.0\.0\.1:1' within 1 s")
add("campaign --scheduler not an address", lambda w, t: [
    "campaign", str(CAMPAIGN), "--out", str(t / "o"), "--engine", "dask", "--scheduler", "no-such-protocol://x"],
    r"--scheduler")


# ---------------------------------------------------------------------------
# running the corpus
# ---------------------------------------------------------------------------

def run_main(argv) -> int:
    """testbed ARGV in this process: the exit code (argparse's own exits too)."""
    try:
        return cli.main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code or 0)


def test_corpus_size():
    """At least 200 malformed inputs, every command among them."""
    assert len(CASES) >= 200, len(CASES)
    assert len({c.id for c in CASES}) == len(CASES)
    cmds = set()
    for c in CASES:
        for word in ("fly", "closure", "export", "sense", "allan", "run", "campaign", "summarize", "regress",
                     "stream", "calibrate", "demo", "replay"):
            if re.search(rf"\b{word}\b", c.id):
                cmds.add(word)
    assert cmds == {"fly", "closure", "export", "sense", "allan", "run", "campaign", "summarize", "regress",
                    "stream", "calibrate", "demo", "replay"}, cmds


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_malformed_input(case: Case, world, tmp_path, capfd):
    argv = case.argv(world, tmp_path)
    code = run_main(argv)
    out, err = capfd.readouterr()
    assert code == case.code, (argv, code, err[-2000:])
    assert "Traceback" not in out + err, err
    assert "testbed: internal error" not in err, err
    assert err.strip(), "no message"
    if case.names:
        assert re.search(case.names, err), (case.names, err[-2000:])
    assert not (Path(os.environ["TESTBED_CACHE_DIR"]) / "truth").exists(), "a case reached a flight"


# ---------------------------------------------------------------------------
# the top-level handler: internal errors, --debug, Ctrl-C, the OSError net
# ---------------------------------------------------------------------------

def _boom(a):
    raise RuntimeError("boom\nsecond line")


INTERNAL = re.compile(r"testbed: internal error: RuntimeError: boom \(details in (\S+); --debug shows the "
                      r"traceback\)\n")


def test_internal_error_is_one_line_and_a_log(world, tmp_path, monkeypatch, capfd):
    monkeypatch.setattr(cli, "cmd_export", _boom)
    argv = ["export", str(world.run), "--format", "csv", "--out", str(tmp_path / "o")]
    assert run_main(argv) == 1
    out, err = capfd.readouterr()
    m = INTERNAL.fullmatch(err)
    assert m, err
    assert out == "" and "Traceback" not in err
    log = Path(m.group(1))
    assert log.parent == tmp_path / "cache" / "errors" == cli.error_log_dir()
    text = log.read_text()
    assert "Traceback (most recent call last)" in text and "RuntimeError: boom" in text
    assert json.dumps(argv) in text and "_boom" in text


def test_error_logs_are_pruned(world, tmp_path, monkeypatch, capfd):
    monkeypatch.setattr(cli, "cmd_export", _boom)
    monkeypatch.setattr(cli, "MAX_ERROR_LOGS", 3)
    paths = []
    for _ in range(5):
        assert run_main(["export", str(world.run), "--format", "csv", "--out", str(tmp_path / "o")]) == 1
        paths.append(INTERNAL.fullmatch(capfd.readouterr().err).group(1))
    assert len(set(paths)) == 5                           # one log per error, none overwritten
    assert sorted(p.name for p in (tmp_path / "cache" / "errors").glob("*.log")) == sorted(
        Path(p).name for p in paths[2:])


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_shows_the_traceback(world, tmp_path, monkeypatch, capfd, where):
    monkeypatch.setattr(cli, "cmd_export", _boom)
    argv = ["export", str(world.run), "--format", "csv", "--out", str(tmp_path / "o")]
    with pytest.raises(RuntimeError, match="boom"):
        cli.main(["--debug", *argv] if where == "before" else [*argv, "--debug"])
    assert not (tmp_path / "cache" / "errors").exists()
    # a foreseeable error keeps its message and exit 2, with the traceback above it
    assert run_main(["--debug", "sense", str(world.run), "--imu", "nope"]) == 2
    err = capfd.readouterr().err
    assert "Traceback" in err and err.rstrip().endswith("or a path to a grade .toml file)")


def test_ctrl_c_and_os_errors(world, tmp_path, monkeypatch, capfd):
    def interrupted(a):
        raise KeyboardInterrupt

    def disk_full(a):
        raise OSError(28, "No space left on device", str(tmp_path / "o" / "x.csv"))

    argv = ["export", str(world.run), "--format", "csv", "--out", str(tmp_path / "o")]
    monkeypatch.setattr(cli, "cmd_export", interrupted)
    assert run_main(argv) == 130
    assert capfd.readouterr().err == "interrupted\n"
    monkeypatch.setattr(cli, "cmd_export", disk_full)
    assert run_main(argv) == 2
    assert capfd.readouterr().err == f"error: {tmp_path / 'o' / 'x.csv'}: No space left on device\n"


# ---------------------------------------------------------------------------
# the real entry point (a few subprocesses: ~2 s of imports each)
# ---------------------------------------------------------------------------

def _testbed(*argv, cwd, env_extra=None, code=None):
    env = {**os.environ, "TESTBED_CACHE_DIR": str(cwd / "cache"), **(env_extra or {})}
    prog = [sys.executable, "-m", "testbed.cli"] if code is None else [sys.executable, "-c", code]
    return subprocess.run([*prog, *map(str, argv)], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


def test_entry_point_bad_input_and_internal_error(tmp_path, world):
    p = Path(put(tmp_path, "m.toml", not_utf8(MISSION_TEXT)[0]))
    r = _testbed("fly", p, "--out", tmp_path / "o", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr + r.stdout
    assert r.stderr.startswith(f"error: {p}: not a UTF-8 text file")
    assert not (tmp_path / "o").exists()

    bad = Path(put(tmp_path, "cd/results/abc.parquet", b"PAR1garbagePAR1"))
    (bad.parents[1] / "manifest.json").write_text((world.camp / "manifest.json").read_text())
    r = _testbed("summarize", bad.parents[1], cwd=tmp_path)
    # a result file that is not one is named and skipped (the store's rule), never a traceback
    assert r.returncode == 0 and "Traceback" not in r.stderr and f"{bad}: " in r.stderr
    assert "skipped" in r.stderr

    code = ("import sys, testbed.cli as c\n"
            "def boom(a): raise ZeroDivisionError('division by zero')\n"
            "c.cmd_demo = boom\nsys.argv[0] = 'testbed'\nraise SystemExit(c.main())\n")
    r = _testbed("demo", cwd=tmp_path, code=code)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert re.fullmatch(r"testbed: internal error: ZeroDivisionError: division by zero \(details in "
                        rf"{re.escape(str(tmp_path))}/cache/errors/\S+\.log; --debug shows the traceback\)\n", r.stderr)
    r = _testbed("demo", "--debug", cwd=tmp_path, code=code)
    assert r.returncode == 1 and "Traceback (most recent call last)" in r.stderr
    assert r.stderr.rstrip().endswith("ZeroDivisionError: division by zero")


# ---------------------------------------------------------------------------
# outages against a flight
# ---------------------------------------------------------------------------

def test_check_outages_against_the_flight():
    from testbed.errors import InputError
    from testbed.sensors.gnss import check_outages
    assert check_outages([(10, 5), (50, 100)], 0.0, 60.0) == ((10.0, 5.0), (50.0, 100.0))  # may run past the end
    with pytest.raises(InputError, match=r"^cli: outages\[1\]: 70:5 starts after the flight ends at 60 s "
                                         r"\(allowed: start_s < 60\)$"):
        check_outages([(10, 5), (70, 5)], 0.0, 60.0, source="cli")
    with pytest.raises(InputError, match=r"outages\[0\] 0:60 covers the whole flight \(0 to 60 s\)"):
        check_outages([(0, 60)], 0.0, 60.0)
    with pytest.raises(InputError, match=r"outages\[0\] 30:40, outages\[2\] 0:31 cover the whole flight"):
        check_outages([(30, 40), (5, 1), (0, 31)], 0.0, 60.0)
    check_outages([(0, 30), (31, 40)], 0.0, 60.0)         # a second of fixes between them


# ---------------------------------------------------------------------------
# hypothesis: arbitrary values where numbers belong
# ---------------------------------------------------------------------------

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

FUZZ = settings(derandomize=True, max_examples=150, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
TOML_VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),           # nan, inf: TOML's own
    st.integers(min_value=-(10**400), max_value=10**400).map(str),
    st.text(max_size=8).map(json.dumps), st.booleans().map(lambda b: str(b).lower()),
    st.lists(st.integers(-5, 5), max_size=3).map(str))


@FUZZ
@given(field=st.sampled_from(MISSION_FIELDS + [("imu_rate_hz", 0), ("count", 0)]), value=TOML_VALUES)
def test_mission_fields_take_any_value(tmp_path, field, value):
    """Whatever a numeric mission field holds: a mission whose values are finite and within the
    documented ranges, or a MissionError naming the file -- nothing else."""
    from testbed.flight._segments import MAX_MISSION_S, planned_s
    from testbed.flight.missions import MissionError, load_mission
    key, nth = field
    p = Path(put(tmp_path, "h.toml", sub(MISSION_TEXT, key, value, nth)))
    try:
        m = load_mission(p)
    except MissionError as e:
        assert str(e).startswith(str(p)), e
        return
    import dataclasses
    for seg in m.segments:
        for f in dataclasses.fields(seg):
            v = getattr(seg, f.name)
            assert not isinstance(v, float) or np.isfinite(v), (f.name, v)
    assert sum(planned_s(s, m.aircraft) for s in m.segments) <= MAX_MISSION_S


JSON_VALUES = st.recursive(st.none() | st.booleans() | st.floats() | st.integers(-(10**30), 10**30)
                           | st.text(max_size=6), lambda c: st.lists(c, max_size=3)
                           | st.dictionaries(st.text(max_size=4), c, max_size=3), max_leaves=6)


@FUZZ
@given(key=st.sampled_from(["grade", "procedure", "seed", "unit_seed", "date", "site", "duration_s", "rate_hz",
                            "coefficients", "fits", "c0_name", "c0_unit", "c0_estimate", "c0_sigma", "c0_reason"]),
       value=JSON_VALUES)
def test_calibration_fields_take_any_value(tmp_path, key, value):
    """Any JSON value in any field of a calibration file: loaded, or an InputError naming it."""
    from testbed.calibration.calfile import load_calibration
    from testbed.errors import InputError
    p = Path(put(tmp_path, "h.json", _cal(**{key: value}).replace("NaN", "null").replace("Infinity", "1e400")))
    try:
        cal = load_calibration(p)
    except InputError as e:
        assert str(e).startswith(str(p)), e
        return
    for c in cal.coefficients.values():
        assert c.estimate is None or np.isfinite(c.estimate)


@FUZZ
@given(text=st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=10),
                      st.integers(-(10**30), 10**30).map(str)))
def test_number_options_take_any_text(text):
    """The CLI's number and seed types: a finite value in range, or argparse's error."""
    import argparse
    rate = cli.number_arg("HZ", 0, 1000, lo_open=True, unit=" Hz")
    for parse, ok in ((rate, lambda v: 0 < v <= 1000), (cli.seed_arg, lambda v: 0 <= v <= 2**63 - 1),
                      (cli.workers_arg, lambda v: 1 <= v <= cli.MAX_WORKERS)):
        try:
            v = parse(text)
        except argparse.ArgumentTypeError as e:
            assert "allowed" in str(e)
            continue
        assert ok(v) and np.isfinite(v), (text, v)


# ---------------------------------------------------------------------------
# a corrupt truth-cache entry; the importers (Python API, no CLI command)
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("command", ["closure", "run"])
def test_corrupt_truth_cache_entry_is_a_message(tmp_path, monkeypatch, capfd, command):
    """A cache entry whose truth.parquet is garbage: exit 2 naming it (or, where the cache
    verifies its entries and flies them again, the flight -- stubbed here), no traceback."""
    from testbed.flight import fly as fly_module
    from testbed.flight.cache import truth_key
    from testbed.flight.guidance import FlightError
    from testbed.flight.missions import load_mission

    def no_flight(*a, **k):
        raise FlightError("stub: the corrupt entry would be flown again")
    monkeypatch.setattr(fly_module, "fly", no_flight)
    m = load_mission(MISSION)
    entry = tmp_path / "cache" / "truth" / truth_key(m, float(m.imu_rate_hz), 0)
    entry.mkdir(parents=True)
    (entry / "truth.parquet").write_bytes(b"PAR1" + bytes(range(200)) + b"PAR1")
    (entry / "run.json").write_text("{}")
    argv = ["closure", str(MISSION)] if command == "closure" else ["run", str(MISSION), "--out", str(tmp_path / "o")]
    assert run_main(argv) == 2
    err = capfd.readouterr().err
    assert "Traceback" not in err and "testbed: internal error" not in err
    assert str(entry / "truth.parquet") in err or "stub: the corrupt entry" in err, err


IMPORT_FILES = {
    "empty": b"", "binary": bytes(range(256)) * 3, "NUL": b"\x00" * 100, "Parquet magic": b"PAR1xxxxPAR1",
    "Latin-1": "# caf\u00e9\nt_s,dthx_rad\n0,0\n".encode("latin-1"), "UTF-16": "t_s,lat_rad\n0,1\n".encode("utf-16"),
    "header only": b"t_s,dthx_rad,dthy_rad,dthz_rad,dvx_mps,dvy_mps,dvz_mps\n",
    "NaN": b"t_s,lat_rad,lon_rad,alt_m,dthx_rad,dthy_rad,dthz_rad,dvx_mps,dvy_mps,dvz_mps\n0,nan,0,0,0,0,0,0,0,0\n"
           b"1,0.8,nan,0,0,0,0,0,0,inf\n",
    "1e400": b"t_s,lat_rad,lon_rad,alt_m,dthx_rad,dthy_rad,dthz_rad,dvx_mps,dvy_mps,dvz_mps\n0,1e400,0,0,0,0,0,0,0,0\n",
    "text": b"t_s,lat_rad,lon_rad,alt_m,dthx_rad,dthy_rad,dthz_rad,dvx_mps,dvy_mps,dvz_mps\n0,abc,0,0,0,0,0,0,0,0\n",
    "time backwards": b"t_s,lat_rad,lon_rad,alt_m,dthx_rad,dthy_rad,dthz_rad,dvx_mps,dvy_mps,dvz_mps\n"
                      b"1,0.8,0.1,1,0,0,0,0,0,0\n0,0.8,0.1,1,0,0,0,0,0,0\n",
    "KF-GINS ragged": b"1 2 3\n4 5\n", "KF-GINS NaN": b"100.0 nan 0 0 0 0 0\n100.01 0 0 0 0 0 0\n",
}


@pytest.mark.parametrize("name", sorted(IMPORT_FILES))
def test_importers_refuse_malformed_files(tmp_path, name):
    """load_imu, load_gnss, load_truth on a malformed .csv, .parquet, .txt: InputError only."""
    import warnings

    from testbed.errors import InputError
    from testbed.io.importers import load_gnss, load_imu, load_truth
    for ext in (".csv", ".parquet", ".txt"):
        p = Path(put(tmp_path, f"x{ext}", IMPORT_FILES[name]))
        for load in (load_imu, load_gnss, load_truth):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with pytest.raises(InputError):
                    load(p)


@pytest.mark.parametrize("outage, mission_outage, names", [
    ("0:100", None, r"^error: outages: outages\[0\] 0:100 covers the whole flight \(0 to 8 s\)"),
    ("20:5", None, r"^error: outages: outages\[0\]: 20:5 starts after the flight ends at 8 s"),
    (None, (50.0, 10.0), r"m\.toml: gnss_outages: outages\[0\]: 50:10 starts after the flight ends at 8 s"),
])
def test_run_checks_outages_against_the_flight(tmp_path, monkeypatch, capfd, outage, mission_outage, names):
    """testbed run: outages are checked once the flight is known, before sensing and navigating
    (the flight is stubbed with the 8 s synthetic truth; navigate must not be reached)."""
    from helpers import synthetic_truth
    from testbed import pipeline
    from testbed.nav import navigator

    truth, meta = synthetic_truth(8.0, 50.0)
    monkeypatch.setattr(pipeline, "fly_truth", lambda *a, **k: (truth, meta, True))
    monkeypatch.setattr(navigator, "navigate", lambda *a, **k: pytest.fail("navigated"))
    text = MISSION_TEXT + ("" if mission_outage is None else
                           "\n[[gnss_outages]]\nstart_s = %r\nduration_s = %r\n" % mission_outage)
    argv = ["run", put(tmp_path, "m.toml", text), "--out", str(tmp_path / "o")]
    assert run_main(argv + ([f"--outage={outage}"] if outage else [])) == 2
    err = capfd.readouterr().err
    assert re.search(names, err), err
