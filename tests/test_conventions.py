"""One home per convention (issue 16, point 3): each unit constant is written once, in
:mod:`testbed.earth` (standard gravity, foot, knot) or :mod:`testbed.rotations` (the degree),
and imported everywhere else.

Read from the source with :mod:`tokenize`: a number in code counts, the same digits in a
docstring or a comment do not."""

from __future__ import annotations

import ast
import io
import math
import sys
import tokenize
from pathlib import Path

import pytest

from testbed import earth, rotations

PACKAGE = Path(__file__).resolve().parents[1] / "testbed"


def _code_tokens(path: Path) -> list[tokenize.TokenInfo]:
    """The tokens of a module that are code (no comments, strings, layout)."""
    skip = {tokenize.COMMENT, tokenize.STRING, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT,
            tokenize.DEDENT, tokenize.ENCODING, tokenize.ENDMARKER}
    text = path.read_text(encoding="utf-8")
    return [t for t in tokenize.generate_tokens(io.StringIO(text).readline) if t.type not in skip]


def _literal_uses(value: float, home: Path) -> list[str]:
    """``file:line`` of every numeric literal equal to ``value`` in the package's code outside
    ``home``."""
    out = []
    for f in sorted(PACKAGE.rglob("*.py")):
        if f == home:
            continue
        for t in _code_tokens(f):
            if t.type == tokenize.NUMBER and not t.string.endswith(("j", "J")):
                if float(eval(t.string)) == value:          # noqa: S307 (a number token)
                    out.append(f"{f.relative_to(PACKAGE.parent)}:{t.start[0]}")
    return out


def _degree_factors(home: Path) -> list[str]:
    """``file:line`` of every ``pi / 180`` (math.pi, np.pi) in the package's code outside
    ``home`` and the kernels (which import only earth and write their compiled twins)."""
    out = []
    for f in sorted(PACKAGE.rglob("*.py")):
        if f == home or f.parent.name == "kernels":
            continue
        s = [t.string for t in _code_tokens(f)]
        lines = [t.start[0] for t in _code_tokens(f)]
        for i in range(len(s) - 2):
            if s[i] == "pi" and s[i + 1] == "/" and s[i + 2] in ("180", "180.0"):
                out.append(f"{f.relative_to(PACKAGE.parent)}:{lines[i]}")
    return out


@pytest.mark.parametrize("name, value", [("G0_MPS2", 9.80665), ("FT_M", 0.3048)])
def test_unit_constant_written_once_in_earth(name, value):
    """Standard gravity and the foot: earth's value, no other literal in the package."""
    assert getattr(earth, name) == value
    assert _literal_uses(value, Path(earth.__file__)) == []


def test_knot_written_once_in_earth():
    """The knot: 1852 m per hour, in earth only."""
    assert earth.KT_MPS == 1852.0 / 3600.0
    assert _literal_uses(1852.0, Path(earth.__file__)) == []


def test_degree_written_once_in_rotations():
    assert rotations.DEG == math.pi / 180.0
    assert math.radians(1.0) == rotations.DEG
    assert _degree_factors(Path(rotations.__file__)) == []


def test_the_checks_find_a_planted_definition(tmp_path, monkeypatch):
    """The scanners see a definition in code and not the same digits in a docstring."""
    pkg = tmp_path / "testbed"
    pkg.mkdir()
    (pkg / "a.py").write_text('"""g = 9.80665 in a docstring"""\n# 9.80665 in a comment\n'
                              "G = 9.80665\nDEG = math.pi / 180.0\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    assert _literal_uses(9.80665, tmp_path / "none.py") == ["testbed/a.py:3"]
    assert _degree_factors(tmp_path / "none.py") == ["testbed/a.py:4"]


_HOMES = {"G0_MPS2": "earth.py", "FT_M": "earth.py", "KT_MPS": "earth.py", "DEG": "rotations.py",
          "GM_PEAK_TAU": "sensors/allan.py", "BI_FACTOR": "sensors/allan.py"}


def test_each_constant_is_assigned_in_its_home_only():
    """No module assigns one of these names (or a private copy, _NAME) but its home."""
    where: dict[str, list[str]] = {}
    for f in sorted(PACKAGE.rglob("*.py")):
        for node in ast.parse(f.read_text(encoding="utf-8")).body:
            targets = (node.targets if isinstance(node, ast.Assign)
                       else [node.target] if isinstance(node, ast.AnnAssign) else [])
            for t in targets:
                if isinstance(t, ast.Name) and t.id.lstrip("_") in _HOMES:
                    where.setdefault(t.id.lstrip("_"), []).append(str(f.relative_to(PACKAGE)))
    assert where == {k: [v] for k, v in _HOMES.items()}


def test_flight_seed_rule_is_one_function(monkeypatch):
    """A run flies with its flight seed only when the mission has turbulence; the campaign's
    flight grouping uses the same function."""
    from types import SimpleNamespace as NS

    import testbed.flight.missions as missions
    from testbed.campaign.engines import flight_key
    from testbed.pipeline import mission_flight_seed
    calm, windy = NS(wind=None), NS(wind=NS(turbulence="none"))
    rough = NS(wind=NS(turbulence="moderate"))
    assert [mission_flight_seed(m, 7) for m in (calm, windy, rough)] == [0, 0, 7]
    for m, want in ((calm, 0), (rough, 7)):
        monkeypatch.setattr(missions, "load_mission", lambda path, aircraft, m=m: m)
        assert flight_key(NS(mission="m.toml", aircraft=None, flight_seed=7)) == ("m.toml", None, want)


def test_gnss_timeout_has_one_default():
    """The navigator, the master and P2 take their 'aiding lost' time from one constant."""
    import inspect

    from testbed.nav.master import MasterConfig
    from testbed.nav.navigator import NavConfig
    from testbed.nav.platforms.base import GNSS_TIMEOUT_S
    from testbed.nav.platforms.gnss_damped import GnssDampedPlatform
    p2 = inspect.signature(GnssDampedPlatform.__init__).parameters["outage_after_s"].default
    assert NavConfig().gnss_timeout_s == MasterConfig().gnss_timeout_s == p2 == GNSS_TIMEOUT_S == 2.5


def test_platform_list_written_once():
    """The platform order is nav.platforms.PLATFORM_NAMES; the score's and the stream's
    follow it (the stream's system ids are a contract: unchanged)."""
    from testbed.nav.platforms import PLATFORM_NAMES
    from testbed.scoring import SCORE_PLATFORMS
    from testbed.stream.schedule import PLATFORM_SYSIDS
    assert PLATFORM_NAMES == ("schuler", "self_damped", "gnss_damped", "ekf", "scalar")
    assert SCORE_PLATFORMS == PLATFORM_NAMES + ("master",)
    assert PLATFORM_SYSIDS == {"schuler": 11, "self_damped": 12, "gnss_damped": 13, "ekf": 14,
                               "scalar": 15}


def test_isa_atmosphere_lives_in_baro():
    """The stream's air-data conversions are sensors.baro's functions, not copies."""
    from testbed.sensors import baro
    from testbed.stream import messages
    for name in ("isa_temperature_k", "air_density", "eas_mps", "dynamic_pressure_pa", "RHO0_KGPM3"):
        assert getattr(messages, name) is getattr(baro, name)
    assert baro.isa_temperature_k(baro.isa_pressure_pa(11000.0, geometric=False)) == pytest.approx(216.65)


def test_one_time_check():
    """errors.check_times: the message names the source and the first row not after the
    one before it (a NaN counts); too few rows are refused by count."""
    import numpy as np

    from testbed.errors import InputError, check_times
    assert check_times([0.0, 0.1, 0.2], "imu", min_rows=3).dtype == float
    with pytest.raises(InputError, match=r"^imu: t_s must increase: t\[2\] = 0\.100000 s after 0\.100000 s \(row 2\)$"):
        check_times([0.0, 0.1, 0.1, 0.3], "imu")
    with pytest.raises(InputError, match=r"^imu: t_s must increase: t\[1\] = nan s after 0\.000000 s \(row 1\)$"):
        check_times([0.0, np.nan, 0.3], "imu")
    with pytest.raises(InputError, match=r"^truth: t_s needs at least 3 rows with increasing times \(got 2\)$"):
        check_times([0.0, 1.0], "truth", min_rows=3)
    with pytest.raises(ValueError, match=r"^strapdown: t_s must increase: t\[1\]"):
        check_times([1.0, 0.5], "strapdown", min_rows=0, exc=ValueError)


def test_time_checks_use_the_one_helper():
    """No module writes its own 'diff(t) > 0' check of a time column any more (the importers'
    repairing check, which sorts or drops duplicates on request, is its own)."""
    hits = []
    for f in sorted(PACKAGE.rglob("*.py")):
        if f.name == "errors.py":            # the helper itself
            continue
        s = " ".join(t.string for t in _code_tokens(f))
        for pat in ("np . diff ( t ) > 0", "np . diff ( t ) <= 0", "np . diff ( T ) > 0",
                    "np . diff ( ti ) > 0"):
            if pat in s:
                hits.append(f"{f.relative_to(PACKAGE)}: {pat}")
    assert hits == []


def test_one_function_per_name_truth_at():
    """One truth_at (scoring's, a public name); the sensors' column sampler has its own name."""
    from testbed.sensors import _common
    assert not hasattr(_common, "truth_at") and callable(_common.truth_columns_at)
    defs = [f"{f.relative_to(PACKAGE)}" for f in sorted(PACKAGE.rglob("*.py"))
            for node in ast.walk(ast.parse(f.read_text(encoding="utf-8")))
            if isinstance(node, ast.FunctionDef) and node.name == "truth_at"]
    assert defs == ["scoring/errors.py"]


def _class_names(path: Path) -> set[str]:
    return {n.name for n in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
            if isinstance(n, ast.ClassDef)}


def test_mission_segments_and_their_guidance_have_distinct_names():
    """missions.Turn is the segment read from the file; guidance.TurnGuidance flies it."""
    from testbed.flight.guidance import SEGMENT_GUIDANCE
    shared = _class_names(PACKAGE / "flight" / "missions.py") & _class_names(PACKAGE / "flight" / "guidance.py")
    assert shared == set()
    assert all(cls.__name__.endswith("Guidance") for cls in SEGMENT_GUIDANCE.values())
    assert len(SEGMENT_GUIDANCE) == 14


def test_one_class_called_context():
    """The navigator's (shared by the platforms of a run); the flight's are named for what
    they carry."""
    where = [str(f.relative_to(PACKAGE)) for f in sorted(PACKAGE.rglob("*.py")) if "Context" in _class_names(f)]
    assert where == ["nav/navigator.py"]


def test_nav_file_lives_in_io():
    """nav.parquet's schema, rate rule and writer are io.navfile's (pipeline re-exports them
    for its callers; the stream's default rate is the same constant)."""
    import testbed.pipeline as P
    from testbed.io import navfile
    from testbed.stream import schedule
    for name in ("NAV_FILE", "DEFAULT_NAV_RATE_HZ", "nav_stride", "nav_table", "write_nav_parquet"):
        assert getattr(P, name) is getattr(navfile, name)
    assert schedule.DEFAULT_NAV_RATE_HZ is navfile.DEFAULT_NAV_RATE_HZ
    defs = [str(f.relative_to(PACKAGE)) for f in sorted(PACKAGE.rglob("*.py"))
            for node in ast.parse(f.read_text(encoding="utf-8")).body
            if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "DEFAULT_NAV_RATE_HZ"
                                                    for t in node.targets)]
    assert defs == ["io/navfile.py"]
