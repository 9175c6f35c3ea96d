"""The multiplatform navigator: alignment, shared compensation, every platform, the master.

Reads recorded streams only (IMU increments, GNSS fixes, baro), never truth, so it runs
on logs as well as on simulated streams.  One pass:

1. :func:`testbed.nav.alignment.align` (``ground`` if the first GNSS speed is below
   ``ground_speed_mps``, else ``air``) gives the start state and its sigma.
2. The raw increments are compensated once per block with the *shared* sensor-error
   estimates (:class:`Compensation`): the static alignment's gyro bias, then the ``ekf``'s
   bias estimates after each of its updates (frozen in outages).  Every platform sees the
   same compensated increments; the uncalibrated MEMS turn-on biases (1 deg/s for
   ``book-mems``) would otherwise swamp every damping law.
3. Ticks: every GNSS availability epoch (``t_avail_s``), plus a regular grid of the
   GNSS interval through outages.  Between ticks each platform integrates one block
   (:meth:`Platform.advance`); at the tick it receives the fixes (:meth:`Platform.aid`).
4. The master (:mod:`testbed.nav.master`) runs over the platforms' outputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from dataclasses import replace as dc_replace

import numpy as np

from testbed import earth
from testbed.errors import InputError, check_times
from testbed.io.schema import DTHETA_COLS, DV_COLS
from testbed.kernels.compensation import compensate
from testbed.nav.alignment import ImuPrior, align, gnss_sigma_ned
from testbed.nav.calibration import apply_calibration
from testbed.nav.platforms import PLATFORM_NAMES, check_params, make_platform
from testbed.nav.platforms.base import GNSS_TIMEOUT_S, Block, Fix, InitState
from testbed.sensors.faults import add_gyro_steps, gyro_steps


@dataclass
class NavConfig:
    """What the navigator knows about its installation and sensors (not the realized errors).

    ``prior``: the IMU datasheet figures (:class:`ImuPrior`), for the filters' initial
    uncertainty; ``gnss_lever_arm_b_m``: antenna from the IMU, body FRD [m];
    ``gnss_vel_sigma_mps``: receiver velocity noise (None: estimated from the stream);
    ``platforms``: which to run (the master needs them all); ``params``: per-platform
    keyword overrides {name: {key: value}}."""
    prior: ImuPrior = field(default_factory=ImuPrior)
    gnss_lever_arm_b_m: tuple = (0.0, 0.0, 0.0)
    gnss_vel_sigma_mps: tuple | None = None
    gravity: str = "j2"
    ground_speed_mps: float = 5.0
    #: "fixed-wing" (flies along its x axis: the filters may use the zero-sideslip constraint)
    #: or "multirotor"
    vehicle: str = "fixed-wing"
    gnss_timeout_s: float = GNSS_TIMEOUT_S  # no fix for this long: aiding lost (Platform.aiding_lost)
    #: air alignment window [s]: 15 s of steady straight flight (aerobatic and UAV missions
    #: have few straights of 30 s; the EKF refines the level within a minute anyway)
    air_level_window_s: float = 15.0
    #: alignment: "auto" (ground when the first GNSS speed is below ground_speed_mps, else
    #: air), "ground", "air" or "in-motion" (:func:`testbed.nav.alignment.align`); align_kw:
    #: further keyword arguments of align() (thresholds: min_static_s, min_speed_mps,
    #: level_window_s, window_s, ...); initial_q_nb / initial_heading_rad /
    #: initial_sigma_rpy_rad / initial_position: the in-motion alignment's given attitude
    #: (scalar-first q_nb) or heading [rad], their 1-sigma, and (lat_rad, lon_rad, alt_m)
    #: without GNSS; align_t_s: data before it are not used for the alignment
    align_mode: str = "auto"
    align_kw: dict = field(default_factory=dict)
    initial_q_nb: tuple | None = None
    initial_heading_rad: float | None = None
    initial_sigma_rpy_rad: tuple | None = None
    initial_position: tuple | None = None
    align_t_s: float | None = None
    #: the fixes are valid this long before their ``t_s`` [s] (a log that time-stamps a fix
    #: when it arrives): t_s -= gnss_latency_s, ``t_avail_s`` (else the old t_s) kept
    gnss_latency_s: float = 0.0
    #: use the airspeed stream where one is given (the ``ekf``'s true-airspeed updates)
    air_data: bool = True
    #: the Earth's field the ``ekf``'s magnetometer updates assume (with a mag stream):
    #: declination (east +), inclination (down +) [deg], intensity [uT]; the defaults are
    #: WMM2025 at the missions' flight area (47 N, 8 E, 1.5 km, 2026.0), as the sensor
    #: model's: set your flight's
    mag_declination_deg: float = 3.41
    mag_inclination_deg: float = 63.11
    mag_intensity_uT: float = 48.19
    #: with a mag stream: the shared compass (:mod:`testbed.nav.compass`: the hard iron
    #: learned in flight, a heading aid for ``gnss_damped`` and ``scalar``); compass_kw:
    #: keyword arguments of :class:`testbed.nav.compass.Compass`
    compass: bool = True
    compass_kw: dict = field(default_factory=dict)
    platforms: tuple = PLATFORM_NAMES
    params: dict = field(default_factory=dict)
    master: bool = True
    #: injected faults (:class:`testbed.sensors.faults.Fault`): the navigator applies those
    #: whose ``target`` is one of its platforms (a gyro step in that platform's increments,
    #: after the shared compensation); sensor faults are already in the streams
    faults: tuple = ()
    grade: object = None            # testbed.sensors.grades.Grade, for the EKF's noise model
    #: factory calibration (testbed.calibration.calfile.Calibration) or None: the raw
    #: increments are compensated with it (book ch. 4) before alignment and the platforms
    calibration: object = None


class Compensation:
    """Shared sensor-error estimates, body frame: gyro bias [rad/s], accelerometer bias
    [m/s^2].  ``history`` keeps (t_s, b_g, b_a) at every change (for the record)."""

    def __init__(self, gyro_bias_b_radps=None, accel_bias_b_mps2=None):
        self.b_g = np.zeros(3) if gyro_bias_b_radps is None else np.asarray(gyro_bias_b_radps, float).copy()
        self.b_a = np.zeros(3) if accel_bias_b_mps2 is None else np.asarray(accel_bias_b_mps2, float).copy()
        self.history = []

    def apply(self, dt_s, dth_raw, dv_raw, out_dth, out_dv) -> None:
        """out = raw - bias * dt (rows of one block; dt_s (m,) the row intervals)."""
        compensate(dt_s, dth_raw, dv_raw, self.b_g, self.b_a, out_dth, out_dv)

    def add(self, t_s, d_b_g, d_b_a) -> None:
        self.b_g += d_b_g
        self.b_a += d_b_a
        self.history.append((float(t_s), self.b_g.copy(), self.b_a.copy()))


@dataclass
class Context:
    """Shared by the platforms of one run."""
    t_s: np.ndarray
    dtheta_rad: np.ndarray          # compensated, filled block by block
    dv_mps: np.ndarray
    comp: Compensation
    config: NavConfig
    lever_arm_b_m: np.ndarray
    gravity: str
    gnss_vel_sigma_mps: np.ndarray
    prior: ImuPrior
    #: whether gnss_vel_sigma_mps is the stream's own estimate (a filter may refine it from
    #: its innovations: :mod:`testbed.nav.receiver_noise`) rather than a figure given
    gnss_vel_sigma_estimated: bool = False
    #: (gyro [rad/s], accelerometer [m/s^2]) 1-sigma of the shared bias estimates, set by
    #: the EKF after each update; None: the prior's figures apply
    bias_sigma: tuple | None = None
    #: per body axis gyro-bias 1-sigma [rad/s] of the shared estimate (the EKF's), or None;
    #: the z axis decides how fast an unaided heading drifts
    gyro_bias_sigma_b_radps: np.ndarray | None = None
    #: the shared heading reference (:class:`testbed.nav.yaw_gsf.YawGsf`), advanced and aided
    #: before the platforms at every tick
    yaw_ref: object = None
    #: whether the run has an airspeed stream (the filters' airspeed states)
    airspeed: bool = False
    #: the Earth's field in n [uT] when the run has a magnetometer stream, else None
    mag_field_n_uT: np.ndarray | None = None
    #: the shared compass (:class:`testbed.nav.compass.Compass`), advanced before the
    #: platforms at every tick, when the run has a magnetometer stream; else None
    compass: object = None

    def body_rate_at(self, t_s: float) -> np.ndarray:
        """Compensated body rate [rad/s] of the row covering t_s."""
        k = min(max(int(np.searchsorted(self.t_s, t_s)), 1), len(self.t_s) - 1)
        return self.dtheta_rad[k] / (self.t_s[k] - self.t_s[k - 1])


@dataclass
class NavRun:
    """Every platform's solution over the run (rows = IMU samples; NaN before ``row0``)."""
    t_s: np.ndarray
    row0: int
    solutions: dict                 # name -> NavSolution
    sigmas: dict                    # name -> (n, 9) 1-sigma (see platforms.base.SIGMA_COLS)
    alignment: object
    compensation: Compensation
    dtheta_rad: np.ndarray          # the compensated increments every platform used
    dv_mps: np.ndarray
    gnss_valid_t_s: np.ndarray      # valid fixes' t_s (the master's GNSS availability)
    gnss_avail_t_s: np.ndarray
    covariances: dict = field(default_factory=dict)   # name -> {"t_s", "P"} where kept
    mode: object = None             # master's detected class per row (pandas Categorical)
    info: dict = field(default_factory=dict)


def _fixes(gnss, vel_sigma) -> list[Fix]:
    need = ["t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps"]
    missing = [c for c in need if c not in gnss]
    if missing:
        raise InputError(f"gnss: missing columns {missing}")
    t = gnss["t_s"].to_numpy(float)
    ta = gnss["t_avail_s"].to_numpy(float) if "t_avail_s" in gnss else t
    a = {c: gnss[c].to_numpy(float) for c in need[1:]}
    ok = np.isfinite(t) & np.isfinite(ta)
    for c in need[1:]:
        ok &= np.isfinite(a[c])
    if "fix_type" in gnss:
        ok &= gnss["fix_type"].to_numpy() > 0
    sig, _ = gnss_sigma_ned(gnss)
    ft = (gnss["fix_type"].to_numpy() if "fix_type" in gnss else np.full(len(t), 3))
    out = []
    vs = np.asarray(vel_sigma, float)
    for j in np.flatnonzero(ok):
        out.append(Fix(float(t[j]), float(ta[j]), a["lat_rad"][j], a["lon_rad"][j], a["alt_m"][j],
                       np.array([a["vn_mps"][j], a["ve_mps"][j], a["vd_mps"][j]]),
                       sig[j].copy(), vs, int(ft[j])))
    out.sort(key=lambda f: f.t_avail_s)
    return out


def _tick_rows(t, row0, fix_rows, interval_s):
    """Rows of the ticks: every fix-availability row after row0, gaps filled on a grid."""
    rows = sorted(set(int(r) for r in fix_rows if r > row0) | {len(t) - 1})
    out = []
    last = row0
    for r in rows:
        while t[r] - t[last] > 1.5 * interval_s:
            g = int(np.searchsorted(t, t[last] + interval_s))
            if g <= last or g >= r:
                break
            out.append(g)
            last = g
        if r > last:
            out.append(r)
            last = r
    return np.array(out, dtype=int)


def _on_rows(t, stream, cols, keep=None):
    """A sensor stream's columns ``cols`` on the IMU rows ``t`` (each sample on the row at or
    after it; later samples of a row win), NaN elsewhere: (n, len(cols)); None without the
    stream or its columns.  ``keep`` (values (m, c) -> bool (m,)) drops samples that are
    not measurements; non-finite ones always go."""
    if stream is None or len(stream) == 0 or not set(cols) <= set(stream.columns):
        return None
    out = np.full((len(t), len(cols)), np.nan)
    ts = stream["t_s"].to_numpy(float)
    v = stream[list(cols)].to_numpy(float)
    ok = np.isfinite(ts) & np.isfinite(v).all(axis=1)
    if keep is not None:
        ok &= keep(v)
    r = np.searchsorted(t, ts[ok])
    inside = r < len(t)
    out[r[inside]] = v[ok][inside]
    return out


def _baro_rows(t, baro, offset_m):
    """Baro height [m] (offset applied) on the IMU rows, NaN where no sample."""
    h = _on_rows(t, baro, ["baro_alt_m"])
    return np.full(len(t), np.nan) if h is None else h[:, 0] + (offset_m or 0.0)


def _tas_rows(t, airspeed):
    """Measured true airspeed [m/s] on the IMU rows, NaN where none; None without a
    stream.  Readings of 0 (the sensor's below-threshold output) are not measurements."""
    v = _on_rows(t, airspeed, ["tas_mps"], keep=lambda x: x[:, 0] > 0.0)
    return None if v is None else v[:, 0]


def _mag_rows(t, mag):
    """Magnetometer readings [uT] (n, 3) on the IMU rows, NaN where none; None without a
    stream."""
    return _on_rows(t, mag, ["mx_uT", "my_uT", "mz_uT"])


def earth_field_n_uT(declination_deg: float, inclination_deg: float, intensity_uT: float) -> np.ndarray:
    """The Earth's magnetic field in NED [uT] from declination (east +), inclination (down
    +) [deg] and intensity [uT] (:func:`testbed.earth.magnetic_field_n_uT`)."""
    return earth.magnetic_field_n_uT(declination_deg, inclination_deg, intensity_uT)


def _platform_steps(cfg: NavConfig, plats: dict) -> dict:
    """{platform: gyro steps [(axis, rate [rad/s], start_s, end_s)]} of the faults that
    target one platform; a target the run does not have is an error."""
    out = {}
    bi = cfg.prior.gyro_bias_instability_radps if cfg.grade is None else cfg.grade.gyro.bias_instability
    for i, f in enumerate(cfg.faults):
        if f.target == "imu":
            continue
        if f.target not in plats:
            raise InputError(f"faults: faults[{i}]: target {f.target!r} is not a platform of this "
                             f"run (allowed: imu, {', '.join(plats)})")
    for name in plats:
        steps = gyro_steps(cfg.faults, bi, target=name)
        if steps:
            out[name] = steps
    return out


def _faulted(blk: Block, steps, dts) -> Block:
    """The block with a platform's injected gyro steps added to its increments (rows a+1..b:
    rate x row interval, by each row's end time)."""
    rate = np.zeros((blk.b - blk.a, 3))
    add_gyro_steps(blk.t_s[1:], rate, steps)
    if not rate.any():
        return blk
    dth = blk.dtheta_rad.copy()
    dth[1:] += rate * dts[blk.a + 1:blk.b + 1, None]
    return dc_replace(blk, dtheta_rad=dth)


def navigate(imu, gnss, baro=None, config: NavConfig | None = None, progress=None,
             airspeed=None, mag=None) -> NavRun:
    """Run alignment, every platform of ``config.platforms`` and the master over the streams.

    imu : IMU stream (t_s [s], dthx..z [rad], dvx..z [m/s]); gnss : GNSS fixes; baro :
    baro stream (t_s, baro_alt_m) or None; airspeed : airspeed stream (t_s, tas_mps [m/s])
    or None (used when ``config.air_data``); mag : magnetometer stream (t_s, mx_uT, my_uT,
    mz_uT: body FRD [uT]) or None.  progress : callable(t_s) or None.
    """
    from testbed.nav.alignment import gnss_velocity_noise
    cfg = config or NavConfig()
    check_params(cfg.params)           # before any work: a misspelt override fails at once
    if cfg.calibration is not None:
        imu = apply_calibration(imu, cfg.calibration)
    t = imu["t_s"].to_numpy(float)
    dth_raw = imu[DTHETA_COLS].to_numpy(float)
    dv_raw = imu[DV_COLS].to_numpy(float)
    check_times(t, "imu", min_rows=3)
    bad = ~np.isfinite(dth_raw).all(axis=1) | ~np.isfinite(dv_raw).all(axis=1)
    if bad.any():
        raise InputError(f"imu: non-finite increment at t = {t[np.argmax(bad)]:.6f} s")
    if cfg.gnss_latency_s:
        gnss = gnss.assign(t_avail_s=gnss["t_avail_s"] if "t_avail_s" in gnss else gnss["t_s"],
                           t_s=gnss["t_s"] - float(cfg.gnss_latency_s))
    gv = (np.asarray(cfg.gnss_vel_sigma_mps, float) if cfg.gnss_vel_sigma_mps is not None
          else np.maximum(gnss_velocity_noise(gnss), 0.01))
    mode = cfg.align_mode
    if mode == "auto":
        g_speed = float(np.hypot(*gnss[["vn_mps", "ve_mps"]].dropna().to_numpy(float)[0]))
        mode = "ground" if g_speed < cfg.ground_speed_mps else "air"
    kw = {"level_window_s": cfg.air_level_window_s, **cfg.align_kw}
    if mode == "in-motion":
        kw.update(initial_q_nb=cfg.initial_q_nb, initial_heading_rad=cfg.initial_heading_rad,
                  initial_sigma_rpy_rad=cfg.initial_sigma_rpy_rad, position=cfg.initial_position)
    al = align(imu, gnss, baro, mode=mode, t_align_s=cfg.align_t_s, prior=cfg.prior, vel_sigma_mps=gv,
               gnss_lever_arm_b_m=cfg.gnss_lever_arm_b_m, gravity=cfg.gravity, **kw)
    row0 = al.imu_index
    comp = Compensation(al.gyro_bias_b_radps)
    n = len(t)
    dth = np.zeros((n, 3))          # before row0: no increment (the navigator has not started)
    dv = np.zeros((n, 3))
    ctx = Context(t, dth, dv, comp, cfg, np.asarray(cfg.gnss_lever_arm_b_m, float), cfg.gravity,
                  gv, cfg.prior, gnss_vel_sigma_estimated=cfg.gnss_vel_sigma_mps is None)
    pr = cfg.prior
    ctx.bias_sigma = ((pr.gyro_bias_instability_radps if al.gyro_bias_b_radps is not None
                       else max(pr.gyro_bias_radps, pr.gyro_bias_instability_radps)),
                      pr.accel_bias_mps2)
    ctx.airspeed = bool(cfg.air_data and airspeed is not None and len(airspeed) > 0)
    mrows = _mag_rows(t, mag)
    if mrows is not None:
        ctx.mag_field_n_uT = earth_field_n_uT(cfg.mag_declination_deg, cfg.mag_inclination_deg,
                                              cfg.mag_intensity_uT)
        if cfg.compass:
            from testbed.nav.compass import Compass
            try:
                ctx.compass = Compass(ctx.mag_field_n_uT, **cfg.compass_kw)
            except TypeError as e:
                raise InputError(f"compass_kw: {e}") from None
    init: InitState = al            # an Alignment is the platforms' InitState
    from testbed.nav.yaw_gsf import YawGsf
    # the heading reference runs on its own compensation (the static alignment's gyro bias
    # only, never a filter's feedback), so a filter that has lost itself cannot take it along
    g0 = float(np.linalg.norm(dv_raw[row0 + 1:row0 + 201].mean(axis=0))
               / np.median(np.diff(t[row0:row0 + 201])))
    gsf_comp = Compensation(al.gyro_bias_b_radps)
    gsf = YawGsf(t, row0, init.q_nb, init.v_n_mps, ctx.bias_sigma[0],
                 gyro_scale=pr.gyro_scale_misalignment or 0.01, g_mps2=g0)
    ctx.yaw_ref = gsf
    # the EKF first: its bias feedback at a tick applies to every platform's next block
    names = sorted(cfg.platforms, key=lambda p: p != "ekf")
    plats = {p: make_platform(p, init, t, ctx, **cfg.params.get(p, {})) for p in names}
    # fixes valid after the start and available before the last IMU sample
    fixes = [f for f in _fixes(gnss, gv) if f.t_s > t[row0] and f.t_avail_s <= t[-1]]
    fix_rows = np.searchsorted(t, [f.t_avail_s for f in fixes])
    interval = float(np.median(np.diff([f.t_s for f in fixes]))) if len(fixes) > 2 else 1.0
    ticks = _tick_rows(t, row0, fix_rows, min(interval, 1.0))
    hb = _baro_rows(t, baro, al.baro_offset_m)
    tas = _tas_rows(t, airspeed) if cfg.air_data else None
    dts = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    plat_steps = _platform_steps(cfg, plats)
    a = row0
    dth[a] = 0.0
    dv[a] = 0.0
    j = 0
    last_fix_t = -np.inf
    lost = True                     # until the first fix
    for b in ticks:
        comp.apply(dts[a + 1:b + 1], dth_raw[a + 1:b + 1], dv_raw[a + 1:b + 1],
                   dth[a + 1:b + 1], dv[a + 1:b + 1])
        blk = Block(a, b, t[a:b + 1], dth[a:b + 1], dv[a:b + 1], hb[a:b + 1],
                    None if tas is None else tas[a:b + 1],
                    None if mrows is None else mrows[a:b + 1])
        avail = []
        while j < len(fixes) and fix_rows[j] <= b:
            avail.append(fixes[j])
            j += 1
        gdth = np.zeros((b - a + 1, 3))
        gdv = np.zeros((b - a + 1, 3))
        gsf_comp.apply(dts[a + 1:b + 1], dth_raw[a + 1:b + 1], dv_raw[a + 1:b + 1], gdth[1:], gdv[1:])
        gsf.advance(Block(a, b, t[a:b + 1], gdth, gdv, hb[a:b + 1]))
        if avail:
            gsf.aid(avail, blk)
        if ctx.compass is not None:
            ctx.compass.advance(blk, gsf.q_a)
        for name, p in plats.items():
            steps = plat_steps.get(name)
            p.advance(_faulted(blk, steps, dts) if steps else blk)
            if avail:
                p.aid(avail, blk)
            p.report(blk)
        if avail:
            last_fix_t = avail[-1].t_avail_s
            lost = False
        elif not lost and t[b] - last_fix_t > cfg.gnss_timeout_s:
            lost = True
            for p in plats.values():
                p.aiding_lost(plats, blk)
        a = b
        if progress is not None:
            progress(float(t[b]))
    run = NavRun(t, row0, {k: p.sol for k, p in plats.items()},
                 {k: p.sigma for k, p in plats.items()}, al, comp, dth, dv,
                 np.array([f.t_s for f in fixes]), np.array([f.t_avail_s for f in fixes]),
                 {k: p.covariance_record() for k, p in plats.items()
                  if hasattr(p, "covariance_record")},
                 info={"align_mode": mode, "vehicle": cfg.vehicle,
                       "ticks": int(len(ticks)), "gnss_interval_s": interval,
                       "gnss_sigma_source": gnss_sigma_ned(gnss)[1],
                       # the receiver's velocity noise the platforms start from [m/s]
                       "gnss_vel_sigma_mps": [float(x) for x in gv],
                       # when a platform took another's state (self_damped from the ekf as
                       # aiding is lost): scoring measures its outage drift from there
                       "events": {k: list(p.events) for k, p in plats.items()
                                  if getattr(p, "events", None)},
                       "filters": {k: dict(p.info) for k, p in plats.items()
                                   if isinstance(getattr(p, "info", None), dict)},
                       "handovers_s": {k: list(p.reseeds) for k, p in plats.items()
                                       if getattr(p, "reseeds", None)},
                       "faults": [f.record() for f in cfg.faults]})
    run.yaw_ref = gsf
    run.compass = ctx.compass
    run.health = {k: p.health for k, p in plats.items()}
    #: each wind-estimating filter's wind per tick: {platform: EkfPlatform.wind_record()}
    run.winds = {k: w for k, w in ((k, p.wind_record()) for k, p in plats.items()
                                   if hasattr(p, "wind_record")) if w is not None}
    #: when each filter's gates rejected what: {platform: {kind: tick times [s]}}
    run.rejections = {k: {kind: np.asarray(v) for kind, v in p.rejected_t.items()}
                      for k, p in plats.items() if getattr(p, "rejected_t", None)}
    run.gravity = cfg.gravity
    if cfg.master:
        from testbed.nav.master import run_master
        del dth_raw, dv_raw, dts, hb, tas, mrows    # the master's peak need not hold them
        run_master(run)
    return run
