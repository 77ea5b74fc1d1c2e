"""Progress bars on stderr for the long phases (tqdm), shown only when stderr is a terminal.

Every phase that takes more than a moment reports here: the simulation in both modes (simulated
seconds), rendering (frames), writing the outputs (files), validate's two runs and each sweep
point. ``--quiet`` or a stderr that is not a terminal (a pipe, a file, CI) shows nothing.
"""

from __future__ import annotations

import sys

from tqdm import tqdm

#: Set by the command line's ``--quiet``.
QUIET = False


def enabled() -> bool:
    """Whether bars are shown: stderr is a terminal and not ``--quiet``."""
    return not QUIET and sys.stderr.isatty()


class Progress:
    """A bar over a quantity that grows to ``total`` (simulated seconds, frames, files).

    Args:
        total: the end value.
        desc: what the phase is.
        unit: the quantity's unit.
    """

    def __init__(self, total: float, desc: str = "simulating", unit: str = "s") -> None:
        self.total = float(total)
        self.bar = tqdm(total=self.total, desc=desc, unit=unit, disable=not enabled(), leave=False,
                        dynamic_ncols=True, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} "
                        "{unit} [{elapsed}<{remaining}]")
        self._shown, self.value = -1, 0.0

    def update(self, value: float) -> None:
        """The quantity reached (redrawn at most once per percent)."""
        self.value = value
        pct = int(100 * value / self.total) if self.total > 0 else 100
        if pct != self._shown and not self.bar.disable:
            self._shown = pct
            self.bar.n = min(value, self.total)
            self.bar.refresh()

    def step(self, n: int = 1) -> None:
        """Count n more (files, frames, points)."""
        self.update(self.value + n)

    def close(self) -> None:
        """Remove the bar."""
        self.bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
