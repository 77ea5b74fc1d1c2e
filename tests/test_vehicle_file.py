"""Vehicle files: MEDUSA's own, hand-written ones, and what run / replay / scenarios do with them."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from medusa_sim.cli import main
from medusa_sim.errors import ConfigError
from medusa_sim.vehicle.params import MEDUSA_VEHICLE_TOML, HydroParams, ThrusterParams
from medusa_sim.vehicle.replay import read_commands
from medusa_sim.vehicle.scene import VehicleSpec, build_scene
from medusa_sim.vehicle.vehicle_file import read_vehicle, vehicle_text


def test_medusa_file_is_table_2_2_in_the_vehicle_format():
    """The model folder's file reads, as any vehicle file, to the parameters the code uses, and
    those are Table 2.2's and DSOR's printed values (exact: they are the same decimal strings)."""
    v = read_vehicle(MEDUSA_VEHICLE_TOML)
    assert v.hydro == HydroParams() and v.thruster == ThrusterParams()
    assert (v.hydro.x_udot_kg, v.hydro.y_vdot_kg, v.hydro.n_rdot_kgm2) == (-20.0, -30.0, -8.69)
    assert (v.hydro.x_u_kgps, v.hydro.y_v_kgps, v.hydro.n_r_kgm2ps) == (-0.2, -50.0, -4.14)
    assert (v.hydro.x_uu_kgpm, v.hydro.n_rr_kgm2) == (-25.0, -6.23)
    assert (v.thruster.delay_s, v.thruster.lag_pole_radps) == (0.345, 7.2115)


def test_written_file_reads_back_and_silent_fields_keep_medusa(tmp_path):
    """vehicle_text -> read_vehicle is the identity on what it writes (repr round-trips floats)."""
    hydro = {"x_udot_kg": -23.456789012345, "n_r_kgm2ps": -3.1}
    path = tmp_path / "v.toml"
    path.write_text(vehicle_text(hydro, {"x_udot_kg": 0.7}, {"delay_s": 0.3}, header="identified\nby a test"))
    v = read_vehicle(path)
    assert v.hydro.x_udot_kg == hydro["x_udot_kg"] and v.hydro.n_r_kgm2ps == -3.1
    assert v.hydro.y_vdot_kg == HydroParams().y_vdot_kg
    assert v.hydro_stderr == {"x_udot_kg": 0.7} and v.thruster.delay_s == 0.3


def test_rigid_overrides_reach_mujoco(tmp_path):
    """[rigid] mass_kg and iz_kgm2: MuJoCo's joint-space mass matrix is m + X_udot-armature on the
    slides and I_z - N_rdot on the hinge (to 1e-12: the compiled model's own numbers)."""
    path = tmp_path / "heavy.toml"
    path.write_text("[rigid]\nmass_kg = 21.0\niz_kgm2 = 2.5\n")
    spec = read_vehicle(path).apply(VehicleSpec("v"))
    scene = build_scene([spec])
    rigid = scene.params[0].rigid
    assert rigid.mass_kg == pytest.approx(21.0, rel=1e-12) and rigid.iz_kgm2 == pytest.approx(2.5, rel=1e-12)
    data = mujoco.MjData(scene.model)
    mujoco.mj_forward(scene.model, data)
    full = np.zeros((3, 3))
    mujoco.mj_fullM(scene.model, data, full)
    h = HydroParams()
    assert full[2, 2] == pytest.approx(2.5 - h.n_rdot_kgm2, rel=1e-12)
    assert full[0, 0] == pytest.approx(21.0 - max(h.x_udot_kg, h.y_vdot_kg), rel=1e-12)


@pytest.mark.parametrize("text, needle", [
    ("[hydro]\nx_u_kgps = 0.5\n", "x_u_kgps"),            # a positive derivative
    ("[hydro]\nx_udot = -20\n", "x_udot"),                 # unknown field
    ("[hull]\nmass_kg = 3\n", "hull"),                     # unknown table
    ("[hydro]\ny_v_kgps = 'fifty'\n", "y_v_kgps"),         # not a number
    ("[hydro_stderr]\ny_v_kgps = -1.0\n", "y_v_kgps"),     # negative standard error
    ("[rigid]\nmass_kg = 0\n", "mass_kg"),
    ("[thruster]\nlag_pole_radps = -2\n", "lag_pole_radps"),
    # outside the physical ranges (MuJoCo refused 1e-300 kg with a ValueError after the run began;
    # a 1000 rad/s lag is beyond what RK4 follows at the largest physics step)
    ("[rigid]\nmass_kg = 1e-300\n", r"mass_kg = 1e-300: expected 0.1 <= mass_kg <= 100000 kg"),
    ("[rigid]\niz_kgm2 = 1e300\n", r"iz_kgm2 = 1e\+300: expected"),
    ("[rigid]\nthruster_x_m = -1e6\n", r"thruster_x_m = -1000000.0: expected -50 <= thruster_x_m <= 50 m"),
    ("[thruster]\nlag_pole_radps = 1000\n", r"lag_pole_radps = 1000.0: expected 0 < lag_pole_radps <= 50 rad/s"),
    ("[thruster]\ndelay_s = 1e308\n", r"delay_s = 1e\+308: expected 0 <= delay_s <= 10 s"),
    ("[hydro]\nn_r_kgm2ps = -1e300\n", r"n_r_kgm2ps = -1e\+300: expected"),
    ("hydro = 3\n", "hydro"),
    ("[hydro\n", "not valid TOML"),
])
def test_bad_vehicle_files_name_the_field(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        read_vehicle(path)


def test_replay_with_vehicle_reaches_its_terminal_speed(tmp_path, capsys):
    """A hand-written hull with doubled quadratic surge damping: under 2 x 10 N the replayed surge
    speed settles at the root of 2F = d_l u + d_q u^2 (to 1e-4 m/s after 60 s: the slowest time
    constant, (m + m_a) / (d_l + 2 d_q u) = 1.1 s, has decayed 50 times)."""
    hull = tmp_path / "hull.toml"
    hull.write_text("[hydro]\nx_uu_kgpm = -50.0\n")
    cmds = tmp_path / "cmds.csv"
    cmds.write_text("t_s,thrust_port_n,thrust_stbd_n\n0,10,10\n60,10,10\n")
    out = tmp_path / "traj.csv"
    assert main(["--quiet", "replay", str(cmds), "--out", str(out), "--vehicle", str(hull)]) == 0
    u = np.loadtxt(out, delimiter=",", skiprows=1)[-1, 4]
    d_l, d_q = -HydroParams().x_u_kgps, 50.0
    expect = (-d_l + math.sqrt(d_l**2 + 4 * d_q * 20.0)) / (2 * d_q)
    assert u == pytest.approx(expect, abs=1e-4)
    assert read_commands(cmds).unit == "n"


def test_scenario_file_vehicle_relative_to_the_file(tmp_path):
    """``vehicle = "FILE"`` in a scenario is read relative to the scenario file and gives every
    vehicle's MJCF spec its parameters (test_identify runs a dynamic run with --vehicle and reads
    metrics.json's vehicle_file); a missing file is refused by name."""
    from medusa_sim.sim.config import load_file
    from medusa_sim.sim.dynamic import vehicle_specs

    (tmp_path / "hull.toml").write_text("[hydro]\nn_r_kgm2ps = -6.0\n")
    scen = tmp_path / "s.toml"
    scen.write_text('base = "pf"\nvehicle = "hull.toml"\nduration_s = 5.0\n')
    sc = load_file(scen)
    specs = vehicle_specs(sc.formation.vehicles(), hull=sc.hull())
    assert all(s.hydro.n_r_kgm2ps == -6.0 for s in specs)
    (tmp_path / "s2.toml").write_text('base = "pf"\nvehicle = "missing.toml"\n')
    with pytest.raises(ConfigError, match=r"missing\.toml"):
        load_file(tmp_path / "s2.toml")


def test_thruster_arm_override_sets_the_spin_rate(tmp_path):
    """[rigid] thruster_arm_m = 0.25: +-5 N on the spot spins the hull at the r that balances
    2 l F = -N_r r - N_|r|r r^2 (to 1e-3 rad/s after 40 s, the yaw time constant being 1.6 s;
    surge and sway stay at rest, so the Munk and Coriolis terms vanish)."""
    hull = tmp_path / "hull.toml"
    hull.write_text("[rigid]\nthruster_arm_m = 0.25\nthruster_x_m = -0.3\n")
    spec = read_vehicle(hull).apply(VehicleSpec("v"))
    assert build_scene([spec]).params[0].rigid.thruster_arm_m == pytest.approx(0.25, abs=1e-12)
    cmds = tmp_path / "c.csv"
    cmds.write_text("t_s,thrust_port_n,thrust_stbd_n\n0,5,-5\n40,5,-5\n")
    out = tmp_path / "t.csv"
    assert main(["--quiet", "replay", str(cmds), "--out", str(out), "--vehicle", str(hull)]) == 0
    r = np.loadtxt(out, delimiter=",", skiprows=1)[-1, 6]
    h = HydroParams()
    d_l, d_q = -h.n_r_kgm2ps, -h.n_rr_kgm2
    expect = (-d_l + math.sqrt(d_l**2 + 4 * d_q * 2 * 0.25 * 5.0)) / (2 * d_q)
    assert r == pytest.approx(expect, abs=1e-3)


def test_margins_with_medusas_own_vehicle_file_are_medusas(tmp_path):
    """validate's dynamic margins read the vehicle file's hull: MEDUSA's own file gives MEDUSA's
    loop, so the margins are those without a file (the same parameters through the same model,
    1e-9), and a thruster delay twice MEDUSA's 0.345 s (phase lag at the crossover) lowers the
    phase margin by more than a degree."""
    from medusa_sim.sim.margins import scenario_margins
    from medusa_sim.sim.scenarios import get

    sc = get("pf_line")
    plain = scenario_margins(sc, "dynamic")["auv0"]
    own = scenario_margins(sc.with_overrides(vehicle=str(MEDUSA_VEHICLE_TOML)), "dynamic")["auv0"]
    assert math.isclose(own.phase_margin_deg, plain.phase_margin_deg, rel_tol=0, abs_tol=1e-9)
    assert math.isclose(own.crossover_radps, plain.crossover_radps, rel_tol=0, abs_tol=1e-9)
    text = MEDUSA_VEHICLE_TOML.read_text()
    slow = tmp_path / "slow.toml"
    slow.write_text(text.replace("delay_s = 0.345 ", "delay_s = 0.690 "))
    assert slow.read_text() != text
    late = scenario_margins(sc.with_overrides(vehicle=str(slow)), "dynamic")["auv0"]
    assert late.phase_margin_deg < plain.phase_margin_deg - 1.0, (late, plain)
