"""Your own path-following law, plugged into the thesis's stack by its spec.

A law with a proportional course loop on the path's Serret-Frenet frame: the desired course is
the tangent angle turned towards the path by ``atan(-y1 / lookahead_m)`` (lookahead LOS, Eq. 3.9,
written from scratch against the law protocol ``controllers.pf.PathFollowingLaw``), and the turn
rate ``k (chi_d - theta)``, wrapped, clipped to ``max_rate_radps``. Its reference point is the
vehicle's projection on the path, so CPF and ETC coordinate it on gamma = s / L like the
built-in laws.

Give it to one AUV or to all, from the command line or a scenario file::

    medusa-sim run cpf_etc --pf-law medusa_sim/examples/my_law.py:CourseLOS --out out/my_law
    medusa-sim run cpf_etc --set 'auv[1].law=medusa_sim/examples/my_law.py:CourseLOS' \\
        --set 'auv[1].law_args={lookahead_m = 4.0}' --out out/my_law1

The simulator builds it as ``CourseLOS(path, speed_mps=..., s0_m=..., **law_args)``.

It declares two telemetry channels (``channels``) and returns their values with every step
(``PFOutput.channels``): the line-of-sight correction ``atan(-y1 / lookahead_m)`` and the course
error it steers on. They land in trajectory.csv (columns ``los_angle_rad`` and
``course_error_rad`` on its AUV's rows), in the Rerun log's "Telemetry" panel and in
metrics.json's ``telemetry``.
"""

from __future__ import annotations

import math

from controllers.paths import Path
from controllers.pf import PFOutput, Reference, frenet_at


class CourseLOS:
    """Lookahead LOS on the projection, with a clipped proportional course loop.

    Attributes:
        path: the path it follows.
        s: arc length of the vehicle's projection [m] (unwrapped on closed paths).
        lookahead_m: Delta [m].
        k: course gain [1/s].
        max_rate_radps: turn-rate clip [rad/s].
        channels: the telemetry channels each step returns, (name, unit).
    """

    channels = (("los_angle_rad", "rad"), ("course_error_rad", "rad"))

    def __init__(self, path: Path, speed_mps: float, s0_m: float = 0.0, lookahead_m: float = 5.0,
                 k: float = 1.0, max_rate_radps: float = 0.5) -> None:
        """Args: path: the path. speed_mps: nominal speed (unused: the law is speed-free).
        s0_m: a hint for the first projection [m]. lookahead_m, k, max_rate_radps: the gains."""
        if not (lookahead_m > 0 and k > 0 and max_rate_radps > 0):
            raise ValueError(f"lookahead_m, k and max_rate_radps must be > 0 (got {lookahead_m}, {k}, "
                             f"{max_rate_radps})")
        self.path, self.s = path, float(s0_m)
        self.lookahead_m, self.k, self.max_rate_radps = lookahead_m, k, max_rate_radps

    def _closest(self, x: float, y: float) -> float:
        s = self.path.closest(x, y, self.s)
        return self.s + math.remainder(s - self.s, self.path.length) if self.path.closed else s

    def locate(self, x: float, y: float) -> None:
        """Start from the projection of (x, y)."""
        self.s = self._closest(x, y)

    def reference(self, x: float, y: float) -> Reference:
        """(x, y) relative to its projection on the path."""
        s = self._closest(x, y)
        frame = self.path.frame(s)
        s1, y1, theta_c, kappa = frenet_at(frame, x, y)
        return Reference(s, s1, y1, theta_c, kappa, frame[0], frame[1])

    def step(self, x: float, y: float, theta_m: float, v: float, dt: float, *,
             reference: Reference | None = None) -> PFOutput:
        """The desired course and the turn rate towards it."""
        ref = self.reference(x, y) if reference is None else reference
        self.s = ref.s
        los = math.atan(-ref.y1 / self.lookahead_m)
        chi = ref.theta_c + los
        error = math.remainder(chi - theta_m, 2 * math.pi)
        omega = max(-self.max_rate_radps, min(self.max_rate_radps, self.k * error))
        return PFOutput(omega, ref.s, v, 0.0, ref.y1, heading_ref=chi,
                        channels={"los_angle_rad": los, "course_error_rad": error})
