"""The thesis code's figures, scenario by scenario and seed by seed, and the same figures of ours.

The thesis's own simulation code (the public repository ``franciscobranco/Thesis``, commit
89d3823, the version delivered with the thesis, whose runs gave its figures) has one
simulation per thesis example under ``Simulations/lib/simN``. Nine of them are this project's
thesis scenarios (:data:`SIMULATIONS`). This module runs them headless (matplotlib's Agg
backend, the plot and the pickle file left out, numpy's global generator seeded per seed, as
the code draws its noise from it), reads the figures off their recorded states and stores them:

    git --git-dir=THESIS.git worktree add /tmp/thesis-code 89d3823
    python -m medusa_sim.tools.thesis_code_figures --code /tmp/thesis-code \\
        --out tests/data/thesis_code_figures.json [--scenarios ekf,ckf] [--seeds 0-4] [--workers 2]

(a checkout of commit 89d3823; a run of the code takes 10 s to 2 min on one core, its
``cmfc_filters`` about a minute; ``--workers`` code runs at a time). The same figures of this
project's runs come from :func:`our_figures`, through the one :func:`figures` of a
:class:`Series`, so both sides are measured alike. ``python -m medusa_sim.benchmarks
thesis_table`` puts them side by side.

The figures (:func:`figures`), for each vehicle (``auv0``.., ``asv0``..), network (``auv``,
``asv``, ``cmfc``: the virtual circle and the elected AUV) and filter (``ekf/auv0``, ..):

- ``pf/V/settle_0.5m_s``, ``pf/V/settle_0.1m_s``: the time after which the vehicle's distance to
  its virtual target stays below 0.5 m (0.1 m) [s]; ``pf/V/final_m`` that distance at the end,
  ``pf/V/rms_last_quarter_m`` its RMS over the last quarter [m];
- ``coord/N/final``, ``coord/N/rms_last_quarter``: the largest difference of two members'
  gammas (wrapped to +-0.5; gamma units), at the end and RMS over the last quarter;
  ``coord/N/settle_0.01_s`` the time after which it stays below 0.01 [s];
- ``broadcasts/N``, ``broadcasts/N/V``: the network's and each member's broadcasts;
  ``first_broadcast/N/V`` each member's first broadcast time [s];
- ``F/mean_last_half_m``, ``F/rms_last_half_m``, ``F/max_last_half_m``: the filter's position
  error over the second half [m].
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import inspect
import io
import json
import math
import os
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: The thesis code's commit whose runs gave the thesis's figures.
COMMIT = "89d3823"
#: The repository it is in.
REPOSITORY = "franciscobranco/Thesis"
#: Our thesis scenario -> its simulation in the thesis code (``Simulations/lib/simN``).
SIMULATIONS = {"pf": "sim1", "cpf": "sim2", "cpf_etc": "sim3", "mpf": "sim5", "cmpf": "sim6",
               "ekf": "sim8_2", "ckf": "sim10", "cmfc": "sim11", "cmfc_filters": "sim12"}
#: The scenarios whose runs draw noise (range and DVL noise): their figures are compared as the
#: mean over seeds; the others' runs are the same whatever the seed.
NOISY = ("cmfc_filters", "ckf", "ekf")
#: The seeds the noisy scenarios are run with.
SEEDS = (0, 1, 2, 3, 4)
#: Where the stored figures are.
DATA = Path(__file__).resolve().parents[2] / "tests" / "data" / "thesis_code_figures.json"


@dataclass
class Series:
    """What the figures are read from, alike for either code.

    Attributes:
        t: (K,) the time grid [s].
        pf_error: vehicle -> (K,) distance to its virtual target [m].
        gamma: member -> (K,) path parameter (gamma units; a virtual circle's too).
        networks: network -> its members (names in ``gamma``).
        broadcasts: network -> member -> broadcast times [s] (no entry: continuous).
        filters: filter -> (K,) position error [m].
    """

    t: np.ndarray
    pf_error: dict[str, np.ndarray] = field(default_factory=dict)
    gamma: dict[str, np.ndarray] = field(default_factory=dict)
    networks: dict[str, list[str]] = field(default_factory=dict)
    broadcasts: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    filters: dict[str, np.ndarray] = field(default_factory=dict)


def _settle(t: np.ndarray, e: np.ndarray, threshold: float) -> float | None:
    """The time after which |e| stays below threshold (None if it is above it at the end)."""
    bad = np.abs(e) >= threshold
    if not bad.any():
        return float(t[0])
    last = int(np.flatnonzero(bad)[-1])
    return None if last == len(t) - 1 else float(t[last + 1])


#: A settle time is also taken with its threshold 10 % lower and higher (figures NAME@0.9 and
#: NAME@1.1, not rows of the table): where an error hovers about the threshold, which swing
#: crosses it last is arbitrary, and the two bracket how far the time moves with the threshold.
BRACKET = (0.9, 1.1)


def _settles(out: dict, name: str, t: np.ndarray, e: np.ndarray, threshold: float) -> None:
    out[name] = _settle(t, e, threshold)
    for f in BRACKET:
        out[f"{name}@{f}"] = _settle(t, e, f * threshold)


def _wrap(d: np.ndarray) -> np.ndarray:
    return (d + 0.5) % 1.0 - 0.5


def coordination(s: Series, net: str) -> np.ndarray:
    """(K,) the largest wrapped gamma difference of two members of a network."""
    g = np.stack([s.gamma[m] for m in s.networks[net]], axis=1)
    return np.max([np.abs(_wrap(g[:, i] - g[:, j])) for i in range(g.shape[1]) for j in range(i)], axis=0)


def _f(x: float) -> float:
    return float(x)


def figures(s: Series) -> dict[str, float | None]:
    """The figures of a run (the module docstring lists them)."""
    out: dict[str, float | None] = {}
    k4 = 3 * len(s.t) // 4
    dt = float(s.t[1] - s.t[0])
    half = s.t >= 0.5 * (s.t[-1] + dt)
    for v, e in s.pf_error.items():
        _settles(out, f"pf/{v}/settle_0.5m_s", s.t, e, 0.5)
        _settles(out, f"pf/{v}/settle_0.1m_s", s.t, e, 0.1)
        out[f"pf/{v}/final_m"] = _f(e[-1])
        out[f"pf/{v}/rms_last_quarter_m"] = _f(np.sqrt(np.mean(e[k4:] ** 2)))
    for net in s.networks:
        eps = coordination(s, net)
        out[f"coord/{net}/final"] = _f(eps[-1])
        out[f"coord/{net}/rms_last_quarter"] = _f(np.sqrt(np.mean(eps[k4:] ** 2)))
        _settles(out, f"coord/{net}/settle_0.01_s", s.t, eps, 0.01)
    for net, members in s.broadcasts.items():
        out[f"broadcasts/{net}"] = float(sum(len(b) for b in members.values()))
        for m, b in members.items():
            out[f"broadcasts/{net}/{m}"] = float(len(b))
        for m, b in members.items():
            out[f"first_broadcast/{net}/{m}"] = float(b[0]) if len(b) else None
    for name, e in s.filters.items():
        late = e[half]
        out[f"{name}/mean_last_half_m"] = _f(np.mean(late))
        out[f"{name}/rms_last_half_m"] = _f(np.sqrt(np.mean(late**2)))
        out[f"{name}/max_last_half_m"] = _f(np.max(late))
    return out


# --- the thesis code's side -------------------------------------------------------------------

#: Where each simulation keeps its records: its ``past_values`` tuple's entries (the path
#: follower's, the CPF's, the EKF's) and its ``all_outputs`` keys (gammas, the CKF's estimate),
#: by our vehicles' names (the code's target i is our auv i, its tracker or follower i our asv i;
#: the single target of sim8_2 and sim10 is its "target1"; ``circle``: the entry holding the
#: virtual circle's gamma).
LAYOUT: dict[str, dict] = {
    "sim1": {"pf": {"auv0": 3}},
    "sim2": {"pf": {"auv0": 2, "auv1": 4}, "gamma": {"auv0": "s0", "auv1": "s1"},
             "networks": {"auv": ["auv0", "auv1"]}},
    "sim3": {"pf": {"auv0": 2, "auv1": 5}, "gamma": {"auv0": "s0", "auv1": "s1"},
             "cpf": {"auv": {"auv0": 3, "auv1": 6}}},
    "sim5": {"pf": {"auv0": 2, "asv0": 4}},
    "sim6": {"pf": {"auv0": 2, "auv1": 5, "auv2": 8, "asv0": 11, "asv1": 14},
             "gamma": {"auv0": "s_target0", "auv1": "s_target1", "auv2": "s_target2",
                       "asv0": "s_follower0", "asv1": "s_follower1"},
             "cpf": {"auv": {"auv0": 3, "auv1": 6, "auv2": 9}, "asv": {"asv0": 12, "asv1": 15}}},
    "sim8_2": {"pf": {"auv0": 2, "asv0": 4, "asv1": 7},
               "gamma": {"asv0": "s_tracker0", "asv1": "s_tracker1"},
               "cpf": {"asv": {"asv0": 5, "asv1": 8}}, "ekf": {"ekf/auv0": (9, "target1")}},
    "sim10": {"pf": {"auv0": 2, "asv0": 5, "asv1": 8},
              "gamma": {"asv0": "s_tracker0", "asv1": "s_tracker1"},
              "cpf": {"asv": {"asv0": 6, "asv1": 9}}, "ekf": {"ekf/auv0": (10, "target1")},
              "ckf": {"ckf/auv0": "target1"}},
    "sim11": {"pf": {"auv0": 2, "auv1": 5, "auv2": 9, "asv0": 12, "asv1": 17},
              "gamma": {"auv0": "s_target0", "auv1": "s_target1", "auv2": "s_target2",
                        "asv0": "s_tracker0", "asv1": "s_tracker1"}, "circle": 15,
              "cpf": {"auv": {"auv0": 3, "auv1": 6, "auv2": 10}, "asv": {"asv0": 13, "asv1": 18},
                      "cmfc": {"circle": 14, "auv1": 7}}},
    "sim12": {"pf": {"auv0": 2, "auv1": 6, "auv2": 11, "asv0": 15, "asv1": 20},
              "gamma": {"auv0": "s_target0", "auv1": "s_target1", "auv2": "s_target2",
                        "asv0": "s_tracker0", "asv1": "s_tracker1"}, "circle": 18,
              "cpf": {"auv": {"auv0": 3, "auv1": 7, "auv2": 12}, "asv": {"asv0": 16, "asv1": 21},
                      "cmfc": {"circle": 17, "auv1": 8}},
              "ekf": {"ekf/auv0": (22, "target0"), "ekf/auv1": (23, "target1"), "ekf/auv2": (24, "target2")},
              "ckf": {"ckf/auv0": "target0", "ckf/auv1": "target1", "ckf/auv2": "target2"}},
}


#: The vehicles on fixed paths, by simulation: vehicle -> (its path in the code's ``paths``, the
#: suffix of its ``all_outputs`` keys x, y, s).
FIXED_PATHS: dict[str, dict[str, tuple[str, str]]] = {
    "sim1": {"auv0": ("p1", "")},
    "sim2": {"auv0": ("p0", "0"), "auv1": ("p1", "1")},
    "sim3": {"auv0": ("p0", "0"), "auv1": ("p1", "1")},
    "sim5": {"auv0": ("p_target", "_target")},
    "sim6": {f"auv{i}": (f"p_target{i}", f"_target{i}") for i in range(3)},
    "sim8_2": {"auv0": ("p_target1", "_target1")},
    "sim10": {"auv0": ("p_target1", "_target1")},
    "sim11": {f"auv{i}": (f"p_target{i}", f"_target{i}") for i in range(3)},
    "sim12": {f"auv{i}": (f"p_target{i}", f"_target{i}") for i in range(3)},
}


#: The trackers, by simulation: tracker -> (its path in ``paths``, the suffix of its
#: ``all_outputs`` keys), and where the moving frame's origin is: ("xy", x key, y key) in
#: ``all_outputs``, ("path", path, gamma key) a path's point, ("entry", i) an entry's x and y
#: (an EKF's estimate), ("circle", path, i) the virtual circle's point on a path.
TRACKERS: dict[str, tuple[dict[str, tuple[str, str]], tuple]] = {
    "sim5": ({"asv0": ("p_tracker", "_tracker")}, ("xy", "x_target", "y_target")),
    "sim6": ({"asv0": ("p_follower0", "_follower0"), "asv1": ("p_follower1", "_follower1")},
             ("path", "p_target1", "s_target1")),
    "sim8_2": ({"asv0": ("p_tracker0", "_tracker0"), "asv1": ("p_tracker1", "_tracker1")}, ("entry", 9)),
    "sim10": ({"asv0": ("p_tracker0", "_tracker0"), "asv1": ("p_tracker1", "_tracker1")}, ("entry", 10)),
    "sim11": ({"asv0": ("p_tracker0", "_tracker0"), "asv1": ("p_tracker1", "_tracker1")}, ("circle", "p_target1", 15)),
    "sim12": ({"asv0": ("p_tracker0", "_tracker0"), "asv1": ("p_tracker1", "_tracker1")}, ("circle", "p_target1", 18)),
}


def _frame_origin(spec: tuple, paths: dict, out: dict, past: Sequence) -> tuple[np.ndarray, np.ndarray]:
    kind = spec[0]
    if kind == "xy":
        return np.asarray(out[spec[1]], dtype=float), np.asarray(out[spec[2]], dtype=float)
    if kind == "entry":
        return np.asarray(past[spec[1]]["x"], dtype=float), np.asarray(past[spec[1]]["y"], dtype=float)
    gamma = np.asarray(out[spec[2]] if kind == "path" else past[spec[2]], dtype=float)
    xy = np.array([paths[spec[1]].get_xy(g) for g in gamma])
    return xy[:, 0], xy[:, 1]


def _same_instant_pf_error(path, out: dict, suffix: str, origin=(0.0, 0.0)) -> np.ndarray:
    """|vehicle - virtual target| with both at the same step, from ``all_outputs``' x, y and s
    (recorded together), the path and the origin of the path's frame."""
    x, y, gamma = (np.asarray(out[k + suffix], dtype=float) for k in ("x", "y", "s"))
    xy = np.array([path.get_xy(g) for g in gamma])
    return np.hypot(x - origin[0] - xy[:, 0], y - origin[1] - xy[:, 1])


def code_series(sim: str, t: np.ndarray, past: Sequence, paths: dict | None = None) -> Series:
    """A thesis-code run's series from its ``past_values`` (:data:`LAYOUT`).

    The code's path followers record the distance from the vehicle before the step to the
    virtual target after it (``pf_update`` advances s, then measures from the inputs' position),
    v dt along the path more than at one instant: with ``paths``, every vehicle has the distance
    at one instant instead, from the recorded positions and gammas (a tracker's path in its
    moving frame, :data:`TRACKERS`).
    """
    lay, out = LAYOUT[sim], past[0]
    s = Series(np.asarray(t, dtype=float))
    for v, i in lay["pf"].items():
        s.pf_error[v] = np.hypot(np.asarray(past[i]["s1_geo"]), np.asarray(past[i]["y1_geo"]))
    for v, (name, suffix) in FIXED_PATHS[sim].items() if paths is not None else ():
        s.pf_error[v] = _same_instant_pf_error(paths[name], out, suffix)
    if paths is not None:
        trackers, spec = TRACKERS.get(sim, ({}, ("xy",)))
        origin = _frame_origin(spec, paths, out, past) if trackers else (0.0, 0.0)
        for v, (name, suffix) in trackers.items():
            s.pf_error[v] = _same_instant_pf_error(paths[name], out, suffix, origin)
    for v, key in lay.get("gamma", {}).items():
        s.gamma[v] = np.asarray(out[key], dtype=float)
    if "circle" in lay:  # the virtual circle's gamma, a list of its own
        s.gamma["circle"] = np.asarray(past[lay["circle"]], dtype=float)
    s.networks = {net: list(members) for net, members in lay.get("networks", {}).items()}
    for net, members in lay.get("cpf", {}).items():
        s.networks[net] = list(members)
        s.broadcasts[net] = {m: [float(x) for x in past[i]["broadcasts"]] for m, i in members.items()}
    for name, (i, target) in lay.get("ekf", {}).items():
        s.filters[name] = np.hypot(np.asarray(past[i]["x"]) - out["x_" + target],
                                   np.asarray(past[i]["y"]) - out["y_" + target])
    for name, target in lay.get("ckf", {}).items():
        s.filters[name] = np.hypot(np.asarray(out["x_pred_" + target]) - out["x_" + target],
                                   np.asarray(out["y_pred_" + target]) - out["y_" + target])
    return s


def run_code(code: str | Path, scenario: str, seed: int = 0) -> dict[str, float | None]:
    """The figures of one run of the thesis code's simulation of ``scenario``.

    Args:
        code: a checkout of the thesis code (the folder holding ``Simulations``).
        scenario: one of :data:`SIMULATIONS`.
        seed: numpy's global seed before the run (the code draws its noise from it).
    """
    import matplotlib

    matplotlib.use("Agg")
    sim = SIMULATIONS[scenario]
    root = Path(code).resolve() / "Simulations"
    sys.path.insert(0, str(root))
    os.chdir(root)
    run = importlib.import_module(f"lib.{sim}.run")
    captured: dict = {}

    def keep(paths, num_points, total_time, resolution, t, past_values):
        captured["t"], captured["past"], captured["paths"] = t, past_values, paths

    run.plotting.plot = keep
    np.random.seed(seed)
    with contextlib.redirect_stdout(io.StringIO()):
        if inspect.signature(run.simulation).parameters:
            run.simulation("")
        else:
            run.simulation()
    return figures(code_series(sim, captured["t"], captured["past"], captured["paths"]))


def _run_code_job(job: tuple[str, str, int]) -> tuple[str, int, dict]:
    code, scenario, seed = job
    return scenario, seed, run_code(code, scenario, seed)


# --- this project's side ----------------------------------------------------------------------


def our_series(res) -> Series:
    """A run's series (a :class:`medusa_sim.sim.loop.RunResult` of a thesis scenario)."""
    from controllers.formation import AUVComm
    from medusa_sim.output.metrics import filter_errors

    c, setup = res.control, res.scenario.formation
    auv, asv = setup.vehicle_names()
    names = [*auv, *asv]
    s = Series(np.asarray(res.t_s, dtype=float))
    for j, v in enumerate(names):
        s.pf_error[v] = np.asarray(c.pf_error_m[:, j])
    if c.gamma is not None:
        for j, v in enumerate(names):
            s.gamma[v] = np.asarray(c.gamma[:, j])
    if len(auv) > 1 and setup.auv_network.comm is not AUVComm.NONE:
        s.networks["auv"] = list(auv)
        if setup.auv_network.comm is not AUVComm.CONTINUOUS:
            s.broadcasts["auv"] = _fired(s.t, c.broadcasts_auv, auv)
    if len(asv) > 1:
        s.networks["asv"] = list(asv)
        s.broadcasts["asv"] = _fired(s.t, c.broadcasts_asv, asv)
    if setup.cmfc is not None:
        s.gamma["circle"] = np.asarray(c.circle_gamma)
        members = ["circle", auv[setup.trackers.frame_auv]]
        s.networks["cmfc"] = members
        s.broadcasts["cmfc"] = _fired(s.t, c.broadcasts_cmfc, members)
    for kind in ("ekf", "ckf"):
        e = filter_errors(res, kind)
        if e is not None:
            for i, v in enumerate(auv):
                s.filters[f"{kind}/{v}"] = np.asarray(e[:, i])
    return s


def _fired(t: np.ndarray, fired: np.ndarray, members: Sequence[str]) -> dict[str, list[float]]:
    return {m: [float(x) for x in t[np.asarray(fired[:, j], dtype=bool)]] for j, m in enumerate(members)}


def our_figures(scenario: str, seed: int = 0, profile: str = "thesis-code") -> dict[str, float | None]:
    """The figures of our kinematic run of a thesis scenario under a profile."""
    from medusa_sim.sim import scenarios
    from medusa_sim.sim.scenario import simulate

    return figures(our_series(simulate(scenarios.get(scenario, seed=seed).with_profile(profile))))


def seeds_of(scenario: str, seeds: Sequence[int] = SEEDS) -> tuple[int, ...]:
    """The seeds a scenario is compared over (one, 0, when its runs draw no noise)."""
    return tuple(seeds) if scenario in NOISY else (0,)


def load(path: str | Path = DATA) -> dict:
    """The stored figures of the thesis code (:func:`main` writes them)."""
    return json.loads(Path(path).read_text())


def _seeds(text: str) -> tuple[int, ...]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += range(int(lo), int(hi or lo) + 1)
    return tuple(out)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the thesis code's simulations and store their figures (the module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m medusa_sim.tools.thesis_code_figures",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--code", required=True, help=f"a checkout of {REPOSITORY} at commit {COMMIT}")
    ap.add_argument("--out", default=str(DATA), help="the JSON file to write (kept entries are updated)")
    ap.add_argument("--scenarios", default=",".join(SIMULATIONS), help="comma-separated, of " + ", ".join(SIMULATIONS))
    ap.add_argument("--seeds", default="0-4", help="the noisy scenarios' seeds (e.g. 0-4 or 0,2)")
    ap.add_argument("--workers", type=int, default=2, help="code runs at a time")
    a = ap.parse_args(argv)
    names = [n for n in a.scenarios.split(",") if n]
    unknown = sorted(set(names) - set(SIMULATIONS))
    if unknown:
        ap.error(f"unknown scenarios {unknown}")
    out = Path(a.out)
    data = load(out) if out.exists() else {}
    data.update({"repository": REPOSITORY, "commit": COMMIT,
                 "command": "python -m medusa_sim.tools.thesis_code_figures --code CHECKOUT --out "
                            "tests/data/thesis_code_figures.json --seeds " + a.seeds,
                 "noisy": list(NOISY)})
    runs = data.setdefault("scenarios", {})
    code = str(Path(a.code).resolve())
    # the longest runs first, so that two workers finish together
    jobs = [(code, n, seed) for n in sorted(names, key=lambda n: n not in NOISY)
            for seed in seeds_of(n, _seeds(a.seeds))]
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as pool:
        for scenario, seed, figs in pool.map(_run_code_job, jobs):
            entry = runs.setdefault(scenario, {"simulation": f"Simulations/lib/{SIMULATIONS[scenario]}", "seeds": {}})
            entry["seeds"][str(seed)] = {k: (None if v is None or not math.isfinite(v) else round(v, 9))
                                         for k, v in figs.items()}
            print(f"{scenario} seed {seed}: {len(figs)} figures", flush=True)
            _write(out, data)
    return 0


def _write(out: Path, data: dict) -> None:
    """Store the figures (after each run, so that a long job keeps what it has)."""
    ordered = {**data, "scenarios": {n: data["scenarios"][n] for n in SIMULATIONS if n in data["scenarios"]}}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(ordered, indent=1) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())


# --- the comparison ---------------------------------------------------------------------------

#: How close a figure must be to the code's: within 10 % of it.
TOLERANCE = 0.10
#: Figures whose two values are both below these are at the floor of what either record
#: resolves, not a difference: a path-following distance (``pf/..._m``), 5 cm: which step a
#: position is paired with moves it by up to v dt, 0.04 m at 0.8 m/s (the codes record their
#: states at different points of a step, and their steady residuals are 0.3-3 mm on fixed paths,
#: 1-3 cm for trackers in a frame moving 0.01-0.025 m a step); a network's steady coordination
#: error (``coord/.../final``, ``.../rms_last_quarter``), 0.01: c0 of Table 4.1, the event trigger
#: does not act on a gap below it, so where it stays is where the last broadcasts left it.
FLOORS = {"pf/": 0.05, "coord/": 0.01}


#: Figures off by more than the tolerance, with the reason found in the thesis code (figure
#: names are matched as prefixes after the scenario; ``*`` matches any scenario).
EXPLAINED: dict[tuple[str, str], str] = {}
#: Figures off by more than the tolerance whose cause is not yet found in the code: what is seen
#: (shown in the table as "open"; they are the work left).
_EKF_TAIL = ("lower here in every run kept (0.067-0.113 m against the code's 0.082-0.165 m), while the mean and "
             "RMS of the same error agree within 10 %: the peaks are the error's growth over the 2 s between range "
             "sets (the constant-velocity prediction of a manoeuvring AUV), and the code's tail is the heavier "
             "(seed 1, last half: 99th percentile 0.072 m against 0.053-0.059 m here, median 0.017 m in both); "
             "there its AUVs 0 and 2 turn harder (99th percentile of the turn rate 0.015 and 0.020 rad/s against "
             "0.010 and 0.016 here; AUV 1, whose maximum agrees, 0.010 against 0.012)")
OPEN: dict[tuple[str, str], str] = {
    ("cmfc_filters", "ekf/auv0/max_last_half_m"): _EKF_TAIL,
    ("cmfc_filters", "ekf/auv2/max_last_half_m"): _EKF_TAIL,
    ("cmfc_filters", "pf/auv1/settle_0.1m_s"): "the AUVs navigate on their CKFs, so the distance to the target "
                                               "hovers about 0.1 m all run (the CKF's error: 0.04 m mean, 0.2 m "
                                               "max); its last crossing is late in both, at 884-990 s here and "
                                               "778-869 s in the code's four runs kept (ours 1.100 of the code's)",
}


def _floor(name: str) -> float:
    if name.startswith("pf/") and name.endswith("_m"):
        return FLOORS["pf/"]
    if name.startswith("coord/") and name.endswith(("/final", "/rms_last_quarter")):
        return FLOORS["coord/"]
    return 0.0


def explanation(scenario: str, name: str) -> str | None:
    """The named reason a figure differs, if there is one (:data:`EXPLAINED`)."""
    for (scen, prefix), why in EXPLAINED.items():
        if scen in ("*", scenario) and name.startswith(prefix):
            return why
    return None


def mean_over_seeds(per_seed: Sequence[dict]) -> dict[str, float | None]:
    """Each figure's mean over seeds (None where a seed has none)."""
    names = sorted(set().union(*per_seed))
    out: dict[str, float | None] = {}
    for n in names:
        values = [d.get(n) for d in per_seed]
        out[n] = None if any(v is None for v in values) else float(np.mean(values))
    return out


@dataclass(frozen=True)
class Row:
    """One figure of one scenario, the code's beside ours.

    Attributes:
        scenario, figure: where it is.
        code, ours: the values (noisy scenarios: the mean over seeds).
        code_seeds, ours_seeds: per seed (noisy scenarios; empty otherwise).
        verdict: "within 10 %", "both at the floor", "within 10 % of the threshold" (a settle
            time), "within the seeds' spread" (a noisy figure), "explained", "open" (a cause
            not yet found, :data:`OPEN`) or "differs".
        reason: the reason (explained) or the floor.
    """

    scenario: str
    figure: str
    code: float | None
    ours: float | None
    code_seeds: tuple[float | None, ...] = ()
    ours_seeds: tuple[float | None, ...] = ()
    verdict: str = ""
    reason: str = ""

    @property
    def ratio(self) -> float | None:
        if self.code is None or self.ours is None or self.code == 0:
            return None
        return self.ours / self.code

    @property
    def ok(self) -> bool:
        return self.verdict != "differs"


def _span(figs: dict, name: str) -> tuple[float, float] | None:
    """The settle times a threshold 10 % higher and lower give (None if one is missing)."""
    values = [figs.get(name), *(figs.get(f"{name}@{f}") for f in BRACKET)]
    return None if any(v is None for v in values) else (min(values), max(values))


def judge(scenario: str, name: str, code: float | None, ours: float | None,
          code_figs: dict | None = None, our_figs: dict | None = None) -> tuple[str, str]:
    """(verdict, reason) of one figure (``code_figs``, ``our_figs``: all the figures, for a
    settle time's brackets)."""
    floor = _floor(name)
    if code is None and ours is None:
        return "within 10 %", "neither reaches it"
    if code is not None and ours is not None:
        if abs(ours - code) <= TOLERANCE * abs(code):
            return "within 10 %", ""
        if max(abs(code), abs(ours)) < floor:
            return "both at the floor", f"both below {floor:g}"
    if "settle" in name and code_figs is not None and our_figs is not None:
        c, o = _span(code_figs, name), _span(our_figs, name)
        if c is not None and o is not None and c[0] <= o[1] and o[0] <= c[1]:
            return ("within 10 % of the threshold",
                    f"thresholds 10 % either side: code {c[0]:.4g}-{c[1]:.4g} s, ours {o[0]:.4g}-{o[1]:.4g} s")
    why = explanation(scenario, name)
    if why:
        return "explained", why
    seen = OPEN.get((scenario, name))
    return ("open", seen) if seen else ("differs", "")


#: A run is lost when one of its filters' mean error over the second half is above this
#: (medusa_sim.output.verdict.LOST_M): its EKF took the mirror of the two range circles'
#: crossings, which neither code's memoryless EKF recovers from (the thesis code's own seed 4 of
#: cmfc_filters; none of ours in seeds 0-9). A lost run is another mode, not noise about the same mean: the
#: noisy scenarios count the lost runs and average each figure over the runs that are not.
LOST_MEAN_M = 5.0


def lost(figs: dict) -> bool:
    """Whether a run is lost (:data:`LOST_MEAN_M`)."""
    return any(v is not None and v > LOST_MEAN_M for n, v in figs.items()
               if n.startswith(("ekf/", "ckf/")) and n.endswith("/mean_last_half_m"))


def _within_spread(name: str, code: list, ours: list, verdict: str) -> tuple[str, str]:
    """A noisy figure whose two means differ by less than twice the standard error of their
    difference (each mean's over its runs' spread: the runs' standard deviation / sqrt(n)) is
    within what the seeds resolve."""
    if any(v is None for v in (*code, *ours)) or min(len(code), len(ours)) < 2:
        return verdict, ""
    se = math.hypot(np.std(code, ddof=1) / math.sqrt(len(code)), np.std(ours, ddof=1) / math.sqrt(len(ours)))
    gap = abs(float(np.mean(ours)) - float(np.mean(code)))
    if gap <= 2.0 * se:
        return "within the seeds' spread", f"the means differ by {gap:.3g}, twice their standard error is {2 * se:.3g}"
    return verdict, ""


def compare(scenario: str, code_seeds: dict[str, dict], ours_seeds: dict[str, dict]) -> list[Row]:
    """The rows of one scenario: the code's figures (by seed) beside ours (by seed); a noisy
    scenario's are means over the seeds whose runs are not lost, and its first row counts the
    lost runs."""
    seeds = sorted(code_seeds, key=int)
    noisy = scenario in NOISY
    rows = []
    if noisy:
        kept_c = [s for s in seeds if not lost(code_seeds[s])] or seeds
        kept_o = [s for s in seeds if not lost(ours_seeds[s])] or seeds
        code = mean_over_seeds([code_seeds[s] for s in kept_c])
        ours = mean_over_seeds([ours_seeds[s] for s in kept_o])
        n_c, n_o = float(len(seeds) - len(kept_c)), float(len(seeds) - len(kept_o))
        lost_c = tuple(float(lost(code_seeds[s])) for s in seeds)
        lost_o = tuple(float(lost(ours_seeds[s])) for s in seeds)
        verdict, reason = judge(scenario, "lost_runs", n_c, n_o) if n_c else (
            ("within 10 %", "") if n_o == 0 else ("differs", ""))
        if verdict == "differs":  # each seed's run is lost or not: a count the seeds' spread judges
            verdict, reason = _within_spread("lost_runs", list(lost_c), list(lost_o), verdict)
        rows.append(Row(scenario, "lost_runs", n_c, n_o, lost_c, lost_o, verdict, reason))
    else:
        code, ours = code_seeds[seeds[0]], ours_seeds[seeds[0]]
    for name in (n for n in code if "@" not in n):
        verdict, reason = judge(scenario, name, code[name], ours.get(name), code, ours)
        if noisy and verdict == "differs":
            verdict, reason = _within_spread(name, [code_seeds[s].get(name) for s in kept_c],
                                             [ours_seeds[s].get(name) for s in kept_o], verdict)
        rows.append(Row(scenario, name, code[name], ours.get(name),
                        tuple(code_seeds[s].get(name) for s in seeds) if noisy else (),
                        tuple(ours_seeds[s].get(name) for s in seeds) if noisy else (), verdict, reason))
    return rows
