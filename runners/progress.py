"""The sweep's progress bar: one line with ETA and failure counts on stderr."""

from __future__ import annotations

import sys
import time
from collections import Counter
from typing import TextIO

from graspbench.problems.contract import Status

FAILURE_STATUSES = (Status.ERROR, Status.CRASHED, Status.TIME_LIMIT, Status.INACCURATE)


class Progress:
    """A one-line progress bar with ETA and failure counts on stderr (plain text lines when stderr
    is not a terminal: one every 10% or 10 seconds)."""

    def __init__(self, label: str, total: int, quiet: bool, stream: TextIO = sys.stderr) -> None:
        self.label, self.total, self.quiet, self.stream = label, total, quiet, stream
        self.done = 0
        self.failures: Counter[str] = Counter()
        self.start = time.monotonic()
        self.last_print = 0.0
        self.last_fraction = -1.0
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def update(self, statuses: list[str] | None = None) -> None:
        self.done += 1
        for status in statuses or []:
            if status in FAILURE_STATUSES:
                self.failures[status] += 1
        self.show()

    def line(self) -> str:
        elapsed = time.monotonic() - self.start
        frac = self.done / self.total if self.total else 1.0
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        width = 24
        bar = "#" * int(frac * width) + "." * (width - int(frac * width))
        fails = " ".join(f"{k} {self.failures[k]}" for k in FAILURE_STATUSES if self.failures[k]) or "none"
        eta_text = "?" if eta != eta else f"{int(eta) // 60}m{int(eta) % 60:02d}s"
        return (
            f"{self.label} [{bar}] {self.done}/{self.total} {frac:4.0%}  "
            f"elapsed {int(elapsed) // 60}m{int(elapsed) % 60:02d}s  ETA {eta_text}  failures: {fails}"
        )

    def show(self, final: bool = False) -> None:
        if self.quiet:
            return
        t = time.monotonic()
        frac = self.done / self.total if self.total else 1.0
        if self.tty:
            if final or t - self.last_print > 0.2:
                self.stream.write("\r" + self.line() + ("\n" if final else ""))
                self.stream.flush()
                self.last_print = t
        elif final or frac - self.last_fraction >= 0.1 or t - self.last_print > 10.0:
            self.stream.write(self.line() + "\n")
            self.stream.flush()
            self.last_print, self.last_fraction = t, frac
