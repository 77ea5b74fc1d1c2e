"""A one-line progress bar on stderr for long runs (only when stderr is a terminal)."""

from __future__ import annotations

import sys


class Progress:
    """Shows the simulated time reached, as a bar."""

    def __init__(self, total_s: float, enabled: bool) -> None:
        self.total, self.enabled, self.last = total_s, enabled and sys.stderr.isatty(), -1

    def update(self, t_s: float) -> None:
        """Show the simulated time reached."""
        if not self.enabled:
            return
        pct = int(100 * t_s / self.total)
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r[{bar:<25}] {pct:3d}% {t_s:7.1f}/{self.total:.0f} s")
            sys.stderr.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            sys.stderr.write("\n")
