"""The compiled kernels' cache (issue 16, Speed): every kernel is compiled once per install,
not once per process, and a place to keep the machine code is found even where the installed
package and the home directory are read-only (:mod:`testbed.kernels`)."""

from __future__ import annotations

import ast
import os
import tempfile
from pathlib import Path

from testbed.kernels import fallback_cache_dir

PACKAGE = Path(__file__).resolve().parents[1] / "testbed"
JIT_NAMES = {"njit", "jit", "vectorize", "guvectorize", "cfunc", "generated_jit"}


def _jit_decorators():
    """(file, line, decorator node) of every numba decorator in the package."""
    for f in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for d in node.decorator_list:
                    fn = d.func if isinstance(d, ast.Call) else d
                    name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
                    if name in JIT_NAMES:
                        yield f.relative_to(PACKAGE.parent), d.lineno, d


def test_every_kernel_is_cached():
    found = list(_jit_decorators())
    assert len(found) >= 30                        # the scan sees the kernels
    uncached = [f"{f}:{line}" for f, line, d in found
                if not (isinstance(d, ast.Call) and any(k.arg == "cache" and getattr(k.value, "value", None) is True
                                                        for k in d.keywords))]
    assert not uncached, "numba decorators without cache=True (recompiled in every process): " + ", ".join(uncached)


def test_numba_finds_its_own_place_when_one_is_writable(tmp_path):
    kernels = tmp_path / "site" / "testbed" / "kernels"
    assert fallback_cache_dir({"NUMBA_CACHE_DIR": str(tmp_path / "x")}, kernels) is None      # the user's choice
    assert fallback_cache_dir({"XDG_CACHE_HOME": str(tmp_path / "c")}, kernels) is None       # next to the kernels
    assert (kernels / "__pycache__").is_dir()
    blocked = tmp_path / "file"
    blocked.write_text("a file: nothing can be created under it, not even by root")
    user = tmp_path / "xdg"
    assert fallback_cache_dir({"XDG_CACHE_HOME": str(user)}, blocked / "kernels") is None      # the user's cache
    assert (user / "numba").is_dir()


def test_read_only_package_and_home_fall_back(tmp_path, monkeypatch):
    """Neither the package's __pycache__ nor ~/.cache/numba can be made: the testbed cache,
    else a per-user temporary directory."""
    blocked = tmp_path / "file"
    blocked.write_text("")
    env = {"XDG_CACHE_HOME": str(blocked / "cache")}
    assert fallback_cache_dir({**env, "TESTBED_CACHE_DIR": str(tmp_path / "tb")}, blocked / "k") == tmp_path / "tb" / "numba"
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    d = fallback_cache_dir(env, blocked / "k")
    assert d == tmp_path / "tmp" / f"testbed-numba-{os.getuid()}" and d.is_dir()
    assert fallback_cache_dir({**env, "TESTBED_CACHE_DIR": str(blocked / "tb")}, blocked / "k") == d
    monkeypatch.setattr(tempfile, "tempdir", str(blocked))
    assert fallback_cache_dir(env, blocked / "k") is None          # nowhere: numba says so itself
