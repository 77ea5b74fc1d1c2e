"""The scenario schema: one set of typed records read from TOML, the command line, sweep and
campaign keys, and written back, with every value checked against its field's range."""

from __future__ import annotations

import math
import tomllib
import typing
from dataclasses import fields, is_dataclass
from pathlib import Path

import pytest
import tomli_w

from controllers.fields import meta_of
from controllers.formation import AUVComm, AUVNetwork, FormationSetup
from controllers.pf import LapierreParams
from medusa_sim.errors import ConfigError
from medusa_sim.output.sweep import Param, grid_scenarios, map_axes, parse_param
from medusa_sim.sim import config, schema
from medusa_sim.sim.scenario import Scenario
from medusa_sim.sim.scenarios import get, names

DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenario-file.md"


@pytest.mark.parametrize("name", names())
def test_every_registry_scenario_round_trips_through_its_table(name):
    """A scenario written as a table and read back is the same scenario (records compare by
    value), through TOML text too (what a run folder's scenario.toml holds)."""
    sc = get(name)
    table = sc.to_table()
    assert sc.with_table(table) == sc
    assert config.from_document(tomllib.loads(tomli_w.dumps(table)), "scenario.toml") == sc


def test_the_reference_page_is_the_records():
    """docs/scenario-file.md is what the records say. Regenerate it with
    ``python -m medusa_sim.sim.config --reference docs/scenario-file.md``."""
    assert DOCS.read_text() == config.reference_page()


def _records(cls, seen):
    """Every record reachable from ``cls`` (through unions, tuples and Optional)."""
    if cls in seen:
        return
    seen.add(cls)
    for f in fields(cls):
        for tp in _types_in(typing.get_type_hints(cls)[f.name]):
            if is_dataclass(tp):
                _records(tp, seen)


def _types_in(tp):
    args = typing.get_args(tp)
    return [tp] if not args else [t for a in args for t in _types_in(a)]


def test_every_key_of_the_scenario_file_is_described():
    """Each field a scenario file can set carries a one-line description, and each number a
    unit (a gain without one says so: "1"): the reference page and the messages are written
    from them, so a field without them would be a key no user can read about."""
    records: set[type] = set()
    _records(Scenario, records)
    missing = []
    for cls in records:
        for f in schema.schema_fields(cls):
            meta = meta_of(f)
            if not meta.doc:
                missing.append(f"{cls.__name__}.{f.name}")
    assert not missing, missing
    assert len(records) > 20  # the walk reached the nested records (paths, triggers, filters, ...)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("current.speed_mps", 20, "current.speed_mps = 20: expected 0 <= speed_mps <= 3 m/s"),
    ("auv[1].speed_mps", -0.1, "auv[1].speed_mps = -0.1: expected 0 < speed_mps <= 5 m/s"),
    ("comms.loss", 1.5, "comms.loss = 1.5: expected 0 <= loss <= 1"),
    ("auv[0].path.radius_m", 0, "auv[0].path.radius_m = 0: expected 0 < radius_m m"),
    ("duration_s", math.nan, "duration_s = nan"),
    ("auv[7].speed_mps", 0.3, "auv[7]"),
    ("auv[0].sped_mps", 0.3, "sped_mps"),
    ("auv_network.comm", "radio", 'auv_network.comm = "radio": expected one of [\'etc\', \'continuous\', \'none\']'),
])
def test_a_bad_value_is_refused_naming_its_key_and_range(key, value, message):
    """The field's metadata gives the message: the key as the user wrote it and the physical
    range it must lie in."""
    with pytest.raises(ConfigError) as err:
        get("cpf").with_keys({key: value}, "--set")
    assert message in str(err.value)
    assert str(err.value).startswith("--set")


def test_per_vehicle_keys_set_one_vehicle_or_all():
    """``auv[1].x`` (also ``auv.1.x``) sets one AUV's field and leaves the other's; ``auv[*].x``
    sets every AUV's."""
    cpf = get("cpf")
    one = cpf.with_keys({"auv[1].speed_mps": 0.3})
    assert [a.speed_mps for a in one.formation.auv] == [cpf.formation.auv[0].speed_mps, 0.3]
    assert cpf.with_keys({"auv.1.speed_mps": 0.3}) == one
    every = cpf.with_keys({"auv[*].law": "ilos", "auv[*].law_args": {"k1": 0.2}})
    assert [a.law for a in every.formation.auv] == ["ilos", "ilos"]
    assert [a.law_spec().gains for a in every.formation.auv] == [(("k1", 0.2),)] * 2


def test_records_built_in_python_hold_enum_members():
    """A string given for an enum field in Python becomes its member, so the controller's
    identity checks see the same value as a file's; a wrong one names the field."""
    assert AUVNetwork(comm="continuous").comm is AUVComm.CONTINUOUS
    with pytest.raises(ConfigError, match=r"comm = 'contin': expected one of"):
        AUVNetwork(comm="contin")


def test_toml_keys_are_the_field_names():
    """The scenario file's keys are the records' field names (one vocabulary for the file, the
    Python API and the command line): a formation's table has exactly its fields' names."""
    table = get("cmfc_filters").to_table()
    formation_keys = {f.name for f in fields(FormationSetup)}
    assert formation_keys <= set(table)
    assert set(table["auv"][0]) == {"path", "start", "speed_mps", "k_xi", "s0_m", "law", "law_args"}
    assert LapierreParams().delta_form == "code"  # the form every scenario and the thesis code use


def test_a_current_sweep_with_a_fixed_speed_option_varies_only_the_direction():
    """``--current-speed 0.15 --current-directions 0,90``: the option fixes the speed for every
    point and the grid varies the direction: two points, both at 0.15 m/s, 0 and 90 degrees."""
    from medusa_sim.cli import _grid, _no_clash, _parser

    args = _parser().parse_args(["sweep", "cpf", "--current-speed", "0.15", "--current-directions", "0,90",
                                      "--out", "unused"])
    params = [Param("current.direction_deg", (0.0, 90.0))]
    _no_clash(args, params)
    grid = _grid(args, params)
    assert [(sc.run.current.speed_mps, sc.run.current.direction_deg) for _, sc in grid] == [(0.15, 0.0),
                                                                                          (0.15, 90.0)]


def test_an_option_and_a_parameter_on_the_same_key_are_refused_naming_the_key():
    from medusa_sim.cli import _no_clash, _parser

    args = _parser().parse_args(["sweep", "cpf", "--current-speed", "0.15", "--out", "unused"])
    with pytest.raises(ConfigError, match=r"--current-speed and --param current.speed_mps=\.\.\. both set "
                                          r"current\.speed_mps"):
        _no_clash(args, [Param("current.speed_mps", (0.1, 0.2))])
    args = _parser().parse_args(["sweep", "cpf", "--pf-law", "ilos", "--out", "unused"])
    with pytest.raises(ConfigError, match=r"both set auv\[\*\]\.law"):
        _no_clash(args, [parse_param("auv[1].law=lapierre,ilos")])


def test_a_one_value_parameter_is_no_axis_of_the_map():
    """With ``--current-speeds 0.15 --current-directions 0,90`` the map's axis is the direction
    (the one parameter that varies), so the two directions stay apart."""
    params = [Param("current.speed_mps", (0.15,)), Param("current.direction_deg", (0.0, 90.0))]
    assert [p.name for p in map_axes(params)] == ["current.direction_deg"]


def test_a_sweep_over_one_vehicle_builds_each_point():
    grid = grid_scenarios(get("cpf"), [parse_param("auv.0.speed_mps=0.3,0.4")], "cpf")
    assert [sc.formation.auv[0].speed_mps for _, sc in grid] == [0.3, 0.4]
    with pytest.raises(ConfigError, match=r"--param auv\[0\]\.speed_mps=9: cpf: auv\[0\]\.speed_mps = 9"):
        grid_scenarios(get("cpf"), [parse_param("auv[0].speed_mps=9")], "cpf")


def test_set_option_reaches_the_run_and_its_scenario_file_reruns_it(tmp_path):
    """``--set KEY=VALUE`` on the command line is the same key as in a file: the run folder's
    scenario.toml holds it, and running that file gives the same trajectory, bit for bit."""
    from medusa_sim.cli import main

    out, again = tmp_path / "run", tmp_path / "again"
    assert main(["--quiet", "run", "cpf", "--duration", "2", "--no-rrd", "--set", "auv[1].k_xi=0.3",
                 "--set", "pf.gamma=0.5", "--seed", "4", "--out", str(out)]) == 0
    written = tomllib.loads((out / "scenario.toml").read_text())
    assert written["auv"][1]["k_xi"] == 0.3 and written["pf"]["gamma"] == 0.5 and written["seed"] == 4
    assert main(["--quiet", "run", str(out / "scenario.toml"), "--no-rrd", "--out", str(again)]) == 0
    assert (again / "trajectory.csv").read_bytes() == (out / "trajectory.csv").read_bytes()
    assert main(["--quiet", "run", "cpf", "--set", "pf.gama=0.5", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("command", [["run", "cpf"], ["sweep", "cpf"], ["campaign", "cpf"], ["validate", "cpf"]])
def test_the_option_table_is_the_command_line(command):
    """config.OPTIONS is the one table of overriding options: each row's dest is an option of
    every scenario command, its flag is how argparse spells it, and each key it claims is a key
    of the scenario file (a typo would let a sweep vary a key an option also fixes)."""
    from medusa_sim.cli import _parser

    args = _parser().parse_args([*command, "--out", "o"])
    keys = {row[0].replace("[i]", "[*]") for row in schema.reference(Scenario).rows}
    for option in config.OPTIONS:
        assert hasattr(args, option.dest), (command, option.flag)
        for key in option.keys:
            assert key in keys, (option.flag, key)
    assert config.option_flags("current") == "--current-speed/--current-direction/--current-model"
    assert config.option_flags("current", {"direction_deg": 90.0}) == "--current-direction"


def test_changed_table_holds_only_what_differs_from_the_defaults():
    """A scenario's changed keys are what its file must say: the same scenario with one more key
    set has that key more and nothing else."""
    from medusa_sim.sim.scenarios import get
    from medusa_sim.sim.schema import changed_table

    base = get("cpf_etc")
    more = base.with_keys({"comms.loss": 0.25})
    before, after = changed_table(base), changed_table(more)
    assert after["comms"]["loss"] == 0.25 and "loss" not in before.get("comms", {})
    assert {k: v for k, v in after.items() if k != "comms"} == {k: v for k, v in before.items() if k != "comms"}
