"""Errors shared by every stage.

:class:`InputError` is the base of every "the user gave us something bad"
error (a mission file, an airframe metadata file, a command-line option).  The
CLI maps it to exit code 2 and prints its message; anything else is a bug.

Messages follow one shape, one problem per line, so that an editor or a grep
can jump to them::

    FILE: FIELD: PROBLEM (allowed: ...)

Build lines with :func:`format_problem`.
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Iterable, Sequence

__all__ = ["InputError", "format_problem", "did_you_mean", "check_times"]


class InputError(ValueError):
    """Bad user input; the CLI maps it to exit code 2.

    Holds one or more problem lines (``problems``); ``str(err)`` is the lines
    joined with newlines.
    """

    def __init__(self, problems: str | Sequence[str]):
        if isinstance(problems, str):
            problems = [problems]
        self.problems: tuple[str, ...] = tuple(problems)
        super().__init__("\n".join(self.problems))


def format_problem(file: str | os.PathLike | None, field: str | None, problem: str,
                   allowed: str | Iterable[str] | None = None) -> str:
    """``"FILE: FIELD: PROBLEM (allowed: ALLOWED)"``; empty parts are left out.

    ``allowed`` may be a string (``"0 < bank_deg <= 60"``) or a list of choices
    (joined with ``", "``).
    """
    parts = [str(p) for p in (file, field) if p not in (None, "")]
    text = ": ".join(parts + [problem])
    if allowed is not None:
        if not isinstance(allowed, str):
            allowed = ", ".join(str(a) for a in allowed)
        text += f" (allowed: {allowed})"
    return text


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest choice, or ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def check_times(t_s, source: str, min_rows: int = 2, exc: type[Exception] = InputError):
    """``t_s`` [s] as a float array if it has at least ``min_rows`` strictly increasing
    times, else raise ``exc``: ``"SOURCE: t_s needs at least N rows with increasing times
    (got M)"`` or ``"SOURCE: t_s must increase: t[k] = ... s after ... s (row k)"`` at the first
    row k not after the one before it (a NaN counts as not after).  The one check of a
    stream's time column (IMU, truth, run directories, the strapdown)."""
    import numpy as np
    t = np.asarray(t_s, dtype=float)
    if len(t) < min_rows:
        raise exc(f"{source}: t_s needs at least {min_rows} rows with increasing times (got {len(t)})")
    bad = ~(np.diff(t) > 0)
    if bad.any():
        k = int(np.argmax(bad)) + 1
        raise exc(f"{source}: t_s must increase: t[{k}] = {t[k]:.6f} s after {t[k - 1]:.6f} s (row {k})")
    return t
