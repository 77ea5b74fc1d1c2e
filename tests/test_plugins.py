"""A researcher's own law or controller, named by a spec, through the commands and the records."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from controllers.paths import Line
from medusa_sim.cli import main
from medusa_sim.errors import ConfigError
from medusa_sim.output.metrics import compute
from medusa_sim.sim import plugins
from medusa_sim.sim.config import apply_overrides, load_file
from medusa_sim.sim.margins import linearise, linearise_law, scenario_margins
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get

EXAMPLES = Path(__file__).resolve().parents[1] / "medusa_sim" / "examples"
LAW = f"{EXAMPLES / 'my_law.py'}:CourseLOS"
CONTROLLER = f"{EXAMPLES / 'own_controller.py'}:WaypointLOS"


def test_a_plug_in_law_follows_the_path_in_the_thesis_stack():
    """--pf-law FILE.py:Class puts the user's law on every AUV: on pf_line (5 m off, heading 30
    deg) CourseLOS (lookahead LOS, Eq. 3.9, with a proportional course loop) converges, its
    cross-track distance over the last quarter below 2 cm, and the metrics name it."""
    plug = apply_overrides(get("pf_line", duration_s=120.0), pf_law=LAW)
    assert [a.law for a in plug.formation.auv] == [LAW]
    m = compute(simulate(plug))
    assert m["laws"] == {"auv0": LAW} and m["plugins"]["auv0"]["file"] == str(EXAMPLES / "my_law.py")
    mine = m["vehicles"]["auv0"]
    assert mine["verdict"] == "converged" and mine["cross_track_rms_last_quarter_m"] < 0.02


def test_margins_of_a_plug_in_law_come_from_its_own_step():
    """The numerical linearisation reads the law's step, whatever it is: CourseLOS's command
    near the path is omega = k (atan(-y1/Delta) - theta), so k_theta = k and k_y = k / Delta,
    to the central difference's O(eps^2); its scenario margins are computed like a built-in's."""
    from medusa_sim.examples.my_law import CourseLOS

    k_theta, k_y = linearise(lambda path: CourseLOS(path, 0.8, 500.0, lookahead_m=4.0, k=0.7), 0.8)
    assert k_theta == pytest.approx(0.7, rel=1e-6) and k_y == pytest.approx(0.7 / 4.0, rel=1e-6)
    plug = apply_overrides(get("pf_line"), pf_law=LAW)
    assert math.isfinite(scenario_margins(plug, "dynamic")["auv0"].phase_margin_deg)


def test_linearising_a_built_in_law_is_unchanged_by_the_plug_in_door():
    """Table 3.1's Lapierre at 0.8 m/s: the same (k_theta, k_y) through both functions."""
    from controllers.pf import LawSpec

    spec = LawSpec.of("lapierre")
    direct = linearise_law(spec, 0.8)
    assert linearise(lambda path: spec.build(path, 0.8, 500.0), 0.8) == direct


def test_a_plug_in_controller_runs_from_the_command_line_and_is_named_in_the_records(tmp_path):
    """--controller SPEC with --controller-arg: the run's metrics name the spec and its file's
    SHA-256, the laws of the stack it replaced are not claimed, and the scenario file written
    beside the run holds the controller and reruns it."""
    out = tmp_path / "run"
    assert main(["--quiet", "run", "pf_line", "--duration", "40", "--no-rrd", "--controller", CONTROLLER,
                 "--controller-arg", "a=[0, 0]", "--controller-arg", "b=[300, 0]", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller"] == CONTROLLER and m["laws"] == {}
    assert m["plugins"]["controller"]["sha256"] == plugins.load_class(CONTROLLER, "controller")[1].sha256
    assert load_file(out / "scenario.toml").controller.args == {"a": [0, 0], "b": [300, 0]}


def test_a_scenario_file_names_its_plug_ins_relative_to_itself(tmp_path, monkeypatch):
    """A file's ``law = "my_law.py:CourseLOS"`` is found next to the file, whatever the working
    folder; the law's arguments reach its constructor."""
    shutil.copy(EXAMPLES / "my_law.py", tmp_path / "my_law.py")
    (tmp_path / "s.toml").write_text('base = "pf_line"\nduration_s = 60\n[[auv]]\nstart = [0.0, -5.0, 0.0]\n'
                                     'speed_mps = 0.8\nlaw = "my_law.py:CourseLOS"\nlaw_args = { lookahead_m = 3.0 }\n'
                                     'path = { type = "line", start = [0.0, 0.0], length_m = 300.0 }\n')
    monkeypatch.chdir(EXAMPLES.parent)
    sc = load_file(tmp_path / "s.toml")
    assert sc.formation.auv[0].law == f"{tmp_path / 'my_law.py'}:CourseLOS"
    law = sc.auv_laws()[0]
    assert law.lookahead_m == 3.0 and law.path.length == 300.0


@pytest.mark.parametrize(("argv", "message"), [
    (["--pf-law", "nosuch.py:X"], "no file"),
    (["--pf-law", f"{EXAMPLES / 'my_law.py'}:Nope"], "has no class 'Nope' (its classes: CourseLOS)"),
    (["--pf-law", "json:JSONDecoder"], "TypeError"),  # a class that is not a law: its constructor refuses the path
    (["--set", "auv[0].law_args={k = -1}", "--pf-law", LAW], "must be > 0"),
    (["--controller", "not.a.module:X"], "importing not.a.module failed"),
    (["--controller-arg", "a=1"], "no plug-in controller"),
])
def test_a_bad_plug_in_is_one_line_naming_it_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "o"
    assert main(["run", "pf_line", "--duration", "5", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_a_step_that_raises_names_the_plug_in_and_the_time(tmp_path):
    """A controller whose step raises at 2 s: a PluginError naming the spec and t = 2.000 s."""
    (tmp_path / "bad.py").write_text(
        "from controllers.interface import Commands\n"
        "class Bad:\n"
        "    def reset(self, vehicles, dt_s, first):\n        self.n = len(vehicles)\n"
        "    def step(self, t_s, m):\n"
        "        if t_s >= 2.0:\n            raise RuntimeError('lost the plot')\n"
        "        return Commands.of([0.5] * self.n, [0.0] * self.n)\n")
    sc = get("pf_line", duration_s=5.0).with_keys({"controller.spec": f"{tmp_path / 'bad.py'}:Bad"})
    with pytest.raises(ConfigError, match=r"bad\.py:Bad' at t = 2\.0\d\d s: step raised RuntimeError: lost the plot"):
        simulate(sc, "kinematic", control_period_s=0.1)


def test_sweeps_reach_a_plug_in_law_arguments():
    """``--param auv[*].law_args.lookahead_m=2,6`` builds each point with its lookahead."""
    from medusa_sim.output.sweep import grid_scenarios, parse_param

    base = apply_overrides(get("pf_line"), pf_law=LAW)
    grid = grid_scenarios(base, [parse_param("auv[*].law_args.lookahead_m=2,6")], "pf_line")
    assert [sc.auv_laws()[0].lookahead_m for _, sc in grid] == [2, 6]


def test_a_law_on_a_line_is_built_with_the_path_and_speed():
    from medusa_sim.examples.my_law import CourseLOS

    law, origin = plugins.build(LAW, "law", Line((0.0, 0.0), 0.0, 100.0), speed_mps=0.5, s0_m=0.0)
    assert type(law).__name__ == CourseLOS.__name__ and law.path.length == 100.0  # the file's own module
    assert origin.file == str(EXAMPLES / "my_law.py") and len(origin.sha256) == 64


@pytest.mark.parametrize("command", ["sweep", "campaign"])
def test_a_point_whose_law_does_not_take_its_argument_is_refused_before_any_run(tmp_path, capsys, command):
    """A misspelt law argument on a sweep's or campaign's axis names the point, the law and the
    argument, exit 2, before any run and before the folder exists (its constructor's signature
    is checked, the law is not built)."""
    out, toml = tmp_path / "o", tmp_path / "mine.toml"
    toml.write_text(f'base = "pf_line"\n[[auv]]\nstart = [0.0, -5.0, 0.0]\nspeed_mps = 0.8\nlaw = "{LAW}"\n'
                    'path = { type = "line", start = [0.0, 0.0], heading_deg = 0.0, length_m = 300.0 }\n')
    argv = [command, str(toml), "--mode", "kinematic", "--duration", "5",
            "--param", "auv[*].law_args.lookahed_m=2,4", "--out", str(out)]
    assert main(argv + (["--seeds", "0:2", "--jobs", "1"] if command == "campaign" else ["--jobs", "1"])) == 2
    err = capsys.readouterr().err
    assert "point {'auv[*].law_args.lookahed_m': 2}" in err and "unexpected keyword argument 'lookahed_m'" in err, err
    assert not out.exists()


def test_a_law_file_imports_the_modules_beside_it(tmp_path, monkeypatch):
    """A plug-in file may import a module of its own folder (a researcher's code in several
    files); the folder is on the import path only while the file imports."""
    import sys

    (tmp_path / "helpers_for_my_law.py").write_text("LOOKAHEAD_M = 4.0\n")
    (tmp_path / "split_law.py").write_text(
        "from helpers_for_my_law import LOOKAHEAD_M\n"
        "from medusa_sim.examples.my_law import CourseLOS\n\n\n"
        "class SplitLOS(CourseLOS):\n"
        "    def __init__(self, path, speed_mps, s0_m=0.0):\n"
        "        super().__init__(path, speed_mps, s0_m, lookahead_m=LOOKAHEAD_M)\n")
    before = list(sys.path)
    law, _ = plugins.build(f"{tmp_path / 'split_law.py'}:SplitLOS", "law", Line((0.0, 0.0), 0.0, 100.0),
                           speed_mps=0.8)
    assert law.lookahead_m == 4.0 and sys.path == before
    sys.modules.pop("helpers_for_my_law", None)


def test_a_copy_of_a_plug_in_file_is_its_own_plug_in(tmp_path):
    """The same law file copied elsewhere is another plug-in: its records name the copy's file,
    and the original's name the original (a cache keyed by content alone once gave the
    original the copy's path, depending on which the process imported first)."""
    copy = tmp_path / "my_law.py"
    shutil.copy(EXAMPLES / "my_law.py", copy)
    line = Line((0.0, 0.0), 0.0, 100.0)
    _, first = plugins.build(f"{copy}:CourseLOS", "law", line, speed_mps=0.8)
    _, second = plugins.build(LAW, "law", line, speed_mps=0.8)
    assert first.file == str(copy.resolve()) and second.file == str((EXAMPLES / "my_law.py").resolve())
    assert first.sha256 == second.sha256


def test_a_whole_controller_without_its_linearisation_has_no_margins_and_says_why(tmp_path, capsys):
    """A whole plug-in controller runs its own laws, which the loop model cannot see: without a
    linearise(scenario, auv_index) method validate gives it no margins and no probe and says how
    to have them (it once gave the scenario's unused built-in law's margins: pf_line's Lapierre,
    2.2 deg, for a waypoint LOS that never runs it)."""
    from medusa_sim.sim.margins import NO_MARGINS_WHY, probe

    argv = ["--controller", f"{EXAMPLES / 'own_controller.py'}:WaypointLOS", "--controller-arg", "a=[0.0, 0.0]",
            "--controller-arg", "b=[300.0, 0.0]"]
    sc = apply_overrides(get("pf_line", duration_s=20.0), controller=argv[1],
                         controller_args={"a": [0.0, 0.0], "b": [300.0, 0.0]})
    assert scenario_margins(sc, "dynamic") == {} and scenario_margins(sc, "kinematic") == {}
    assert probe(sc) == {}
    assert main(["--quiet", "validate", "pf_line", "--duration", "20", *argv, "--out", str(tmp_path / "v")]) == 0
    out = capsys.readouterr().out
    assert NO_MARGINS_WHY in out and " | - | " in out


def test_the_continuous_reference_gives_a_whole_controller_no_margins_either():
    """The continuous reference model (an explicit form) treats a whole controller without its
    linearisation as the exact model does: no margins, not those of a law it does not run."""
    from medusa_sim.sim.margins import SIMPLE_FORM

    sc = apply_overrides(get("pf_line", duration_s=20.0), controller=f"{EXAMPLES / 'own_controller.py'}:WaypointLOS",
                         controller_args={"a": [0.0, 0.0], "b": [300.0, 0.0]})
    assert scenario_margins(sc, "dynamic", form=SIMPLE_FORM) == {}
    assert scenario_margins(get("pf_line"), "dynamic", form=SIMPLE_FORM)  # the thesis's stack has them
