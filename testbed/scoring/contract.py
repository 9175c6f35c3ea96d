"""The ``score.json`` contract of ``testbed run``: its platforms and their order, its metrics,
statistics and keys, the sigma components, and JSON-ready values (numpy as Python, NaN as
null)."""

from __future__ import annotations

import numpy as np

from testbed.nav.platforms import PLATFORM_NAMES

#: Platforms in the order every score lists them (only those that ran appear).
SCORE_PLATFORMS = PLATFORM_NAMES + ("master",)

#: The metrics of a score (from :data:`METRICS`) and their statistics.
SCORE_METRICS = ("roll_deg", "pitch_deg", "heading_deg", "vel_mps", "pos_h_m", "pos_v_m")
SCORE_STATS = ("rms", "p95", "max")


def score_key(metric: str, stat: str) -> str:
    """JSON key of a metric's statistic: ("pos_h_m", "rms") -> "pos_h_rms_m"."""
    base, unit = metric.rsplit("_", 1)
    return f"{base}_{stat}_{unit}"


#: Keys of every {MODE: {PLATFORM: ...}} and "overall" entry of a score, in order.
SCORE_KEYS = ("duration_s",) + tuple(score_key(m, s) for m in SCORE_METRICS for s in SCORE_STATS)

#: Top-level keys of a score (the contract); ``"consistency"``, ``"fault_detection"`` and
#: ``"wind"`` are optional extras.
SCORE_TOP_KEYS = ("mission", "aircraft", "imu", "seed", "platforms", "modes", "overall",
                  "mode_detection", "outages", "nees")

#: Short names of the 9 error components, in the order of the platforms' sigma columns
#: (:data:`testbed.nav.platforms.base.SIGMA_COLS`).
SIGMA_NAMES = ("roll", "pitch", "yaw", "vn", "ve", "vd", "n", "e", "d")


def score_platforms(run) -> list[str]:
    """The platforms of a run in :data:`SCORE_PLATFORMS` order (any unknown name after)."""
    names = list(run.solutions)
    return [p for p in SCORE_PLATFORMS if p in names] + [p for p in names if p not in SCORE_PLATFORMS]


def _finite_or_none(x):
    x = float(x)
    return x if np.isfinite(x) else None


def json_ready(x):
    """``x`` with numpy scalars and arrays as Python values and NaN/inf as None (JSON null)."""
    if isinstance(x, dict):
        return {str(k): json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_ready(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return _finite_or_none(x)
    return x
