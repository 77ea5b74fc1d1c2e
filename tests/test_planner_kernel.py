"""The compiled period planner (:mod:`medusa_sim.vehicle.planner_kernel`) plans every period as
the readable planner does (PeriodPlanner.pieces, then CompiledPlans.write), to the bit."""

from __future__ import annotations

import numpy as np

from medusa_sim.vehicle.commands import CommandSchedule
from medusa_sim.vehicle.compiled_plans import MAX_PIECES
from medusa_sim.vehicle.currents import ConstantCurrent
from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.scene import VehicleSpec, build_scene


def _readable(plans, planner, schedule, current, t0, n_steps):
    """The readable plan of a period: (pieces, ctrl, t_end) copied out of its buffer, or None
    when it does not fit one."""
    pieces = planner.pieces(t0, n_steps, schedule.switch_times(t0, t0 + n_steps * planner.dt_s))
    if not plans.fits(pieces):
        return None
    plan = plans.write(t0, pieces, planner, schedule, current)
    b = plan.buffer
    return plans._pieces[b, :plan.n_pieces].copy(), plans._ctrl[b, :plan.n_pieces].copy(), plan.t_end_s


def test_the_compiled_planner_writes_the_readable_planners_plans_to_the_bit():
    """Periods of three vehicles under commands given at each period's start and now and then
    inside it (so that the delayed switches fall anywhere: on step boundaries, within SNAP_STEPS
    of them, inside steps, two in one step), that sometimes repeat (no switch then); delays
    shorter and longer than the period, and periods of 0, 1, 10 and 37 steps, starting where the
    last plan ended, as the plant's do; and periods of more pieces than a buffer holds, refused
    by both."""
    scene = build_scene([VehicleSpec(f"v{k}") for k in range(3)])
    plant = MujocoPlant(scene)
    plans, planner, dt = plant._plans, plant._planner, plant.dt
    current = ConstantCurrent(0.2, 1.0)
    rng = np.random.default_rng(7)
    cuts = refused = 0
    for delay in (0.345, 0.055, 0.3, 1.2345, 0.0):
        schedule = CommandSchedule([delay] * 3)
        line = schedule.single_line
        t0 = last = 0.0
        for k in range(300):
            n_steps = int(rng.choice([0, 1, 10, 10, 10, 37]))
            if rng.random() < 0.03:
                schedule.reset()
                t0 = last = 0.0
            schedule.forget(t0)
            t = max(t0, last)  # commands never go back in time
            for _ in range(int(rng.integers(1, 4))):
                thrust = np.round(rng.uniform(-20, 20, (3, 2)), 0)  # repeats now and then
                thrust[rng.random(3) < 0.2] = 0.0
                schedule.push(t, thrust)
                t += float(rng.choice([dt, 0.5 * dt, 1e-9, 0.0137]))
            if k % 50 == 0:  # a command every 0.0013 s over a long period: more pieces than a buffer
                for j in range(120):
                    schedule.push(t + 0.0013 * j, np.full((3, 2), float(j % 7)))
                n_steps = 200
                t += 0.0013 * 120
            last = t
            ref = _readable(plans, planner, schedule, current, t0, n_steps)
            plans._pieces[:] = np.nan
            plans._ctrl[:] = np.nan
            got = plans.write_compiled(t0, n_steps, dt, line, current)
            if ref is None:
                assert got is None, (delay, k)
                refused += 1
                continue
            pieces, ctrl, t_end = ref
            assert got is not None and got.n_pieces == len(pieces), (delay, k)
            b = got.buffer
            assert plans._pieces[b, :got.n_pieces].tobytes() == pieces.tobytes(), (delay, k)
            assert plans._ctrl[b, :got.n_pieces].tobytes() == ctrl.tobytes(), (delay, k)
            assert got.t_end_s == t_end, (delay, k)
            cuts += int((pieces[:, 2] == 0).sum())
            t0 = t_end
    plant.close()
    assert cuts > 500 and refused >= 5
    assert MAX_PIECES == plans._pieces.shape[1]
