"""The testbed as users run it: one runner for both plants, outputs, Rerun, video, validate, sweep."""

from __future__ import annotations

import csv
import itertools
import json
from dataclasses import replace
from itertools import pairwise

import numpy as np
import pytest

from controllers.formation import FormationController
from controllers.interface import Measurements
from medusa_sim.cli import main
from medusa_sim.errors import ConfigError
from medusa_sim.output.metrics import compute
from medusa_sim.sim.config import apply_overrides, load_file
from medusa_sim.sim.kinematic import KinematicPlant
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get


def test_kinematic_runner_equals_the_controllers_own_run():
    """cmpf through the simulator in kinematic mode is the formation controller stepped by hand on
    the unicycles (Eq. 2.24, the poses as its measurements), bit for bit."""
    scenario = get("cmpf", duration_s=120.0)
    a = simulate(scenario, "kinematic")
    setup = scenario.formation
    dt, n_t = scenario.run.grid(scenario.name)
    na, ns = len(setup.auv), len(setup.asv)
    current = scenario.current_field().sample(0.0)[0]
    plant = KinematicPlant(np.array(setup.starts_rad()), [setup.turn_limits.auv] * na
                           + [setup.turn_limits.asv] * ns, tuple(current), scenario.run.method)
    ctl = FormationController(setup, seed=scenario.run.seed)
    vel, yaw_rate = np.zeros((na + ns, 2)), np.zeros(na + ns)
    ctl.reset(setup.vehicles(), dt, Measurements(plant.pose, vel, yaw_rate, None, None))
    b = {name: [] for name in ("pose_ned", "gamma", "broadcasts_auv", "broadcasts_asv")}
    for k in range(n_t):
        cmd = ctl.step(k * dt, Measurements(plant.pose, vel, yaw_rate, None, None))
        b["pose_ned"].append(plant.pose.copy())
        for name in ("gamma", "broadcasts_auv", "broadcasts_asv"):
            b[name].append(getattr(ctl.telemetry, name))
        yaw_rate = np.array(plant.step(cmd.surge_mps, cmd.yaw_rate_radps, dt))
        vel = plant.water_velocity_ned + plant.current_ned
    b = {name: np.array(rows) for name, rows in b.items()}
    assert len(a.t_s) == n_t
    for name, mine, theirs in (("auv_pose", a.pose_ned[:, :na], b["pose_ned"][:, :na]),
                               ("asv_pose", a.pose_ned[:, na:], b["pose_ned"][:, na:]),
                               ("auv_gamma", a.control.gamma[:, :na], b["gamma"][:, :na]),
                               ("asv_gamma", a.control.gamma[:, na:], b["gamma"][:, na:]),
                               ("broadcasts_auv", a.control.broadcasts_auv, b["broadcasts_auv"]),
                               ("broadcasts_asv", a.control.broadcasts_asv, b["broadcasts_asv"])):
        assert mine.dtype == theirs.dtype and mine.tobytes() == theirs.tobytes(), name


@pytest.mark.parametrize("extra_rows", [1, -1])
def test_formation_controller_refuses_measurements_for_another_fleet(extra_rows):
    """The per-step laws index their per-vehicle lists (no zip), so the controller checks the
    measurements' shape once: a row too many or too few is a ConfigError naming the scenario and
    the time, not a silently ignored vehicle or an IndexError."""
    scenario = get("cmfc", duration_s=10.0)
    setup = scenario.formation
    n, dt = len(setup.auv) + len(setup.asv), scenario.run.grid(scenario.name)[0]
    poses = np.array(setup.starts_rad(), dtype=float)
    ctl = FormationController(setup)
    ctl.reset(setup.vehicles(), dt, Measurements(poses, np.zeros((n, 2)), np.zeros(n), None, None))
    ctl.step(0.0, Measurements(poses, np.zeros((n, 2)), np.zeros(n), None, None))
    wrong = np.vstack([poses, poses[:1]]) if extra_rows > 0 else poses[:-1]
    m = len(wrong)
    with pytest.raises(ConfigError, match=rf"cmfc at t = 0\.050 s: pose_ned has shape \({m}, 3\), "
                                          rf"expected \({n}, 3\)"):
        ctl.step(dt, Measurements(wrong, np.zeros((m, 2)), np.zeros(m), None, None))


def test_dynamic_pf_converges_and_a_cross_current_degrades_it():
    """Dynamic pf (R 25 m circle at 0.8 m/s) with the Lapierre cross-track weight gamma = 0.3,
    fed the course through the water: in still water the PF error stays below 0.1 m after 60 s
    and its last-quarter RMS is under 1 cm (measured 0.2 mm). With Table 3.1's gamma = 1 the
    dynamic vehicle limit-cycles (test_validation), so the override is part of the scenario
    tested. In a 0.3 m/s current across the circle (to the East) the run completes, and the
    metrics show the degradation: the error never stays below 0.5 m and its RMS grows by more
    than 100x (measured 0.56 m)."""
    pf = get("pf")
    pf = apply_overrides(pf.with_overrides(pf=replace(pf.formation.pf, gamma=0.3)), pf_feedback="course-water")
    still = compute(simulate(pf, "dynamic"))
    v = still["vehicles"]["auv0"]
    assert v["pf_error_stays_below_0.1m_s"] is not None and v["pf_error_stays_below_0.1m_s"] < 60.0
    assert v["pf_error_rms_last_quarter_m"] < 0.01
    in_current = apply_overrides(pf, current={"speed_mps": 0.3, "direction_deg": 90.0})
    cross = compute(simulate(in_current, "dynamic"))["vehicles"]["auv0"]
    assert cross["pf_error_stays_below_0.5m_s"] is None
    assert cross["pf_error_rms_last_quarter_m"] > 100 * v["pf_error_rms_last_quarter_m"]
    assert 0 < cross["max_sideslip_rad"] < 1.0


def test_heading_fed_lapierre_keeps_the_sideslip_offset_on_a_circle():
    """Fed the heading, Lapierre on the R 25 m circle at 0.8 m/s (gamma = 0.3) settles where its
    linear law balances the hull's steady sideslip: the hull turns at r = v / R with its course
    tangent and its heading turned in by beta = m_u r / d_v (sway equation, no current), which
    the law reads as a heading error; omega = -(k_theta theta + k_y y1) then holds
    y1 = k_theta beta / k_y = 0.556 x 0.0237 / 0.336 = 0.039 m (k_theta, k_y from the law's
    linearisation). The last quarter's mean cross-track distance is within 10 % of it (the
    rest: the nonlinear terms and the quadratic sway damping)."""
    from medusa_sim.sim.margins import linearise_law, medusa_loop_model

    pf = get("pf")
    pf = pf.with_overrides(pf=replace(pf.formation.pf, gamma=0.3))
    res = simulate(pf, "dynamic")
    auv = pf.formation.auv[0]
    k_theta, k_y = linearise_law(auv.law_spec(), 0.8, pf.formation.pf)
    model = medusa_loop_model()
    beta = model.m_u * (0.8 * auv.geometry.max_curvature) / model.d_v_lin
    late = res.t_s >= 0.75 * res.t_s[-1]
    offset = float(np.mean(auv.geometry.distance(res.pose_ned[late, 0, :2])))
    assert offset == pytest.approx(k_theta * beta / k_y, rel=0.1)


def test_run_outputs_and_rerun_read_back(tmp_path):
    """run writes run.rrd, metrics.json, trajectory.csv, summary.png and scenario.json; the .rrd
    read back with Rerun's own reader holds exactly the trajectory file's positions and gammas
    (float64 scalars) and the plotted points (float32, to 1e-6 relative), and a blueprint."""
    from rerun.chunk import RrdReader

    out = tmp_path / "run"
    assert main(["run", "cmpf", "--mode", "kinematic", "--duration", "40", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "run.rrd", "scenario.json", "scenario.toml",
                                                     "summary.png", "trajectory.csv"]
    table = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True, dtype=None, encoding="utf8")
    reader = RrdReader(out / "run.rrd")
    assert reader.blueprints(), "no blueprint in the recording"
    logged = {}
    for chunk in reader.stream().to_chunks():
        rb = chunk.to_record_batch()
        cols = rb.schema.names
        if "Scalars:scalars" in cols:
            logged[chunk.entity_path] = np.array([x[0] for x in rb.column("Scalars:scalars").to_pylist()])
        if "Points2D:positions" in cols and rb.num_rows > 1:
            logged[chunk.entity_path + "#pts"] = np.array([x[0] for x in rb.column("Points2D:positions").to_pylist()])
    for name in ("auv1", "asv0"):
        rows = table[table["vehicle"] == name]
        np.testing.assert_array_equal(logged[f"/vehicles/{name}/x_m"], rows["x_m"])
        np.testing.assert_array_equal(logged[f"/plots/gamma/{name}"], rows["gamma"])
        pts = logged[f"/world/vehicles/{name}#pts"]
        np.testing.assert_allclose(pts[:, 0], rows["y_m"], rtol=1e-6, atol=1e-5)  # East
        np.testing.assert_allclose(-pts[:, 1], rows["x_m"], rtol=1e-6, atol=1e-5)  # North up
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["vehicles"]) == {"auv0", "auv1", "auv2", "asv0", "asv1"}
    assert metrics["vehicles"]["auv0"]["max_sideslip_rad"] is None  # kinematic


def test_video_frames_size_and_content(tmp_path):
    """video.mp4 has fps x duration frames of the requested size and is not blank.

    Frames differ because the formation moves: below the time stamp's band (which changes on
    every frame by itself) the mean absolute difference of consecutive frames is several grey
    levels for this run (4.8 at least) and under 0.01 for the same run with the poses frozen, so
    0.5 separates the two. Each frame shows each AUV in its own colour (the dashboard's: orange,
    green, red), which the water (drawn (36, 126, 178)), its grid and the white paths do not have:
    within 70 levels of it, 57-293 pixels measured for the AUVs at 320 x 176, so at least 30 (an
    empty sea has none)."""
    import imageio_ffmpeg

    from medusa_sim.output.colours import vehicle_colour
    from medusa_sim.output.video import render, video_data

    res = simulate(get("cmpf", duration_s=60.0), "kinematic")
    path = tmp_path / "video.mp4"
    render(video_data(res), path, width=320, height=176, fps=4, video_s=3.0)
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    assert tuple(meta["size"]) == (320, 176)
    frames = [np.frombuffer(f, np.uint8).reshape(176, 320, 3).astype(int) for f in gen]
    assert len(frames) == 12
    below_stamp = slice(30, None)
    assert all(np.abs(a[below_stamp] - b[below_stamp]).mean() > 0.5 for a, b in pairwise(frames))
    for f in frames:
        for j in range(3):
            near = np.abs(f - np.array(vehicle_colour(j))).max(axis=2) < 70
            assert near[below_stamp].sum() >= 30, j


def test_video_drawn_in_workers_is_the_one_drawn_here(tmp_path):
    """Frames drawn in two worker processes come back in order and equal those drawn in this
    process: the two MP4 files are identical byte for byte (the encoder is deterministic)."""
    from medusa_sim.output.video import render, video_data

    data = video_data(simulate(get("cmpf", duration_s=30.0), "kinematic"))
    for workers in (1, 2):
        render(data, tmp_path / f"w{workers}.mp4", width=320, height=176, fps=4, video_s=3.0, workers=workers)
    assert (tmp_path / "w1.mp4").read_bytes() == (tmp_path / "w2.mp4").read_bytes()


@pytest.mark.skipif(not hasattr(__import__("os"), "sched_setaffinity"), reason="CPU sets are Linux's")
def test_a_video_is_the_same_file_on_one_cpu_and_on_all(tmp_path):
    """The encoder's thread count is fixed (video.X264_THREADS): a process confined to one CPU
    (taskset, a container's cpuset) writes the same bytes as one with every CPU (libx264's own
    default, 1.5 x the CPUs, changed the bitstream with them)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = ("import os, sys; from pathlib import Path; "
              "cpus = sys.argv[2]; cpus != 'all' and os.sched_setaffinity(0, {int(cpus)}); "
              "from medusa_sim.output.video import render, video_data; "
              "from medusa_sim.sim.scenario import simulate; from medusa_sim.sim.scenarios import get; "
              "data = video_data(simulate(get('cmpf', duration_s=20.0), 'kinematic')); "
              "render(data, Path(sys.argv[1]), width=160, height=96, fps=4, video_s=2.0, workers=1)")
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(root), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    one_cpu = str(min(os.sched_getaffinity(0)))
    for name, cpus in (("one.mp4", one_cpu), ("all.mp4", "all")):
        subprocess.run([sys.executable, "-c", script, str(tmp_path / name), cpus], check=True, env=env,
                       capture_output=True, timeout=300)
    assert (tmp_path / "one.mp4").read_bytes() == (tmp_path / "all.mp4").read_bytes()


def test_video_worker_that_dies_is_a_clear_error(tmp_path, monkeypatch):
    """A drawing process that cannot start (here: no such GL backend in its environment) is a
    RenderError that says what to check, not a broken pool's traceback; no frames are written."""
    from medusa_sim.errors import RenderError
    from medusa_sim.output.video import render, video_data

    data = video_data(simulate(get("cmpf", duration_s=10.0), "kinematic"))
    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")  # read by the spawned workers only
    with pytest.raises(RenderError, match="drawing process died"):
        render(data, tmp_path / "v.mp4", width=64, height=64, fps=2, video_s=2.0, workers=2)


def _frames(path) -> list[np.ndarray]:
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    return [np.frombuffer(f, np.uint8).reshape(h, w, 3).astype(int) for f in gen]


def test_video_of_a_toml_run_folder_draws_its_paths_and_explains_itself(tmp_path):
    """`video DIR` on the run folder of a TOML scenario with lawn-mower paths draws those paths:
    it reads the folder's scenario.json, not the registry (rendered again with the paths removed
    from scenario.json, the last frame loses 1403 of its 2014 near-white pixels at 640 x 360; at
    least 400 asked). The time stamp's text is at least 2 % of the frame's height (its font is
    4.5 %; the digits' white measured 3.1 % after encoding). The four frames are drawn here
    (--video-workers 1): two drawing processes would cost more to start than to draw them, and
    test_video_drawn_in_workers_is_the_one_drawn_here holds the workers' frames to these."""
    import shutil
    from importlib import resources

    survey_toml = str(resources.files("medusa_sim.examples") / "survey.toml")
    out = tmp_path / "run"
    assert main(["--quiet", "run", survey_toml, "--duration", "60", "--no-rrd", "--out", str(out)]) == 0
    assert main(["--quiet", "video", str(out), "--fps", "2", "--video-seconds", "2", "--size", "640x360",
                 "--video-workers", "1"]) == 0
    with_paths = _frames(out / "video.mp4")
    bare = tmp_path / "bare"
    shutil.copytree(out, bare)
    geo = json.loads((bare / "scenario.json").read_text())
    assert set(geo["paths"]) == {"auv0", "auv1"} and len(geo["paths"]["auv0"]) > 100
    geo["paths"] = {}
    (bare / "scenario.json").write_text(json.dumps(geo))
    assert main(["--quiet", "video", str(bare), "--fps", "2", "--video-seconds", "2", "--size", "640x360",
                 "--video-workers", "1"]) == 0
    without = _frames(bare / "video.mp4")
    white = [((f > 200).all(axis=2)).sum() for f in (with_paths[-1], without[-1])]
    assert white[0] - white[1] > 400, white
    stamp = with_paths[0][: int(0.07 * 360), : 640 // 3]  # the time stamp's corner, above the legend
    rows = np.flatnonzero(((stamp > 200).all(axis=2)).any(axis=1))
    assert rows.size and rows.max() - rows.min() + 1 >= 0.02 * 360


def test_validate_writes_the_report_with_every_plot_and_the_verdict_table(tmp_path):
    """validate cmfc_filters (60 s): report.html, parsed, holds every plot as an embedded PNG (the
    four every scenario has, plus coordination and filters) whose bytes are the PNG beside it,
    the verdict table with a row per vehicle (five) and a margin for each AUV, and the
    parameters; comparison.json holds both runs and the verdicts."""
    import base64
    from html.parser import HTMLParser

    out = tmp_path / "val"
    assert main(["validate", "cmfc_filters", "--duration", "60", "--out", str(out)]) == 0
    plots = ["trajectories", "cross_track", "yaw_rate", "surge", "coordination", "filters"]
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["comparison.json", "comparison.md", "report.html"] + [f"{n}.png" for n in plots])

    class Report(HTMLParser):
        def __init__(self):
            super().__init__()
            self.images, self.rows, self.ids, self._cells = {}, [], set(), None

        def handle_starttag(self, tag, attrs):
            a = dict(attrs)
            if "id" in a:
                self.ids.add(a["id"])
            if tag == "img":
                self.images[a["id"]] = a["src"]
            if tag == "tr":
                self._cells = []

        def handle_data(self, data):
            if self._cells is not None and data.strip():
                self._cells.append(data.strip())

        def handle_endtag(self, tag):
            if tag == "tr":
                self.rows.append(self._cells)
                self._cells = None

    rep = Report()
    rep.feed((out / "report.html").read_text())
    for name in plots:
        src = rep.images[f"plot-{name}"]
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) == (out / f"{name}.png").read_bytes()
    body = [r for r in rep.rows[1:] if r and r[0].startswith(("auv", "asv"))]
    assert [r[0] for r in body] == ["auv0", "auv1", "auv2", "asv0", "asv1"]
    assert all("deg at" in r[2] and "deg at" in r[4] for r in body[:3])
    assert {"verdicts", "parameters"} <= rep.ids
    table = json.loads((out / "comparison.json").read_text())
    assert table["kinematic"]["mode"] == "kinematic" and table["dynamic"]["mode"] == "dynamic"
    assert [r["vehicle"] for r in table["verdicts"]] == ["auv0", "auv1", "auv2", "asv0", "asv1"]
    assert "| vehicles.auv1.pf_error_rms_last_quarter_m |" in (out / "comparison.md").read_text()


def test_validate_pf_fed_the_course_says_limit_cycle_and_why(tmp_path):
    """validate pf with the thesis gains fed the course, 260 s (three periods of its 20 s cycle in
    the last quarter; 200 s reads undecided): the dynamic verdict is a limit cycle of metres
    (measured 2.9 m, 20 s), the predicted phase margin is negative, the kinematic run converges
    with a positive margin."""
    out = tmp_path / "val"
    assert main(["validate", "pf", "--pf-feedback", "course-water", "--duration", "260", "--out", str(out)]) == 0
    row = json.loads((out / "comparison.json").read_text())["verdicts"][0]
    assert row["dynamic"] == "limit_cycle" and row["dynamic_margins"]["phase_margin_deg"] < 0
    assert row["dynamic_figures"]["amplitude_m"] > 1.0
    assert row["kinematic"] == "converged" and row["kinematic_margins"]["phase_margin_deg"] > 20


def test_sweep_over_two_gains_writes_a_row_per_point_with_its_verdict(tmp_path):
    """sweep pf over gamma x feedback (2 x 2, 260 s on the hulls: three periods of the 20 s cycle
    fed the course in the last quarter): four rows, in grid order, each with its parameters and a
    verdict; Table 3.1's gamma = 1 limit-cycles fed either angle and gamma = 0.3 does not
    (test_validation's margins: -1.4 / -17 deg against 33 / 15 deg at 0.3), and the map is
    written."""
    out = tmp_path / "sw"
    assert main(["sweep", "pf", "--param", "pf.gamma=0.3,1", "--param", "dynamics.pf_feedback=heading,course-water",
                 "--duration", "260", "--jobs", "2", "--out", str(out)]) == 0
    with (out / "sweep.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["pf.gamma"], r["dynamics.pf_feedback"]) for r in rows] == [
        ("0.3", "heading"), ("0.3", "course-water"), ("1", "heading"), ("1", "course-water")]
    verdicts = [r["verdict"] for r in rows]
    assert verdicts[2:] == ["limit_cycle", "limit_cycle"] and "limit_cycle" not in verdicts[:2]
    assert all(r["ok"] == "True" for r in rows)
    rms = [float(r["cross_track_rms_last_quarter_m"]) for r in rows]
    assert max(rms[:2]) < 0.5  # gamma = 0.3 converges: what is left is its sideslip offset
    assert min(rms[2:]) > 1.0  # the limit cycles swing metres
    assert (out / "sweep.png").stat().st_size > 1000 and not (out / "heatmap.png").exists()


def test_sweep_values_may_be_toml_arrays():
    """A swept value is a TOML literal; commas inside brackets or quotes belong to it."""
    from medusa_sim.output.sweep import parse_param

    p = parse_param('dynamics.inner_gains=[6.03, 0.997, 9.17, 2.54],[19, 13, 10, 5]')
    assert p.values == ([6.03, 0.997, 9.17, 2.54], [19, 13, 10, 5])
    assert parse_param('dynamics.pf_feedback=heading,"course-water"').values == ("heading", "course-water")


def test_sweep_reports_a_failed_run_with_its_reason(tmp_path, monkeypatch):
    """A run that fails (here made to) is a row marked not ok with its reason; the others run."""
    from medusa_sim.output import sweep as sweep_module

    real = sweep_module.simulate

    def flaky(sc, mode, **options):
        if sc.run.seed == 1:
            raise ValueError("made to fail, with a comma")
        return real(sc, mode, **options)

    monkeypatch.setattr(sweep_module, "simulate", flaky)
    out = tmp_path / "sw"
    assert main(["sweep", "pf", "--duration", "20", "--param", "seed=0,1,2", "--jobs", "1", "--out", str(out)]) == 0
    with (out / "sweep.csv").open(newline="") as fh:  # the error text survives the CSV intact
        rows = list(csv.DictReader(fh))
    assert [r["ok"] for r in rows] == ["True", "False", "True"]
    assert rows[1]["error"] == "ValueError: made to fail, with a comma"


def test_current_sweep_polar_map_tiles_the_directions(tmp_path):
    """The current shorthands make the polar map; each direction's wedge spans its own bin: the
    wedges of any set of directions tile the circle without overlapping (0 and 90 deg: 180 deg
    each, centred between their neighbours), and a lone direction gets 30 deg."""
    from medusa_sim.output.sweep import direction_bins_deg

    for dirs in ([0.0, 90.0], [0.0, 90.0, 180.0, 270.0], [10.0, 20.0, 200.0]):
        bins = direction_bins_deg(dirs)
        assert sum(w for _, w in bins) == pytest.approx(360.0)
        spans = sorted((lo % 360.0, w) for lo, w in bins)
        for (a, wa), (b, _) in itertools.pairwise([*spans, (spans[0][0] + 360.0, 0.0)]):
            assert a + wa == pytest.approx(b)
    assert direction_bins_deg([0.0, 90.0]) == [(-135.0, 180.0), (45.0, 180.0)]
    assert direction_bins_deg([45.0]) == [(30.0, 30.0)]
    out = tmp_path / "sw"
    assert main(["sweep", "pf", "--duration", "20", "--current-speeds", "0,0.1", "--current-directions", "0,90",
                 "--out", str(out)]) == 0
    assert (out / "heatmap.png").stat().st_size > 1000


@pytest.mark.parametrize(("argv", "message"), [
    (["run", "nope", "--out", "X"], "unknown scenario"),
    (["run", "pf", "--out", "X", "--fault", "auv9:port:1:loss"], "auv9"),
    (["run", "pf", "--out", "X", "--fault", "auv0:port:x:loss"], "must be numbers"),
    (["run", "pf", "--out", "X", "--range-std", "0.2"], "no sensors to add noise to"),
    (["sweep", "pf", "--current-speeds", "0.1,abc", "--current-directions", "0", "--out", "X"],
     "--current-speeds"),
    (["sweep", "pf", "--current-speeds", "0.1,-0.2", "--current-directions", "0", "--out", "X"],
     "current.speed_mps"),
    (["sweep", "pf", "--param", "pf.gamam=0.3,1", "--out", "X"], "gamam"),
    (["sweep", "pf", "--param", "pf.gamma=0.3,fast", "--out", "X"], "pf.gamma"),
    (["sweep", "pf", "--param", "dynamics.pf_feedback=heading,sideways", "--out", "X"], "pf_feedback"),
    (["sweep", "pf", "--param", "pf.gamma", "--out", "X"], "NAME=V1,V2"),
    (["sweep", "pf", "--out", "X"], "at least one --param"),
    (["sweep", "pf", "--param", "seed=0,1", "--seed", "5", "--out", "X"], "--seed and --param seed"),
    (["sweep", "pf", "--param", "dynamics.r_max_radps=0.4,-1", "--out", "X"], "dynamics.r_max_radps"),
    (["sweep", "pf", "--param", "dynamics.yaw_moment_limit_nm=14,abc", "--out", "X"], "yaw_moment_limit_nm"),
    (["sweep", "pf", "--param", "dynamics.inner_gains=[6.03, 0.997]", "--out", "X"], "inner_gains"),
    (["run", "pf", "--duration", "0.05", "--out", "X"], "fewer than two control steps"),
    (["run", "pf", "--mode", "dynamic", "--duration", "0.15", "--out", "X"], "fewer than two control steps"),
    (["run", "pf", "--duration", "1e7", "--out", "X"], "fit in memory"),
    (["run", "pf", "--loss", "1.5", "--out", "X"], "comms.loss = 1.5: expected 0 <= loss <= 1"),
    (["run", "pf", "--delay", "-2", "--out", "X"], "comms.delay_s = -2.0: expected 0 <= delay_s"),
    (["run", "pf", "--out", ""], "--out ''"),
])
def test_bad_input_gives_a_clear_error_and_no_output(tmp_path, capsys, argv, message):
    argv = [a if a != "X" else str(tmp_path / "o") for a in argv]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_malformed_scenario_files(tmp_path):
    bad = tmp_path / "a.toml"
    bad.write_text('base = "cmfc"\ncurent = { speed_mps = 0.2 }\n')
    with pytest.raises(ConfigError, match=r"a\.toml: unknown field\(s\) \['curent'\]"):
        load_file(bad)
    bad.write_text('base = "cmfc"\n[current]\nspeed_mps = "fast"\n')
    with pytest.raises(ConfigError, match=r"a\.toml: current\.speed_mps = \"fast\": expected a number"):
        load_file(bad)
    bad.write_text("base = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_file(bad)
    good = tmp_path / "g.toml"
    good.write_text('base = "cmfc"\nname = "mine"\nduration_s = 10\n[[faults]]\nvehicle = "auv1"\n'
                    'thruster = "port"\nt_start_s = 5\nfraction = 0.5\n[pf]\ngamma = 0.3\n')
    sc = load_file(good)
    assert sc.formation.name == "mine" and sc.formation.pf.gamma == 0.3 and sc.faults[0].fraction == 0.5


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["run", "pf", "--duration", "5", "--out", str(blocker / "out")]) == 2
    assert "cannot write" in capsys.readouterr().err


def test_video_command_on_a_run_folder(tmp_path, capsys):
    """`video DIR` renders from the folder's trajectory.csv and scenario.json; a folder that is
    not a run's is refused by name."""
    out = tmp_path / "run"
    assert main(["run", "mpf", "--duration", "30", "--no-rrd", "--out", str(out)]) == 0
    assert main(["video", str(out), "--fps", "2", "--video-seconds", "2", "--size", "160x96"]) == 0
    assert (out / "video.mp4").stat().st_size > 1000
    assert main(["video", str(tmp_path), "--size", "160x96"]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_noise_loss_and_delay_overrides_reach_the_run():
    """Sensor and channel overrides change what the run sees: more range and GPS noise makes the
    EKF worse; 100 % loss on the acoustic links stops every AUV and CMFC delivery."""
    base = compute(simulate(apply_overrides(get("ekf"), duration_s=200.0), "kinematic"))
    noisy = compute(simulate(apply_overrides(get("ekf"), duration_s=200.0, range_std_m=1.0, gps_std_m=1.0),
                             "kinematic"))
    rms = [m["filters"]["ekf/auv0"]["position_error_rms_m"] for m in (base, noisy)]
    assert rms[1] > 2 * rms[0]
    sc = apply_overrides(get("cmfc"), duration_s=100.0, loss=1.0, delay_s=1.0)
    ctl = sc.default_controller()
    simulate(sc, "kinematic", controller=ctl)
    for net in (ctl.net_auv, ctl.net_f):
        d = np.array(net.channel.deliveries)
        assert len(net.channel.sent) > 0 and len(d) > 0 and not d[:, 4].any()
    asv = ctl.net_asv.channel.deliveries  # the ASVs' WiFi link is not acoustic: unaffected
    assert asv and all(x[4] for x in asv)


def test_progress_shows_on_a_terminal_and_not_when_piped(tmp_path):
    """run on a pseudo-terminal draws tqdm bars for the simulation and the writing on stderr; the
    same run with stderr piped, or with --quiet (after the subcommand) on the terminal, writes
    none."""
    import fcntl
    import os
    import pty
    import struct
    import subprocess
    import sys
    import termios

    def run(out, quiet: bool, tty: bool) -> str:
        argv = [sys.executable, "-m", "medusa_sim.cli", "run", "pf", *(["--quiet"] if quiet else []),
                "--duration", "100", "--out", str(out)]
        if not tty:
            return subprocess.run(argv, capture_output=True, text=True, check=True).stderr
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal's size
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=slave)
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        proc.wait()
        os.close(master)
        assert proc.returncode == 0
        return b"".join(chunks).decode(errors="replace")

    shown = run(tmp_path / "a", quiet=False, tty=True)
    assert "pf (kinematic)" in shown and "%|" in shown and "writing" in shown
    assert "%|" not in run(tmp_path / "b", quiet=False, tty=False)
    assert "%|" not in run(tmp_path / "c", quiet=True, tty=True)


def test_video_overlay_sits_on_the_hulls():
    """The overlay's NED-to-pixel map (labels, trails, scale bar) agrees with where MuJoCo draws
    each hull marker: the median pixel of an AUV's and an ASV's colour lies within 6 px of the
    map's pixel for the vehicle, at two zooms (measured 0.8-1.2 px one way and 2.6-4.7 px the
    other: the stern thrusters and the label, in the same colour, move it; the camera is
    orthographic, so the AUVs' markers below the ASVs' land on the same map)."""
    from medusa_sim.output.colours import vehicle_colour
    from medusa_sim.output.video import _FrameDrawer, video_data

    res = simulate(get("cmpf", duration_s=60.0), "kinematic")
    data = video_data(res)
    drawer = _FrameDrawer(data, 640, 360, trail_s=0.0)
    try:
        for k in (0, len(res.t_s) - 1):
            frame = drawer.frame(k).astype(int)
            for j in (0, 3):  # auv0, asv0
                x, y = drawer.last_view.pixel(res.pose_ned[k, j, :2])
                x0, y0 = int(x) - 30, int(y) - 30  # a window about the mapped pixel (not the legend's swatch)
                window = frame[max(y0, 0):y0 + 61, max(x0, 0):x0 + 61]
                ys, xs = np.nonzero(np.abs(window - np.array(vehicle_colour(j))).max(axis=2) < 60)
                assert xs.size > 20
                assert abs(np.median(xs) + max(x0, 0) - x) < 6 and abs(np.median(ys) + max(y0, 0) - y) < 6, (k, j)
    finally:
        drawer.close()


def test_progress_counts_every_step(monkeypatch):
    """A bar counted with step() reaches its total (it froze at 1 when it redrew only on a new
    percent and took its count from the bar's last drawn value)."""
    from medusa_sim.sim import progress

    monkeypatch.setattr(progress, "enabled", lambda: True)
    bar = progress.Progress(900, "rendering", "frames")
    for _ in range(900):
        bar.step()
    assert bar.value == 900 and bar.bar.n == 900
    bar.close()
