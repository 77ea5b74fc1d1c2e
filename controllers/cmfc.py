"""Cooperative multiple formation control and smart CPF (Chapter 7), as small laws and a state.

All speeds in m/s; gamma errors become metres along the path they belong to (the CPF
convention of :mod:`controllers.cpf`) before the tanh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.errors import ConfigError
from controllers.mpf import FrameState
from controllers.paths import Path


def scpf_speed(v_p: float, v_c: float, e_f: float, k_s: float) -> float:
    """Smart CPF (Eq. 7.8): v_d = v_p + (1 - tanh(k_s e_f)) v_c.

    The coordination correction fades in as the vehicle reaches its virtual target (e_f is its
    distance to it, Eq. 7.3).
    """
    return v_p + (1.0 - math.tanh(k_s * e_f)) * v_c


def elected_target_speed(v_p: float, v_c: float, v_cf: float, e_f: float, k_s: float) -> float:
    """Elected AUV (Eq. 7.9): v = v_p + (1 - tanh(k_s e_f)) (v_c + v_cf), the smart CPF law with
    the formation correction added to its own."""
    return scpf_speed(v_p, v_c + v_cf, e_f, k_s)


def tracker_speed(v_p: float, v_c: float, gamma_error: float, e_f: float, k_g: float,
                  k_s: float) -> float:
    """Tracker (Eq. 7.10, read as SPEC errata 6):

    v = min(1, 1 - tanh(k_g |gamma_error|) + tanh(k_s e_f)) v_p + (1 - tanh(k_s e_f)) v_c.

    The first factor can exceed 1 (far from the circle while the formations are aligned); it is
    clipped to 1 so that the SCPF compensation lets a far tracker move at its nominal speed, never
    beyond it (the formation-discoordination factor is then the only thing that slows it).
    """
    factor = min(1.0, 1.0 - math.tanh(k_g * abs(gamma_error)) + math.tanh(k_s * e_f))
    return factor * v_p + (1.0 - math.tanh(k_s * e_f)) * v_c


@dataclass
class VirtualCircle:
    """The moving circle's centre riding a path (Eq. 7.4), run on one ASV.

    v_circle = (1 - tanh(k_f e_f_av)) v_p + v_cf, gamma_dot = v_circle / L.

    Attributes:
        path: the path the centre rides (the elected AUV's path).
        speed_profile: v_p of the circle [m/s].
        k_f: sensitivity to the trackers' mean distance to their virtual targets [1/m].
        gamma: the centre's coordination state (unwrapped; state).
        speed: the last commanded speed [m/s].
    """

    path: Path
    speed_profile: float
    k_f: float
    gamma: float = 0.0
    speed: float = 0.0

    def __post_init__(self) -> None:
        for name in ("speed_profile", "k_f"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"virtual_circle.{name} = {v} must be a finite number >= 0")

    def frame(self) -> FrameState:
        """The non-rotating frame the trackers' circle is fixed in."""
        x, y, _, _, c, sn = self.path.frame(self.gamma * self.path.length)
        return FrameState(x, y, self.speed * c, self.speed * sn)

    def step(self, mean_tracker_error_m: float, v_cf: float, dt: float) -> float:
        """Command the centre's speed (7.4) and advance gamma.

        Returns:
            The centre's speed [m/s].
        """
        self.speed = (1.0 - math.tanh(self.k_f * mean_tracker_error_m)) * self.speed_profile + v_cf
        self.gamma += self.speed / self.path.length * dt
        return self.speed
