"""The benchmark's task set: the frozen file ``v1.toml`` read into :class:`Suite`, its digests,
its tasks registered as scenarios (``bench_v1_NAME``), and the design under test applied to them.

A task is a registry scenario with scenario-file keys set on it, a settling time, and the figures
it is scored on (:mod:`medusa_sim.bench.score`). The file is the one place for every number of
the benchmark; :data:`V1_DEFINITION_SHA256` is its parsed content's digest, checked whenever the
version is loaded, so a changed file cannot pass for v1. :data:`V1_SCENARIOS_SHA256` is the digest
of the scenarios the tasks build (their full tables), recorded so that a change elsewhere (a
registry scenario a task starts from, a default of the scenario records) is seen by the test that
compares them.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from typing import Any

from controllers.errors import ConfigError
from medusa_sim.sim import schema
from medusa_sim.sim.scenario import Scenario

#: The version this package scores.
VERSION = "medusa-bench v1"
#: The frozen file of v1, in this package.
V1_FILE = "v1.toml"
#: SHA-256 of v1.toml's parsed content as canonical JSON (:func:`definition_sha256`).
V1_DEFINITION_SHA256 = "198a594c5e721bd6c6f1dc7e8e0d446bc7349a7c122d945b4326c831d9cfcd16"
#: SHA-256 of the scenario tables v1's tasks build (:meth:`Suite.scenarios_sha256`).
V1_SCENARIOS_SHA256 = "6ae1fddfa7d10d04c7441dfc7a5301ffc316dae717f9fca6e8b4ed35dd633d88"
#: The prefix of the tasks' registered scenario names.
SCENARIO_PREFIX = "bench_v1_"


@dataclass(frozen=True)
class Task:
    """One task: a scenario and how it is scored.

    Attributes:
        name: its name in the suite.
        title: one line.
        why: what it tests, one line.
        base: the registry scenario it starts from.
        keys: scenario-file keys set on the base (duration included).
        settle_s: the figures are taken from this time on [s].
        figures: the names of the figures it is scored on (:data:`medusa_sim.bench.score.FIGURES`).
    """

    name: str
    title: str
    why: str
    base: str
    keys: dict[str, Any]
    settle_s: float
    figures: tuple[str, ...]

    def scenario(self, duration_s: float | None = None) -> Scenario:
        """The task's scenario, named ``bench_v1_NAME`` (``duration_s``: cut to that length, for a
        reduced suite)."""
        from medusa_sim.sim.scenarios import get

        keys = dict(self.keys) | {"name": SCENARIO_PREFIX + self.name}
        if duration_s is not None:
            keys["duration_s"] = duration_s
        return get(self.base).with_keys(keys, f"{VERSION} task {self.name}")


@dataclass(frozen=True)
class Suite:
    """A version's tasks and its scoring constants (what ``v1.toml`` holds).

    Attributes:
        version: e.g. "medusa-bench v1".
        mode: the plant every task runs on.
        seeds: every task's seeds.
        tasks: {name: task}, in the file's order.
        run_time_limit_s: a run's wall-clock limit [s].
        score_cap: the most a normalised figure counts.
        max_filter_lost_s: a filter lost longer than this after the settling time fails the run [s].
        diverged_min_m: a vehicle judged diverged fails the run when it was farther than this
            from its path in the run's last quarter [m].
        floors: {figure: its floor}, added to both values before their ratio.
        bootstrap_resamples: resamples of the seeds for the 95 % intervals.
        bootstrap_seed: their generator's seed.
        durations_s: {task: duration} that replace the tasks' own (a reduced suite; empty for v1).
        definition_sha256: the digest of what it was read from.
    """

    version: str
    mode: str
    seeds: tuple[int, ...]
    tasks: dict[str, Task]
    run_time_limit_s: float
    score_cap: float
    max_filter_lost_s: float
    diverged_min_m: float
    floors: dict[str, float]
    bootstrap_resamples: int
    bootstrap_seed: int
    durations_s: dict[str, float] = field(default_factory=dict)
    definition_sha256: str = ""

    @property
    def is_reduced(self) -> bool:
        """True when it is not the frozen version as it stands (tasks cut or seeds changed)."""
        return bool(self.durations_s) or self.definition_sha256 != V1_DEFINITION_SHA256

    def scenario(self, name: str) -> Scenario:
        """Task ``name``'s scenario as this suite runs it."""
        return self.tasks[name].scenario(self.durations_s.get(name))

    def settle_s(self) -> dict[str, float]:
        """{registered scenario name: its task's settling time [s]} (what the figures read)."""
        return {SCENARIO_PREFIX + n: t.settle_s for n, t in self.tasks.items()}

    def select(self, names: list[str] | None) -> Suite:
        """The suite with only the tasks ``names`` (None: all), in the suite's order.

        Raises:
            ConfigError: an unknown task, naming it and the known ones.
        """
        if names is None:
            return self
        unknown = [n for n in names if n not in self.tasks]
        if unknown:
            raise ConfigError(f"--tasks: unknown task {unknown[0]!r} in {self.version}; known: "
                              f"{', '.join(self.tasks)}")
        if not names:
            raise ConfigError("--tasks: give at least one task")
        kept = {n: t for n, t in self.tasks.items() if n in names}
        if len(kept) == len(self.tasks):
            return self
        return replace(self, tasks=kept, definition_sha256=self.definition_sha256 + "+tasks")

    def reduced(self, tasks: list[str], seeds: list[int], durations_s: dict[str, float],
                settle_s: dict[str, float] | None = None) -> Suite:
        """A smaller suite for tests and previews: some tasks, some seeds, shorter runs (and their
        settling times, where given). Its score cards say so (``reduced``) and are scored against
        the reference run on the same suite."""
        suite = self.select(tasks)
        settle = settle_s or {}
        kept = {n: replace(t, settle_s=settle.get(n, t.settle_s)) for n, t in suite.tasks.items()}
        return replace(suite, tasks=kept, seeds=tuple(seeds), durations_s=dict(durations_s),
                       definition_sha256=suite.definition_sha256 + "+reduced")

    def with_seeds(self, seeds: list[int]) -> Suite:
        """The suite on some of its seeds only, the runs as frozen (so the stored reference still
        applies); its score cards say they are reduced."""
        unknown = [s for s in seeds if s not in self.seeds]
        if unknown or not seeds:
            raise ConfigError(f"seeds {seeds}: need some of {self.version}'s seeds {list(self.seeds)}")
        return replace(self, seeds=tuple(seeds), definition_sha256=self.definition_sha256.split("+")[0] + "+seeds")

    @property
    def frozen_runs(self) -> bool:
        """True when every run is as the version freezes it (tasks and seeds may be fewer): the
        stored reference's figures then apply."""
        return not self.durations_s and "+reduced" not in self.definition_sha256

    def scenarios_sha256(self) -> str:
        """SHA-256 of every task's scenario as the keys it sets away from the schema's defaults
        (canonical JSON, in order): a change to a scenario the tasks start from changes it; a
        field added to the schema later, at a default that keeps the old behaviour, does not
        (:func:`medusa_sim.sim.schema.changed_table`). What the defaults do is held by the
        reference's stored figures, which a fresh reference run must reproduce."""
        tables = {n: schema.changed_table(self.scenario(n)) for n in self.tasks}  # unbounded: Infinity
        return hashlib.sha256(json.dumps(tables, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def canonical(data: Any) -> str:
    """JSON text with sorted keys and no spaces: the form the digests are taken of."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def definition_sha256(document: dict) -> str:
    """SHA-256 of a parsed version file as canonical JSON (its comments and layout do not count)."""
    return hashlib.sha256(canonical(document).encode()).hexdigest()


def read_document(document: dict, where: str) -> Suite:
    """A suite from a parsed version file.

    Raises:
        ConfigError: a missing or malformed entry, naming it.
    """
    try:
        tasks = {name: Task(name, t["title"], t["why"], t["base"], dict(t["set"]), float(t["settle_s"]),
                            tuple(t["figures"]))
                 for name, t in document["tasks"].items()}
        suite = Suite(document["version"], document["mode"], tuple(int(s) for s in document["seeds"]), tasks,
                      float(document["run_time_limit_s"]), float(document["score_cap"]),
                      float(document["max_filter_lost_s"]), float(document["diverged_min_m"]),
                      {k: float(v) for k, v in document["floors"].items()},
                      int(document["bootstrap_resamples"]), int(document["bootstrap_seed"]),
                      definition_sha256=definition_sha256(document))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: malformed version file ({type(exc).__name__}: {exc})") from None
    from medusa_sim.bench.score import FIGURES

    for task in tasks.values():
        for name in task.figures:
            if name not in FIGURES or name not in suite.floors:
                raise ConfigError(f"{where}: task {task.name}: figure {name!r} is not a known figure with a floor")
    return suite


def v1_document() -> dict:
    """v1.toml, parsed."""
    return tomllib.loads(resources.files("medusa_sim.bench").joinpath(V1_FILE).read_text(encoding="utf-8"))


def load(version: str = VERSION) -> Suite:
    """The frozen suite of ``version``.

    Raises:
        ConfigError: an unknown version, or a v1.toml whose content no longer hashes to
            :data:`V1_DEFINITION_SHA256` (a changed task set is a new version).
    """
    if version not in (VERSION, "v1", "1"):
        raise ConfigError(f"--bench-version {version!r}: unknown benchmark version; known: {VERSION}")
    document = v1_document()
    suite = read_document(document, V1_FILE)
    if suite.definition_sha256 != V1_DEFINITION_SHA256:
        raise ConfigError(f"{V1_FILE}: its content hashes to {suite.definition_sha256}, not v1's recorded "
                          f"{V1_DEFINITION_SHA256}: a changed task set is a new version (v2), in a file of its own")
    return suite


def _register() -> None:
    """Register every v1 task as a scenario ``bench_v1_NAME`` (its docstring the task's title and
    why), without the digest check (the registry must load even while the file is being edited)."""
    from medusa_sim.sim.scenarios import register

    suite = read_document(v1_document(), V1_FILE)
    for name, task in suite.tasks.items():
        def factory(task: Task = task) -> Scenario:
            return task.scenario()

        factory.__doc__ = (f"{VERSION} task {name}: {task.title}; {task.why} (docs/benchmark.md). "
                           f"Starts from {task.base}; {task.keys['duration_s']:g} s, scored from "
                           f"{task.settle_s:g} s on.")
        register(SCENARIO_PREFIX + name)(factory)
