"""Strict JSON text: what every ``--json`` prints and every JSON file of a run holds.

``json.dumps`` writes ``NaN`` and ``Infinity`` for non-finite floats, which strict parsers
(JavaScript's ``JSON.parse``, Go, jq) reject; a figure that does not exist is ``null`` here.
"""

from __future__ import annotations

import json
import math


def json_text(obj, indent=None, default=None) -> str:
    """Strict JSON of ``obj``: NaN and infinities become ``null``, numpy scalars and arrays
    plain numbers and lists."""
    return json.dumps(finite(obj), indent=indent, allow_nan=False, default=default)


def finite(x):
    """``x`` with every non-finite float replaced by None (dicts, lists, tuples, numpy values)."""
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    if type(x).__module__ == "numpy" and hasattr(x, "tolist"):
        x = x.tolist()
        if isinstance(x, list):
            return finite(x)
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
