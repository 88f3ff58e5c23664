"""Log lines rate-limited per kind, cheaply (``Throttle``)."""

from __future__ import annotations

import math
import time
from collections import Counter


class Throttle:
    """Log lines rate-limited per ``key``: at most one per ``period`` s (wall), the next one
    saying how many were left out. rclpy's own ``throttle_duration_sec`` finds its caller with
    ``inspect`` (reading the source file) on every call, even a suppressed one: ~1 ms each, so a
    flood of bad input cost the sim its real time in log calls that printed nothing."""

    def __init__(self, logger, period: float = 1.0):
        self.logger, self.period = logger, period
        self._last: dict[str, float] = {}
        self.suppressed: Counter[str] = Counter()

    def due(self, key: str) -> bool:
        """True (and the line counts as logged) if a line of ``key`` may be logged now."""
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) < self.period:
            self.suppressed[key] += 1
            return False
        self._last[key] = now
        return True

    def log(self, key: str, text: str, level: str = "warning") -> None:
        """Log ``text`` at ``level`` unless a line of ``key`` was logged less than ``period``
        ago."""
        if self.due(key):
            n = self.suppressed.pop(key, 0)
            getattr(self.logger, level)(text + (f" (and {n} more since the last)" if n else ""))

    def warning(self, key: str, text: str) -> None:
        self.log(key, text, "warning")
