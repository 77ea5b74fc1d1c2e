"""The open-loop replay and the ``medusa-sim replay`` command."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from medusa_sim.cli import main
from medusa_sim.vehicle.currents import ConstantCurrent
from medusa_sim.vehicle.params import ThrusterParams
from medusa_sim.vehicle.replay import TRAJECTORY_COLUMNS, CommandTable, read_commands, replay
from medusa_sim.vehicle.thrusters import percent_to_thrust


def _write(path, text):
    path.write_text(text)
    return path


def test_cli_replay_writes_one_row_per_step(tmp_path, capsys):
    """30 s at the default 0.01 s step: 3001 rows with the documented columns, the delivered
    thrusts after the model (60 % -> 12.96 N after delay and lag), and a printed summary."""
    cmd = _write(tmp_path / "c.csv", "t_s,port_pct,stbd_pct\n0,60,60\n10,80,40\n30,80,40\n")
    out = tmp_path / "sub" / "traj.csv"
    rc = main(["replay", str(cmd), "--out", str(out), "--current-speed", "0.2",
               "--current-direction", "90", "--initial", "1,2,45,0.3,0,0"])
    assert rc == 0
    with out.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    table = np.array(rows[1:], dtype=float)
    assert table.shape == (3001, 11)
    np.testing.assert_allclose(table[:, 0], np.arange(3001) * 0.01, atol=1e-9)
    np.testing.assert_allclose(table[0, 1:5], [1.0, 2.0, math.radians(45), 0.3])
    f60 = float(percent_to_thrust(np.array(60.0), ThrusterParams()))
    assert table[1000, 7] == pytest.approx(f60, rel=1e-4)  # 10 s: settled on 60 %
    assert table[999, 9] == pytest.approx(f60, rel=1e-12)  # the command in force, before delay and lag
    f80 = float(percent_to_thrust(np.array(80.0), ThrusterParams()))
    assert table[1000, 9] == pytest.approx(f80, rel=1e-12) and table[1001, 7] < f60 + 1e-6  # issued at 10 s
    assert "wrote" in capsys.readouterr().out


def test_replay_in_newtons_equals_replay_in_percent():
    """The same commands given in percent or as the forces they map to give the same run."""
    pct = CommandTable(np.array([0.0, 5.0, 12.0]), np.array([[50.0, 50.0], [70.0, 20.0],
                                                              [0.0, 0.0]]), "pct")
    newton = CommandTable(pct.t_s, percent_to_thrust(pct.values, ThrusterParams()), "n")
    current = ConstantCurrent.from_degrees(0.1, 200.0)
    a = replay(pct, current=current).table
    b = replay(newton, current=current).table
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    cmd = _write(tmp_path / "c.csv", "t_s,port_pct\n0,60\n")
    out = tmp_path / "traj.csv"
    assert main(["replay", str(cmd), "--out", str(out)]) == 2
    assert "missing columns" in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.iterdir()) == [cmd]


def test_cli_unwritable_output(tmp_path, capsys):
    cmd = _write(tmp_path / "c.csv", "t_s,port_pct,stbd_pct\n0,60,60\n1,60,60\n")
    blocker = _write(tmp_path / "file", "x")
    assert main(["replay", str(cmd), "--out", str(blocker / "traj.csv")]) == 2
    assert "cannot write" in capsys.readouterr().err


def test_read_commands_accepts_extra_columns_and_spaces(tmp_path):
    path = _write(tmp_path / "c.csv", "note, t_s, thrust_port_n, thrust_stbd_n\na, 0, 1, 2\nb, 1, 3, 4\n")
    table = read_commands(path)
    assert table.unit == "n"
    np.testing.assert_array_equal(table.values, [[1, 2], [3, 4]])
