"""The ``testbed`` command line: JSON contracts, exit codes, bad input without tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import closure_bound
from testbed.cli import main

REPO = Path(__file__).resolve().parents[1]
MANEUVERING = str(REPO / "missions" / "maneuvering.toml")


def run_cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "testbed.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO)


#: every subcommand of ``testbed`` (spelled out: the test is the list's second copy)
SUBCOMMANDS = ("fly", "closure", "export", "sense", "allan", "run", "replay", "campaign", "summarize",
               "regress", "stream", "demo", "generate", "calibrate")


def test_help_lists_every_subcommand():
    """``testbed --help`` lists exactly these commands, each on a line of its own under
    COMMAND (a substring would not do: "run" is in "runs"), and each answers --help."""
    r = run_cli("--help")
    assert r.returncode == 0
    block = r.stdout.split("COMMAND\n", 1)[1].split("\noptions:", 1)[0]
    listed = [line.split()[0] for line in block.splitlines() if line.startswith("    ") and
              not line.startswith("     ")]
    assert listed == list(SUBCOMMANDS)
    for cmd in SUBCOMMANDS:
        with pytest.raises(SystemExit) as e:
            main([cmd, "--help"])
        assert e.value.code == 0, cmd


def test_fly_json_and_files(flights, tmp_path, capsys):
    flights.get("maneuvering", "c172x")          # flown once per session; the CLI reads the cache
    out = tmp_path / "run"
    assert main(["fly", MANEUVERING, "--out", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    for key in ("duration_s", "mode_durations_s", "max_bank_deg", "max_load_factor",
                "max_rate_dps", "tracking"):
        assert key in s
    assert s["from_cache"] is True
    assert 55.0 < s["max_bank_deg"] < 70.0          # the mission's 60 deg turn
    assert s["max_load_factor"] > 1.7               # the pull-ups
    assert abs(sum(s["mode_durations_s"].values()) - s["duration_s"]) < 0.01
    assert {"segment", "max_alt_err_m", "max_heading_err_deg", "max_bank_err_deg",
            "max_airspeed_err_mps"} <= set(s["tracking"][0])
    for f in ("truth.parquet", "run.json", "flight.png"):
        assert (out / f).stat().st_size > 1000


def test_closure_json(flights, capsys):
    flights.get("maneuvering", "c172x")
    assert main(["closure", MANEUVERING, "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r) >= {"mission", "aircraft", "duration_s", "pos_err_h_m", "pos_err_v_m",
                      "vel_err_mps", "att_err_deg"}
    assert (r["mission"], r["aircraft"]) == ("maneuvering", "c172x")
    # the CLI prints closure_summary's figures: bounded near the measured ones (2.9 mm
    # horizontal, conftest's CLOSURE_MEASURED), not at the 5 m floor
    for k, b in closure_bound("maneuvering", "c172x").items():
        assert r[k] <= b, (k, r[k], b)


def test_export_kfgins_and_csv(flights, tmp_path, capsys):
    import numpy as np
    from testbed.io.kfgins import read_imu, read_nav
    flights.get("maneuvering", "c172x")
    run = tmp_path / "run"
    assert main(["fly", MANEUVERING, "--out", str(run), "--no-plot"]) == 0
    assert main(["export", str(run), "--format", "kfgins", "--out", str(tmp_path / "kf")]) == 0
    assert main(["export", str(run), "--format", "csv", "--out", str(tmp_path / "csv")]) == 0
    capsys.readouterr()
    truth, _ = flights.get("maneuvering", "c172x")
    imu = read_imu(tmp_path / "kf" / "truth_imu.txt")
    assert np.array_equal(imu.dtheta_rad, truth[["dthx_rad", "dthy_rad", "dthz_rad"]].to_numpy())
    nav = read_nav(tmp_path / "kf" / "truth.nav")
    assert np.max(np.abs(nav.lat_rad - truth["lat_rad"].to_numpy())) < 1e-12
    assert (tmp_path / "csv" / "truth.csv").stat().st_size > 10_000


BAD_MISSIONS = {
    "unknown segment type": ("[[segments]]\ntype = \"loop\"\nduration_s = 5.0\n", r"segments\[0\]\.type"),
    "missing field": ("[[segments]]\ntype = \"turn\"\nbank_deg = 30.0\n", r"segments\[0\]\.to_heading_deg"),
    "mistyped field": ("[[segments]]\ntype = \"straight\"\nduration_s = \"long\"\n",
                       r"segments\[0\]\.duration_s"),
    "bank beyond limit": ("[[segments]]\ntype = \"turn\"\nto_heading_deg = 90.0\nbank_deg = 80.0\n",
                          r"segments\[0\]\.bank_deg.*60"),
    "altitude below ground": ("[[segments]]\ntype = \"descent\"\nto_alt_m = 420.0\n",
                              r"segments\[0\]\.to_alt_m"),
}
HEADER = """name = "bad"
aircraft = "{aircraft}"
[start]
lat_deg = 47.0
lon_deg = 8.0
heading_deg = 0.0
ground_alt_m = 400.0
alt_m = 1500.0
"""


@pytest.mark.parametrize("case", sorted(BAD_MISSIONS) + ["unknown aircraft"])
def test_bad_mission_exits_2_with_a_clear_message(tmp_path, case):
    body, field = BAD_MISSIONS.get(case, ("[[segments]]\ntype = \"straight\"\nduration_s = 5.0\n",
                                          r"aircraft.*'concorde-x'.*c172x"))
    p = tmp_path / "bad.toml"
    p.write_text(HEADER.format(aircraft="concorde-x" if case == "unknown aircraft" else "c172x") + body)
    r = run_cli("fly", p, "--out", tmp_path / "out")
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert str(p) in r.stderr
    assert __import__("re").search(field, r.stderr), r.stderr
    assert "allowed" in r.stderr
    assert not (tmp_path / "out").exists()          # refused before flying


def test_usage_errors_exit_2():
    assert run_cli("fly").returncode == 2
    r = run_cli("fly", MANEUVERING, "--imu-rate", "2000")
    assert r.returncode == 2 and "imu_rate_hz: 2000 is out of range (allowed: 50 <= imu_rate_hz <= 1000)" in r.stderr
    assert run_cli("nonsense").returncode == 2
    r = run_cli("closure", "missions/does-not-exist.toml")
    assert r.returncode == 2 and "does-not-exist.toml" in r.stderr and "Traceback" not in r.stderr


def test_options_are_consistent_and_documented():
    """One spelling, one default: sense's GNSS receiver and seed are run's; --no-plots is the
    spelling of fly and summarize (fly still takes --no-plot); every option of every command
    has a help text (or is deliberately hidden)."""
    import argparse

    from testbed.cli import build_parser
    p = build_parser()
    run = p.parse_args(["run", "maneuvering"])
    sense = p.parse_args(["sense", "d", "--imu", "book-mems"])
    assert (sense.gnss, sense.seed) == (run.gnss, run.seed) == ("single", 1)
    assert p.parse_args(["fly", "m", "--no-plots"]).no_plot and p.parse_args(["fly", "m", "--no-plot"]).no_plot
    assert p.parse_args(["summarize", "d", "--no-plots"]).no_plots
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    missing = [f"{name} {'/'.join(a.option_strings) or a.dest}" for name, sp in sub.choices.items()
               for a in sp._actions if not isinstance(a, argparse._HelpAction) and not a.help]
    assert missing == []


def test_json_output_is_strict(tmp_path, capsys):
    """--json prints null where a figure does not exist (json.dumps would print NaN)."""
    import math

    from testbed.cli import json_text
    import numpy as np
    doc = {"a": float("nan"), "b": [1.0, float("inf")], "c": np.float32(2.5), "d": np.array([np.nan, 1.0]),
           "e": np.int64(3), "f": "x"}
    def strict(c):
        raise ValueError(c)
    back = json.loads(json_text(doc), parse_constant=strict)
    assert back == {"a": None, "b": [1.0, None], "c": 2.5, "d": [None, 1.0], "e": 3, "f": "x"}
    assert not math.isnan(back["c"])


def test_plot_format_option(tmp_path, capsys):
    """--plot-format pdf: flight.pdf (PDF bytes) instead of flight.png."""
    assert main(["fly", "maneuvering", "--out", str(tmp_path), "--plot-format", "pdf", "--json"]) == 0
    files = json.loads(capsys.readouterr().out)["files"]
    assert str(tmp_path / "flight.pdf") in files and not (tmp_path / "flight.png").exists()
    assert (tmp_path / "flight.pdf").read_bytes()[:5] == b"%PDF-"
    with pytest.raises(SystemExit) as e:
        main(["fly", "maneuvering", "--out", str(tmp_path), "--plot-format", "jpg"])
    assert e.value.code == 2 and "'png', 'pdf', 'svg'" in capsys.readouterr().err


def test_progress_lines_off_a_terminal(capsys):
    """Off a terminal, progress is plain lines on stderr (none on stdout): DESC: N/TOTAL UNIT
    (P %), postfix, elapsed; nothing before the first interval, a done line at close only
    after a line was printed.  every_s=0 prints at each update (no clock is asserted)."""
    import io
    from testbed.progress import LineBar, bar
    assert isinstance(bar(10, "x"), LineBar)               # pytest's stderr is not a terminal
    f = io.StringIO()
    b = LineBar(4, "small", "run", every_s=0.0, file=f)
    b.update()
    b.set_postfix(failed=1)
    b.update(2)
    b.close()
    lines = f.getvalue().splitlines()
    assert [x.rsplit(", ", 1)[0] for x in lines] == ["small: 1/4 run (25 %)", "small: 3/4 run (75 %), failed=1",
                                                     "small: done, 3/4 run (75 %), failed=1"]
    assert all(x.rsplit(", ", 1)[1].endswith(" s") for x in lines)
    quiet = io.StringIO()
    q = LineBar(None, "flying", "sim s", every_s=3600.0, file=quiet)
    q.update(5.0)
    q.close()
    assert quiet.getvalue() == "" and capsys.readouterr().out == ""
