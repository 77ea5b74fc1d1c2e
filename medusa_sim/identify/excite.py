"""A thruster command sequence that excites every parameter of the 3-DOF model.

The design, phase by phase (thrusts as fractions of the thruster's full thrust, port / stbd):

1. **Surge staircase and coast-down** (common mode): four levels held 20 s each, so the speed
   settles at four points of the damping curve (linear and quadratic surge damping), with the
   steps between them exciting the surge added mass; then 30 s of coasting, where the slow decay
   at low speed is what the linear damping X_u shows.
2. **Reversal**: astern thrust, then coasting: the sign of X_|u|u u|u| and the added mass again.
3. **Differential turns at speed**, to starboard and port, at two differentials: the yaw rate
   settles (linear and quadratic yaw damping), the centripetal coupling drives sway (sway added
   mass and damping), the steps excite the yaw inertia.
4. **Spins** (pure differential, no common mode): yaw without surge.
5. **Random steps** (seeded): common and differential levels drawn every 3-8 s, mixing every
   effect; the last 60 s of the default sequence are of this kind, the natural held-out segment.

The sequence is in newtons of delivered-force command (the static map's output) or, with
``unit="pct"``, in percent through the inverse of the thruster map.
"""

from __future__ import annotations

import numpy as np

from medusa_sim.errors import ConfigError
from medusa_sim.vehicle.params import ThrusterParams
from medusa_sim.vehicle.thrusters import thrust_to_percent

#: (duration [s], port, stbd as fractions of full thrust, label) of the fixed phases 1-4.
PHASES = (
    (20.0, 0.05, 0.05, "surge 1"), (20.0, 0.15, 0.15, "surge 2"), (20.0, 0.35, 0.35, "surge 3"),
    (20.0, 0.7, 0.7, "surge 4"), (30.0, 0.0, 0.0, "coast"),
    (20.0, -0.3, -0.3, "reverse"), (15.0, 0.0, 0.0, "coast"),
    (25.0, 0.35, 0.1, "turn starboard"), (25.0, 0.1, 0.35, "turn port"),
    (20.0, 0.5, 0.0, "hard turn starboard"), (20.0, 0.0, 0.5, "hard turn port"),
    (15.0, 0.2, -0.2, "spin starboard"), (15.0, -0.2, 0.2, "spin port"), (15.0, 0.0, 0.0, "coast"),
)
#: Random steps' hold times [s] and level ranges (fractions of full thrust).
RANDOM_HOLD_S = (3.0, 8.0)
RANDOM_COMMON = (-0.1, 0.6)
RANDOM_DIFFERENTIAL = (-0.3, 0.3)
#: Default length of the whole sequence [s].
DEFAULT_DURATION_S = 600.0
#: The longest excitation [s]: a day at ROW_PERIOD_S is some 10^6 rows (a bound that stops a
#: typo such as 1e12 before it allocates, not a use).
MAX_DURATION_S = 86_400.0
#: Command period of the written table [s] (each row held until the next).
ROW_PERIOD_S = 0.1


def excite(duration_s: float = DEFAULT_DURATION_S, seed: int = 0,
           thruster: ThrusterParams | None = None) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The excitation sequence, one row per ``ROW_PERIOD_S``.

    Args:
        duration_s: total length [s]; the fixed phases take 290 s, random steps fill the rest
            (a shorter sequence is the fixed phases cut short).
        seed: seed of the random steps.
        thruster: the thruster whose full thrust the fractions refer to (MEDUSA's by default).

    Returns:
        (t_s (K,), thrust_n (K, 2) port and starboard, phase label per row).

    Raises:
        ConfigError: a duration outside 10 s to MAX_DURATION_S, a negative seed.
    """
    if not 10.0 <= duration_s <= MAX_DURATION_S:  # NaN fails too
        raise ConfigError(f"excite --duration = {duration_s:g}: expected 10 to {MAX_DURATION_S:g} s")
    if isinstance(seed, bool) or not 0 <= seed < 2**63:
        raise ConfigError(f"excite --seed = {seed}: expected 0 <= seed < 2^63")
    full = (thruster or ThrusterParams()).max_thrust_n
    rng = np.random.default_rng(seed)
    steps: list[tuple[float, float, float, str]] = list(PHASES)
    t = sum(p[0] for p in steps)
    while t < duration_s:
        hold = float(rng.uniform(*RANDOM_HOLD_S))
        common, diff = float(rng.uniform(*RANDOM_COMMON)), float(rng.uniform(*RANDOM_DIFFERENTIAL))
        steps.append((hold, common + diff, common - diff, "random"))
        t += hold
    n = int(round(duration_s / ROW_PERIOD_S)) + 1
    times = np.arange(n) * ROW_PERIOD_S
    ends = np.cumsum([p[0] for p in steps])
    which = np.minimum(np.searchsorted(ends, times, side="right"), len(steps) - 1)
    fractions = np.clip(np.array([[steps[i][1], steps[i][2]] for i in which]), -1.0, 1.0)
    return times, fractions * full, [steps[i][3] for i in which]


def as_percent(thrust_n: np.ndarray, thruster: ThrusterParams | None = None) -> np.ndarray:
    """The percent commands that give these forces (0 inside the dead zone's force)."""
    tp = thruster or ThrusterParams()
    pct = thrust_to_percent(thrust_n, tp)
    return np.where(thrust_n == 0.0, 0.0, np.clip(pct, -tp.max_pct, tp.max_pct))
