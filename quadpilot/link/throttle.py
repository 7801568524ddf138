"""Rate-limited warnings: one line per kind per period, with how many were held back.

Bad input from outside (a fuzzer, a reordering link, a stranger on the
network) can arrive hundreds of times a second; a warning per packet floods
the log and costs the loop time.  The counters that matter are kept
elsewhere (``LinkStats``, ``MeasurementDecoder.rejected``); this only
decides which lines are printed.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

DEFAULT_PERIOD_S = 1.0


class WarningThrottle:
    """Runtime state: per kind, when it was last printed and how many were suppressed since."""

    def __init__(self, logger: logging.Logger, period_s: float = DEFAULT_PERIOD_S,
                 clock: Callable[[], float] = time.monotonic):  # fmt: skip
        self.logger = logger
        self.period_s = period_s
        self.clock = clock
        self._last_s: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def warn(self, kind: str, fmt: str, *args) -> bool:
        """Log ``fmt % args`` unless ``kind`` was logged less than a period ago (True if logged)."""
        now = self.clock()
        last = self._last_s.get(kind)
        if last is not None and now - last < self.period_s:
            self._held[kind] = self._held.get(kind, 0) + 1
            return False
        held = self._held.pop(kind, 0)
        self._last_s[kind] = now
        if held:
            fmt += " (%d more like it in the last %.1f s)"
            args = (*args, held, now - last)
        self.logger.warning(fmt, *args)
        return True
