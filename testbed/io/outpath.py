"""Output paths checked before the work: a directory or file that cannot be written is an
:class:`~testbed.errors.InputError` naming the option (or field) that gave it, raised before
any flight, simulation or campaign starts (so nothing is computed only to be lost)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from testbed.errors import InputError


def out_dir(path, option: str) -> Path:
    """Create directory ``path`` (parents too) and prove it writable, before expensive work;
    InputError naming ``option`` when it is a file, under /proc, read-only, ..."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{option}: {p} exists and is not a directory (allowed: a new or existing directory)")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as e:
        raise InputError(f"{option}: cannot write to {p}: {e.strerror or e} (allowed: a directory "
                         f"you can create and write)") from None
    return p


def out_file(path, option: str, create_dir: bool = True) -> Path:
    """Check that file ``path`` can be written: InputError naming ``option`` when it is a
    directory, read-only, or its directory cannot be written (or, without ``create_dir``,
    does not exist)."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{option}: {p} is a directory (allowed: a file name)")
    if p.exists() and not os.access(p, os.W_OK):
        raise InputError(f"{option}: {p} is not writable (allowed: a file you can write)")
    if not create_dir and not p.parent.is_dir():
        raise InputError(f"{option}: {p}: not a file in an existing directory (allowed: a file "
                         f"in an existing directory)")
    out_dir(p.parent, option)
    return p
