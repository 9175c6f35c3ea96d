"""The first and the next ``testbed demo`` (issue 16, Speed): what compiling the kernels costs.

    python bench/demo_time.py [--json]

Runs ``testbed demo`` of this checkout three times, each a fresh process, with its own empty
temporary numba cache (``NUMBA_CACHE_DIR``) and truth cache (``TESTBED_CACHE_DIR``): nothing of
the machine's caches is used or changed.

  first_s        the first demo after an install: both caches empty (flies the mission,
                 compiles every kernel)
  cold_numba_s   the truth cached, the numba cache empty (compiling alone)
  warm_s         both caches warm: every later demo
  *_navigate_s   the demo's own "navigated in S s" (its navigation stage)

compile_s = cold_numba_s - warm_s is what numba's cache saves each later run.  Wall times on
a shared machine move with its load (printed).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def demo(numba_dir: Path, truth_dir: Path, out: Path) -> dict:
    """One ``testbed demo`` with these caches: wall s and the navigation stage's s."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(numba_dir), "TESTBED_CACHE_DIR": str(truth_dir),
           "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "testbed", "demo", "--out", str(out)], cwd=ROOT, env=env,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"testbed demo exited {r.returncode}: {r.stderr[-2000:]}")
    nav = re.search(r"navigated in ([0-9.]+) s", r.stdout)
    return {"wall_s": round(wall, 2), "navigate_s": float(nav.group(1)) if nav else None,
            "flown": "flown in" in r.stdout}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="testbed-demo-time-") as tmp:
        t = Path(tmp)
        first = demo(t / "numba1", t / "truth", t / "d1")          # nothing cached
        cold = demo(t / "numba2", t / "truth", t / "d2")           # the truth cached, no machine code
        warm = demo(t / "numba1", t / "truth", t / "d3")           # both cached
    r = {"first_s": first["wall_s"], "first_navigate_s": first["navigate_s"], "first_flew": first["flown"],
         "cold_numba_s": cold["wall_s"], "cold_numba_navigate_s": cold["navigate_s"],
         "warm_s": warm["wall_s"], "warm_navigate_s": warm["navigate_s"],
         "compile_s": round(cold["wall_s"] - warm["wall_s"], 2),
         "load_avg": os.getloadavg(), "cpus": os.cpu_count(),
         "PYTHONDONTWRITEBYTECODE": os.environ.get("PYTHONDONTWRITEBYTECODE")}
    if a.json:
        print(json.dumps(r, indent=1))
        return 0
    print(f"{r['cpus']} cpus, load {r['load_avg'][0]:.1f} at the end; testbed demo wall s (navigate stage s):")
    print(f"  first after install (nothing cached{', flies the mission' if first['flown'] else ''}): "
          f"{r['first_s']:.1f} ({r['first_navigate_s']})")
    print(f"  truth cached, numba cache empty:  {r['cold_numba_s']:.1f} ({r['cold_numba_navigate_s']})")
    print(f"  both cached (every later demo):   {r['warm_s']:.1f} ({r['warm_navigate_s']})")
    print(f"  compiling the kernels: {r['compile_s']:.1f} s of the cold run")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
