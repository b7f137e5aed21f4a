"""A minimal progress display for long CLI work, on stderr.

On a terminal one line is redrawn in place (at most every ``min_interval_s``); otherwise
(logs, CI) a line is written at every quarter so logs stay short.
"""
from __future__ import annotations

import sys
import time


class Progress:
    """Callable ``progress(done, total)``."""

    def __init__(self, label: str, stream=None, min_interval_s: float = 0.2) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.min_interval_s = min_interval_s
        self._last_time = 0.0
        self._last_quarter = 0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, total: int) -> None:
        final = done >= total
        text = f"{self.label}: {100.0 * done / max(total, 1):5.1f} % ({done}/{total})"
        if self._tty:
            now = time.monotonic()
            if final or now - self._last_time >= self.min_interval_s:
                self._last_time = now
                self.stream.write("\r" + text + ("\n" if final else ""))
                self.stream.flush()
            return
        quarter = (4 * done) // max(total, 1)
        if quarter > self._last_quarter:
            self._last_quarter = quarter
            self.stream.write(text + "\n")
            self.stream.flush()
