"""Telemetry channels a controller or a plug-in law declares: recorded as computed, landing in
trajectory.csv, metrics.json and the Rerun log, and refused, on one line naming the vehicle, the
channel and the time, when undeclared, missing or not finite."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from controllers.errors import ConfigError
from controllers.formation import FormationController
from controllers.interface import Commands
from medusa_sim.output.outputs import write_run
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get

ROOT = Path(__file__).resolve().parents[1]
LAW = f"{ROOT / 'medusa_sim' / 'examples' / 'my_law.py'}:CourseLOS"
LOOKAHEAD_M = 4.0


def _los_run(duration_s: float = 40.0):
    sc = get("pf_line", duration_s=duration_s).with_keys({"auv[*].law": LAW,
                                                         "auv[*].law_args": {"lookahead_m": LOOKAHEAD_M}})
    return simulate(sc, "kinematic")


def test_a_laws_channel_is_what_it_computed_from_the_pose():
    """pf_line's path is the line through (0, 0) heading North, so the cross-track error in its
    Serret-Frenet frame is the East coordinate y1 = y_m, and CourseLOS's line-of-sight angle is
    atan(-y_m / lookahead). The kinematic plant feeds the law the true pose (no sensor noise in
    pf_line), so the channel equals it to rounding (1e-12 rad)."""
    res = _los_run()
    assert res.channel_units == {"los_angle_rad": "rad", "course_error_rad": "rad"}
    los = res.channels["los_angle_rad"][:, 0]
    np.testing.assert_allclose(los, np.arctan(-res.pose_ned[:, 0, 1] / LOOKAHEAD_M), rtol=0, atol=1e-12)
    # the course error is what the law turns into its rate command, k = 1 /s, clipped at 0.5 rad/s
    np.testing.assert_allclose(np.clip(res.channels["course_error_rad"][:, 0], -0.5, 0.5),
                               res.yaw_rate_cmd_radps[:, 0], rtol=0, atol=1e-12)


def test_channels_land_in_the_csv_the_metrics_and_the_rerun_log(tmp_path):
    res = _los_run()
    write_run(res, tmp_path / "run")
    table = np.genfromtxt(tmp_path / "run" / "trajectory.csv", delimiter=",", names=True, dtype=None, encoding="utf8")
    los = res.channels["los_angle_rad"][:, 0]
    np.testing.assert_array_equal(table["los_angle_rad"], los)  # the shortest form that reads back exactly
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())["telemetry"]["los_angle_rad"]
    assert m["unit"] == "rad"
    assert m["vehicles"]["auv0"] == {"mean": float(np.mean(los)), "min": float(np.min(los)),
                                     "max": float(np.max(los)), "final": float(los[-1])}
    reader = RrdReader(tmp_path / "run" / "run.rrd")
    logged = {}
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        rb = chunk.to_record_batch()
        if "Scalars:scalars" in rb.schema.names:
            logged.setdefault(chunk.entity_path, []).extend(x[0] for x in rb.column("Scalars:scalars").to_pylist())
    np.testing.assert_array_equal(logged["/plots/telemetry/los_angle_rad/auv0"], los)
    origins = [rb.column("ViewBlueprint:space_origin").to_pylist()[-1][0]
               for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks()
               if "ViewBlueprint:space_origin" in (rb := chunk.to_record_batch()).schema.names]
    assert origins.count("/plots/telemetry") == 1


class _Straight:
    """A controller of every vehicle: constant surge and turn rate, and one channel per vehicle
    whose values the test chooses (``bad_at_s``: from then on, ``bad`` is returned)."""

    channels = (("probe_m", "m"),)

    def __init__(self, bad=None, bad_at_s: float = math.inf, extra: bool = False) -> None:
        self.bad, self.bad_at_s, self.extra = bad, bad_at_s, extra

    def reset(self, vehicles, dt_s, first) -> None:
        self.n = len(vehicles)

    def step(self, t_s, m) -> Commands:
        values = {"probe_m": m.pose_ned[:, 0].copy()}
        if t_s >= self.bad_at_s:
            values = {"probe_m": self.bad} if not self.extra else values | {"other_rad": 0.0}
        return Commands.of([0.5] * self.n, [0.0] * self.n, channels=values)


def test_a_controllers_channel_is_recorded_per_vehicle():
    res = simulate(get("pf_line", duration_s=5.0), "kinematic", controller=_Straight())
    np.testing.assert_array_equal(res.channels["probe_m"], res.pose_ned[:, :, 0])
    assert res.channel_units == {"probe_m": "m"}


@pytest.mark.parametrize(("controller", "message"), [
    (_Straight(bad=[math.nan], bad_at_s=1.0), "at t = 1.000 s: channel 'probe_m' of vehicle 'auv0' is nan"),
    (_Straight(bad=[1.0, 2.0], bad_at_s=0.5), "at t = 0.500 s: channel 'probe_m' has shape (2,)"),
    (_Straight(bad_at_s=2.0, extra=True), "at t = 2.000 s: channel 'other_rad' is not declared"),
])
def test_a_bad_channel_value_is_one_line_naming_it(controller, message):
    """At a 0.1 s control period, the first bad step is the one at the time the message names."""
    with pytest.raises(ConfigError) as err:
        simulate(get("pf_line", duration_s=5.0), "kinematic", controller=controller, control_period_s=0.1)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_bad_declaration_is_refused_before_the_first_step():
    class Clash(_Straight):
        channels = (("x_m", "m"),)  # trajectory.csv's own column

    class Unitless(_Straight):
        channels = (("probe_m", ""),)

    with pytest.raises(ConfigError, match=re.escape("'x_m' would replace trajectory.csv's own column")):
        simulate(get("pf_line", duration_s=1.0), "kinematic", controller=Clash())
    with pytest.raises(ConfigError, match="unit ''"):
        simulate(get("pf_line", duration_s=1.0), "kinematic", controller=Unitless())


def test_a_law_that_declares_a_channel_and_returns_none_names_its_auv():
    """A law without its values: the formation names the law and its AUV."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("my_law_for_test", ROOT / "medusa_sim" / "examples" / "my_law.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)

    class Silent(module.CourseLOS):
        def step(self, *args, **kwargs):
            return super().step(*args, **kwargs)._replace(channels=None)

    sc = get("pf_line", duration_s=2.0)
    law = Silent(sc.formation.auv[0].geometry, speed_mps=0.8)
    with pytest.raises(ConfigError, match=r"law 'Silent' of auv0 at t = 0.000 s: channel 'los_angle_rad' is declared "
                                          "but the step returned no value"):
        simulate(sc, "kinematic", controller=FormationController(sc.formation, laws=[law]))
