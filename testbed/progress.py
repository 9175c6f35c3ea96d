"""Progress of long work on stderr: a tqdm bar on a terminal, else one plain line every few
seconds (CI logs, notebooks, ``testbed demo > out.txt``: a bar's carriage returns would be
one endless line there, and silence looks like a hang).

:func:`bar` returns either; both take ``update(n)``, ``set_postfix(**kw)``, ``refresh()``
(print if a line is due), ``close()`` and have ``n``.  Nothing here goes to stdout, which
keeps ``--json`` output clean.
"""

from __future__ import annotations

import sys
import time

#: seconds of wall time between two progress lines when stderr is not a terminal
LINE_EVERY_S = 5.0


class LineBar:
    """Plain progress lines on ``file`` (default stderr): ``DESC: N/TOTAL UNIT (P %), k=v,
    W s``, at most one every ``every_s`` seconds, the first after ``every_s`` (short work
    prints nothing), and a last ``DESC: done ...`` line on close if any line was printed."""

    def __init__(self, total=None, desc: str = "", unit: str = "it", every_s: float = LINE_EVERY_S, file=None):
        self.total, self.desc, self.unit, self.every_s = total, desc, unit, float(every_s)
        self.file = file
        self.n = 0
        self.postfix: dict = {}
        self.t0 = self._last = time.monotonic()
        self.lines = 0

    def _line(self, head: str) -> None:
        f = self.file or sys.stderr
        n = f"{self.n:.0f}" + (f"/{self.total:.0f}" if self.total else "")
        pct = f" ({100.0 * self.n / self.total:.0f} %)" if self.total else ""
        post = "".join(f", {k}={v}" for k, v in self.postfix.items())
        print(f"{self.desc}: {head}{n} {self.unit}{pct}{post}, {time.monotonic() - self.t0:.0f} s", file=f, flush=True)
        self.lines += 1

    def refresh(self) -> None:
        now = time.monotonic()
        if now - self._last >= self.every_s:
            self._last = now
            self._line("")

    def update(self, n: float = 1) -> None:
        self.n += n
        self.refresh()

    def set_postfix(self, refresh: bool = False, **kw) -> None:
        self.postfix.update(kw)

    def close(self) -> None:
        if self.lines:
            self._line("done, ")
            self.lines = 0


def bar(total=None, desc: str = "", unit: str = "it", leave: bool = True):
    """A tqdm bar when stderr is a terminal, else a :class:`LineBar` (same calls)."""
    if sys.stderr.isatty():
        from tqdm import tqdm
        return tqdm(total=total, unit=unit, desc=desc, leave=leave, dynamic_ncols=True)
    return LineBar(total, desc, unit)
