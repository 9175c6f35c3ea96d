"""Scoring (DESIGN.md section 6): navigation errors against truth and their statistics.

One contract, two implementations, in rooms of their own:

* :mod:`~testbed.scoring.errors`: the error time series (:func:`nav_errors`,
  :func:`error_series`) and the truth on a solution's times (:func:`truth_at`);
* :mod:`~testbed.scoring.reference`: the tabular reference, slow and plain:
  :func:`per_mode_metrics` (RMS, p95, max per motion mode), :func:`outage_drift` (growth
  into GNSS outages), :func:`mode_confusion` (mode detection), :func:`sigma_consistency`
  (share inside 3 sigma), on the errors of :func:`run_errors`;
* :mod:`~testbed.scoring.score`: the fast :func:`score_run`, the ``score.json`` object of
  ``testbed run``: the reference's figures to the bit, without the tables
  (tests/test_scoring_reference.py holds them equal);
* :mod:`~testbed.scoring.table`: the terminal tables (:func:`score_table`,
  :func:`format_score`).

Beside them: :mod:`~testbed.scoring.contract` (score.json's platforms, keys and JSON values),
:mod:`~testbed.scoring.modes` (mode labels, the rows of each mode, the label -> class
mappings), :mod:`~testbed.scoring.stats` (the statistics both implementations take) and
:mod:`~testbed.scoring.consistency` (:func:`nees`, :func:`nees_stats`,
:func:`share_inside_3sigma`, :func:`covariance_nees`).  Every public name is importable from
``testbed.scoring`` itself.

All errors are navigation minus truth.  Position errors are resolved in the truth's local
NED frame (m); the attitude error is the rotation vector of q_nav * conj(q_truth), i.e. the
small angle in n by which the computed frame is off (rad).
"""

from testbed.scoring.consistency import (covariance_nees, effective_sample_count,
                                         model_sample_count, nees, nees_stats, share_inside_3sigma)
from testbed.scoring.contract import (SCORE_KEYS, SCORE_METRICS, SCORE_PLATFORMS, SCORE_STATS,
                                      SCORE_TOP_KEYS, SIGMA_NAMES, json_ready, score_key,
                                      score_platforms)
from testbed.scoring.errors import (METRICS, NavErrors, component_errors, error_series, nav_errors,
                                    position_error_ned, scored_rows, state_errors, truth_at)
from testbed.scoring.modes import DEFAULT_MODE_MAPPING, MASTER_MODE_MAPPING, sample_intervals
from testbed.scoring.reference import (METRIC_COLS, mode_confusion, outage_drift, per_mode_metrics,
                                       run_errors, sigma_consistency)
from testbed.scoring.score import MAGNITUDES, SCORED_TRUTH_COLS, error_magnitudes, score_run
from testbed.scoring.stats import OUTAGE_AFTER_S
from testbed.scoring.table import HEADLINE, RUN_TABLE_COLUMNS, format_score, score_table

__all__ = [
    "DEFAULT_MODE_MAPPING", "HEADLINE", "MAGNITUDES", "MASTER_MODE_MAPPING", "METRICS", "METRIC_COLS",
    "NavErrors", "OUTAGE_AFTER_S", "RUN_TABLE_COLUMNS", "SCORED_TRUTH_COLS", "SCORE_KEYS",
    "SCORE_METRICS", "SCORE_PLATFORMS", "SCORE_STATS", "SCORE_TOP_KEYS", "SIGMA_NAMES",
    "component_errors", "covariance_nees", "effective_sample_count", "error_magnitudes",
    "error_series", "format_score", "json_ready", "mode_confusion", "model_sample_count",
    "nav_errors", "nees",
    "nees_stats", "outage_drift", "per_mode_metrics", "position_error_ned", "run_errors",
    "sample_intervals", "score_key", "score_platforms", "score_run", "score_table", "scored_rows",
    "share_inside_3sigma", "sigma_consistency", "state_errors", "truth_at",
]
