"""Physics regressions for your own design, in your own repository's pytest suite.

Installed with medusa-sim (the ``pytest11`` entry point ``medusa_sim``), this plugin gives a
``medusa`` fixture: build a scenario with your law or controller, run it on both plants and
assert on the verdicts and loop margins, which explain themselves when they fail::

    def test_my_los_survives_a_cross_current(medusa):
        r = medusa.validate("pf_line", law="my_los.py:LOS", current_ned=(0.0, 0.15), duration_s=200)
        r.assert_verdict("converged", mode="dynamic")
        r.assert_margin_deg(min=20)

A failure prints every vehicle's verdicts (with their figures) and margins, as
``medusa-sim validate`` does. Specs are relative to the test file's folder.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:  # the simulator is imported when a test first uses the fixture, not at pytest's start
    from medusa_sim.output.compare import Validation
    from medusa_sim.sim.loop import RunResult
    from medusa_sim.sim.scenario import Scenario


class Medusa:
    """What the ``medusa`` fixture gives a test: scenarios with your design, runs and
    validations (see the module docstring).

    Attributes:
        folder: what relative specs and scenario files are relative to (the test file's folder).
    """

    def __init__(self, folder: Path) -> None:
        """Args: folder: the test file's folder."""
        self.folder = folder

    def scenario(self, scenario: str | Scenario, *, law: str | None = None, law_args: dict | None = None,
                 controller: str | None = None, controller_args: dict | None = None,
                 current_ned: tuple[float, float] | None = None, duration_s: float | None = None,
                 seed: int | None = None, keys: dict[str, Any] | None = None) -> Scenario:
        """A scenario with your design on it.

        Args:
            scenario: a registry name, a scenario file (relative to the test's folder) or a
                :class:`Scenario`.
            law: every AUV's law: a built-in name or a spec (``file.py:Class``).
            law_args: that law's arguments.
            controller: a plug-in controller's spec, driving every vehicle.
            controller_args: its constructor's arguments.
            current_ned: a constant current (North, East) [m/s].
            duration_s: the run's length [s].
            seed: the run's seed.
            keys: any other scenario-file keys ({"auv[1].speed_mps": 0.4}).
        """
        from medusa_sim.sim.config import apply_overrides, load
        from medusa_sim.sim.run_settings import CurrentSetup

        if isinstance(scenario, str):
            path = self.folder / scenario
            scenario = load(str(path) if scenario.endswith(".toml") else scenario)
        sc = apply_overrides(scenario, duration_s=duration_s, seed=seed,
                             pf_law=self._spec(law) if law is not None else None,
                             controller=self._spec(controller) if controller is not None else None,
                             controller_args=controller_args)
        extra = dict(keys or {})
        if law_args:
            extra |= {f"auv[*].law_args.{k}": v for k, v in law_args.items()}
        if current_ned is not None:
            north, east = current_ned
            sc = sc.with_overrides(current=CurrentSetup(speed_mps=math.hypot(north, east),
                                                        direction_deg=math.degrees(math.atan2(east, north))))
        return sc.with_keys(extra) if extra else sc

    def _spec(self, spec: str) -> str:
        from medusa_sim.sim.plugins import is_spec, resolve

        return resolve(spec, self.folder) if is_spec(spec) else spec

    def run(self, scenario: str | Scenario, mode: str = "dynamic", **design: Any) -> RunResult:
        """One run of :meth:`scenario` (same arguments) on a plant."""
        from medusa_sim.sim.scenario import simulate

        return simulate(self.scenario(scenario, **design), mode)

    def validate(self, scenario: str | Scenario, **design: Any) -> Validation:
        """:meth:`scenario` (same arguments) run on both plants and judged
        (:class:`medusa_sim.output.compare.Validation`: ``assert_verdict``,
        ``assert_margin_deg``, ``explain``)."""
        from medusa_sim.output.compare import validation

        return validation(self.scenario(scenario, **design))


@pytest.fixture(scope="module")
def medusa(request: pytest.FixtureRequest) -> Medusa:
    """Scenarios with your design, runs and validations (:class:`Medusa`); module-scoped, so a
    module's own fixture can share one validation between its tests."""
    return Medusa(Path(request.path).parent)
