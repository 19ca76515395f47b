"""Progress bars on stderr for long work (iterations, rollouts, SGD), without a dependency.

On a terminal a bar redraws in place; in a log file or CI (stderr not a TTY) it prints one line
at each quarter and at the end, so logs stay short.
"""

from __future__ import annotations

import sys
import time

WIDTH = 28
"""Characters of the bar."""
QUARTERS = 4
"""Lines printed when stderr is not a terminal."""


class Progress:
    """``with Progress(total, label) as bar: bar.update(1, loss=0.3)``."""

    def __init__(self, total: int, label: str, stream=None):
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.done = 0
        self._t0 = time.monotonic()
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._printed_quarter = 0

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, n: int = 1, **postfix) -> None:
        """Advance by n; postfix values are shown after the bar (e.g. loss, crashes)."""
        self.done = min(self.done + n, self.total)
        quarter = self.done * QUARTERS // self.total
        if self._tty:
            self._draw(postfix, "\r")
        elif quarter > self._printed_quarter:
            self._printed_quarter = quarter
            self._draw(postfix, "")
            self.stream.write("\n")
        self.stream.flush()

    def _draw(self, postfix: dict, prefix: str) -> None:
        filled = WIDTH * self.done // self.total
        elapsed = time.monotonic() - self._t0
        extra = " ".join(f"{k}={_short(v)}" for k, v in postfix.items())
        self.stream.write(f"{prefix}{self.label:<12} [{'#' * filled}{'.' * (WIDTH - filled)}] "
                          f"{self.done}/{self.total} {elapsed:6.1f} s {extra}")

    def close(self) -> None:
        """End the bar's line on a terminal."""
        if self._tty:
            self.stream.write("\n")
            self.stream.flush()


def _short(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)
