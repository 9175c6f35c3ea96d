"""Content-addressed truth cache: the same mission, airframe, rate and seed is flown once.

The key hashes everything that changes the flown truth: the parsed mission
(:meth:`Mission.content_hash`, which includes the airframe metadata), the
project airframe's JSBSim files, the IMU rate, the seed, the JSBSim version and
:data:`TRUTH_VERSION` (bumped when this package's flight or truth code changes
what it produces).  An entry is a run directory (``truth.parquet`` +
``run.json`` + ``check.json``) written to a temporary directory and renamed into
place, so a crash never leaves a half entry.  ``check.json`` records, at write
time, the row count and the SHA-256 of the two other files; an entry is used only
if both files still hash to it and the table reads back whole with that row count
(:func:`check_entry`).  A corrupt entry (a disk error, a truncated copy of the
cache, a hand edit) is reported on stderr, set aside and flown again.

Location: ``$TESTBED_CACHE_DIR``, else ``$XDG_CACHE_HOME/testbed``, else
``~/.cache/testbed``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from testbed.errors import InputError
from testbed.io.rundir import META_FILE, TRUTH_FILE, read_truth, write_truth

#: 2: the climb/descent labels hold with hysteresis (:mod:`testbed.flight.modes`);
#: 3: a climb at climb power may trade height for airspeed
#: (:data:`testbed.flight.guidance.CLIMB_POWER_MIN_RATE_MPS`; climbs at a rate, as in every
#: committed mission, fly as before)
TRUTH_VERSION = 3
CHECK_FILE = "check.json"


def cache_root() -> Path:
    """Directory holding the truth cache."""
    env = os.environ.get("TESTBED_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "testbed"


def _airframe_files_hash(airframe) -> str:
    h = hashlib.sha256()
    d = getattr(airframe, "jsbsim_xml_dir", None)
    if d is not None:
        root = Path(d) / airframe.name
        for p in sorted(root.rglob("*")):
            if p.is_file() and p.suffix in (".xml",):
                h.update(str(p.relative_to(root)).encode())
                h.update(p.read_bytes())
    return h.hexdigest()


#: modules of the flight package that store or hand out truth, or write missions, but do not
#: fly them (a generated mission's content is in the key through Mission.content_hash): an
#: edit there must not send every cached flight to be flown again
NOT_TRUTH_CODE = ("cache.py", "memo.py", "generator.py")


def _code_hash() -> str:
    """Hash of the source that produces truth, so a code change never serves stale truth."""
    root = Path(__file__).resolve().parents[1]
    files = sorted(p for p in (root / "flight").glob("*.py") if p.name not in NOT_TRUTH_CODE)
    files += [root / "earth.py", root / "rotations.py", root / "io" / "schema.py"]
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def truth_key(mission, imu_rate_hz: float, seed: int) -> str:
    """Cache key (hex) of a flight."""
    import jsbsim
    doc = {
        "truth_version": TRUTH_VERSION,
        "code": _code_hash(),
        "mission": mission.content_hash(),
        "airframe_files": _airframe_files_hash(mission.aircraft),
        "imu_rate_hz": float(imu_rate_hz),
        "seed": int(seed),
        "jsbsim": getattr(jsbsim, "__version__", "?"),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:32]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _write_check(entry: Path, rows: int) -> None:
    doc = {"rows": int(rows), "sha256": {n: _sha256(entry / n) for n in (TRUTH_FILE, META_FILE)}}
    (entry / CHECK_FILE).write_text(json.dumps(doc, indent=1) + "\n")


def check_entry(entry) -> tuple[tuple | None, str | None]:
    """((truth DataFrame, meta), None) of a whole cache entry, or (None, why it is not)."""
    entry = Path(entry)
    try:
        doc = json.loads((entry / CHECK_FILE).read_text())
        rows, sums = int(doc["rows"]), dict(doc["sha256"])
    except FileNotFoundError:
        return None, f"no {CHECK_FILE}"
    except (OSError, ValueError, KeyError, TypeError) as e:
        return None, f"unreadable {CHECK_FILE}: {e}"
    for name in (TRUTH_FILE, META_FILE):
        try:
            if _sha256(entry / name) != sums.get(name):
                return None, f"{name} does not match its checksum"
        except OSError as e:
            return None, f"{name}: {e.strerror or e}"
    try:
        df, meta = read_truth(entry)
    except InputError as e:
        return None, str(e).splitlines()[0]
    if len(df) != rows:
        return None, f"{len(df)} rows, {rows} written"
    return (df, meta), None


def _set_aside(entry: Path) -> None:
    """Move a corrupt entry out of the way (a rename, then removal: another process may be
    doing the same; whoever loses finds nothing to move)."""
    aside = entry.parent / f".{entry.name}-corrupt-{os.getpid()}"
    try:
        os.replace(entry, aside)
    except FileNotFoundError:
        return
    except OSError:           # a leftover of an earlier attempt in the way: remove it first
        shutil.rmtree(aside, ignore_errors=True)
        os.replace(entry, aside)
    shutil.rmtree(aside, ignore_errors=True)


def fly_cached(mission, imu_rate_hz: float | None = None, seed: int = 0, progress=None,
               use_cache: bool = True):
    """Truth of a flight, from the cache when it is there and whole (else it is flown, and a
    corrupt entry reported on stderr and replaced).

    Returns (truth DataFrame, meta dict, from_cache: bool).
    """
    rate = float(imu_rate_hz or mission.imu_rate_hz)
    key = truth_key(mission, rate, seed)
    entry = cache_root() / "truth" / key
    if not use_cache:
        return _fly_and_store(mission, rate, seed, progress, key, None)
    if entry.is_dir():
        hit, why = check_entry(entry)
        if hit is not None:
            return (*hit, True)
    # one process flies a flight at a time; another that needs it waits, then reads it
    # (parallel test workers, campaign workers starting on the same mission)
    with _flight_lock(entry):
        if entry.is_dir():
            hit, why = check_entry(entry)
            if hit is not None:
                return (*hit, True)
            print(f"truth cache entry {entry} is corrupt ({why}): re-flying", file=sys.stderr)
            _set_aside(entry)
        return _fly_and_store(mission, rate, seed, progress, key, entry)


@contextlib.contextmanager
def _flight_lock(entry: Path):
    """An exclusive advisory lock on ``entry``'s lock file (``locks/<key>.lock`` in the cache
    root, beside ``truth/``; fcntl, released by the system if the holder dies); no lock where
    fcntl is missing."""
    try:
        import fcntl
    except ImportError:                      # not POSIX: racing flights stay correct, only wasteful
        yield
        return
    locks = entry.parent.parent / "locks"
    locks.mkdir(parents=True, exist_ok=True)
    with open(locks / f"{entry.name}.lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _fly_and_store(mission, rate, seed, progress, key, entry):
    """Fly, and store the truth as ``entry`` (None: not stored)."""
    from testbed.flight.fly import fly
    from testbed.io.rundir import as_stored_truth
    use_cache = entry is not None
    flight = fly(mission, imu_rate_hz=rate, seed=seed, progress=progress)
    meta = dict(flight.meta, cache_key=key, wall_s=flight.wall_s, sim_steps=flight.sim_steps)
    if use_cache:
        entry.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=entry.parent))
        try:
            write_truth(tmp, flight.truth, meta)
            _write_check(tmp, len(flight.truth))
            try:
                os.replace(tmp, entry)
            except OSError:       # another process won the race: theirs is identical
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    # the table a later cache hit would read (the flight builds it in that form: no copy)
    truth = flight.truth
    del flight
    return as_stored_truth(truth, copy=False), meta, False
