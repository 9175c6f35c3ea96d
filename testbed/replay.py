"""``testbed replay``: the multiplatform INS on a recorded flight log, scored against a reference.

:func:`replay_log` reads a log (:func:`read_log`: ArduPilot DataFlash, PX4 ULog, a KF-GINS
data set, CSV or Parquet stream tables), runs the navigator on its streams (alignment, every
platform, the master: :func:`testbed.nav.navigator.navigate`) and scores every platform
against the reference: the autopilot's own solution (kind ``autopilot-ekf``: agreement with
an estimator, not accuracy) or a truth table (kind ``truth``: a KF-GINS ``.nav``, the truth
table of a stream directory, or ``reference=FILE``, which takes precedence).  A log has no
truth motion modes, so the score is per *detected* mode (the master's classes).
:func:`write_replay` writes the run directory (the shape of ``testbed run``'s) atomically:
built in a temporary directory beside it and renamed into place, so a failure leaves
nothing half written.

Configuration (recorded in ``replay.json``, with where each value came from):

* IMU prior: ``imu_grade`` (a grade name or file) or ``imu_prior`` (a JSON/TOML file of
  :class:`~testbed.nav.alignment.ImuPrior` fields, SI); default :data:`DEFAULT_GRADE`, the
  autopilots' class of part.
* Vehicle: ``vehicle`` or the log's (ULog vehicle_status / MAV_TYPE, ArduPilot firmware);
  ``multirotor`` switches the EKF's zero-sideslip constraint off.  Unknown: fixed-wing.
* GNSS velocity 1-sigma: the receiver's reported speed accuracy where logged, else the
  navigator's estimate from the stream (or :data:`~testbed.io.importers.recorded.DEFAULT_GNSS_VEL_SIGMA_MPS`
  with fewer than 12 fixes).  GNSS latency: ``gnss_latency_s``, else the log's (EKF2_GPS_DELAY,
  GPA.lag, ...), else 0.
* Alignment ``align``: ``auto`` tries the navigator's own (static on the ground, or steady
  straight flight); if the log has neither (motors idling before take-off, a hovering
  copter, a log that starts in the air) it falls back to the in-motion alignment
  (:func:`testbed.nav.alignment.align`, mode ``in-motion``) with the log's own attitude at
  the first fix after :data:`ALIGN_WINDOW_S` s, or, without one, the accelerometer level
  (GNSS acceleration removed) and the heading from ``initial_heading_deg`` or the GNSS
  track.  ``in-motion`` goes there directly; ``initial_heading_deg`` ("log" for the log's
  own) gives the heading and levels from the accelerometers.  The record says which ran
  and why.
* Magnetometer ``mag``: ``auto`` (default) and ``on`` give the log's magnetometer stream to
  the navigator (the ``ekf``'s heading updates, with its in-flight hard-iron estimate), with
  the Earth's field of the World Magnetic Model
  (:func:`testbed.sensors.mag.world_magnetic_field`) at the first fix (or the initial
  position) and the log's GPS date (unknown: :data:`MAG_YEAR_WITHOUT_DATE`, recorded);
  ``mag_declination_deg``
  replaces the model's declination (the autopilot's own parameter, say).  ``on`` without a
  magnetometer stream or a place is an error; ``auto`` then runs without it and says why;
  ``off`` never uses it.  A field whose median magnitude is more than
  :data:`MAG_MAX_RATIO` off the model's is not the Earth's as read (a simulator's, an
  uncalibrated part): ``auto`` runs without it and says why, ``on`` scales it to the
  model's intensity and uses its direction (recorded).  A hovering copter's GNSS track
  says nothing about its heading: the magnetometer is what gives it one.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from testbed.errors import InputError, format_problem

FORMATS = ("auto", "ardupilot", "ulog", "kfgins", "csv", "parquet")
DEFAULT_GRADE = "consumer-mems"
#: the in-motion alignment's window before its epoch [s]
ALIGN_WINDOW_S = 2.0
REPLAY_FILE = "replay.json"
REFERENCE_FILE = "reference.parquet"
ALIGN_CHOICES = ("auto", "ground", "air", "in-motion")
MAG_CHOICES = ("auto", "on", "off")
#: the field's epoch for a log without GPS time: the newest model edition's
MAG_YEAR_WITHOUT_DATE = 2025.0
#: a log's magnetometer whose median field is more than this factor off the model's
#: intensity is not reading the Earth's field (the Earth's spans 22-67 uT; a model at the
#: place is good to a few %)
MAG_MAX_RATIO = 2.0
#: the GPS time scale's origin (UTC and GPS coincided then)
GPS_EPOCH_UTC = "1980-01-06T00:00:00"
#: ``--align-threshold NAME=VALUE``: the navigator's alignment limits a user may change, with
#: their units and allowed range (:func:`testbed.nav.alignment.align`'s arguments; ``static.*``
#: the ground alignment's static-interval tests, ``steady.*`` the air alignment's steady
#: straight-flight tests: :class:`~testbed.nav.alignment.DetectorThresholds` fields)
ALIGN_THRESHOLDS = {
    "min_static_s": (1.0, 600.0), "max_static_s": (1.0, 3600.0), "min_speed_mps": (0.5, 100.0),
    "level_window_s": (2.0, 600.0), "max_track_change_rad": (0.001, 1.0), "heading_window_s": (1.0, 600.0),
    "min_heading_s": (0.5, 600.0), "max_rate_radps": (0.001, 1.0), "window_s": (0.1, 60.0),
    **{f"{k}.{f}": (0.0, hi) for k in ("static", "steady")
       for f, hi in (("gyro_norm_radps", 1.0), ("accel_norm_mps2", 5.0), ("gyro_std_radps", 1.0),
                     ("accel_std_mps2", 10.0), ("gyro_step_radps", 1.0), ("accel_step_mps2", 10.0))},
}


def align_kwargs(thresholds: dict | None) -> dict:
    """The ``align()`` keyword arguments of ``--align-threshold`` values ({NAME: value},
    :data:`ALIGN_THRESHOLDS`); InputError naming a bad one."""
    from testbed.nav.alignment import STATIC, STEADY_FLIGHT
    kw, det = {}, {"static": {}, "steady": {}}
    for k, v in (thresholds or {}).items():
        if k not in ALIGN_THRESHOLDS:
            raise InputError(format_problem(None, "--align-threshold", f"unknown name {k!r}",
                                            list(ALIGN_THRESHOLDS)))
        lo, hi = ALIGN_THRESHOLDS[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= float(v) <= hi):
            raise InputError(format_problem(None, f"--align-threshold {k}", f"{v!r} is out of range",
                                            f"{lo:g} .. {hi:g}"))
        if "." in k:
            det[k.split(".")[0]][k.split(".")[1]] = float(v)
        else:
            kw[k] = float(v)
    if det["static"]:
        kw["static_thresholds"] = replace(STATIC, **det["static"])
    if det["steady"]:
        kw["steady_thresholds"] = replace(STEADY_FLIGHT, **det["steady"])
    return kw


# ---------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------

def detect_format(path) -> str:
    """The format of a log by its content: ULog magic, DataFlash FMT header, a directory of
    stream tables (imu.parquet: parquet, imu.csv: csv) or of KF-GINS text; a text file whose
    first line is all numbers is KF-GINS."""
    p = Path(path)
    if p.is_dir():
        if (p / "imu.parquet").is_file():
            return "parquet"
        if (p / "imu.csv").is_file():
            return "csv"
        if any(p.glob("*.txt")):
            return "kfgins"
        raise InputError(format_problem(p, None, "a directory without imu.parquet, imu.csv or KF-GINS text files",
                                        "a log file (.bin, .ulg) or a directory of stream tables or KF-GINS files"))
    try:
        with open(p, "rb") as f:
            head = f.read(256)
    except FileNotFoundError:
        raise InputError(format_problem(p, None, "no such file")) from None
    except OSError as e:
        raise InputError(format_problem(p, None, f"cannot read: {e.strerror or e}")) from None
    if head.startswith(b"ULog"):
        return "ulog"
    if head.startswith(b"\xa3\x95"):
        return "ardupilot"
    try:
        first = head.decode("utf-8").splitlines()[0]
        [float(x) for x in first.replace(",", " ").split()]
        if first.strip():
            return "kfgins"
    except (UnicodeDecodeError, ValueError, IndexError):
        pass
    raise InputError(format_problem(p, None, "not a recognized flight log (no ULog or DataFlash header, "
                                    "not KF-GINS text)", "ArduPilot .bin, PX4 .ulg, a KF-GINS data set, "
                                    "a directory of CSV/Parquet streams"))


def read_log(path, fmt: str = "auto", imu_instance: int | None = None):
    """The :class:`~testbed.io.importers.recorded.Recording` of a log (``fmt`` one of
    :data:`FORMATS`)."""
    if fmt not in FORMATS:
        raise InputError(format_problem(None, "--format", f"unknown format {fmt!r}", FORMATS))
    f = detect_format(path) if fmt == "auto" else fmt
    if imu_instance is not None and f not in ("ardupilot", "ulog"):
        raise InputError(format_problem(path, "--imu-instance", f"a {f} log has one IMU stream",
                                        "an ArduPilot or PX4 log"))
    if f == "ardupilot":
        from testbed.io.importers.ardupilot import read_ardupilot
        return read_ardupilot(path, imu_instance)
    if f == "ulog":
        from testbed.io.importers.ulog import read_ulog
        return read_ulog(path, imu_instance)
    from testbed.io.importers import datasets
    if f == "kfgins":
        return datasets.read_kfgins_set(path)
    return datasets.read_stream_dir(path, f)


def reference_from_file(path, rec) -> tuple[pd.DataFrame, dict]:
    """A truth table given by the user (any :func:`testbed.io.importers.load_truth` source)
    as the reference; a KF-GINS .nav is put on the log's GPS time when the log knows it."""
    import warnings

    from testbed.io.importers import load_truth
    from testbed.io.importers.datasets import truth_reference
    p = Path(path)
    kw = {}
    if p.suffix == ".nav":
        if rec.gps_sow_s is None:
            raise InputError(format_problem(p, "--reference", "a KF-GINS .nav is on GPS time and the log "
                                            "has none to put it on", "a truth table on the log's t_s"))
        kw["t0_s"] = float(rec.gps_sow_s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = load_truth(p, **kw)
    return truth_reference(tr), {"kind": "truth", "source": f"--reference {p}"}


def crop(rec, start_s: float | None, end_s: float | None):
    """The recording restricted to start_s <= t_s <= end_s (the reference kept whole)."""
    if start_s is None and end_s is None:
        return rec
    lo = -math.inf if start_s is None else float(start_s)
    hi = math.inf if end_s is None else float(end_s)
    if hi <= lo:
        raise InputError(f"--start/--end: {lo:g} s .. {hi:g} s is empty (allowed: START < END)")

    def cut(df):
        if df is None:
            return None
        t = df["t_s"].to_numpy(float)
        return df[(t >= lo) & (t <= hi)].reset_index(drop=True)
    from testbed.io.importers.recorded import check_imu
    out = replace(rec, imu=cut(rec.imu), gnss=cut(rec.gnss), baro=cut(rec.baro), airspeed=cut(rec.airspeed),
                  mag=cut(rec.mag), record=json.loads(json.dumps(rec.record, default=str)))
    if len(out.imu) == 0:
        t = rec.imu["t_s"].to_numpy(float)
        raise InputError(format_problem(rec.path, "--start/--end", f"{lo:g} s .. {hi:g} s holds no IMU sample",
                                        f"a window inside the log's {t[0]:g} s .. {t[-1]:g} s"))
    out.imu.iloc[0, 1:7] = 0.0          # the first row owns no interval
    out.record["window_s"] = [None if start_s is None else lo, None if end_s is None else hi]
    check_imu(rec.path, out.imu, out.record, out.record.get("imu", {}).get("source", "IMU") + " (--start/--end)")
    return out


def load_prior(path):
    """An :class:`~testbed.nav.alignment.ImuPrior` from a JSON or TOML file of its fields (SI)."""
    import dataclasses
    import tomllib

    from testbed.nav.alignment import ImuPrior
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
        d = tomllib.loads(text) if p.suffix == ".toml" else json.loads(text)
    except FileNotFoundError:
        raise InputError(format_problem(p, "--imu-prior", "no such file")) from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError(format_problem(p, "--imu-prior", f"not a JSON or TOML file: {e}")) from None
    names = [f.name for f in dataclasses.fields(ImuPrior)]
    if not isinstance(d, dict):
        raise InputError(format_problem(p, None, "expected an object of ImuPrior fields", names))
    for k, v in d.items():
        if k not in names:
            raise InputError(format_problem(p, k, "unknown field", names))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(format_problem(p, k, f"{v!r} is not a finite number >= 0 (SI units)"))
    return ImuPrior(**{k: float(v) for k, v in d.items()})


# ---------------------------------------------------------------------------
# the replay
# ---------------------------------------------------------------------------

@dataclass
class ReplayResult:
    """Everything one replay produced."""
    recording: object               # testbed.io.importers.recorded.Recording (cropped)
    config: object                  # testbed.nav.navigator.NavConfig
    run: object                     # testbed.nav.navigator.NavRun
    reference: pd.DataFrame | None  # the reference on its own times
    reference_info: dict | None
    scored: pd.DataFrame | None     # the reference on the navigator's rows, with the detected modes
    score: dict
    replay: dict                    # replay.json
    wall_s: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        """One line: the log, its reference, the rows navigated (the dataclass's own repr
        prints every table)."""
        ref = self.score.get("reference") or {}
        return (f"ReplayResult(log={self.replay.get('log')!r}, format={self.replay.get('format')!r}, "
                f"reference={ref.get('kind')!r}, rows={len(self.run.t_s)}, "
                f"platforms={sorted(self.run.solutions)})")

    def _repr_html_(self) -> str:
        """Jupyter: the table ``testbed replay`` prints."""
        import html
        return f"<pre>{html.escape(format_replay(self))}</pre>"


def _sha256(path: Path) -> str | None:
    if not path.is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _prior(imu_grade, imu_prior):
    from testbed.nav.alignment import ImuPrior
    from testbed.sensors.grades import load_grade
    if imu_grade is not None and imu_prior is not None:
        raise InputError("--imu-grade and --imu-prior: give one of them (allowed: a grade, or a prior file)")
    if imu_prior is not None:
        return load_prior(imu_prior), None, {"prior": str(imu_prior), "source": "--imu-prior"}
    name = imu_grade or DEFAULT_GRADE
    g = load_grade(name)
    return (ImuPrior.from_grade(g), g,
            {"grade": g.name, "source": "--imu-grade" if imu_grade else f"default ({DEFAULT_GRADE}: the "
             "IMU of an autopilot is unknown to the log; give --imu-grade or --imu-prior)"})


def _valid_fixes(gnss) -> np.ndarray:
    if len(gnss) == 0:
        return np.zeros(0, bool)
    ok = np.isfinite(gnss[["lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps"]].to_numpy(float)).all(axis=1)
    if "fix_type" in gnss:
        ok &= gnss["fix_type"].to_numpy() > 0
    return ok


def _reference_attitude(ref, t_q):
    """q_nb of the reference at t_q (normalized interpolation), or None where it has none."""
    from testbed.scoring import truth_at
    if ref is None:
        return None
    r = ref[np.isfinite(ref[["qw", "qx", "qy", "qz"]].to_numpy(float)).all(axis=1)]
    if len(r) < 2 or not (r["t_s"].iloc[0] <= t_q <= r["t_s"].iloc[-1]):
        return None
    T = truth_at(r.fillna(0.0), np.array([t_q]), with_mode=False)
    return tuple(float(x) for x in T[["qw", "qx", "qy", "qz"]].to_numpy()[0])


def _in_motion(cfg, rec, ref, gnss_shifted, heading_deg, why, attitude_deg=None, position=None):
    """NavConfig for the in-motion alignment (module docstring), and its record.
    ``attitude_deg`` (roll, pitch, yaw) [deg] and ``position`` (lat_deg, lon_deg, alt_m):
    the user's initial state."""
    from testbed.rotations import euler_from_quat
    t = rec.imu["t_s"].to_numpy(float)
    ok = _valid_fixes(gnss_shifted)
    tg = gnss_shifted["t_s"].to_numpy(float)[ok] if ok.any() else np.zeros(0)
    k = np.flatnonzero(tg >= t[0] + ALIGN_WINDOW_S)
    te = float(tg[k[0]]) if k.size else float(t[0] + ALIGN_WINDOW_S)
    ie = int(np.argmin(np.abs(t - te)))
    q = _reference_attitude(ref, float(t[ie])) if heading_deg is None else None
    rec_al = {"mode": "in-motion", "why": why, "epoch_s": float(t[ie])}
    kw = dict(align_mode="in-motion", align_t_s=te - ALIGN_WINDOW_S,
              align_kw={**cfg.align_kw, "window_s": ALIGN_WINDOW_S})
    if position is not None:
        kw["initial_position"] = (math.radians(position[0]), math.radians(position[1]), float(position[2]))
        rec_al["position"] = (f"given: {position[0]:g} deg, {position[1]:g} deg, {position[2]:g} m"
                              + ("" if not k.size else " (GNSS fixes take over)"))
    elif not k.size:
        pos = None
        if ref is not None:
            r = ref[np.isfinite(ref[["lat_rad", "lon_rad", "alt_m"]].to_numpy(float)).all(axis=1)]
            if len(r):
                j = int(np.argmin(np.abs(r["t_s"].to_numpy(float) - t[ie])))
                pos = tuple(float(x) for x in r[["lat_rad", "lon_rad", "alt_m"]].to_numpy()[j])
        kw["initial_position"] = pos or (0.0, 0.0, 0.0)
        rec_al["position"] = ("no GNSS: the reference's position (not aided; position outputs unavailable)"
                              if pos else "no GNSS, no reference position: (0, 0, 0) (position outputs unavailable)")
    if attitude_deg is not None:
        from testbed.rotations import quat_from_euler
        r, p_, y = (math.radians(float(x)) for x in attitude_deg)
        kw["initial_q_nb"] = tuple(float(x) for x in np.asarray(quat_from_euler(r, p_, y)).ravel())
        rec_al["attitude"] = ("given: roll {:g}, pitch {:g}, yaw {:g} deg".format(*map(float, attitude_deg)))
    elif heading_deg == "log":
        qh = _reference_attitude(ref, float(t[ie]))
        if qh is None:
            raise InputError("--initial-heading log: the log has no attitude of its own at the alignment epoch "
                             f"t = {t[ie]:.2f} s (allowed: a heading in degrees)")
        kw["initial_heading_rad"] = float(euler_from_quat(np.asarray(qh))[2])
        rec_al["attitude"] = "level from the accelerometers, heading the log's own (autopilot's) at the epoch"
    elif heading_deg is not None:
        kw["initial_heading_rad"] = math.radians(float(heading_deg))
        rec_al["attitude"] = f"level from the accelerometers, heading given: {float(heading_deg):g} deg"
    elif q is not None:
        kw["initial_q_nb"] = q
        rec_al["attitude"] = "the log's own (autopilot's) attitude at the epoch"
    else:
        rec_al["attitude"] = "level from the accelerometers, heading from the GNSS track"
    return replace(cfg, **kw), rec_al


def _decimal_year(gps_week, gps_sow_s) -> float | None:
    """The decimal year of a GPS week and second of week (None if either is unknown; leap
    seconds, < 20 s, are below what a year's fraction needs here)."""
    if gps_week is None or gps_sow_s is None:
        return None
    t = np.datetime64(GPS_EPOCH_UTC) + np.timedelta64(int(round((int(gps_week) * 604800.0 + float(gps_sow_s)) * 1e3)), "ms")
    y = int(str(t.astype("datetime64[Y]")))
    y0, y1 = np.datetime64(f"{y}-01-01"), np.datetime64(f"{y + 1}-01-01")
    return y + float((t - y0) / (y1 - y0))


def _mag_config(cfg, rec, mag: str, declination_deg, initial_position):
    """(cfg with the Earth's field for the magnetometer updates, the mag stream to give the
    navigator or None, the record of what was decided and why)."""
    from testbed.sensors.mag import world_magnetic_field
    if mag not in MAG_CHOICES:
        raise InputError(format_problem(None, "--mag", f"unknown choice {mag!r}", MAG_CHOICES))
    if declination_deg is not None and not (math.isfinite(declination_deg) and -180.0 <= declination_deg <= 180.0):
        raise InputError(format_problem(None, "--mag-declination-deg", f"{declination_deg!r} is not a declination",
                                        ["-180 to 180 deg, east positive"]))
    have = rec.mag is not None and len(rec.mag) > 0

    def off(why):
        if mag == "on":
            raise InputError(format_problem(rec.path, "--mag on", why))
        return cfg, None, {"used": False, "why": why}
    if mag == "off":
        return cfg, None, {"used": False, "why": "--mag off"}
    if not have:
        return off("the log has no magnetometer stream")
    fixes = rec.gnss[_valid_fixes(rec.gnss)] if len(rec.gnss) else rec.gnss
    if len(fixes):
        f = fixes.iloc[0]
        place = (math.degrees(float(f["lat_rad"])), math.degrees(float(f["lon_rad"])), float(f["alt_m"]))
        place_src = "the first GNSS fix"
    elif initial_position is not None:
        place, place_src = tuple(float(v) for v in initial_position), "--initial-position"
    else:
        return off("no GNSS fix and no --initial-position: the Earth's field needs a place")
    year = _decimal_year(rec.gps_week, rec.gps_sow_s)
    year_src = "the log's GPS time"
    if year is None:
        # not today's date: a replay must not change with the day it runs (the field
        # moves ~0.1 deg a year)
        year = MAG_YEAR_WITHOUT_DATE
        year_src = f"{MAG_YEAR_WITHOUT_DATE} (the log has no GPS time)"
    fld = world_magnetic_field(*place, year)
    decl, decl_src = fld["declination_deg"], fld["model"]
    if declination_deg is not None:
        decl, decl_src = float(declination_deg), "--mag-declination-deg"
    rec_mag = {"used": True, "declination_deg": decl, "declination_source": decl_src,
               "inclination_deg": fld["inclination_deg"], "intensity_uT": fld["intensity_uT"],
               "model": fld["model"], "model_year": fld["year"], "year_source": year_src,
               "place": {"lat_deg": place[0], "lon_deg": place[1], "alt_m": place[2], "source": place_src}}
    stream = rec.mag
    cols = ["mx_uT", "my_uT", "mz_uT"]
    norm = float(np.nanmedian(np.linalg.norm(stream[cols].to_numpy(float), axis=1)))
    ratio = norm / fld["intensity_uT"]
    rec_mag["log_median_uT"] = norm
    if not (1.0 / MAG_MAX_RATIO <= ratio <= MAG_MAX_RATIO):
        what = (f"the log's field, median {norm:.4g} uT, is {ratio:.3g} x the model's {fld['intensity_uT']:.4g} uT "
                f"at the place (allowed: within a factor {MAG_MAX_RATIO:g}): not the Earth's field as read "
                "(a simulator's, or an uncalibrated magnetometer; the units are the log format's)")
        if mag == "auto":
            return cfg, None, {"used": False, "why": what + "; --mag on scales it to the model's intensity "
                               "and uses its direction", "log_median_uT": norm,
                               "intensity_uT": fld["intensity_uT"], "model": fld["model"]}
        # --mag on: the user insists: its direction, at the model's magnitude
        stream = stream.assign(**{c: stream[c] / ratio for c in cols})
        rec_mag["scaled"] = {"by": 1.0 / ratio, "why": what + "; --mag on: scaled to the model's intensity, "
                             "its direction used"}
    cfg = replace(cfg, mag_declination_deg=decl, mag_inclination_deg=fld["inclination_deg"],
                  mag_intensity_uT=fld["intensity_uT"])
    return cfg, stream, rec_mag


def _navigate(imu, gnss, baro, cfg, progress, airspeed=None, mag=None):
    """navigate(); a log without a single fix runs the master after the platforms with a
    sentinel fix epoch long before the log (testbed.nav.master indexes the fix epochs and
    has none to index otherwise), restored afterwards: GNSS is lost throughout.  The
    airspeed and magnetometer (None: not used) go in as ``testbed run`` gives them."""
    from testbed.nav.navigator import navigate
    if _valid_fixes(gnss).any() or not cfg.master:
        return navigate(imu, gnss, baro, cfg, progress=progress, airspeed=airspeed, mag=mag)
    from testbed.nav.master import run_master
    run = navigate(imu, gnss, baro, replace(cfg, master=False), progress=progress, airspeed=airspeed, mag=mag)
    avail = run.gnss_avail_t_s
    run.gnss_avail_t_s = np.array([-1e18])
    try:
        run_master(run)
    finally:
        run.gnss_avail_t_s = avail
    return run


def replay_log(path, fmt: str = "auto", imu_grade=None, imu_prior=None, imu_instance=None,
               reference=None, start_s=None, end_s=None, vehicle=None, align: str = "auto",
               initial_heading_deg=None, gnss_latency_s=None, progress=None, align_thresholds=None,
               initial_attitude_deg=None, initial_position=None, mag: str = "auto",
               mag_declination_deg=None) -> ReplayResult:
    """Read, navigate and score one log (module docstring); InputError on a bad log.

    ``align_thresholds``: {NAME: value} of :data:`ALIGN_THRESHOLDS` (the navigator's
    alignment limits); ``initial_attitude_deg`` (roll, pitch, yaw) [deg] and
    ``initial_position`` (lat_deg, lon_deg, alt_m): an initial state for the in-motion
    alignment (the attitude replaces the log's own and any heading); ``mag`` (``auto``,
    ``on``, ``off``) and ``mag_declination_deg`` [deg, east +]: the magnetometer (module
    docstring)."""
    from testbed.io.importers.recorded import DEFAULT_GNSS_VEL_SIGMA_MPS
    from testbed.nav.alignment import AlignmentError
    from testbed.nav.navigator import NavConfig
    from testbed.pipeline import available_platforms

    if align not in ALIGN_CHOICES:
        raise InputError(format_problem(None, "--align", f"unknown alignment {align!r}", ALIGN_CHOICES))
    if vehicle not in (None, "fixed-wing", "multirotor"):
        raise InputError(format_problem(None, "--vehicle", f"unknown vehicle {vehicle!r}", ["fixed-wing", "multirotor"]))
    akw = align_kwargs(align_thresholds)
    if initial_attitude_deg is not None and initial_heading_deg is not None:
        raise InputError("--initial-attitude and --initial-heading: give one of them (allowed: an attitude, "
                         "or a heading)")
    wall = {}
    t0 = time.perf_counter()
    prior, grade, prior_rec = _prior(imu_grade, imu_prior)
    rec = read_log(path, fmt, imu_instance)
    ref, ref_info = rec.reference, rec.reference_info
    if reference is not None:
        ref, ref_info = reference_from_file(reference, rec)
    rec = crop(rec, start_s, end_s)
    wall["read"] = time.perf_counter() - t0

    gnss = rec.gnss
    n_fix = int(_valid_fixes(gnss).sum())
    veh = vehicle or rec.vehicle or "fixed-wing"
    veh_src = ("--vehicle" if vehicle else rec.record.get("vehicle", {}).get("from", "the log")
               if rec.vehicle else "default (the log does not say): fixed-wing")
    if rec.gnss_vel_sigma_mps is not None:
        vs, vs_src = tuple(rec.gnss_vel_sigma_mps), "the receiver's reported speed accuracy"
    elif n_fix >= 12:
        vs, vs_src = None, "estimated from the stream by the navigator (gnss_velocity_noise)"
    else:
        vs = (DEFAULT_GNSS_VEL_SIGMA_MPS,) * 3
        vs_src = f"default {DEFAULT_GNSS_VEL_SIGMA_MPS} m/s (fewer than 12 fixes)"
    lat = (float(gnss_latency_s) if gnss_latency_s is not None else
           float(rec.gnss_latency_s) if rec.gnss_latency_s is not None else 0.0)
    lat_src = ("--gnss-latency-s" if gnss_latency_s is not None else
               rec.record.get("gnss", {}).get("latency", {}).get("source", "the log")
               if rec.gnss_latency_s is not None else "default 0 (not logged)")
    names, have_master = available_platforms()
    lever = tuple(rec.gnss_lever_arm_b_m) if rec.gnss_lever_arm_b_m is not None else (0.0, 0.0, 0.0)
    cfg = NavConfig(prior=prior, grade=grade, vehicle=veh, gnss_vel_sigma_mps=vs, gnss_latency_s=lat,
                    gnss_lever_arm_b_m=lever, platforms=names, master=have_master, align_kw=akw)
    cfg, mag_stream, mag_rec = _mag_config(cfg, rec, mag, mag_declination_deg, initial_position)
    given = initial_attitude_deg is not None or initial_position is not None
    shifted = gnss.assign(t_s=gnss["t_s"] - lat) if len(gnss) else gnss
    align_rec = {}
    if n_fix == 0 and align in ("ground", "air"):
        raise InputError(format_problem(rec.path, "--align", f"{align} alignment needs GNSS fixes and the log has none",
                                        ["auto", "in-motion"]))
    if align == "in-motion" or initial_heading_deg is not None or given or n_fix < 12:
        why = ("--align in-motion" if align == "in-motion" else "--initial-heading" if initial_heading_deg is not None
               else "--initial-attitude/--initial-position" if given
               else f"{n_fix} GNSS fixes: the navigator's own alignments need at least 12")
        cfg, align_rec = _in_motion(cfg, rec, ref, shifted, initial_heading_deg, why, initial_attitude_deg,
                                    initial_position)
    elif align != "auto":
        cfg = replace(cfg, align_mode=align)
    t0 = time.perf_counter()
    try:
        run = _navigate(rec.imu, gnss, rec.baro, cfg, progress, airspeed=rec.airspeed, mag=mag_stream)
    except AlignmentError as e:
        if align != "auto" or cfg.align_mode == "in-motion":
            raise InputError(format_problem(rec.path, "alignment", str(e))) from None
        cfg, align_rec = _in_motion(cfg, rec, ref, shifted, None,
                                    f"the navigator's own alignment failed: {e}")
        try:
            run = _navigate(rec.imu, gnss, rec.baro, cfg, progress, airspeed=rec.airspeed, mag=mag_stream)
        except AlignmentError as e2:
            raise InputError(format_problem(rec.path, "alignment", f"{e}; in-motion: {e2}")) from None
    wall["navigate"] = time.perf_counter() - t0
    al = run.alignment
    align_rec.update(mode=al.mode, method=al.method, t_s=float(al.t_s),
                     sigma_rpy_deg=[float(x) for x in np.degrees(al.sigma_rpy_rad)])
    align_rec.setdefault("why", f"--align {align}" if align != "auto" else "the navigator's own (auto)")

    t0 = time.perf_counter()
    scored, score = score_replay(run, ref, ref_info, rec, cfg, grade_name=prior_rec.get("grade", "prior file"))
    wall["score"] = time.perf_counter() - t0
    replay = {
        "log": str(rec.path), "format": rec.fmt, "sha256": _sha256(Path(rec.path)),
        "reference": ref_info or {"kind": None, "source": "none: the log has no solution of its own; "
                                  "give --reference FILE"},
        "config": {"imu": prior_rec, "vehicle": {"type": veh, "source": veh_src},
                   "gnss_vel_sigma": {"sigma_mps": None if vs is None else list(vs), "source": vs_src},
                   "gnss_latency": {"s": lat, "source": lat_src},
                   "gnss_lever_arm_b_m": {"m": list(lever), "source": "the log's parameters"
                                          if rec.gnss_lever_arm_b_m is not None else "default 0 (not logged)"},
                   "alignment": align_rec, "magnetometer": mag_rec,
                   "align_thresholds": {"given": dict(align_thresholds or {}),
                                        "source": "--align-threshold" if align_thresholds else
                                        "the navigator's defaults (testbed.nav.alignment)"},
                   "platforms": list(names), "master": bool(have_master)},
        "streams": rec.record, "row0": int(run.row0), "t_s": [float(rec.imu["t_s"].iloc[0]),
                                                               float(rec.imu["t_s"].iloc[-1])],
        "gps_time_of_t0": None if rec.gps_week is None else {"week": rec.gps_week, "sow_s": rec.gps_sow_s},
        "outputs_unavailable": ([] if n_fix else ["position", "velocity (unaided)"]),
        "navigator_info": {k: v for k, v in run.info.items() if k in ("align_mode", "ticks", "gnss_interval_s",
                                                                     "gnss_sigma_source")},
    }
    from testbed.scoring import json_ready
    return ReplayResult(rec, cfg, run, ref, ref_info, scored, score, json_ready(replay), wall)


def score_replay(run, ref, ref_info, rec, cfg, grade_name: str):
    """(reference on the navigator's rows with the detected modes, score.json object): the
    score of :func:`testbed.scoring.score_run` with the master's detected classes as the
    modes and the reference named (``"reference"``); ``mode_detection`` carries the time per
    detected class only (a log has no truth modes to check them against)."""
    from testbed.nav.master import CLASSES
    from testbed.scoring import json_ready, sample_intervals, score_run, truth_at
    t = np.asarray(run.t_s, float)
    det = (np.asarray(run.mode).astype(str) if run.mode is not None else np.full(len(t), "none"))
    det = np.where(np.arange(len(t)) < run.row0, "none", det)
    if ref is None or len(ref) < 2:
        T = pd.DataFrame({c: np.full(len(t), np.nan) for c in ("lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps",
                                                               "vd_mps", "qw", "qx", "qy", "qz", "roll_rad",
                                                               "pitch_rad", "yaw_rad")})
        T.insert(0, "t_s", t)
    else:
        T = truth_at(ref, t, with_mode=False)
        # across a gap in the reference there is nothing to compare with
        tr = ref["t_s"].to_numpy(float)
        h = float(np.median(np.diff(tr)))
        k = np.searchsorted(tr, t)
        lo, hi = np.clip(k - 1, 0, len(tr) - 1), np.clip(k, 0, len(tr) - 1)
        far = np.minimum(np.abs(tr[lo] - t), np.abs(tr[hi] - t)) > max(0.5, 5.0 * h)
        T.loc[far, T.columns[1:]] = np.nan
    T["mode"] = pd.Categorical(det)
    mapping = {c: c for c in (*CLASSES, "none")} | {m: m for m in np.unique(det)}
    score = score_run(T, run, [], mission=Path(rec.path).name, aircraft=cfg.vehicle, imu=grade_name, seed=0,
                      mapping=mapping)
    dt = sample_intervals(t[run.row0:])
    d = det[run.row0:]
    score["mode_detection"] = {"accuracy": None, "note": "a recorded log has no truth modes: the scores are "
                               "per detected class, whose time is given here",
                               "time_s": {c: float(dt[d == c].sum()) for c in dict.fromkeys(d)}}
    score["reference"] = ref_info or {"kind": None, "source": "none"}
    return T, json_ready(score)


# ---------------------------------------------------------------------------
# the run directory
# ---------------------------------------------------------------------------

def write_replay(result: ReplayResult, out_dir) -> list[Path]:
    """Write the replay's run directory: ``score.json``, ``nav.parquet``, ``errors.png``,
    ``modes.png``, ``replay.json``, ``reference.parquet`` and the streams read
    (``imu.parquet``, ``gnss.parquet``, ``baro.parquet``, ``airspeed.parquet``,
    ``mag.parquet``: those the log has).  Built in a temporary directory beside ``out_dir``
    and renamed onto it at the end (an existing ``out_dir`` is replaced only then)."""
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.replay-"))
    try:
        names = _write_files(result, tmp)
        if out.exists():
            old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
            os.rmdir(old)
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    os.chmod(out, 0o777 & ~_umask())
    return [out / n for n in names]


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def _write_files(result: ReplayResult, d: Path) -> list[str]:
    from testbed.pipeline import write_nav_parquet
    from testbed.plots import plot_detected_modes, plot_errors
    from testbed.scoring import run_errors

    rec, run = result.recording, result.run
    names = []

    def table(name, df):
        if df is None:
            return
        df = df.copy()
        df.attrs = {}
        df.to_parquet(d / f"{name}.parquet", index=False)
        names.append(f"{name}.parquet")
    for name in ("imu", "gnss", "baro", "airspeed", "mag"):
        table(name, getattr(rec, name))
    if result.reference is not None:
        table("reference", result.reference)
    (d / "score.json").write_text(json.dumps(result.score, indent=2) + "\n", encoding="utf-8")
    (d / REPLAY_FILE).write_text(json.dumps(result.replay, indent=2) + "\n", encoding="utf-8")
    names += ["score.json", REPLAY_FILE]
    write_nav_parquet(d / "nav.parquet", run, {"mission": Path(rec.path).name, "aircraft": result.config.vehicle,
                                               "imu": result.score["imu"], "gnss": "log", "seed": "0",
                                               "replay": "1"})
    names.append("nav.parquet")
    r0 = int(run.row0)
    T, errs = run_errors(result.scored, run)
    det = T["mode"].to_numpy().astype(str)
    kind = (result.reference_info or {}).get("kind") or "none"
    title = f"{Path(rec.path).name} | {result.config.vehicle} | IMU prior {result.score['imu']} | reference: {kind}"
    sig = {k: np.asarray(v, float)[r0:] for k, v in (run.sigmas or {}).items()}
    plot_errors(T["t_s"].to_numpy(float), errs, sig, det, d / "errors.png",
                title=title + " (shaded: detected class)", band_colors=DETECTED_BANDS)
    t = np.asarray(run.t_s, float)[r0:]
    plot_detected_modes(t, det, d / "modes.png", title=title, gnss_t_s=np.asarray(run.gnss_valid_t_s, float))
    names += ["errors.png", "modes.png"]
    return names


#: shading of the detected classes in errors.png (the colours of the truth modes they stand for)
DETECTED_BANDS = {"smooth": "cruise", "maneuver": "maneuver", "ground": "ground", "hover": "climb"}


def format_replay(result: ReplayResult) -> str:
    """The text ``testbed replay`` prints: the per-class table against the reference and the
    alignment used."""
    s = result.score
    ref = s.get("reference") or {}
    head = (f"reference: {ref.get('kind')} ({ref.get('source')})"
            + ("; agreement with the autopilot's estimator, not accuracy" if ref.get("kind") == "autopilot-ekf" else ""))
    al = result.replay["config"]["alignment"]
    lines = [head, f"alignment: {al.get('mode')} at t = {al.get('t_s', float('nan')):.2f} s ({al.get('why')})",
             _table_text(s)]
    if result.replay.get("outputs_unavailable"):
        lines.append("unavailable (no GNSS): " + ", ".join(result.replay["outputs_unavailable"]))
    return "\n".join(lines)


def _table_text(score: dict) -> str:
    from testbed.scoring import format_score
    text = format_score(score).replace("RMS errors per truth motion mode", "RMS differences per detected class")
    md = score.get("mode_detection") or {}
    times = ", ".join(f"{c} {v:.0f} s" for c, v in (md.get("time_s") or {}).items())
    return "\n".join(f"detected classes (no truth modes in a log): {times}" if ln.startswith("mode detection:")
                     else ln for ln in text.splitlines()) + "\n"
