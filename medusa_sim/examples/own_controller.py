"""Your own controller on both plants: a waypoint line-of-sight guidance law of its own.

Written against the public API only (``medusa_sim.simulate``, ``medusa_sim.scenarios`` and the
controller contract of ``controllers.interface``). The vehicle of the ``pf_line`` scenario steers
towards a point ``lookahead_m`` ahead of its projection on the segment between two waypoints,
with a proportional heading loop turned into a yaw-rate command; the simulator runs the same
object on the kinematic unicycle and on the MuJoCo hull, and measures its distance to the
scenario's path. Run it::

    python -m medusa_sim.examples.own_controller
"""

from __future__ import annotations

import math

import numpy as np

from controllers.interface import Commands, Measurements, VehicleInfo
from medusa_sim import scenarios, simulate
from medusa_sim.output.metrics import compute


class WaypointLOS:
    """Steer along the segment from ``a`` to ``b`` (NED, metres) at a fixed speed.

    chi_d = atan2 of the point ``lookahead_m`` ahead of the projection on the segment;
    r = k (chi_d - psi) wrapped, clipped to ``max_rate_radps``.

    Attributes:
        a, b: the waypoints (x North, y East) [m].
        speed_mps: surge command [m/s].
        lookahead_m: LOS lookahead [m].
        k: heading gain [1/s].
        max_rate_radps: yaw-rate clip [rad/s].
    """

    def __init__(self, a, b, speed_mps=0.8, lookahead_m=6.0, k=0.8, max_rate_radps=0.5) -> None:
        self.a, self.b = np.asarray(a, float), np.asarray(b, float)
        self.speed_mps, self.lookahead_m, self.k, self.max_rate_radps = speed_mps, lookahead_m, k, max_rate_radps
        self.n = 0

    def reset(self, vehicles: tuple[VehicleInfo, ...], dt_s: float, first: Measurements) -> None:
        """One vehicle, steered by yaw rate."""
        self.n = len(vehicles)

    def step(self, t_s: float, measurements: Measurements) -> Commands:
        """The LOS heading and the yaw rate towards it."""
        x, y, psi = measurements.pose_ned[0]
        d = self.b - self.a
        length = float(np.hypot(*d))
        tangent = d / length
        along = float(np.dot(np.array([x, y]) - self.a, tangent))
        aim = self.a + tangent * min(along + self.lookahead_m, length + self.lookahead_m)
        chi = math.atan2(aim[1] - y, aim[0] - x)
        err = (chi - psi + math.pi) % (2 * math.pi) - math.pi
        rate = max(-self.max_rate_radps, min(self.max_rate_radps, self.k * err))
        return Commands.of([self.speed_mps] * self.n, [rate] * self.n)


def main() -> dict[str, float]:
    """Run the controller on both plants and print its cross-track RMS over the last quarter.

    Returns:
        mode -> cross-track RMS [m].
    """
    scenario = scenarios.get("pf_line")
    out = {}
    for mode in ("kinematic", "dynamic"):
        result = simulate(scenario, mode, controller=WaypointLOS((0.0, 0.0), (300.0, 0.0)))
        metrics = compute(result)
        out[mode] = metrics["vehicles"]["auv0"]["cross_track_rms_last_quarter_m"]
        print(f"{mode}: cross-track RMS over the last quarter {out[mode]:.4f} m")
    return out


if __name__ == "__main__":
    main()
