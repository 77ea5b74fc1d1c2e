"""load_run reads back what write_run wrote, bit for bit; a folder that is not a run, or of a
newer format, is one clear error; to_pandas without pandas says how to get it."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.errors import ConfigError
from medusa_sim import load_run, write_run
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get

ROOT = Path(__file__).resolve().parents[1]
LAW = f"{ROOT / 'medusa_sim' / 'examples' / 'my_law.py'}:CourseLOS"
#: The arrays a run folder stores (trajectory.csv), which must come back exactly.
STORED = ("t_s", "pose_ned", "nu_body", "thrust_n", "surge_cmd_mps", "yaw_rate_cmd_radps")


@pytest.fixture(scope="module")
def dynamic_run(tmp_path_factory):
    """A short dynamic run (thrusts are finite there) with a plug-in law's channels and a
    current, written once."""
    sc = get("pf_line", duration_s=15.0).with_keys({"auv[*].law": LAW, "current.speed_mps": 0.2,
                                                   "current.direction_deg": 90.0})
    res = simulate(sc, "dynamic")
    out = tmp_path_factory.mktemp("runs") / "run"
    write_run(res, out, rrd=False)
    return res, out


def test_write_then_load_gives_the_stored_arrays_bit_for_bit(dynamic_run):
    res, out = dynamic_run
    back = load_run(out)
    for name in STORED:
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name), err_msg=name, strict=True)
    np.testing.assert_array_equal(back.control.gamma, res.control.gamma, strict=True)
    assert back.channels.keys() == res.channels.keys() == {"los_angle_rad", "course_error_rad"}
    for name, values in res.channels.items():
        np.testing.assert_array_equal(back.channels[name], values, strict=True)
    assert back.channel_units == res.channel_units
    assert (back.mode, back.controller, back.wall_s, back.names) == (res.mode, res.controller, res.wall_s, res.names)
    assert back.scenario.to_table() == res.scenario.to_table()
    assert np.isnan(back.current_ned).all() and not back.saturated.any()  # not stored: said so, not made up
    assert back.to_arrow().equals(res.to_arrow())  # trajectory.csv's table, channels included


def test_a_folder_that_is_not_a_run_is_one_clear_error(tmp_path, dynamic_run):
    _, out = dynamic_run
    with pytest.raises(ConfigError, match=re.escape("not a run folder (no such folder)")):
        load_run(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    empty = re.escape("not a run folder (no metrics.json, trajectory.csv, scenario.toml;")
    with pytest.raises(ConfigError, match=empty):
        load_run(tmp_path / "empty")
    newer = tmp_path / "newer"
    newer.mkdir()
    for name in ("trajectory.csv", "scenario.toml"):
        (newer / name).write_bytes((out / name).read_bytes())
    metrics = json.loads((out / "metrics.json").read_text())
    (newer / "metrics.json").write_text(json.dumps(metrics | {"run_format": 99}))
    with pytest.raises(ConfigError, match=re.escape("format 99, newer than this medusa-sim reads (up to 1)")):
        load_run(newer)
    (newer / "metrics.json").write_text(json.dumps(metrics))
    (newer / "trajectory.csv").write_text("t_s,vehicle\n0,auv0\n")
    with pytest.raises(ConfigError, match=re.escape("trajectory.csv: not a run's trajectory")):
        load_run(newer)


def test_to_pandas_without_pandas_says_how_to_get_it(dynamic_run, monkeypatch):
    res, _ = dynamic_run
    monkeypatch.setitem(sys.modules, "pandas", None)  # as if it were not installed
    with pytest.raises(ImportError, match="pip install pandas"):
        res.to_pandas()
