"""Bad input never crashes and never destroys a good run: every example of the issue,
each as a test. A failure is exit status 2 with one line on stderr naming the field, and the
output folder exactly as it was."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from medusa_sim.cli import main


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under folder (hidden ones too) and its content's hash: 'exactly as it was'."""
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def leftovers(parent: Path) -> list[str]:
    """Staging or set-aside folders left beside an output folder."""
    return [p.name for p in parent.iterdir() if ".staging-" in p.name or ".old-" in p.name]


def fails(capsys, argv: list[str], *needles: str) -> str:
    """Run the CLI, expect exit 2 and a one-line message containing every needle."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def good_run(tmp_path_factory) -> Path:
    """A finished 20 s cpf run folder (what the failing reruns must leave alone)."""
    out = tmp_path_factory.mktemp("good") / "D"
    assert main(["--quiet", "run", "cpf", "--duration", "20", "--no-rrd", "--out", str(out)]) == 0
    return out


def test_toml_scenario_takes_the_command_line_overrides(tmp_path, capsys) -> None:
    """`run s.toml --duration 50 --seed 7 --loss 0.5 --fault auv9:bad:x:y` ran the file's 5 s and
    exited 0: now the bad fault fails by name, and valid overrides apply on top of the file."""
    toml = tmp_path / "s.toml"
    toml.write_text('base = "cpf"\nduration_s = 5.0\n')
    fails(capsys, ["run", str(toml), "--duration", "50", "--seed", "7", "--loss", "0.5", "--fault", "auv9:bad:x:y",
                   "--out", str(tmp_path / "o")], "--fault", "auv9:bad:x:y")
    assert not (tmp_path / "o").exists()
    out = tmp_path / "ok"
    assert main(["--quiet", "run", str(toml), "--duration", "8", "--no-rrd", "--out", str(out)]) == 0
    import json

    # the thesis code's grid ends within one control step (about 0.05 s) of the duration
    assert json.loads((out / "metrics.json").read_text())["run"]["sim_s"] == pytest.approx(8.0, abs=0.06)


def test_a_name_is_a_label_in_every_figure(tmp_path) -> None:
    """A scenario named with matplotlib's mathematics markers (`bad $\\x{$ n`: bad mathematics
    to matplotlib) is drawn as written: run and validate write their figures and exit 0 (a figure
    that failed would lose the simulation before it)."""
    import json

    toml = tmp_path / "s.toml"
    toml.write_text('base = "cpf"\nname = "bad $\\\\x{$ n"\nduration_s = 4.0\n')
    assert main(["--quiet", "run", str(toml), "--no-rrd", "--out", str(tmp_path / "r")]) == 0
    assert json.loads((tmp_path / "r" / "metrics.json").read_text())["scenario"] == "bad $\\x{$ n"
    assert (tmp_path / "r" / "summary.png").stat().st_size > 0
    assert main(["--quiet", "validate", str(toml), "--out", str(tmp_path / "v")]) == 0
    assert list((tmp_path / "v").glob("*.png"))


def test_figures_show_no_mathematics_markup(tmp_path, monkeypatch) -> None:
    """With mathematics off in the figures (names are labels), matplotlib's default log-axis
    labels showed as ``$\\mathdefault{10^{0}}$`` in every summary figure: every text of every
    figure a run writes (ticks, titles, legends) is now plain, checked on the drawn canvas."""
    from matplotlib.figure import Figure
    from matplotlib.text import Text

    texts: list[str] = []
    save = Figure.savefig

    def checked(fig, *args, **kwargs):
        fig.canvas.draw()
        texts.extend(t.get_text() for t in fig.findobj(Text))
        return save(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", checked)
    assert main(["--quiet", "run", "cmfc_filters", "--duration", "10", "--no-rrd", "--out", str(tmp_path / "r")]) == 0
    assert any(t == "1" or t == "0.01" for t in texts), "the log axes' labels were not seen"
    assert not [t for t in texts if "$" in t or "mathdefault" in t]


@pytest.mark.parametrize("name, shown", [("red \\u001b[31m n", "'\\x1b' at 4"), ("two\\nlines", "'\\n' at 3"),
                                         ("tab\\there", "'\\t' at 3")])
def test_a_name_with_a_control_character_is_refused(tmp_path, capsys, name, shown) -> None:
    """A name is printed (terminal, tables, figures): an ESC would act on the terminal, a newline
    break a line of a table; refused in one line naming the character and where, before anything
    runs or is written."""
    toml = tmp_path / "s.toml"
    toml.write_text(f'base = "cpf"\nname = "{name}"\nduration_s = 4.0\n')
    fails(capsys, ["run", str(toml), "--out", str(tmp_path / "o")], "scenario name", "control character", shown)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


@pytest.mark.parametrize("where", ["vehicle_in_scenario", "vehicle_option", "commands", "scenario_folder"])
def test_only_regular_files_of_bounded_size_are_read(tmp_path, capsys, monkeypatch, where) -> None:
    """A device (/dev/zero: read until the memory ran out), a folder or a file larger than the
    limit, given as a vehicle file (in a scenario or with --vehicle), a replay's commands or a
    scenario file: refused in one line naming the file and what it is, before it is read."""
    from medusa_sim import files

    toml = tmp_path / "s.toml"
    toml.write_text('base = "cpf"\nvehicle = "/dev/zero"\nduration_s = 4.0\n')
    argv, needle = {
        "vehicle_in_scenario": (["run", str(toml), "--mode", "dynamic", "--out", str(tmp_path / "o")],
                                "/dev/zero: a device, pipe or socket, not a file"),
        "vehicle_option": (["replay", str(tmp_path / "c.csv"), "--vehicle", "/dev/zero", "--out",
                            str(tmp_path / "o.csv")], "/dev/zero: a device, pipe or socket, not a file"),
        "commands": (["replay", str(tmp_path / "c.csv"), "--out", str(tmp_path / "o.csv")], "bytes, more than"),
        "scenario_folder": (["run", str(tmp_path / "d.toml"), "--out", str(tmp_path / "o")], "a folder, not a file"),
    }[where]
    (tmp_path / "c.csv").write_text("t_s,thrust_port_n,thrust_stbd_n\n0,1,1\n1,1,1\n")
    (tmp_path / "d.toml").mkdir()
    if where == "commands":
        monkeypatch.setattr(files, "MAX_CSV_BYTES", 10)  # c.csv is larger
    fails(capsys, argv, needle)
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.csv").exists()


def test_a_failed_rerun_leaves_the_previous_folder_exactly_as_it_was(good_run, capsys) -> None:
    """`run cpf --duration 5 --video --fps 0 --out D` after a good run: the video options are
    checked before anything runs, and D is untouched."""
    before = snapshot(good_run)
    fails(capsys, ["run", "cpf", "--duration", "5", "--video", "--fps", "0", "--out", str(good_run)], "fps")
    assert snapshot(good_run) == before
    assert leftovers(good_run.parent) == []


def test_a_rerun_replaces_the_whole_folder(tmp_path) -> None:
    """No stale file of an older run (its video, say) survives beside a new run's files."""
    out = tmp_path / "D"
    assert main(["--quiet", "run", "cpf", "--duration", "5", "--no-rrd", "--out", str(out)]) == 0
    (out / "video.mp4").write_bytes(b"an older run's video")
    assert main(["--quiet", "run", "cpf", "--duration", "6", "--no-rrd", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "scenario.json", "scenario.toml",
                                                     "summary.png", "trajectory.csv"]
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask  # a folder as mkdir makes it, not mkdtemp's 0700
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("phase", ["simulation", "metrics", "log", "video"])
def test_failure_at_each_phase_keeps_the_previous_folder(good_run, monkeypatch, capsys, phase) -> None:
    """A run that fails in its simulation, its metrics, its Rerun log or its video leaves the
    previous folder exactly as it was and no staging folder behind. The simulation and the
    metrics come before any file is staged (nothing may be created or touched by then); the log
    and the video fail inside the staging folder, which must go. The injected error names its
    phase, so the message shows it was that failure that stopped the run."""
    from medusa_sim.errors import DivergenceError

    def boom(*args, **kwargs):
        raise DivergenceError("auv0", 1.0, f"injected failure in the {phase}")

    target = {"simulation": "medusa_sim.sim.scenario.simulate", "metrics": "medusa_sim.output.metrics.compute",
              "log": "medusa_sim.output.rerun_log.write_rrd", "video": "medusa_sim.output.video.render"}[phase]
    monkeypatch.setattr(target, boom)
    before = snapshot(good_run)
    fails(capsys, ["--quiet", "run", "cpf", "--duration", "5", "--video", "--video-seconds", "1", "--size", "64x48",
                   "--out", str(good_run)], phase)
    assert snapshot(good_run) == before
    assert leftovers(good_run.parent) == []


def _staged_video(parent: Path) -> bool:
    """A staging folder beside the output folder holds the video being encoded."""
    return any((stage / "video.mp4").exists() for stage in parent.glob("*.staging-*"))


def _sigint_as_a_terminal_gives_it() -> None:
    """In the child: SIGINT at its default, so Python makes it KeyboardInterrupt (a shell's
    background job, CI's perhaps, starts its children with SIGINT ignored, and Python then
    leaves it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_an_interrupted_run_leaves_no_staging_folder(good_run, tmp_path, sig, code) -> None:
    """SIGTERM or SIGINT while the outputs are being built, here once the video (the last and
    longest file: some 20 s of encoding on two cores) has begun: the process exits 143 / 130,
    removes its staging folder and leaves the old folder as it was."""
    out = tmp_path / "D"
    import shutil

    shutil.copytree(good_run, out)
    before = snapshot(out)
    proc = subprocess.Popen([sys.executable, "-m", "medusa_sim.cli", "--quiet", "run", "cpf", "--duration", "60",
                             "--no-rrd", "--video", "--video-seconds", "120", "--size", "320x240", "--out", str(out)],
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "MUJOCO_GL": "egl"},
                            preexec_fn=_sigint_as_a_terminal_gives_it)
    deadline = time.monotonic() + 600  # bounds a failure only (some 20 s on two idle cores)
    while not _staged_video(tmp_path) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None and leftovers(tmp_path), "the run finished before its video was being written"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == code, err
    assert leftovers(tmp_path) == []
    assert snapshot(out) == before


def test_replay_timestep_is_bounded_and_thrust_never_exceeds_its_limit(tmp_path, capsys) -> None:
    """`replay --timestep 0.5` gave -37.6 N for a +50 % command (limit 36 N) and `--timestep 1000`
    x = -1e12 m, both exit 0: now both are refused by name. At the largest allowed step the
    thruster lag's RK4 step is a convex blend of thrust and command (the amplification
    1 + z + z^2/2 + z^3/6 + z^4/24 of z = -dt/tau lies in (0, 1) for dt < 2.78 tau), so the
    delivered thrust stays within the command's, itself within the limit."""
    from medusa_sim.vehicle.params import ThrusterParams
    from medusa_sim.vehicle.replay import MAX_TIMESTEP_S, read_commands, replay

    cmd = tmp_path / "c.csv"
    cmd.write_text("t_s,port_pct,stbd_pct\n0,50,50\n5,-100,100\n10,100,-100\n15,0,0\n")
    for step in ("0.5", "1000", "0", "-0.01", "nan"):
        fails(capsys, ["replay", str(cmd), "--timestep", step, "--out", str(tmp_path / "r.csv")], "--timestep")
    assert not (tmp_path / "r.csv").exists()
    late = tmp_path / "late.csv"  # a last time of 1e308 s: a count of steps no integer holds
    late.write_text("t_s,port_pct,stbd_pct\n0,50,50\n1e308,0,0\n")
    fails(capsys, ["replay", str(late), "--out", str(tmp_path / "r.csv")], "the commands last 1e+308 s")
    assert not (tmp_path / "r.csv").exists()
    limit = ThrusterParams().max_thrust_n
    for dt in (MAX_TIMESTEP_S, 0.02, 0.01):
        thrust = replay(read_commands(cmd), timestep_s=dt).table[:, 7:9]
        assert np.abs(thrust).max() <= limit * (1 + 1e-12), dt


FAULT = b'base = "cpf"\n[[faults]]\nvehicle = "auv0"\n'
BAD_FILES = {
    "not_utf8.toml": b"\xff\xfe\x00base",
    "utf16.toml": 'base = "cpf"\n'.encode("utf-16"),
    "deep.toml": ("a = " + "[" * 5000 + "]" * 5000 + "\n").encode(),
    "fault_type.toml": FAULT + b'thruster = "port"\nkind = "loss"\nt_start_s = "abc"\n',
    "fault_bool.toml": FAULT + b'thruster = "port"\nkind = "loss"\nt_start_s = true\n',
    "fault_end.toml": FAULT + b'thruster = "both"\nt_start_s = 5.0\nt_end_s = 2.0\n',
    "base_list.toml": b'base = ["cpf"]\n',
    "not_toml.toml": b"base = = cpf\n",
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_scenario_files_fail_in_one_line(tmp_path, capsys, name) -> None:
    """Non-UTF-8 and UTF-16 files, a 5000-deep array, wrong types in a fault (a string, a
    boolean taken as 1.0 before), a fault that ends before it starts, base as a list, broken TOML."""
    path = tmp_path / name
    path.write_bytes(BAD_FILES[name])
    fails(capsys, ["run", str(path), "--mode", "dynamic", "--out", str(tmp_path / "o")], name)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, needle", [
    (["run", "cpf", "--seed", "-1"], "--seed"),
    (["run", "cpf", "--duration", "0.05"], "duration"),
    (["run", "cpf", "--duration", "0.01"], "duration"),
    (["run", "cpf", "--duration", "0.02"], "duration"),
    (["run", "cpf", "--duration", "1e7"], "at most"),
    (["run", "cpf", "--duration", "nan"], "--duration"),
    (["run", "cpf", "--duration", "inf"], "--duration"),
    (["run", "cpf", "--out", ""], "--out ''"),
    (["run", "cpf", "--fault", "auv0:port:1:loss:0.5"], "need --mode dynamic"),
    (["run", "pf", "--loss", "1.5", "--delay", "-2"], "loss"),
    (["run", "pf", "--loss", "0.5"], "acoustic links"),
    (["run", "cpf", "--delay", "1"], "acoustic links"),
    (["run", "cmfc_filters", "--range-std", "-1"], "range_std"),
    (["run", "cmfc_filters", "--dvl-std", "nan"], "--dvl-std"),
    (["run", "cpf", "--current-direction", "nan"], "--current-direction"),
    (["run", "cpf", "--current-speed", "0.1", "--current-direction", "inf"], "--current-direction"),
    (["run", "nosuch"], "nosuch"),
    (["run", "cpf", "--nosuch"], "--nosuch"),
    (["run", "cpf", "--mode", "quantum"], "--mode"),
    (["run", "cpf", "--fault", "auv1:both:700-500:loss", "--mode", "dynamic"], "t_end_s"),
    (["run", "cpf", "--fault", "auv1:port:1:stuck:x", "--mode", "dynamic"], "VALUE"),
    (["sweep", "cpf", "--mode", "kinematic", "--current-speeds=-1,nan"], "current"),
    (["sweep", "cpf", "--mode", "kinematic", "--current-speeds", "0,0.1", "--metric", "nosuch"], "--metric"),
    (["sweep", "cpf", "--mode", "kinematic", "--current-speeds", "0", "--jobs", "0"], "--jobs"),
    (["video", "NOSUCH_FOLDER"], "not a run folder"),
    # counts bounded before they allocate (inf and 1e9 s of video were a 112 GiB allocation)
    (["run", "pf", "--duration", "5", "--video", "--video-seconds", "inf"], "--video-seconds inf: expected"),
    (["run", "pf", "--duration", "5", "--video", "--video-seconds", "1e9"], "at most 3600 s of video"),
    (["run", "pf", "--duration", "5", "--video", "--fps", "1000"], "--fps 1000: expected 1 to 120"),
    (["excite", "--duration", "1e12"], "expected 10 to 86400 s"),
    (["excite", "--seed", "-1"], "excite --seed = -1: expected 0 <= seed"),
    (["run", "pf", "--duration", "1e308"], "duration_s = 1e+308: expected 0 < duration_s <= 1e+07 s"),
    # a negative start is said to be negative, not "not a number"
    (["run", "pf", "--fault", "auv0:port:-5:loss"], "START = -5 s is negative"),
])
def test_bad_options_fail_in_one_line_before_anything_is_written(tmp_path, capsys, argv, needle) -> None:
    """Tracebacks and silent acceptance of the issue's campaign, each now one line naming the field."""
    out = tmp_path / "o"
    full = [a.replace("NOSUCH_FOLDER", str(tmp_path / "none")) for a in argv]
    if "--out" not in full and full[0] != "video":
        full += ["--out", str(out)]
    fails(capsys, ["--quiet", *full], needle)
    assert not out.exists()


def test_replay_out_must_be_a_file_name(tmp_path, capsys) -> None:
    """`replay --out ''` and `replay --out EXISTING_FOLDER` were tracebacks."""
    cmd = tmp_path / "c.csv"
    cmd.write_text("t_s,port_pct,stbd_pct\n0,50,50\n1,50,50\n")
    fails(capsys, ["replay", str(cmd), "--out", ""], "--out ''")
    (tmp_path / "folder").mkdir()
    fails(capsys, ["replay", str(cmd), "--out", str(tmp_path / "folder")], "is a folder")
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"t_s,port_pct,stbd_pct\n0,\xff\xfe,1\n")
    fails(capsys, ["replay", str(bad), "--out", str(tmp_path / "r.csv")], "UTF-8")


def test_video_of_a_malformed_run_folder(tmp_path, capsys) -> None:
    """`video DIR` on a folder whose scenario.json is broken, or whose trajectory is missing."""
    d = tmp_path / "mal"
    d.mkdir()
    (d / "scenario.json").write_text("{")
    fails(capsys, ["video", str(d)], "not a run folder")
    assert sorted(p.name for p in d.iterdir()) == ["scenario.json"]


def test_sweep_where_every_point_fails_is_an_error(tmp_path, capsys, monkeypatch) -> None:
    """A sweep whose every run fails exits 2 naming the first failure (it wrote a table of FAILED
    rows and exited 0); jobs are capped at the number of points (30 asked, one point: one)."""
    import medusa_sim.output.sweep as sweep_module
    from medusa_sim.errors import DivergenceError

    def diverge(*args, **kwargs):
        raise DivergenceError("auv0", 2.0, "injected")

    monkeypatch.setattr(sweep_module, "simulate", diverge)
    fails(capsys, ["--quiet", "sweep", "cpf", "--mode", "kinematic", "--duration", "5", "--current-speeds", "0,0.1",
                   "--jobs", "1", "--out", str(tmp_path / "s")], "all 2 runs failed", "auv0")
    assert not (tmp_path / "s").exists()
    monkeypatch.undo()
    workers = []

    class Pool(sweep_module.ProcessPoolExecutor):
        def __init__(self, max_workers=None, **kw):
            workers.append(max_workers)
            super().__init__(max_workers=max_workers, **kw)

    monkeypatch.setattr(sweep_module, "ProcessPoolExecutor", Pool)
    assert main(["--quiet", "sweep", "cpf", "--mode", "kinematic", "--duration", "5", "--current-speeds", "0",
                 "--jobs", "30", "--out", str(tmp_path / "one")]) == 0
    assert workers == [1]


def _strict_json(path: Path):
    """The file read by a strict parser: NaN and Infinity are not JSON (a JavaScript reader, or
    Python's with parse_constant raising, refuses them)."""
    import json

    def refuse(token: str):
        raise ValueError(f"{path.name}: {token} is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_a_current_faster_than_the_vehicle_is_judged_and_written_as_json(tmp_path, capsys) -> None:
    """pf_line's AUV at 0.8 m/s in a 1 m/s current across its line has no steady state (the
    crab angle asin(c / v) does not exist): the run ends and is judged (diverged), its offset's
    parts are null where the law has no steady state, and every JSON file of run, validate and
    sweep is strict JSON (a bare Infinity there once made the run a traceback with no folder)."""
    run = tmp_path / "run"
    argv = ["--current-speed", "1.0", "--current-direction", "90"]
    assert main(["--quiet", "run", "pf_line", "--mode", "kinematic", "--duration", "30", "--no-rrd", *argv,
                 "--out", str(run)]) == 0
    auv = _strict_json(run / "metrics.json")["vehicles"]["auv0"]
    parts = auv["verdict_figures"]["offset_parts"]
    assert parts["current_mps"] == pytest.approx(1.0) and parts["current_m"] is None and parts["steady_peak_m"] is None
    assert main(["--quiet", "validate", "pf_line", "--duration", "30", *argv, "--out", str(tmp_path / "v")]) == 0
    _strict_json(tmp_path / "v" / "comparison.json")
    assert main(["--quiet", "sweep", "pf_line", "--mode", "kinematic", "--duration", "30", "--current-speeds", "1.0",
                 "--current-directions", "0,90", "--jobs", "1", "--out", str(tmp_path / "s")]) == 0
    _strict_json(tmp_path / "s" / "sweep.json")


def test_an_offset_without_a_steady_state_says_so() -> None:
    """The offset's words where the law has no steady state in the current: no figure, and why."""
    from medusa_sim.output.verdict import STEADY_SEARCH_M, OffsetParts

    text = OffsetParts(float("nan"), 1.0, False, float("nan")).text()
    assert "no steady state in the 1.00 m/s current" in text and f"{STEADY_SEARCH_M:g} m" in text
    assert "nan" not in text.lower()


@pytest.mark.parametrize("where, argv", [
    ("law_args.lookahead_m = nan", []),  # the file's law, with a NaN argument
    ("controller.args.k = inf", ["--controller", "my_law.py:CourseLOS", "--controller-arg", "k=inf"]),
])
def test_a_plug_ins_argument_that_is_not_finite_is_refused_before_the_run(tmp_path, capsys, monkeypatch, where,
                                                                          argv) -> None:
    """A law's or controller's arguments mean what their class says, but a NaN or infinite one
    is never meant: refused on one line naming the argument, exit 2, before anything runs."""
    monkeypatch.chdir(tmp_path)
    toml = tmp_path / "bad.toml"
    law = 'law_args = { lookahead_m = nan }\nlaw = "my_law.py:CourseLOS"\n' if "law_args" in where else ""
    toml.write_text('base = "pf_line"\n[[auv]]\nstart = [0.0, -5.0, 0.0]\nspeed_mps = 0.8\n'
                    'path = { type = "line", start = [0.0, 0.0], heading_deg = 0.0, length_m = 300.0 }\n' + law)
    (tmp_path / "my_law.py").write_text("class CourseLOS:\n    pass\n")
    code = main(["--quiet", "run", str(toml), *argv, "--duration", "5",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and where in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()
