"""Start-up cost (issue 16, Speed): what importing the package, ``testbed --help`` and
collecting the tests cost, and which heavy libraries each one loads.

    python bench/import_time.py [--repeat N] [--before REV|DIR] [--json]

Figures, per source tree (this checkout; with ``--before REV`` also ``git archive REV`` in a
temporary directory, or the source tree DIR, measured in the same run, alternating, so both
see the same load):

  import_s       wall s of ``python -c "import testbed"``
  help_s         wall s of ``python -m testbed --help``
  collect_s      wall s of ``python -m pytest --collect-only -q`` (the default selection)
  *_loads        which of HEAVY each of those loaded (a probe run of the same work)

Each figure is the median of ``--repeat`` runs (default 3; min and max beside it), every run a
fresh interpreter with this environment's bytecode setting (``PYTHONDONTWRITEBYTECODE``: when
set, as on the CI machines, nothing of the package or the tests is cached, so every run
compiles them and pytest rewrites every test module's asserts), then once more with a bytecode
cache (``PYTHONPYCACHEPREFIX`` in a temporary directory, warmed by one run first), as on a
developer's machine.  Wall times on a shared machine move with its load: compare the trees of
one run, not runs of different days.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The libraries whose import is worth avoiding where they are not used (seconds each, cold).
HEAVY = ("numba", "jsbsim", "pandas", "matplotlib", "dask", "distributed", "control", "scipy", "pyarrow",
         "pymavlink", "numpy")

_PROBE = """
import sys, json, io, contextlib
what = sys.argv[1]
if what == "import":
    import testbed
elif what == "help":
    import runpy
    sys.argv = ["testbed", "--help"]
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            runpy.run_module("testbed", run_name="__main__")
        except SystemExit:
            pass
else:
    import pytest
    with contextlib.redirect_stdout(io.StringIO()):
        pytest.main(["--collect-only", "-q", "-p", "no:cacheprovider"])
print(json.dumps(sorted(m for m in %r if m in sys.modules)), file=sys.__stderr__)
""" % (HEAVY,)

COMMANDS = {"import": [sys.executable, "-c", "import testbed"],
            "help": [sys.executable, "-m", "testbed", "--help"],
            "collect": [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider"]}


def _run(cmd, cwd: Path, env: dict) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t0
    if r.returncode not in (0, 5):       # 5: pytest collected nothing (not an error here)
        raise RuntimeError(f"{' '.join(map(str, cmd))} in {cwd} exited {r.returncode}: {r.stderr[-2000:]}")
    return dt


def _loads(what: str, cwd: Path, env: dict) -> list[str]:
    r = subprocess.run([sys.executable, "-c", _PROBE, what], cwd=cwd, env=env, capture_output=True, text=True)
    return json.loads(r.stderr.strip().splitlines()[-1])


def _env(tree: Path, pycache: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONPYCACHEPREFIX")}
    env["PYTHONPATH"] = str(tree)             # this tree's testbed, not the installed one
    if pycache is not None:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = pycache
    return env


def measure(trees: dict[str, Path], repeat: int) -> dict:
    """{mode: {tree: {figure: value}}} for both bytecode modes (module docstring)."""
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="testbed-pycache-") as pyc:
        for mode, pycache in (("as configured", None), ("bytecode cache", pyc)):
            res = {name: {} for name in trees}
            if pycache is not None:             # warm the cache: one untimed run of each
                for name, tree in trees.items():
                    for cmd in COMMANDS.values():
                        _run(cmd, tree, _env(tree, pycache))
            for what, cmd in COMMANDS.items():
                times = {name: [] for name in trees}
                for _ in range(repeat):
                    for name, tree in trees.items():
                        times[name].append(_run(cmd, tree, _env(tree, pycache)))
                for name, tree in trees.items():
                    t = times[name]
                    res[name][f"{what}_s"] = round(statistics.median(t), 3)
                    res[name][f"{what}_s_min_max"] = [round(min(t), 3), round(max(t), 3)]
                    if pycache is None:
                        res[name][f"{what}_loads"] = _loads(what, tree, _env(tree, None))
            out[mode] = res
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (default 3)")
    ap.add_argument("--before", metavar="REV|DIR",
                    help="also measure this git revision (e.g. main, a commit) or source tree")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="testbed-before-") as tmp:
        trees = {"this checkout": ROOT}
        if a.before and Path(a.before).is_dir():
            trees = {Path(a.before).name: Path(a.before), **trees}
        elif a.before:
            archive = subprocess.run(["git", "archive", a.before], cwd=ROOT, capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
            trees = {a.before: Path(tmp), **trees}
        r = measure(trees, a.repeat)
    info = {"python": sys.version.split()[0], "cpus": os.cpu_count(), "load_avg": os.getloadavg(),
            "PYTHONDONTWRITEBYTECODE": os.environ.get("PYTHONDONTWRITEBYTECODE"), "repeat": a.repeat}
    if a.json:
        print(json.dumps({"info": info, "figures": r}, indent=1))
        return 0
    print(f"python {info['python']}, {info['cpus']} cpus, load {info['load_avg'][0]:.1f} at the end, "
          f"PYTHONDONTWRITEBYTECODE={info['PYTHONDONTWRITEBYTECODE']!r}; median of {a.repeat} [min-max], s")
    for mode, res in r.items():
        print(f"\n{mode}:")
        print(f"  {'tree':<16}{'import testbed':>22}{'testbed --help':>22}{'pytest --collect-only':>26}")
        for name, f in res.items():
            cells = [f"{f[k + '_s']:.2f} [{f[k + '_s_min_max'][0]:.2f}-{f[k + '_s_min_max'][1]:.2f}]"
                     for k in COMMANDS]
            print(f"  {name:<16}{cells[0]:>22}{cells[1]:>22}{cells[2]:>26}")
    print("\nheavy libraries loaded:")
    for name, f in r["as configured"].items():
        for k in COMMANDS:
            print(f"  {name:<16}{k:<9}{', '.join(f[k + '_loads']) or '-'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
