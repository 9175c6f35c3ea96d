"""Importers for recorded IMU, GNSS and truth streams, so recorded data can feed the navigator.

:func:`load_imu`, :func:`load_gnss` and :func:`load_truth` read a file, map its columns
onto the canonical in-memory form (a pandas DataFrame, SI units, names carrying the
unit as everywhere in :mod:`testbed`), validate it and return it.  Nothing is changed
silently: every repair needs an explicit flag and is recorded in
``df.attrs["repairs"]`` and issued as a :class:`RepairWarning`.

Modules: :mod:`.imu`, :mod:`.gnss`, :mod:`.truth` (one loader each); :mod:`._formats`
(format detection, Parquet/CSV readers, column mapping); :mod:`._units` (unit tables,
unit-mistake heuristics); :mod:`._checks` (options, time base, NaN, order, gaps,
repairs); :mod:`._stream` (the stream under construction, messages, ``attrs``).  Import
the public names from this package.

Canonical forms
---------------
IMU (:data:`testbed.io.schema.IMU_COLS`)
    ``t_s`` [s]; ``dthx_rad, dthy_rad, dthz_rad`` [rad] gyro increments and
    ``dvx_mps, dvy_mps, dvz_mps`` [m/s] accelerometer increments, body FRD, row k the
    increment over (t_{k-1}, t_k]; optional ``sat_flags`` (uint8 bitmask, bits 0-2 gyro
    x/y/z saturated, bits 3-5 accel x/y/z, as :mod:`testbed.sensors.imu` writes it).
    Row 0 is kept as recorded (the package convention is zeros there; the navigator
    never uses row 0's increments, and recorded files often carry a real one).
GNSS (:data:`testbed.io.schema.GNSS_COLS`)
    ``t_s`` [s]; ``lat_rad, lon_rad`` [rad]; ``alt_m`` [m, ellipsoidal]; optional
    ``t_avail_s`` [s], ``vn_mps, ve_mps, vd_mps`` [m/s], ``fix_type`` (0 = no fix),
    ``num_sats``, ``hdop``, ``vdop`` [-], ``sigma_n_m, sigma_e_m, sigma_d_m`` [m].
    Rows with ``fix_type == 0`` may hold NaN position/velocity/sigma/DOP (the
    testbed's GNSS model writes no-fix rows that way); every other NaN is an error.
Truth (:data:`testbed.io.schema.TRUTH_COLS`)
    The truth columns the source has, in ``TRUTH_COLS`` order (at least ``t_s`` and
    ``lat_rad, lon_rad, alt_m``); ``df.attrs["missing"]`` lists the others.  Missing
    attitude forms are derived (quaternion from Euler or Euler from quaternion,
    recorded in ``attrs["derived"]``).  ``segment`` is int64 and ``mode`` a Categorical
    over :data:`~testbed.io.schema.MODES`, as :func:`testbed.io.rundir.read_truth`
    returns them; a table with every truth column also passes the run-directory
    validation of :mod:`testbed.io.rundir`.

Sources (``fmt``)
-----------------
``"auto"``
    A directory is a run directory (truth only); a file starting with the Parquet
    magic ``PAR1`` is Parquet; a text file whose first line is all numbers is KF-GINS
    text; any other text file is CSV with a header line.
``"parquet"``
    Columns canonical, or mapped with ``columns``.
``"csv"``
    Header line; separator ``,`` ``;`` tab or whitespace, whichever the header uses.
    Columns canonical, or mapped with ``columns``.
``"kfgins"``
    KF-GINS text, read with :mod:`testbed.io.kfgins` (IMU file for :func:`load_imu`,
    GNSS position file for :func:`load_gnss`, ``.nav`` for :func:`load_truth`).  GPS
    seconds of week become ``t_s`` relative to the earliest sample; the absolute time
    of ``t_s = 0`` is kept in ``attrs["gps_sow_s"]`` (and ``attrs["gps_week"]``, known
    for ``.nav`` only).  To put several files on one time base pass
    ``t0_s=imu.attrs["gps_sow_s"]`` to the others.
``"rundir"``
    (truth) ``truth.parquet`` + ``run.json`` of a run directory; ``attrs["meta"]`` is
    the run.json dict and ``gps_week`` / ``gps_sow_s`` come from it.

Column mapping
--------------
``columns={canonical field: file column}``, e.g. ``{"t_s": "time", "dvz_mps": "acc_z"}``;
fields left out are looked up under their canonical name.  A leading ``-`` negates
(``{"dvz_mps": "-acc_z"}`` for a FLU file), unless the file has a column of that exact
name.  For ``kind="rates"`` the IMU fields are ``wx_radps, wy_radps, wz_radps``
(angular rate) and ``fx_mps2, fy_mps2, fz_mps2`` (specific force) instead of the
increments.  File columns not mapped to a field are dropped (``attrs["dropped_columns"]``).

Units (``units``)
-----------------
``units={quantity: unit}`` states the file's units; values are multiplied into SI on
import (recorded in ``attrs["units"]``).  A unit names a scale: for increments ``"deg"``
and ``"deg/s"`` both mean degrees, ``"g"`` and ``"g*s"`` both mean g.  Quantities and
units (see :data:`UNITS`):

=========  ===============================================  =======================
quantity   fields                                           units
=========  ===============================================  =======================
time       t_s, t_avail_s                                   s, ms, us, ns
gyro       dth*_rad / w*_radps                              rad/s, deg/s, rad, deg
accel      dv*_mps / f*_mps2                                m/s^2, g, mg, ft/s^2
                                                            (m/s, g*s, ft/s)
latlon     lat_rad, lon_rad                                 rad, deg
alt        alt_m (truth: also pressure_alt_m, agl_m)        m, ft
vel        v*_mps (truth: also tas_mps, wind_*_mps)         m/s, knots, km/h, ft/s, mph
sigma      sigma_*_m                                        m, ft
angles     roll_rad, pitch_rad, yaw_rad                     rad, deg
pressure   static_pressure_pa                               Pa, hPa, kPa
=========  ===============================================  =======================

Time offset (``t0_s``)
----------------------
``t_s = time * time_unit - t0_s``.  ``t0_s=None`` means ``"first"`` (the earliest
sample) for KF-GINS text, whose time is GPS seconds of week, and ``0`` otherwise;
``"first"`` may be passed for any source (e.g. Unix-epoch or µs timestamps: integer
timestamps are differenced before the conversion to float, so no precision is lost).
The value subtracted is ``attrs["t0_s"]``.

Validation (in this order)
--------------------------
Every error is an :class:`~testbed.errors.InputError` whose message reads
``FILE: FIELD: row K[ (line L)], t_s=T s: PROBLEM, expected ...`` with the canonical
field (and the file column it came from), the 0-based data row in the file (before
any repair; ``line`` for KF-GINS text) and ``t_s`` of the first offending sample.

1. Columns: every required field present (with a "did you mean"), numeric, all-or-none
   groups complete (velocity, sigmas, quaternion, ...).
2. Finite values: NaN or Inf in any field (except the GNSS no-fix rows above).
   Integer fields (``sat_flags`` 0..255, ``fix_type``, ``num_sats``, ``segment``) must
   be non-negative integers.
3. Time: a step back is an error (repair ``"sort"``); a repeated timestamp is an error
   (repair ``"dedupe"``, keeps the first of each run; the record says how many dropped
   rows differed from the one kept).  Fewer than 2 samples is an error.
4. Gaps: a step longer than :data:`GAP_FACTOR` (2) nominal periods (nominal = median
   dt) is an error; ``allow_gaps=True`` accepts them, recorded in ``attrs["gaps"]``
   (and warned).  Gaps are never filled.  With ``kind="rates"`` an accepted gap is
   integrated by the trapezoid across it.
5. Units and kinds detected from the data (skipped with ``check_units=False``, for data
   that is legitimately unusual: bench rate tables, centrifuges, free fall).  Stating
   ``units`` does not switch them off: the stated units must make the data plausible.

Heuristics and thresholds
-------------------------
Time unit
    Nominal period (median dt) must lie in :data:`DT_RANGE_S` (IMU 1e-5..0.5 s, GNSS
    1e-3..120 s, truth 1e-5..120 s); if a time unit (ms, us, ns) brings it into range
    the message suggests it.
Accelerometer unit and increments-vs-rates (:func:`~testbed.io.importers._units._check_accel`)
    The median over rows 1.. of the specific-force norm (``|dv|/dt`` for increments,
    ``|f|`` for rates) must lie in :data:`ACCEL_MEDIAN_BAND_MPS2` = 0.5 g .. 3 g
    (4.90..29.4 m/s^2).  A static IMU gives 1 g; any flight, aerobatics included,
    averages about 1 g over a recording (brief push-overs and pulls do not move the
    median).  Otherwise every alternative (unit m/s^2, g, mg, ft/s^2 x kind
    increments/rates) that brings the median into the band is offered, nearest to 1 g
    first: in g the median is ~1; rates read as increments give ~g/dt (~980 at 100 Hz);
    increments read as rates give ~g*dt (~0.098).  ``repair={"accel_g"}`` converts
    when the best explanation is "in g" (for IMU rates from 50 Hz up the g and
    kind-confusion hypotheses cannot overlap: g*dt <= 0.2 m/s^2).
Gyro unit (:func:`~testbed.io.importers._units._check_gyro`)
    The angular-rate norm (``|dtheta|/dt`` or ``|w|``) is split into blocks of
    :data:`GYRO_BLOCK_S` (0.5 s); the largest block median must stay below
    :data:`GYRO_SUSTAINED_MAX_RADPS` = 10 rad/s (573 deg/s), i.e. the gyro must not read
    more than 10 rad/s for more than half of any block.  Aerobatic rolls reach ~400
    deg/s = 7.0 rad/s, so legitimate aircraft data never fires (tested at 400 deg/s
    sustained); a deg/s gyro is caught once the vehicle turns faster than 10 deg/s for
    about a second (roll-ins, turns; 0.25 s inside one block suffices, 1 s always covers
    a block), which every shipped mission does.  Not detectable: a deg/s gyro
    on a static or gently flying IMU (its readings, < 10 deg/s, are plausible rad/s);
    state ``units={"gyro": "deg/s"}`` for such files.  Faster vehicles (FPV quads,
    spinning projectiles) need ``check_units=False``.  ``repair={"gyro_deg"}`` converts
    when dividing by 57.3 makes the data plausible.
Latitude/longitude unit
    Radians must satisfy ``|lat| <= pi/2`` and ``-pi <= lon <= 2 pi`` (a latitude beyond
    +-1.571 is certainly degrees: everywhere but within 1.6 deg of the equator).  Near
    the equator and the prime meridian: the median ground speed between fixes about
    1 s apart must stay below :data:`GROUND_SPEED_MAX_MPS` (1000 m/s, ~Mach 3); degrees
    read as radians multiply it by 57.3, so a track faster than ~17 m/s is caught.
    ``repair={"latlon_deg"}`` converts.
Velocity unit (when vn/ve are present and the vehicle moves)
    The ratio r of the ground speed from the positions (baselines of ~1 s) to
    ``|(vn, ve)|`` (median over baselines at > 5 m/s, at least 10 of them) must lie in
    0.8..1.25 unless it is statistically indistinguishable from 1 (within 5 robust
    standard errors).  Suggested: velocity in knots (r = 0.514), mph (0.447), ft/s
    (0.305), km/h (0.278), or lat/lon in degrees (57.3) / radians (1/57.3), each when r
    is within 10 % of it.
Height in feet and the sign of vd
    Heights alone cannot tell feet from metres (1000 ft and 1000 m are both plausible):
    not detectable without vertical velocity.  When ``vd_mps`` is present and the
    track climbs or descends (> 2 m/s over ~5 s baselines, at least 10 of them), the
    median ratio of the height rate to ``-vd`` is checked: ~3.28 (within 20 %) means
    heights in feet, ~-1 (within 0.3) means an up-positive vd; other disagreements
    are not reported (a baro or differently referenced height may legitimately differ).
Attitude (truth)
    Euler angles in radians must satisfy ``|roll| <= pi``, ``|pitch| <= pi/2``,
    ``-pi <= yaw <= 2 pi`` (degrees suggested when that fits; unwrapped yaw is refused
    too); quaternions must be unit within 1e-3; when both are present they must
    describe the same attitude within 0.01 rad (catches scalar-last quaternions and
    other Euler orders).

Not detectable at all: sensor axes in another frame (FLU vs FRD: map ``-column``), a
gyro or accelerometer scale factor within the plausibility band, heights in feet
without vd, timestamps in the wrong but plausible unit.

Repairs (``repair``)
--------------------
``"sort"``, ``"dedupe"`` (all streams), ``"accel_g"``, ``"gyro_deg"`` (IMU, truth),
``"latlon_deg"`` (GNSS, truth).  A repair acts only when its problem is found, so a
flag can be passed for a batch of files; each one that acted is a line in
``attrs["repairs"]`` and a :class:`RepairWarning`.  There is deliberately no
``"fill_gaps"``: gaps are an error or are accepted with ``allow_gaps=True``.

Rates to increments (``kind="rates"``)
--------------------------------------
Angular rate w_k [rad/s] and specific force f_k [m/s^2] sampled at t_k become
increments by the trapezoid over each sample interval::

    dtheta_k = (w_{k-1} + w_k) / 2 * (t_k - t_{k-1}),   dv_k likewise,   row 0 = 0

(exact for rates varying linearly between samples; for a smooth signal the error per
sample is -dt^3/12 * w'' (relative (2 pi f dt)^2 / 12 at frequency f), and it does
not accumulate a bias for a periodic signal).  Coning and sculling are the
navigator's business: an increment is the componentwise integral in body axes by
definition.  If the file's rates are interval means rather than samples, the
trapezoid adds a half-sample smoothing.  ``sat_flags_k = sat_flags_{k-1} | sat_flags_k``
(both ends of the interval feed the increment).

``attrs`` of every returned DataFrame
-------------------------------------
``stream`` ("imu", "gnss", "truth"), ``source`` (path), ``format``, ``columns``
(field -> file column), ``dropped_columns``, ``units`` (stated units), ``kind`` (IMU),
``t0_s``, ``gps_week``, ``gps_sow_s`` (None when unknown), ``nominal_dt_s``,
``repairs`` (list of str), ``gaps`` (list of dicts ``row``, ``t_s``, ``after_t_s``,
``dt_s``), truth also ``missing``, ``derived`` and (run directory) ``meta``.
"""

from testbed.io.importers._checks import DT_RANGE_S, GAP_FACTOR
from testbed.io.importers._formats import FORMATS
from testbed.io.importers._stream import RepairWarning
from testbed.earth import G0_MPS2  # noqa: F401  (public name of the former module)
from testbed.io.importers._units import (ACCEL_MEDIAN_BAND_MPS2, GROUND_SPEED_MAX_MPS, GYRO_BLOCK_S,
                                         GYRO_SUSTAINED_MAX_RADPS, UNITS)
from testbed.io.importers.gnss import load_gnss
from testbed.io.importers.imu import load_imu
from testbed.io.importers.truth import load_truth

__all__ = ["load_imu", "load_gnss", "load_truth", "RepairWarning", "UNITS", "FORMATS",
           "ACCEL_MEDIAN_BAND_MPS2", "GYRO_SUSTAINED_MAX_RADPS", "GYRO_BLOCK_S",
           "GROUND_SPEED_MAX_MPS", "GAP_FACTOR", "DT_RANGE_S"]
