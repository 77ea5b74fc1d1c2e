"""The ``medusa-sim`` command line."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

import numpy as np

from medusa_sim.currents import ConstantCurrent
from medusa_sim.errors import MedusaSimError
from medusa_sim.replay import read_commands, replay, write_trajectory


def _initial_state(text: str) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--initial {text!r}: expected X,Y,PSI_DEG,U,V,R") from None
    if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"--initial {text!r}: expected six finite numbers "
                                         "X,Y,PSI_DEG,U,V,R (m, m, deg, m/s, m/s, rad/s)")
    x, y, psi_deg, u, v, r = vals
    return (x, y, math.radians(psi_deg)), (u, v, r)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="medusa-sim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("replay", help="simulate one vehicle under logged thruster commands")
    rep.add_argument("commands", help="CSV: t_s,thrust_port_n,thrust_stbd_n or t_s,port_pct,stbd_pct")
    rep.add_argument("--out", required=True, help="trajectory CSV to write")
    rep.add_argument("--current-speed", type=float, default=0.0, metavar="MPS")
    rep.add_argument("--current-direction", type=float, default=0.0, metavar="DEG",
                     help="where the current flows to, degrees from North")
    rep.add_argument("--initial", type=_initial_state, default=((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                     metavar="X,Y,PSI_DEG,U,V,R", help="initial NED state (m, m, deg, m/s, m/s, rad/s)")
    rep.add_argument("--timestep", type=float, default=None, metavar="S",
                     help="physics step (default: scene.xml's)")
    return parser


def _replay(args: argparse.Namespace) -> None:
    commands = read_commands(args.commands)
    current = ConstantCurrent.from_degrees(args.current_speed, args.current_direction)
    pose, nu = args.initial
    wall = time.perf_counter()
    traj = replay(commands, pose, nu, current=current, timestep_s=args.timestep)
    wall = time.perf_counter() - wall
    path = write_trajectory(args.out, traj)
    t, x, y = traj.column("t_s"), traj.column("x_m"), traj.column("y_m")
    speed = np.hypot(traj.column("u_mps"), traj.column("v_mps"))
    dist = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
    print(f"replayed {t[-1]:.2f} s in {len(t) - 1} physics steps ({wall:.2f} s wall, "
          f"{t[-1] / max(wall, 1e-9):.0f}x real time)")
    print(f"current {current.speed_mps:.3f} m/s towards {args.current_direction:.1f} deg")
    print(f"final pose  x = {x[-1]:.3f} m, y = {y[-1]:.3f} m, "
          f"psi = {math.degrees(traj.column('psi_rad')[-1]):.2f} deg")
    print(f"distance over ground {dist:.2f} m, max speed {speed.max():.3f} m/s")
    print(f"wrote {path}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script.

    Args:
        argv: arguments (default: sys.argv[1:]).

    Returns:
        Process exit status: 0 on success, 2 on bad input or a failed run.
    """
    args = _parser().parse_args(argv)
    try:
        if args.command == "replay":
            _replay(args)
    except MedusaSimError as exc:
        print(f"medusa-sim: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
