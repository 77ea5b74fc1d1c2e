"""A control period's physics steps as pieces, cut where an input MuJoCo cannot see changes.

The delayed thrust commands switch, the current's slope breaks and the faults act at known
times. Between those times whole steps run in one piece; a step that a change falls inside is
cut there into two shorter RK4 steps, so every input is exact over each piece and the scheme
keeps RK4's fourth order.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

#: Input changes within this fraction of a physics step of a step boundary are taken at the
#: boundary (times are floats: 1.5 s is not exactly 150 steps of 0.01 s).
SNAP_STEPS = 1e-6

#: A piece of a period: (start, length) in physics steps from the period's first step; the
#: length is a whole number of whole steps, or the fraction of one step a cut leaves.
Piece = tuple[float, float]


class PieceTimes(NamedTuple):
    """A piece's start, middle (where its inputs are read) and end times [s]."""

    start_s: float
    mid_s: float
    end_s: float


class PeriodPlanner:
    """Cuts periods of a physics step ``dt_s`` [s] into pieces.

    Attributes:
        dt_s: the physics step [s].
    """

    def __init__(self, dt_s: float) -> None:
        self.dt_s = dt_s

    def first_step(self, t0_s: float) -> int:
        """The physics step a period starting at t0 [s] starts on."""
        return round(t0_s / self.dt_s)

    def pieces(self, t0_s: float, n_steps: int, change_times_s: Iterable[float]) -> list[Piece]:
        """The pieces of n_steps from t0, in order and covering [0, n_steps].

        Args:
            t0_s: the period's start [s].
            n_steps: its physics steps.
            change_times_s: the times in (t0, t0 + n dt) where an input changes [s].
        """
        return period_pieces([(e - t0_s) / self.dt_s for e in change_times_s], n_steps)

    def times(self, k0: int, piece: Piece) -> PieceTimes:
        """The times [s] of a piece of the period that starts on physics step k0."""
        start, length = piece
        t_start = (k0 + start) * self.dt_s
        return PieceTimes(t_start, t_start + 0.5 * length * self.dt_s, (k0 + start + length) * self.dt_s)

    def end_time(self, t0_s: float, pieces: list[Piece]) -> float:
        """``data.time`` after the pieces of the period from t0 [s] (as the last piece sets it)."""
        if not pieces:
            return t0_s
        start, length = pieces[-1]
        return (self.first_step(t0_s) + start + length) * self.dt_s

    @staticmethod
    def is_whole(piece: Piece) -> bool:
        """The piece is whole steps (else one cut step)."""
        return piece[1] == math.floor(piece[1])


def period_pieces(switch_steps: Iterable[float], n_steps: int) -> list[Piece]:
    """A period's ``mj_step`` calls: (start, length) in physics steps from the period's start,
    each a whole number of whole steps or a piece of one step, covering [0, n_steps] and cut at
    every switch (a switch within SNAP_STEPS of a step boundary is taken at the boundary).

    Args:
        switch_steps: where the inputs switch, in steps from the period's start.
        n_steps: the period's physics steps.
    """
    pieces: list[Piece] = []
    done = 0.0
    snapped = {round(c) if abs(c - round(c)) < SNAP_STEPS else c for c in switch_steps} | {float(n_steps)}
    for cut in sorted(snapped):
        if cut <= done:
            continue
        if done != math.floor(done):  # finish the step we are inside, or cut it again
            end = min(cut, math.floor(done) + 1.0)
            pieces.append((done, end - done))
            done = end
        whole = math.floor(cut) - done
        if whole > 0:
            pieces.append((done, float(whole)))
            done += whole
        if cut > done:
            pieces.append((done, cut - done))
            done = cut
    return pieces
