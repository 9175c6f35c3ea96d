"""Barometric altimeter: truth static pressure -> lagged, biased, noisy, quantized pressure altitude.

Chain (per stream, all altitudes in m, pressures in Pa)::

    p_lag   = first-order lag (tau = lag_tau_s) of the truth static pressure, run at the
              truth rate with the exact discretization for a piecewise-linear input, started
              settled (p_lag(t0) = p(t0)), then interpolated at the sensor epochs
    h       = isa_pressure_altitude_m(p_lag) + bias + drift + noise
    p_meas  = quant_pa * round(isa_pressure_pa(h) / quant_pa)   (quantized in Pa)
    baro_alt_m = isa_pressure_altitude_m(p_meas),  pressure_pa = p_meas

so without quantization the altitude error is bias + drift + noise exactly.  ``bias`` is
drawn once per run (run-to-run, N(0, bias_m^2)), ``drift`` is a first-order Gauss-Markov
process (thermal drift), ``noise`` is white.

Pressure altitude is *not* the ellipsoidal height ``alt_m``: it is the height at which the
ISA (ICAO Doc 7488, = US Standard Atmosphere 1976 below 32 km) has the measured pressure
above the level where the ISA pressure is ``p_ref_pa`` (101325 Pa: standard pressure altitude;
QNH: height above mean sea level).  It differs from ``alt_m`` by the field elevation/QNH
offset, the real atmosphere's departure from ISA (about 4 m per K of temperature offset
per 1000 m) and the geoid.  In the testbed's JSBSim standard day the truth pressure
follows JSBSim's ISA about the ellipsoid, so pressure altitude tracks ``alt_m`` to
centimetres (this module's: 2.8-3.0 cm below ``alt_m`` at 1500-1750 m).  This module's
pressure altitude is 3.8-3.9 cm below JSBSim's ``pressure_alt_m`` there: JSBSim takes the
sea-level pressure as 2116.228 psf = 101325.545 Pa (-4.4 cm) and M_air = 28.9645 g/mol
(+0.5 cm) where the standard has 101325 Pa and 28.9644 g/mol.

ICAO pressure altitude is geopotential; ``alt_kind = "geometric"`` (the default, like
JSBSim's ``pressure_alt_m`` and the truth's ``alt_m``) converts it with the ISA's
r0 = 6356766 m: Z = r0 H / (r0 - H), 0.35 m more than H at 1500 m.

This module is the package's ISA atmosphere: pressure altitude and its inverse, temperature,
density, equivalent airspeed and dynamic pressure (the MAVLink fields use them too).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from testbed.earth import G0_MPS2
from testbed.sensors._common import child_rngs, epochs_s, gauss_markov
from testbed.tomlcheck import spec_done, spec_from_table

BARO_COLS = ["t_s", "baro_alt_m", "pressure_pa"]
ALT_KINDS = ("geometric", "geopotential")
_STREAMS = ("bias", "drift", "noise")

# ISA / US Standard Atmosphere 1976 constants (SI)
P0_PA = 101325.0                 # sea-level pressure
T0_K = 288.15                    # sea-level temperature
LAPSE_KPM = 0.0065               # troposphere lapse rate, K per geopotential m
RSTAR_JPMOLK = 8.31432           # universal gas constant as in the 1976 standard
M_AIR_KGPMOL = 0.0289644         # molar mass of air
R_AIR = RSTAR_JPMOLK / M_AIR_KGPMOL
R0_M = 6356766.0                 # Earth radius of the geopotential <-> geometric conversion
H_TROPO_M = 11000.0              # tropopause, geopotential m (isothermal layer to 20 km)
T_TROPO_K = T0_K - LAPSE_KPM * H_TROPO_M
_N = R_AIR * LAPSE_KPM / G0_MPS2                     # 0.190263
P_TROPO_PA = P0_PA * (T_TROPO_K / T0_K) ** (1.0 / _N)
#: ISA sea-level density [kg/m^3] (for equivalent airspeed and dynamic pressure).
RHO0_KGPM3 = P0_PA / (R_AIR * T0_K)


def isa_pressure_altitude_m(p_pa, p_ref_pa: float = P0_PA, geometric: bool = True):
    """Pressure altitude [m] of static pressure ``p_pa`` [Pa] in the ISA (valid below 20 km).

    ``p_ref_pa``: the pressure of the zero level (altimeter setting); ``geometric``: return
    the geometric height of that ISA level instead of the (ICAO) geopotential one.
    """
    p = np.asarray(p_pa, float) * (P0_PA / p_ref_pa)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.where(p >= P_TROPO_PA, T0_K / LAPSE_KPM * (1.0 - (p / P0_PA) ** _N),
                     H_TROPO_M - R_AIR * T_TROPO_K / G0_MPS2 * np.log(p / P_TROPO_PA))
    return R0_M * h / (R0_M - h) if geometric else h


def isa_pressure_pa(alt_m, p_ref_pa: float = P0_PA, geometric: bool = True):
    """ISA static pressure [Pa] at pressure altitude ``alt_m`` (inverse of the function above)."""
    z = np.asarray(alt_m, float)
    h = R0_M * z / (R0_M + z) if geometric else z
    with np.errstate(over="ignore", invalid="ignore"):
        p = np.where(h <= H_TROPO_M, P0_PA * (1.0 - LAPSE_KPM * h / T0_K) ** (1.0 / _N),
                     P_TROPO_PA * np.exp(-G0_MPS2 * (h - H_TROPO_M) / (R_AIR * T_TROPO_K)))
    return p * (p_ref_pa / P0_PA)


def isa_temperature_k(p_pa) -> np.ndarray:
    """ISA temperature [K] at static pressure ``p_pa`` [Pa]: T0 - L H at the geopotential
    pressure altitude H, isothermal above 11 km.  The testbed flies JSBSim's standard day, so
    this is the air's own temperature, not a guess."""
    h = isa_pressure_altitude_m(np.asarray(p_pa, float), geometric=False)
    return T0_K - LAPSE_KPM * np.minimum(h, H_TROPO_M)


def air_density(p_pa) -> np.ndarray:
    """Air density [kg/m^3] from static pressure [Pa] in the ISA day (p / (R T))."""
    return np.asarray(p_pa, float) / (R_AIR * isa_temperature_k(p_pa))


def eas_mps(tas_mps, p_pa) -> np.ndarray:
    """Equivalent airspeed [m/s] = TAS sqrt(rho / rho0): what an airspeed indicator shows
    (equal to CAS to within the compressibility correction, < 0.3 % below 70 m/s)."""
    return np.asarray(tas_mps, float) * np.sqrt(air_density(p_pa) / RHO0_KGPM3)


def dynamic_pressure_pa(tas_mps, p_pa) -> np.ndarray:
    """Dynamic pressure [Pa] 0.5 rho TAS^2 (the differential pressure of a pitot-static
    probe, incompressible)."""
    return 0.5 * air_density(p_pa) * np.asarray(tas_mps, float) ** 2


@dataclass(frozen=True)
class BaroSpec:
    """Barometer figures, SI.  Altitude-domain errors in m, quantization in Pa."""
    # 20 Hz: a typical autopilot baro rate (MS5611 at OSR 4096 converts in 9 ms; BMP388 <= 200 Hz).
    rate_hz: float = 20.0
    # Run-to-run offset: BMP388 absolute accuracy +-0.5 hPa (~4 m) over 0..65 C; ~2 m 1-sigma
    # at a constant temperature.  (Weather / QNH offsets are not the sensor's and not here.)
    bias_m: float = 2.0
    # MS5611 RMS noise 0.012 mbar at OSR 4096 (0.1 m), plus airflow on the static port.
    noise_sigma_m: float = 0.15
    # Sensor IIR filter + static line: first-order time constant.
    lag_tau_s: float = 0.1
    # MS5611 drivers report pressure in 0.01 mbar = 1 Pa steps (~0.1 m at 1500 m); 0 = off.
    quant_pa: float = 1.0
    # Thermal drift: BMP388 temperature coefficient +-0.75 Pa/K, a few K over a flight ~ 0.3 m.
    drift_sigma_m: float = 0.3
    drift_tau_s: float = 600.0
    p_ref_pa: float = P0_PA            # pressure of the zero level (altimeter setting)
    alt_kind: str = "geometric"        # "geometric" or "geopotential" (ICAO) pressure altitude

    @classmethod
    def from_dict(cls, d: dict, source: str = "baro") -> "BaroSpec":
        """Validated spec from a parsed table; absent keys keep the defaults above.
        Raises InputError, one "SOURCE: FIELD: PROBLEM (allowed: ...)" line per problem."""
        t, base, num = spec_from_table(cls, d, source)
        kw = dict(
            rate_hz=num("rate_hz", lo=1.0, hi=200.0),
            bias_m=num("bias_m", lo=0.0, hi=1000.0),
            noise_sigma_m=num("noise_sigma_m", lo=0.0, hi=100.0),
            lag_tau_s=num("lag_tau_s", lo=0.0, hi=10.0),
            quant_pa=num("quant_pa", lo=0.0, hi=100.0),
            drift_sigma_m=num("drift_sigma_m", lo=0.0, hi=100.0),
            drift_tau_s=num("drift_tau_s", lo=0.0, hi=1e6, lo_open=True),
            p_ref_pa=num("p_ref_pa", lo=80000.0, hi=110000.0),
            alt_kind=t.string("alt_kind", default=base.alt_kind, choices=ALT_KINDS),
        )
        return spec_done(cls, t, kw)


def first_order_lag(t_s: np.ndarray, u: np.ndarray, tau_s: float) -> np.ndarray:
    """Output of tau y' = u - y for u linear between samples (exact), with y(t_0) = u(t_0).

    Per step h: y_{k+1} = phi y_k + (c - phi) u_k + (1 - c) u_{k+1}, phi = exp(-h/tau),
    c = tau (1 - phi) / h."""
    u = np.asarray(u, float)
    if tau_s <= 0.0 or len(u) < 2:
        return u.copy()
    h = np.diff(t_s)
    du = u - u[0]                                   # filter the deviation: keeps digits
    if np.ptp(h) <= 1e-9 * h.mean():
        h0 = float(h.mean())
        phi = math.exp(-h0 / tau_s)
        c = -math.expm1(-h0 / tau_s) * tau_s / h0
        from scipy.signal import lfilter      # here: scipy.signal loads most of scipy
        return u[0] + lfilter([1.0 - c, c - phi], [1.0, -phi], du)
    phi = np.exp(-h / tau_s)
    c = -np.expm1(-h / tau_s) * tau_s / h
    y = np.empty_like(du)
    y[0] = 0.0
    for k in range(len(h)):
        y[k + 1] = phi[k] * y[k] + (c[k] - phi[k]) * du[k] + (1.0 - c[k]) * du[k + 1]
    return u[0] + y


def simulate_baro(truth: pd.DataFrame, spec: BaroSpec, rng: np.random.Generator) -> pd.DataFrame:
    """Barometer stream (columns :data:`BARO_COLS`): t_s [s], baro_alt_m [m] (pressure altitude of
    the measured pressure, per ``spec.alt_kind``), pressure_pa [Pa] (measured, quantized).

    ``df.attrs["bias_m"]`` is the drawn run-to-run bias."""
    s = child_rngs(rng, _STREAMS)
    te = epochs_s(truth, spec.rate_hz)
    n = len(te)
    T = truth["t_s"].to_numpy(float)
    p_lag = np.interp(te, T, first_order_lag(T, truth["static_pressure_pa"].to_numpy(float),
                                             spec.lag_tau_s))
    geometric = spec.alt_kind == "geometric"
    bias = float(s["bias"].standard_normal() * spec.bias_m)
    drift = gauss_markov(s["drift"], n, 1.0 / spec.rate_hz, spec.drift_sigma_m, spec.drift_tau_s)[:, 0]
    noise = s["noise"].standard_normal(n) * spec.noise_sigma_m
    h = isa_pressure_altitude_m(p_lag, spec.p_ref_pa, geometric) + bias + drift + noise
    p = isa_pressure_pa(h, spec.p_ref_pa, geometric)
    if spec.quant_pa > 0.0:
        p = spec.quant_pa * np.round(p / spec.quant_pa)
        h = isa_pressure_altitude_m(p, spec.p_ref_pa, geometric)
    df = pd.DataFrame({"t_s": te, "baro_alt_m": h, "pressure_pa": p})
    df.attrs = {"sensor": "baro", "spec": dataclasses.asdict(spec), "bias_m": bias}
    return df
