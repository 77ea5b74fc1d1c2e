"""Identification: excite -> replay -> identify recovers the simulated vehicle's hydrodynamics.

Every log here is the MuJoCo plant's own (``replay``), so the truth is known: a vehicle whose
Table 2.2 derivatives are changed by up to +-40 %. The fit's model is the CasADi reference's
equations (:mod:`medusa_sim.vehicle.reference`), which share nothing with the MuJoCo path but
the parameter dataclasses: a recovery is an agreement of two independent implementations.

The logs are as long as the assertions need: the recovery to 10 % and within the 95 % intervals
needs the excitation's full 600 s (its turns and reversals come late), the other cases a few
minutes; the fast solver is checked against the IPOPT reference on 60 s, where both take
seconds.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from medusa_sim.cli import main
from medusa_sim.identify.excite import PHASES, as_percent, excite
from medusa_sim.identify.fit import HYDRO_NAMES
from medusa_sim.identify.logs import LOG_COLUMNS
from medusa_sim.vehicle.currents import ConstantCurrent
from medusa_sim.vehicle.params import HydroParams, ThrusterParams
from medusa_sim.vehicle.replay import TRAJECTORY_COLUMNS, CommandTable, Trajectory, read_commands, replay
from medusa_sim.vehicle.scene import VehicleSpec, build_scene
from medusa_sim.vehicle.thrusters import percent_to_thrust
from medusa_sim.vehicle.vehicle_file import read_vehicle

#: Measurement noise added to the logs: position 0.05 m, heading 0.01 rad, u and v 0.02 m/s (the
#: issue's figures) and a yaw rate 0.01 rad/s (a MEMS gyro's order; the issue is silent).
NOISE_STD = np.array([0.05, 0.05, 0.01, 0.02, 0.02, 0.01])
ADDED_MASS_AND_LINEAR = ("x_udot_kg", "y_vdot_kg", "n_rdot_kgm2", "x_u_kgps", "y_v_kgps", "n_r_kgm2ps")


def _changed_vehicle(seed: int) -> HydroParams:
    """Table 2.2 with every derivative scaled by a factor drawn in [0.6, 1.4]."""
    factors = 1.0 + np.random.default_rng(seed).uniform(-0.4, 0.4, len(HYDRO_NAMES))
    base = HydroParams()
    return HydroParams(**{n: getattr(base, n) * f for n, f in zip(HYDRO_NAMES, factors, strict=True)})


def _noisy(hydro: HydroParams, seed: int, duration_s: float, current: ConstantCurrent | None = None,
           thrust_n: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Replay the excitation (or ``thrust_n``) on the vehicle; (the clean table, the table with
    noise), at the plant's 100 Hz."""
    t, thrust, _ = excite(duration_s)
    traj = replay(CommandTable(t, thrust if thrust_n is None else thrust_n, "n"),
                  spec=VehicleSpec("medusa", hydro=hydro), current=current)
    noisy = traj.table.copy()
    noisy[:, 1:7] += np.random.default_rng(seed + 100).normal(size=(len(noisy), 6)) * NOISE_STD
    return traj.table, noisy


def _log(path, hydro: HydroParams, seed: int, duration_s: float = 600.0, current: ConstantCurrent | None = None,
         thrust_n: np.ndarray | None = None, stride: int = 10) -> np.ndarray:
    """Replay the excitation (or ``thrust_n``) on the vehicle, add noise, write every
    ``stride``-th row as the log CSV (10: a 10 Hz log, the fit's period)."""
    table = _noisy(hydro, seed, duration_s, current, thrust_n)[1][::stride]
    np.savetxt(path, table, delimiter=",", header=",".join(TRAJECTORY_COLUMNS), comments="", fmt="%.10g")
    return table


def _write_table(path, table: np.ndarray, blank_xy: np.ndarray | None = None) -> None:
    lines = [",".join(TRAJECTORY_COLUMNS)]  # replay's, commands included
    for k, row in enumerate(table):
        cells = [f"{v:.10g}" for v in row]
        if blank_xy is not None and blank_xy[k]:
            cells[1] = cells[2] = ""
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def changed_log():
    """600 s of the excitation replayed on a changed vehicle at the plant's 100 Hz: (truth,
    clean, noisy)."""
    truth = _changed_vehicle(7)
    clean, noisy = _noisy(truth, 7, 600.0)
    return truth, clean, noisy


@pytest.fixture(scope="module")
def recovered(tmp_path_factory, changed_log):
    """The 100 Hz log of ``changed_log`` with noise, ten 5 m GPS outliers, 20 s of GPS dropout
    and a 5 s logging gap -> identify through the command line."""
    tmp = tmp_path_factory.mktemp("identify")
    truth, _, table = changed_log
    table = table.copy()
    rng = np.random.default_rng(8)
    spikes = 10 * rng.choice(np.arange(100, 1900), 10, replace=False)  # rows the 10 Hz fit reads
    table[spikes, 1] += 5.0
    dropout = (table[:, 0] >= 200.0) & (table[:, 0] < 220.0)
    keep = ~((table[:, 0] >= 400.0) & (table[:, 0] < 405.0))
    _write_table(tmp / "log.csv", table[keep], dropout[keep])
    rc = main(["--quiet", "identify", str(tmp / "log.csv"), "--out", str(tmp / "ident")])
    report = json.loads((tmp / "ident" / "identification.json").read_text())
    return rc, report, truth, tmp


def test_parameters_recovered_within_their_intervals(recovered):
    """Every identified derivative's 95 % interval holds the truth, and the added masses and
    linear damping are identified within 10 % (the issue's bounds)."""
    rc, report, truth, _ = recovered
    assert rc == 0 and report["verdict"] == "good"
    est = report["estimates"]
    for name in HYDRO_NAMES:
        e = est[name]
        if e["identified"]:
            lo, hi = e["ci95"]
            assert lo <= getattr(truth, name) <= hi, (name, e, getattr(truth, name))
    for name in ADDED_MASS_AND_LINEAR:
        assert est[name]["identified"], (name, est[name])
        assert est[name]["value"] == pytest.approx(getattr(truth, name), rel=0.10), name


def test_held_out_prediction_and_robustness(recovered):
    """The identified model, open loop, follows the held-out 60 s within 0.3 m RMS (the issue's
    bound; the noise alone gives 0.07 m); the ten outliers were left out, the gap cut the log and
    the dropout's samples were fitted without positions."""
    _, report, _, _ = recovered
    hold = report["holdout"]
    assert hold["t_end_s"] - hold["t_start_s"] == pytest.approx(60.0, abs=0.02)
    assert hold["position_rms_m"] < 0.3
    assert report["outliers_left_out"] >= 10
    log = report["logs"][0]
    assert log["gaps"] == 1 and log["dropouts"] == 2000


def test_identified_vehicle_is_simulated_at_once(recovered):
    """vehicle.toml reads back to the reported estimates, and `run --vehicle` and `replay
    --vehicle` take it: the replayed identified vehicle ends within 0.5 m of the true vehicle
    after the 100 s turn of examples/turn_in_current.csv (still water)."""
    _, report, truth, tmp = recovered
    hull = read_vehicle(tmp / "ident" / "vehicle.toml")
    for name in HYDRO_NAMES:
        e = report["estimates"][name]
        assert getattr(hull.hydro, name) == (e["value"] if e["identified"] else getattr(HydroParams(), name))
    from importlib.resources import files

    cmds = str(files("medusa_sim.examples") / "turn_in_current.csv")
    assert main(["--quiet", "replay", cmds, "--out", str(tmp / "ident_turn.csv"),
                 "--vehicle", str(tmp / "ident" / "vehicle.toml")]) == 0
    (tmp / "true.toml").write_text("[hydro]\n" + "".join(f"{n} = {float(getattr(truth, n))!r}\n" for n in HYDRO_NAMES))
    assert main(["--quiet", "replay", cmds, "--out", str(tmp / "true_turn.csv"), "--vehicle",
                 str(tmp / "true.toml")]) == 0
    end_ident = np.loadtxt(tmp / "ident_turn.csv", delimiter=",", skiprows=1)[-1, 1:3]
    end_true = np.loadtxt(tmp / "true_turn.csv", delimiter=",", skiprows=1)[-1, 1:3]
    assert np.hypot(*(end_ident - end_true)) < 0.5
    out = tmp / "run"
    assert main(["--quiet", "run", "pf", "--mode", "dynamic", "--duration", "20", "--no-rrd", "--out", str(out),
                 "--vehicle", str(tmp / "ident" / "vehicle.toml")]) == 0
    assert json.loads((out / "metrics.json").read_text())["vehicle_file"].endswith("vehicle.toml")


def test_current_identified_and_a_wrong_current_is_a_bad_fit(tmp_path):
    """In a 0.1 m/s current towards 30 deg, --fit-current finds it within 0.02 m/s (the issue's
    bound); identified as if in still water, the same log is a bad fit (exit 1, verdict bad):
    the model cannot carry the vehicle with the water, and the held-out stretch drifts metres."""
    current = ConstantCurrent.from_degrees(0.1, 30.0)
    _log(tmp_path / "log.csv", _changed_vehicle(3), seed=3, duration_s=300.0, current=current)
    assert main(["--quiet", "identify", str(tmp_path / "log.csv"), "--out", str(tmp_path / "fit"),
                 "--fit-current"]) == 0
    fitted = json.loads((tmp_path / "fit" / "identification.json").read_text())["current"]["ned_mps"]
    truth = current.sample(0.0)[0][:2]
    assert math.hypot(fitted[0] - truth[0], fitted[1] - truth[1]) < 0.02
    assert main(["--quiet", "identify", str(tmp_path / "log.csv"), "--out", str(tmp_path / "still")]) == 1
    report = json.loads((tmp_path / "still" / "identification.json").read_text())
    assert report["verdict"] == "bad" and report["holdout"]["position_rms_m"] > 1.0


def test_surge_only_log_leaves_sway_and_yaw_unidentified(tmp_path):
    """Equal thrust on both sides (the surge staircase, coast-down and reversal) never turns the
    hull: v and r stay zero, so sway and yaw parameters are reported not identifiable and kept
    at MEDUSA's values, while the surge ones are identified. The held-out stretch runs straight
    at 0.8 m/s, above MEDUSA's directional-stability limit (0.75 m/s): its open-loop prediction
    turns away on the noise of its start, and the verdict says so instead of calling the fit bad."""
    _t, thrust, _ = excite(200.0)
    surge = np.repeat(thrust.mean(axis=1, keepdims=True), 2, axis=1)
    _log(tmp_path / "log.csv", _changed_vehicle(5), seed=5, duration_s=200.0, thrust_n=surge)
    assert main(["--quiet", "identify", str(tmp_path / "log.csv"), "--out", str(tmp_path / "id")]) == 0
    report = json.loads((tmp_path / "id" / "identification.json").read_text())
    assert report["verdict"] == "unstable" and 0.7 < report["directional_stability_limit_mps"] < 0.8
    est = report["estimates"]
    for name in ("y_vdot_kg", "n_rdot_kgm2", "y_v_kgps", "n_r_kgm2ps", "y_vv_kgpm", "n_rr_kgm2"):
        assert not est[name]["identified"], (name, est[name])
        assert est[name]["value"] == getattr(HydroParams(), name)
    for name in ("x_udot_kg", "x_uu_kgpm"):
        assert est[name]["identified"], (name, est[name])
    hull = read_vehicle(tmp_path / "id" / "vehicle.toml")
    assert hull.hydro.y_vdot_kg == HydroParams().y_vdot_kg and "y_vdot_kg" not in hull.hydro_stderr


def test_directional_stability_limit_is_where_an_eigenvalue_crosses_zero():
    """The closed form u_crit against the CasADi reference's own Jacobian about straight running:
    the sway-yaw block's determinant changes sign there (to 1e-9 relative, the Jacobian is exact)."""
    import casadi as ca

    from medusa_sim.identify.run import directional_stability_limit
    from medusa_sim.vehicle.reference import hull_dynamics


    rigid = build_scene([VehicleSpec("m")]).params[0].rigid
    hydro = _changed_vehicle(11)
    u_crit = directional_stability_limit(rigid, hydro)
    nu = ca.SX.sym("nu", 3)
    linear = HydroParams(**{**{n: getattr(hydro, n) for n in HYDRO_NAMES}, "y_vv_kgpm": 0.0, "n_rr_kgm2": 0.0})
    f = hull_dynamics(ca.SX.zeros(3), nu, ca.SX.zeros(2), ca.SX.zeros(2), ca.SX.zeros(2), rigid,
                      {n: getattr(linear, n) for n in HYDRO_NAMES})
    jac = ca.Function("j", [nu], [ca.jacobian(f[4:6], nu[1:3])])
    dets = [float(np.linalg.det(np.asarray(jac([u, 0.0, 0.0])))) for u in (u_crit * (1 - 1e-6), u_crit * (1 + 1e-6))]
    assert dets[0] > 0.0 > dets[1]


@pytest.mark.parametrize("edit, needle", [
    (lambda rows: [rows[0].replace("r_radps,", ""), *rows[1:]], "missing column"),
    (lambda rows: [*rows[:5], rows[5].replace(rows[5].split(",")[4], "nan", 1), *rows[6:]], "row 6, column u_mps"),
    (lambda rows: [*rows[:7], rows[5], *rows[8:]], "row 8, column t_s"),
    (lambda rows: [*rows[:4], rows[4].replace(rows[4].split(",")[3], "north", 1), *rows[5:]], "row 5, column psi_rad"),
])
def test_bad_logs_exit_2_naming_row_and_column(tmp_path, capsys, edit, needle):
    """A missing column, a NaN, a time that goes back and a non-number fail before any fit, with
    exit 2, one line naming the row (the header is row 1) and the column, and no output."""
    header = ",".join(LOG_COLUMNS)
    rows = [header] + [",".join(f"{v:g}" for v in (k * 0.1, k, 0, 0.5, 0.3, 0, 0, 5, 5)) for k in range(50)]
    (tmp_path / "bad.csv").write_text("\n".join(edit(rows)) + "\n")
    assert main(["--quiet", "identify", str(tmp_path / "bad.csv"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_excitation_design_and_percent_form(tmp_path):
    """The sequence holds every designed phase, stays within full thrust, turns both ways and
    reverses; written in percent it gives back the same forces through the thruster map (to 1e-9
    N, outside the dead zone's 0.27 N) and replays exactly as the newton form."""
    _t, thrust, phases = excite(600.0, seed=2)
    tp = ThrusterParams()
    assert set(p[3] for p in PHASES) <= set(phases) and "random" in phases
    assert np.all(np.abs(thrust) <= tp.max_thrust_n + 1e-9)
    assert (thrust[:, 0] - thrust[:, 1]).max() > 0.3 * tp.max_thrust_n
    assert (thrust[:, 0] - thrust[:, 1]).min() < -0.3 * tp.max_thrust_n
    assert thrust.sum(axis=1).min() < 0.0
    pct = as_percent(thrust)
    dead = percent_to_thrust(np.array(tp.dead_zone_pct), tp)
    live = np.abs(thrust) > dead
    assert np.allclose(percent_to_thrust(pct, tp)[live], thrust[live], atol=1e-9)
    for unit in ("pct", "n"):
        assert main(["--quiet", "excite", "--out", str(tmp_path / f"{unit}.csv"), "--unit", unit, "--duration",
                     "60"]) == 0
    assert (tmp_path / "pct.csv").read_text().splitlines()[0] == "t_s,port_pct,stbd_pct,phase"
    by_unit = [replay(read_commands(tmp_path / f"{unit}.csv")).table for unit in ("pct", "n")]
    np.testing.assert_allclose(by_unit[0][:, :9], by_unit[1][:, :9], rtol=0, atol=1e-6)


def test_trajectory_round_trip_is_a_log(tmp_path):
    """replay's output file is a log as it is (the columns identify reads)."""
    from medusa_sim.identify.logs import read_log
    from medusa_sim.vehicle.replay import write_trajectory

    table = np.column_stack([np.arange(5) * 0.25, np.ones((5, 10))])  # exact in %.12g
    write_trajectory(tmp_path / "t.csv", Trajectory(table))
    log = read_log(tmp_path / "t.csv")
    assert np.array_equal(log.t_s, table[:, 0]) and np.array_equal(log.thrust_n, table[:, 7:9])
    assert log.command_unit == "n" and np.array_equal(log.commands, table[:, 9:11])


def test_lag_and_delay_identified_from_commands(tmp_path):
    """With replay's command columns in the log, a thruster of pole 5 rad/s and delay 0.30 s
    (MEDUSA's: 7.21 and 0.345) is recovered: the pole within 1 % and the delay within 5 ms (half
    the plant's physics step: its delay line and RK4 lag are what the exact recursion is held
    to), and vehicle.toml carries them. 300 s of log: from the first 150 s the pole came out
    1.2 % off."""
    tp = ThrusterParams(delay_s=0.3, lag_pole_radps=5.0)
    t, thrust, _ = excite(300.0)
    traj = replay(CommandTable(t, thrust, "n"), spec=VehicleSpec("medusa", thruster=tp))
    np.savetxt(tmp_path / "log.csv", traj.table, delimiter=",", header=",".join(TRAJECTORY_COLUMNS),
               comments="", fmt="%.10g")
    assert main(["--quiet", "identify", str(tmp_path / "log.csv"), "--out", str(tmp_path / "id")]) == 0
    hull = read_vehicle(tmp_path / "id" / "vehicle.toml")
    assert hull.thruster.lag_pole_radps == pytest.approx(5.0, rel=0.01)
    assert hull.thruster.delay_s == pytest.approx(0.3, abs=0.005)


def test_percent_command_columns_give_the_same_lag_and_delay(tmp_path):
    """A log whose commands are in percent (port_pct, stbd_pct) goes through the static map and
    gives the lag and delay the newton columns give (to 1e-9: the same forces)."""
    from medusa_sim.identify.logs import pieces, read_log
    from medusa_sim.identify.thruster import fit_thruster
    from medusa_sim.vehicle.thrusters import thrust_to_percent

    t, thrust, _ = excite(120.0)
    table = replay(CommandTable(t, thrust, "n")).table
    pct = thrust_to_percent(table[:, 9:11], ThrusterParams())
    header = ",".join(LOG_COLUMNS)
    np.savetxt(tmp_path / "n.csv", table, delimiter=",", header=",".join(TRAJECTORY_COLUMNS), comments="",
               fmt="%.17g")
    np.savetxt(tmp_path / "pct.csv", np.column_stack([table[:, :9], pct]), delimiter=",",
               header=header + ",port_pct,stbd_pct", comments="", fmt="%.17g")
    fits = [fit_thruster(pieces(read_log(tmp_path / f"{u}.csv")), ThrusterParams()) for u in ("n", "pct")]
    assert read_log(tmp_path / "pct.csv").command_unit == "pct"
    assert fits[1].lag_pole_radps == pytest.approx(fits[0].lag_pole_radps, rel=1e-9)
    assert fits[1].delay_s == pytest.approx(fits[0].delay_s, abs=1e-9)


def test_equation_error_start_recovers_a_noise_free_vehicle(changed_log):
    """On the noise-free 10 Hz log the equation-error estimate (the output-error fit's start, a
    linear least squares) is within 5 % of every derivative the excitation moves (the trapezoid
    over 5 s intervals at 10 Hz is its only error: X_u, the smallest term, is the worst, some
    3 %); Y_|v|v (1e-4 of the sway damping at these speeds) is not checked."""
    from medusa_sim.identify.equation_error import equation_error
    from medusa_sim.identify.logs import VehicleLog, pieces

    truth, clean, _ = changed_log
    rigid = build_scene([VehicleSpec("m")]).params[0].rigid
    clean = clean[::10]
    log = VehicleLog("clean", clean[:, 0], clean[:, 1:7], clean[:, 7:9])
    start, current = equation_error(pieces(log), 0.1, rigid, HydroParams(), (0.0, 0.0), False)
    assert current == (0.0, 0.0)
    for name in HYDRO_NAMES:
        if name != "y_vv_kgpm":
            assert getattr(start, name) == pytest.approx(getattr(truth, name), rel=0.05), name


def test_sensitivities_agree_with_the_casadi_step():
    """The numpy RK4 and its forward sensitivities (the fast solver's) against the CasADi step
    (the reference's) and CasADi's Jacobian of ten steps, at random states, parameters, thrusts
    and a current, with a zero-length padding step: the same arithmetic, so agreement to
    rounding (1e-12 m on the states, 1e-12 of the largest sensitivity)."""
    import casadi as ca

    from medusa_sim.identify.fit import rk4_step
    from medusa_sim.identify.sensitivity import integrate

    rigid = build_scene([VehicleSpec("m")]).params[0].rigid
    rng = np.random.default_rng(0)
    n, k = 5, 10
    x0 = rng.normal(size=(6, n)) * np.array([[5.0], [5.0], [1.0], [0.8], [0.2], [0.3]])
    theta = np.concatenate([np.abs(rng.normal(size=9)) * 5.0, [0.1, -0.05]])
    inputs = np.concatenate([rng.normal(size=(6, n, k)) * 10.0, np.full((1, n, k), 0.1)])
    inputs[6, 0, -1] = 0.0
    states, sens = integrate(x0, theta, inputs, rigid, sensitivities=True)
    plain, _ = integrate(x0, theta, inputs, rigid, sensitivities=False)
    np.testing.assert_array_equal(states, plain)
    steps = rk4_step(rigid).mapaccum("steps", k)
    xs, th = ca.SX.sym("x", 6), ca.SX.sym("theta", 11)
    for i in range(n):
        ref = np.asarray(steps(x0[:, i], np.vstack([np.repeat(theta[:, None], k, axis=1), inputs[:, i, :]])))
        np.testing.assert_allclose(states[:, i, :], ref, rtol=0, atol=1e-12)
        end = steps(xs, ca.vertcat(ca.repmat(th, 1, k), ca.DM(inputs[:, i, :])))[:, -1]
        jac = np.asarray(ca.Function("j", [xs, th], [ca.jacobian(end, ca.vertcat(xs, th))])(x0[:, i], theta))
        np.testing.assert_allclose(sens[i, -1], jac, rtol=0, atol=1e-12 * np.abs(jac).max())


@pytest.fixture(scope="module")
def short_fit(changed_log):
    """60 s of the noisy log at 10 Hz where the excitation turns both ways (from 130 s: every
    axis moves), identified by both solvers (rigid body and prior MEDUSA's)."""
    from medusa_sim.identify.fit import FitOptions, fit
    from medusa_sim.identify.logs import VehicleLog, pieces

    _, _, noisy = changed_log
    rows = noisy[::10][(noisy[::10, 0] >= 130.0) & (noisy[::10, 0] < 190.0)]
    logs = pieces(VehicleLog("short", rows[:, 0], rows[:, 1:7], rows[:, 7:9]))
    rigid = build_scene([VehicleSpec("m")]).params[0].rigid
    return {solver: fit(logs, FitOptions(rigid, solver=solver)) for solver in ("gauss-newton", "ipopt")}


def test_fast_solver_finds_the_reference_minimum(short_fit):
    """The sparse Gauss-Newton solver and IPOPT (the reference) on the same problem from the same
    start: both converge, identify the same derivatives, agree on each estimate to 0.01 of its
    standard error (both stop within some 1e-3 standard errors of the minimum) and on its
    standard error to 1e-3, and on the noise they read from the residuals to 1e-4."""
    fast, ref = short_fit["gauss-newton"], short_fit["ipopt"]
    assert fast.converged and ref.converged
    assert [e.identified for e in fast.estimates] == [e.identified for e in ref.estimates]
    assert any(e.identified for e in fast.estimates)
    for a, b in zip(fast.estimates, ref.estimates, strict=True):
        if a.identified:
            assert abs(a.value - b.value) <= 0.01 * b.stderr, (a, b)
            assert a.stderr == pytest.approx(b.stderr, rel=1e-3), (a, b)
        else:
            assert a.value == b.value
    for channel, std in ref.noise_std.items():
        assert fast.noise_std[channel] == pytest.approx(std, rel=1e-4), channel


def test_banded_covariance_agrees_with_the_sparse_lu(changed_log):
    """The parameters' covariance block by the banded Schur complement (the fast path) against a
    sparse LU of the whole KKT system (the reference), with the current and one derivative held
    and a GPS dropout (nodes whose positions only the continuity fixes): the same matrix
    inverted two ways, so agreement to 1e-8 (its conditioning, not its noise)."""
    from medusa_sim.identify.fit import FIRST_NOISE_STD, NODE_S, FitOptions, _parameter_block, _Stage
    from medusa_sim.identify.logs import VehicleLog, nodes, pieces

    _, _, noisy = changed_log
    rows = noisy[::10][noisy[::10, 0] < 90.0].copy()
    rows[(rows[:, 0] > 30.0) & (rows[:, 0] < 40.0), 1:3] = np.nan
    log = VehicleLog("short", rows[:, 0], rows[:, 1:7], rows[:, 7:9])
    options = FitOptions(build_scene([VehicleSpec("m")]).params[0].rigid)
    all_nodes = [nd for p in pieces(log) for nd in nodes(p, 0.1, round(NODE_S / 0.1), 30)]
    scale = np.array([-getattr(options.prior, n) for n in HYDRO_NAMES])
    stage = _Stage(all_nodes, options, scale)
    w = np.zeros(stage.nlp.n_w)
    w[:9] = 1.0
    weights, mask = 1.0 / np.asarray(FIRST_NOISE_STD), stage.problem.mask
    varying = np.ones(11, dtype=bool)
    varying[[4, 9, 10]] = False
    fast, res_fast = stage.nlp.parameter_inverse(w, weights, mask, varying)
    ref, res_ref = _parameter_block(stage.nlp, w, weights, mask, varying)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-8 * np.abs(ref).max())
    np.testing.assert_allclose(np.diag(fast), np.diag(ref), rtol=1e-8)
    np.testing.assert_array_equal(res_fast, res_ref)
