"""Benchmark (not a test): cmfc_filters on this tree against an earlier revision, in the same run.

Run: ``python -m medusa_sim.benchmarks baseline [--rev 1b4a465] [--rounds 3] [--repeats 3]`` (or
``python -m medusa_sim.benchmarks run --baseline REV``). Unpacks the revision into a temporary folder
(``git archive``: no git state is left behind) and times, in fresh interpreters taking turns (this
tree, the revision, this tree, ...), whole runs of ``cmfc_filters`` (``simulate`` here,
``run_scenario`` there: each tree's setting up of its plant and controller, and its loop): 1000 s
kinematic at the thesis code's 20 Hz grid, in the 0.05 m/s current of the ``run`` benchmark, and in the
last round one dynamic run as a multiple of bare ``mj_step`` of its own model. The kinematic
figure of each tree is the best of its ``rounds * repeats`` runs (noise only ever adds time),
with the median beside it; the ratio of the bests is the figure. Target: this tree within 10 % of
``1b4a465``, the tree before the simulation loop.

Needs git and the revision in this checkout's history (a full clone). Each interpreter imports
its tree's packages first on ``sys.path`` (checked), with this environment's libraries.
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import medusa_sim
from medusa_sim.benchmarks import run_benchmark

#: This tree: the folder that holds the ``medusa_sim`` package.
TREE = Path(medusa_sim.__file__).resolve().parent.parent

#: The tree before the simulation loop (``medusa_sim`` grouped into layers, the
#: formation run still closed over its own loop).
PRE_LOOP_REV = "1b4a465"

#: The current of both benchmarks' cmfc_filters runs: (speed [m/s], direction it flows to [deg from
#: North]), as ``ConstantCurrent.from_degrees`` takes them (both trees have it).
BENCH_CURRENT = (0.05, 45.0)

#: What each interpreter runs: {root} is the tree, {duration}, {repeats}, {dynamic}, {current} the options.
#: Prints one JSON line: the kinematic run times and the dynamic run's multiple of bare mj_step.
_TIMER = r'''
import json, sys, time
from dataclasses import replace
sys.path.insert(0, {root!r})
import medusa_sim
assert medusa_sim.__file__.startswith({root!r}), medusa_sim.__file__
import mujoco
from medusa_sim.vehicle.currents import ConstantCurrent
current = ConstantCurrent.from_degrees(*{current!r})
try:  # the simulation loop
    from medusa_sim.sim.scenario import simulate
    from medusa_sim.sim.scenarios import get
    try:  # the current as a scenario record (the typed schema)
        from medusa_sim.sim.run_settings import CurrentSetup
        speed, direction = {current!r}
        scenario = get("cmfc_filters", duration_s={duration}).with_overrides(
            current=CurrentSetup(speed_mps=speed, direction_deg=direction))
    except ImportError:  # the current as a field object of the scenario
        scenario = replace(get("cmfc_filters", duration_s={duration}), current=current)
    def run(mode, duration_s):
        return simulate(scenario.with_overrides(duration_s=duration_s), mode)
    def dynamic_model(res):
        from medusa_sim.sim.dynamic import vehicle_specs
        from medusa_sim.vehicle.scene import build_scene
        return build_scene(vehicle_specs(res.vehicles)).model
except ImportError:  # the formation run with its own loop (before the simulation loop)
    from controllers import formation_scenarios
    from medusa_sim.sim.runner import run_scenario
    setup = formation_scenarios.get("cmfc_filters", duration_s={duration})
    def run(mode, duration_s):
        return run_scenario(replace(setup, duration_s=duration_s), mode, current)
    def dynamic_model(res):
        return res.dynamic.plant.model
def timed(mode):
    t0 = time.perf_counter()
    res = run(mode, {duration})
    return res, time.perf_counter() - t0
run("kinematic", 5.0)  # imports and first calls
kinematic = [timed("kinematic")[1] for _ in range({repeats})]
dynamic = None
if {dynamic}:
    run("dynamic", 5.0)  # the first dynamic plant compiles its callback
    res, wall_s = timed("dynamic")
    model = dynamic_model(res)
    data = mujoco.MjData(model)
    data.ctrl[:] = 10.0
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, int(round({duration} / model.opt.timestep)))
    dynamic = wall_s / (time.perf_counter() - t0)
print(json.dumps({{"kinematic": kinematic, "dynamic_x_bare": dynamic}}))
'''


def _unpack(rev: str, into: Path) -> Path:
    """The tree of ``rev`` unpacked into ``into`` (``git archive``, no worktree registered).

    Raises:
        SystemExit: git failed (no git, or the revision is not in this checkout's history).
    """
    repo = TREE
    into.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(repo), "archive", "--format=tar", rev], capture_output=True)
    if archive.returncode != 0:
        raise SystemExit(f"baseline: cannot read revision {rev!r}: {archive.stderr.decode().strip()}")
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(into, filter="data")
    return into


def _time_tree(root: Path, duration: float, repeats: int, dynamic: bool) -> dict:
    code = _TIMER.format(root=str(root), duration=duration, repeats=repeats, dynamic=dynamic,
                         current=BENCH_CURRENT)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root)
    if done.returncode != 0:
        raise SystemExit(f"baseline: the run in {root} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare(rev: str = PRE_LOOP_REV, rounds: int = 3, repeats: int = 3, duration: float = 1000.0) -> dict:
    """Time this tree and ``rev`` in turns; print and return the figures.

    Returns:
        {"this": ..., rev: ...}: each {"kinematic": [wall times, s], "dynamic_x_bare": [...]}.
    """
    if rounds < 1 or repeats < 1:
        raise SystemExit(f"baseline: need at least one round and one repeat (got {rounds}, {repeats})")
    this = TREE
    walls: dict[str, dict[str, list]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        base = _unpack(rev, Path(tmp) / "baseline")
        for k in range(rounds):
            for label, root in (("this", this), (rev, base)):
                got = _time_tree(root, duration, repeats, dynamic=k == rounds - 1)
                row = walls.setdefault(label, {"kinematic": [], "dynamic_x_bare": []})
                row["kinematic"] += got["kinematic"]
                if got["dynamic_x_bare"] is not None:
                    row["dynamic_x_bare"].append(got["dynamic_x_bare"])
    best = {label: min(row["kinematic"]) for label, row in walls.items()}
    print(f"cmfc_filters {duration:.0f} s, kinematic at 20 Hz, wall time of a whole run: best of "
          f"{rounds * repeats} runs (median), fresh interpreters taking turns")
    for label, row in walls.items():
        print(f"  {label:>10}: {best[label]:.2f} s ({statistics.median(row['kinematic']):.2f} s); "
              f"dynamic {row['dynamic_x_bare'][0]:.1f}x bare mj_step")
    ratio = best["this"] / best[rev]
    print(f"this tree / {rev}: kinematic {ratio:.3f} (target: at most 1.10, "
          f"{'met' if ratio <= 1.10 else 'NOT met'}); dynamic "
          f"{walls['this']['dynamic_x_bare'][0] / walls[rev]['dynamic_x_bare'][0]:.3f}")
    return walls


def main(argv: list[str] | None = None) -> dict:
    """Parse the options, print the comparison and return its figures."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks baseline", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rev", default=PRE_LOOP_REV, help=f"the revision to compare with [{PRE_LOOP_REV}]")
    parser.add_argument("--rounds", type=int, default=3, help="turns of each tree [3]")
    parser.add_argument("--repeats", type=int, default=3, help="kinematic runs per turn [3]")
    parser.add_argument("--duration", type=float, default=1000.0, help="simulated seconds [1000]")
    args = parser.parse_args(argv)
    return compare(args.rev, args.rounds, args.repeats, args.duration)


if __name__ == "__main__":
    raise SystemExit(run_benchmark("baseline", sys.argv[1:]))
