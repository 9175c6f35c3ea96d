"""Signals: the truth geometry of every satellite at every epoch and the observables a
receiver measures (book appendix E: rho = geometric range + c dt_r + errors).

Per epoch t (GPS time of reception, true) and satellite j::

    P_j   = rho_j + c (b(t) - dt_sv,j) + I_j + T_j + s_j + m_j + e_j          [m]
    Pdot_j = rhodot_j + c (d(t) - ddt_sv,j) + e'_j                               [m/s]
    rho_j = |R(w_e tau) r_sv(t - tau) - r_ant(t)|,  tau = rho_j / c   (Earth rotation in flight)

* ``b``, ``d``: receiver clock bias [s] and drift [s/s], the two-state TCXO
  (:func:`receiver_clock`); ``dt_sv``: the broadcast satellite clock with its relativistic
  term and group delay (the satellite's true clock: what the broadcast leaves is in ``s``).
* ``I``: ionosphere, the broadcast Klobuchar delay times (1 + f x), f =
  ``iono_residual_fraction``, x = 0.8 x_0 + 0.6 x_j unit Gauss-Markov processes, x_0 common to
  the sky (the model's TEC scale error), x_j per satellite; ``T``: troposphere, Saastamoinen zenith
  delays of the standard atmosphere (RTKLIB's ``tropmodel`` constants) at the antenna's height
  with the RTCA DO-229 mapping 1.001 / sqrt(0.002001 + sin^2 el), times (1 + f_T x_T).
* ``s``: signal-in-space ranging error (orbit and clock), Gauss-Markov per satellite.
* ``m``: code multipath, Gauss-Markov per satellite with an elevation-dependent sigma.
* ``e``, ``e'``: thermal noise of the delay-lock and frequency-lock loops at the
  satellite's C/N0 (Kaplan & Hegarty, *Understanding GPS/GNSS*, 3rd ed., DLL and FLL jitter).
* C/N0 = ``cn0_zenith_dbhz`` + antenna gain at the body-frame elevation
  (:mod:`~testbed.sensors.gnss_sat.masking`) + slow fading.

Tracking (:func:`testbed.kernels.gnss_track.track_states`): a satellite is tracked while
it is above the local horizon, not blocked by the airframe and above the tracking threshold;
it loses lock randomly (more often near the threshold) and is reacquired after
``reacquisition_s`` above the acquisition threshold.

Mission time to GPS time: :func:`epoch_mapping`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from testbed import earth
from testbed.errors import InputError
from testbed.io.schema import RATE_COLS
from testbed.rotations import dcm_from_quat
from testbed.sensors._common import child_rngs, epochs_s, gauss_markov, quat_at, truth_columns_at
from testbed.sensors.gnss_sat import masking
from testbed.sensors.gnss_sat.ephemeris import (C_MPS, SYSTEMS, WEEK_S, NavData, klobuchar_s,
                                                rotate_earth, sat_state, select)
from testbed.sensors.gnss_sat.spec import AntennaSpec, SatGnssSpec

L1_HZ = SYSTEMS["G"]["freq_hz"]
LAMBDA_L1_M = C_MPS / L1_HZ
DAY_S = 86400.0
_STREAMS = ("clock", "iono", "tropo", "sisre", "mp", "code", "doppler", "fade", "loss")


# ---------------------------------------------------------------------------- time
def epoch_mapping(nav: NavData, gps_week: int, gps_sow_s: float, t0_s: float, t_end_s: float) -> dict:
    """Where the mission sits on the navigation file's time axis.

    The mission's GPS time (``gps_week``, ``gps_sow_s`` of ``t_s = 0``; ``t0_s .. t_end_s`` the
    flight) is shifted by a whole number of days so that the flight lies in the span the
    file's ephemerides are valid for, keeping the time of day (the sky of a place at a time
    of day, and the Klobuchar model's local time, stay those of the mission); when no whole
    day shift fits (a flight across the end of the file's day) the flight is moved to end
    where the file does, and ``whole_days`` is False.  Returns ``t0_ref_s`` (the mission's
    ``t_s = 0`` on the file's reference-week axis, s), ``shift_s`` (mission GPS time minus
    mapped GPS time), the mapped ``gps_week`` / ``gps_sow_s`` of ``t_s = 0`` and ``whole_days``."""
    T0 = (int(gps_week) - nav.ref_week) * WEEK_S + float(gps_sow_s)
    lo, hi = nav.span_s()
    a, b = T0 + t0_s, T0 + t_end_s
    if b - a > hi - lo:
        raise InputError(f"{nav.source}: the flight ({b - a:.0f} s) is longer than the span the "
                         f"navigation file covers ({hi - lo:.0f} s) (allowed: a longer file, nav_file)")
    a_map = lo + (a - lo) % DAY_S
    whole = a_map + (b - a) <= hi
    if not whole:
        a_map = hi - (b - a)
    shift = a - a_map
    t0_ref = T0 - shift
    week, sow = divmod(t0_ref, WEEK_S)
    return {"t0_ref_s": float(t0_ref), "shift_s": float(shift), "whole_days": bool(whole),
            "gps_week": int(nav.ref_week + week), "gps_sow_s": float(sow),
            "nav_ref_week": int(nav.ref_week)}


# ---------------------------------------------------------------------------- models
def receiver_clock(rng: np.random.Generator, n: int, dt_s: float, spec: SatGnssSpec):
    """(bias [s], drift [s/s]) of the two-state clock at n epochs dt_s apart, exact
    discretization: Phi = [[1, dt], [0, 1]], Q = [[S_f dt + S_g dt^3/3, S_g dt^2/2],
    [S_g dt^2/2, S_g dt]] with S_f = h0/2, S_g = 2 pi^2 h_-2 (Brown & Hwang, eq. 9.3.x)."""
    Q = clock_q(dt_s, spec.clock_h0, spec.clock_h_2)
    L = np.linalg.cholesky(Q + np.eye(2) * 1e-60)
    w = rng.standard_normal((n, 2)) @ L.T
    b0 = rng.uniform(-spec.clock_bias0_max_s, spec.clock_bias0_max_s)
    d0 = rng.normal(0.0, spec.clock_drift0_sigma)
    drift = d0 + np.concatenate([[0.0], np.cumsum(w[:-1, 1])])
    bias = b0 + np.concatenate([[0.0], np.cumsum(drift[:-1] * dt_s + w[:-1, 0])])
    return bias, drift


def clock_q(dt_s: float, h0: float, h_2: float) -> np.ndarray:
    """Process noise (2, 2) of the clock state [bias s, drift s/s] over dt_s (see
    :func:`receiver_clock`); times c^2 for [m, m/s]."""
    Sf, Sg = h0 / 2.0, 2.0 * math.pi**2 * h_2
    return np.array([[Sf * dt_s + Sg * dt_s**3 / 3.0, Sg * dt_s**2 / 2.0],
                     [Sg * dt_s**2 / 2.0, Sg * dt_s]])


def tropo_zenith_m(alt_m, lat_rad, humidity: float = 0.7):
    """Saastamoinen zenith delay [m] (hydrostatic + wet) of the standard atmosphere at height
    ``alt_m`` (clamped to 0..10 km, where the model holds), with RTKLIB's ``tropmodel`` constants."""
    h = np.clip(np.asarray(alt_m, float), 0.0, 1e4)
    pres = 1013.25 * (1.0 - 2.2557e-5 * h) ** 5.2568
    temp = 15.0 - 6.5e-3 * h + 273.16
    e = 6.108 * humidity * np.exp((17.15 * temp - 4684.0) / (temp - 38.45))
    hyd = 0.0022768 * pres / (1.0 - 0.00266 * np.cos(2.0 * np.asarray(lat_rad)) - 0.00028 * h / 1e3)
    wet = 0.002277 * (1255.0 / temp + 0.05) * e
    return hyd + wet


def tropo_mapping(el_rad):
    """RTCA DO-229 tropospheric mapping function (elevation in rad, > 0)."""
    s = np.sin(el_rad)
    return 1.001 / np.sqrt(0.002001 + s * s)


def code_sigma_m(cn0_dbhz, spec: SatGnssSpec):
    """DLL thermal-noise jitter [m] at C/N0 [dB-Hz]: chip sqrt(B d / (2 c/n0) (1 + 2 / (T c/n0 (2 - d))))."""
    cn = 10.0 ** (np.asarray(cn0_dbhz, float) / 10.0)
    d, B, T = spec.correlator_spacing_chip, spec.dll_bandwidth_hz, spec.integration_s
    return spec.chip_m * np.sqrt(B * d / (2.0 * cn) * (1.0 + 2.0 / (T * cn * (2.0 - d))))


def doppler_sigma_mps(cn0_dbhz, spec: SatGnssSpec):
    """FLL thermal-noise jitter as range rate [m/s]: lambda / (2 pi T) sqrt(4 B / c/n0 (1 + 1 / (T c/n0)))."""
    cn = 10.0 ** (np.asarray(cn0_dbhz, float) / 10.0)
    T, B = spec.integration_s, spec.fll_bandwidth_hz
    return LAMBDA_L1_M / (2.0 * math.pi * T) * np.sqrt(4.0 * B / cn * (1.0 + 1.0 / (T * cn)))


def multipath_sigma_m(el_rad, spec: SatGnssSpec):
    """Code multipath sigma [m] at local elevation [rad]."""
    return spec.mp_zenith_m + spec.mp_low_m * np.exp(-np.degrees(np.maximum(el_rad, 0.0)) / spec.mp_el_scale_deg)


# ---------------------------------------------------------------------------- geometry
@dataclass
class Antenna:
    """The antenna's true state at the epochs: ECEF position/velocity, geodetic position,
    C_nb (the body attitude)."""
    r_e: np.ndarray
    v_e: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    C_nb: np.ndarray
    C_en: np.ndarray


def antenna_truth(truth: pd.DataFrame, te: np.ndarray, lever_b_m) -> Antenna:
    """The antenna at ``lever_b_m`` (body FRD, from the IMU) at mission times ``te``."""
    lat, alt, vn, ve, vd = truth_columns_at(truth, te, ["lat_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps"]).T
    lon = np.interp(te, truth["t_s"].to_numpy(float), np.unwrap(truth["lon_rad"].to_numpy(float)))
    C_nb = dcm_from_quat(quat_at(truth, te))
    lever = np.asarray(lever_b_m, float)
    w_in_n = earth.earth_rate_n(lat) + earth.transport_rate_n(lat, alt, vn, ve)
    w_nb_b = truth_columns_at(truth, te, RATE_COLS) - np.einsum("kji,kj->ki", C_nb, w_in_n)
    Cen = earth.C_en(lat, lon)
    dr_n = C_nb @ lever
    v_n = np.stack([vn, ve, vd], axis=1) + np.einsum("kij,kj->ki", C_nb, np.cross(w_nb_b, lever))
    r_e = earth.geodetic_to_ecef(lat, lon, alt) + np.einsum("kji,kj->ki", Cen, dr_n)
    v_e = np.einsum("kji,kj->ki", Cen, v_n)
    la, lo, h = earth.ecef_to_geodetic(r_e)
    return Antenna(r_e, v_e, la, lo, h, C_nb, earth.C_en(la, lo))


def sky_geometry(nav: NavData, sats: list[str], t_rx: np.ndarray, ant: Antenna, n_iter: int = 3) -> dict:
    """Truth geometry (n epochs x m satellites) at reception times ``t_rx`` [s, file axis]:
    ``rec`` record index, ``tau`` flight time [s], ``st`` the satellite states at transmission,
    ``pos_rx``/``vel_rx`` satellite position/velocity in the ECEF frame of reception, ``range``
    [m], ``rate`` [m/s], ``los_n`` (n, m, 3) unit NED line of sight, ``el``, ``az`` [rad]."""
    rec = select(nav, sats, t_rx)
    tau = np.full(rec.shape, 0.075)
    r = ant.r_e[:, None, :]
    for _ in range(n_iter):
        st = sat_state(nav, rec, t_rx[:, None] - tau)
        p, v = rotate_earth(st.pos_m, st.vel_mps, tau)
        rho = np.linalg.norm(p - r, axis=-1)
        tau = rho / C_MPS
    los_e = (p - r) / rho[..., None]
    rate = np.sum(los_e * (v - ant.v_e[:, None, :]), axis=-1)
    los_n = np.einsum("kij,kmj->kmi", ant.C_en, los_e)
    el = np.arcsin(np.clip(-los_n[..., 2], -1.0, 1.0))
    az = np.mod(np.arctan2(los_n[..., 1], los_n[..., 0]), 2.0 * math.pi)
    return {"rec": rec, "tau": tau, "st": st, "pos_rx": p, "vel_rx": v, "range": rho, "rate": rate,
            "los_n": los_n, "el": el, "az": az}


# ---------------------------------------------------------------------------- observables
def simulate_signals(truth: pd.DataFrame, spec: SatGnssSpec, antenna: AntennaSpec, nav: NavData,
                     t0_ref_s: float, rng: np.random.Generator, outages=()) -> dict:
    """Every satellite's truth and measured observables at the receiver's epochs.

    Returns a dict of arrays: ``t_s`` (n,) mission time; ``sats`` (m,); (n, m) arrays ``el``,
    ``az``, ``el_b``, ``az_b``, ``visible``, ``masked``, ``tracked``, ``lock_s``, ``cn0``,
    ``pr`` [m], ``prr`` [m/s], ``sigma_pr``, ``sigma_prr``, ``iono_model``, ``tropo_model``
    [m] and the truth parts ``range``, ``rate``, ``iono``, ``tropo``, ``sisre``, ``mp``;
    ``clock_b_s``, ``clock_d`` (n,) the receiver clock; ``geom`` (:func:`sky_geometry`)."""
    from testbed.kernels.gnss_track import track_states

    s = child_rngs(rng, _STREAMS)
    te = epochs_s(truth, spec.rate_hz)
    n, dt = len(te), 1.0 / spec.rate_hz
    sats = [x for x in nav.satellites if x[0] in spec.systems]
    m = len(sats)
    lever = antenna.lever_arm_b_m if spec.lever_arm_b_m is None else spec.lever_arm_b_m
    ant = antenna_truth(truth, te, lever)
    t_rx = t0_ref_s + te
    g = sky_geometry(nav, sats, t_rx, ant)
    el, az = g["el"], g["az"]
    valid = g["st"].valid & np.isfinite(g["range"])
    visible = valid & (el > 0.0)
    el_b, az_b = masking.body_angles(g["los_n"], ant.C_nb)
    blocked = masking.shadowed(el_b, az_b, antenna)
    masked = visible & blocked

    bias, drift = receiver_clock(s["clock"], n, dt, spec)
    fade = gauss_markov(s["fade"], n, dt, np.full(m, spec.cn0_fade_sigma_db), spec.cn0_fade_tau_s)
    cn0 = spec.cn0_zenith_dbhz + masking.gain_db(el_b, antenna) + fade

    elc = np.maximum(el, math.radians(1.0))
    iono_model = C_MPS * klobuchar_s(nav.ion_alpha, nav.ion_beta, ant.lat[:, None], ant.lon[:, None],
                                     az, elc, t_rx[:, None])
    tropo_model = tropo_zenith_m(ant.alt, ant.lat)[:, None] * tropo_mapping(elc)
    unit = lambda name, tau: gauss_markov(s[name], n, dt, np.ones(m), tau)  # noqa: E731
    # the broadcast model's error is mostly a scale error of its TEC map, common to the sky
    # (0.8^2 of the variance), the rest per satellite: x = 0.8 x_common + 0.6 x_j
    x_iono = gauss_markov(s["iono"], n, dt, np.ones(m + 1), spec.iono_tau_s)
    x_iono = 0.8 * x_iono[:, :1] + 0.6 * x_iono[:, 1:]
    iono = iono_model * (1.0 + spec.iono_residual_fraction * x_iono)
    tropo = tropo_model * (1.0 + spec.tropo_residual_fraction * unit("tropo", spec.tropo_tau_s))
    sisre = spec.sisre_sigma_m * unit("sisre", spec.sisre_tau_s)
    mp_sig = multipath_sigma_m(el, spec)
    mp = mp_sig * unit("mp", spec.mp_tau_s)
    sig_code = code_sigma_m(cn0, spec)
    sig_dopp = doppler_sigma_mps(cn0, spec)
    e_code = sig_code * s["code"].standard_normal((n, m))
    e_dopp = sig_dopp * s["doppler"].standard_normal((n, m))

    st = g["st"]
    pr = g["range"] + C_MPS * (bias[:, None] - st.clock_s) + iono + tropo + sisre + mp + e_code
    prr = g["rate"] + C_MPS * (drift[:, None] - st.clock_drift_sps) + e_dopp

    outage = np.zeros(n, bool)
    for a, d in outages:
        outage |= (te >= a) & (te < a + d)
    avail = visible & ~blocked & (cn0 >= spec.track_threshold_dbhz) & ~outage[:, None]
    for a, d, keep in spec.partial_outages:
        for k in np.flatnonzero((te >= a) & (te < a + d)):
            cand = np.flatnonzero(avail[k])
            drop = cand[np.argsort(-el[k, cand])][keep:]
            avail[k, drop] = False
    acquirable = avail & (cn0 >= spec.acquire_threshold_dbhz)
    p_loss = spec.lock_loss_rate_per_s * dt * 10.0 ** (-(cn0 - spec.track_threshold_dbhz - 3.0) / 6.0)
    u_loss = s["loss"].uniform(size=(n, m))
    tracked, lock_s = track_states(avail, acquirable, u_loss, np.minimum(p_loss, 1.0),
                                   int(round(spec.reacquisition_s * spec.rate_hz)) + 1, dt)
    sigma_pr = np.sqrt(sig_code**2 + mp_sig**2 + (spec.iono_residual_fraction * iono_model) ** 2
                       + (spec.tropo_residual_fraction * tropo_model) ** 2 + spec.sisre_sigma_m**2)
    return {"t_s": te, "t_rx": t_rx, "sats": sats, "el": el, "az": az, "el_b": el_b, "az_b": az_b,
            "visible": visible, "masked": masked, "tracked": tracked, "lock_s": lock_s, "cn0": cn0,
            "pr": pr, "prr": prr, "sigma_pr": sigma_pr, "sigma_prr": sig_dopp,
            "iono_model": iono_model, "tropo_model": tropo_model, "range": g["range"], "rate": g["rate"],
            "iono": iono, "tropo": tropo, "sisre": sisre, "mp": mp, "clock_b_s": bias, "clock_d": drift,
            "geom": g, "antenna": ant, "lever_arm_b_m": tuple(float(x) for x in lever)}
