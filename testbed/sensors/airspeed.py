"""Airspeed sensor (pitot-static + air-data computer): truth TAS -> measured TAS.

    tas_meas = (1 + k) tas + b + n,    tas_meas := 0 where tas_meas < min_mps

``k`` (scale-factor error, N(0, scale_factor^2)) and ``b`` (bias, N(0, bias_mps^2)) are drawn
once per run; ``n`` is white N(0, noise_sigma_mps^2).  The output is true airspeed: the
air-data computer is taken to correct the dynamic pressure with the static pressure and
temperature exactly, so only the sensor errors remain.  Below ``min_mps`` the differential
pressure (~ rho V^2 / 2, 5 Pa at 3 m/s) is lost in the transducer offset and the reading
is forced to 0, as autopilots do.  Truth is interpolated linearly at the epochs
``t0 + k / rate_hz``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pandas as pd

from testbed.sensors._common import child_rngs, epochs_s, truth_columns_at
from testbed.tomlcheck import spec_done, spec_from_table

AIRSPEED_COLS = ["t_s", "tas_mps"]
_STREAMS = ("bias", "scale_factor", "noise")


@dataclass(frozen=True)
class AirspeedSpec:
    """Airspeed sensor figures, SI.  Sigmas are 1-sigma."""
    rate_hz: float = 20.0
    # Residual after the pre-flight zero of a MS4525DO-class differential-pressure
    # transducer: ~2 Pa, i.e. 0.1-0.2 m/s at 15-25 m/s (dV = dp / (rho V)).
    bias_mps: float = 0.2
    # Transducer noise plus gusts on the probe, at UAV speeds.
    noise_sigma_mps: float = 0.3
    # Pitot position error / calibration ratio (ArduPilot's ARSPD_RATIO) left after
    # calibration, ~2 %.
    scale_factor: float = 0.02
    # Readings below this are reported as 0 (5 Pa of dynamic pressure at sea level).
    min_mps: float = 3.0

    @classmethod
    def from_dict(cls, d: dict, source: str = "airspeed") -> "AirspeedSpec":
        """Validated spec from a parsed table; absent keys keep the defaults above.
        Raises InputError, one "SOURCE: FIELD: PROBLEM (allowed: ...)" line per problem."""
        t, base, num = spec_from_table(cls, d, source)
        kw = dict(
            rate_hz=num("rate_hz", lo=1.0, hi=1000.0),
            bias_mps=num("bias_mps", lo=0.0, hi=20.0),
            noise_sigma_mps=num("noise_sigma_mps", lo=0.0, hi=20.0),
            scale_factor=num("scale_factor", lo=0.0, hi=0.5),
            min_mps=num("min_mps", lo=0.0, hi=50.0),
        )
        return spec_done(cls, t, kw)


def simulate_airspeed(truth: pd.DataFrame, spec: AirspeedSpec,
                      rng: np.random.Generator) -> pd.DataFrame:
    """Airspeed stream (columns :data:`AIRSPEED_COLS`): t_s [s], tas_mps [m/s].

    ``df.attrs`` holds the drawn ``bias_mps`` and ``scale_factor`` (k)."""
    s = child_rngs(rng, _STREAMS)
    te = epochs_s(truth, spec.rate_hz)
    tas = truth_columns_at(truth, te, ["tas_mps"])[:, 0]
    b = float(s["bias"].standard_normal() * spec.bias_mps)
    k = float(s["scale_factor"].standard_normal() * spec.scale_factor)
    meas = (1.0 + k) * tas + b + s["noise"].standard_normal(len(te)) * spec.noise_sigma_mps
    meas = np.where(meas < spec.min_mps, 0.0, meas)
    df = pd.DataFrame({"t_s": te, "tas_mps": meas})
    df.attrs = {"sensor": "airspeed", "spec": dataclasses.asdict(spec), "bias_mps": b,
                "scale_factor": k}
    return df
