"""Compiled kernels (numba) on plain arrays: the only code that imports numba.

Every kernel is compiled with ``cache=True`` (``tests/test_numba_cache.py`` checks each
decorator), so only the first run after an install or an edit compiles (most of a first
``testbed demo``); later processes load the machine code.  numba keeps that cache, in this
order, in ``$NUMBA_CACHE_DIR`` when set, in ``__pycache__`` next to these modules (a checkout,
an editable install, a wheel in a writable environment), or in the user's cache directory
(``$XDG_CACHE_HOME/numba``, else ``~/.cache/numba``).  Where none of these can be written (a
wheel in a read-only site-packages run by a user without a writable home, as in a container)
numba would refuse to import a cached kernel at all ("cannot cache function ...: no locator
available"); importing this package then points numba at ``$TESTBED_CACHE_DIR/numba``, else at
``<temp dir>/testbed-numba-<uid>`` (:func:`fallback_cache_dir`), so the package imports and
compiles once per such directory.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _writable(d: Path) -> bool:
    """Whether directory ``d`` exists or can be made, and a file can be written in it (the
    test numba applies to its cache directories)."""
    try:
        d.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=d).close()
    except OSError:
        return False
    return True


def fallback_cache_dir(env=os.environ, here: Path = Path(__file__).parent) -> Path | None:
    """The directory numba should cache the kernels in because none of its own places can be
    written (see the module), or None when numba finds one itself.  ``env``: the environment
    (``NUMBA_CACHE_DIR``, ``XDG_CACHE_HOME``, ``TESTBED_CACHE_DIR``); ``here``: the kernels'
    directory."""
    if env.get("NUMBA_CACHE_DIR"):
        return None
    user = Path(env.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache"))) / "numba"   # numba's rule
    if _writable(here / "__pycache__") or _writable(user):
        return None
    uid = getattr(os, "getuid", lambda: "user")()
    ours = [Path(env["TESTBED_CACHE_DIR"]) / "numba"] if env.get("TESTBED_CACHE_DIR") else []
    return next((d for d in [*ours, Path(tempfile.gettempdir()) / f"testbed-numba-{uid}"] if _writable(d)), None)


_CACHE_DIR = fallback_cache_dir()
if _CACHE_DIR is not None:           # before any kernel is decorated: numba reads it then
    from numba.core import config

    config.CACHE_DIR = str(_CACHE_DIR)
