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
                  k_s: float, clip_factor: bool = True) -> float:
    """Tracker (Eq. 7.10, read as the thesis's erratum 6):

    v = f v_p + (1 - tanh(k_s e_f)) v_c,  f = 1 - tanh(k_g |gamma_error|) + tanh(k_s e_f).

    The factor f exceeds 1 when a tracker is far from its virtual target (e_f large) while the
    formations are nearly aligned: a far tracker then hurries, up to 2 v_p. That is the thesis
    code's law, and what its figures need: the trackers of ``cmfc_filters`` start about 100 m
    from the moving circle, and at most v_p they take some 150 s longer to reach it, their
    gammas lagging the estimators all that time (measured: 398 ASV broadcasts instead of the
    code's 300; with f unclipped, 312, and 301 with the code's trackers, the thesis-code profile).
    ``clip_factor`` (the default, see
    ``controllers.formation.CMFCSetup.clip_tracker_factor``) caps f at 1 instead: a far tracker
    moves at its nominal speed, never beyond it.
    """
    factor = 1.0 - math.tanh(k_g * abs(gamma_error)) + math.tanh(k_s * e_f)
    if clip_factor:
        factor = min(1.0, factor)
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
