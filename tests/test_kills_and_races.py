"""Kills and races: an output folder is replaced in one atomic step and a killed run's leftovers
are repaired by the next; one writer per folder; children die with their parent however it
dies; an interrupted run leaves no parent folder it made. Every wait here is for an event (a
file or a process appearing or going), with a deadline that only bounds a failure."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from medusa_sim.cli import main
from medusa_sim.output import folders
from medusa_sim.output.folders import exchange, exclusive, lock_path, replace_folder

#: The most a failing wait here waits [s]: it only bounds a failure (a run reaches its video in
#: some 20 s on two idle cores; a busy machine may take several times that).
DEADLINE_S = 180.0


def _env() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(Path(__file__).resolve().parents[1])}


def _cli(*args: str) -> subprocess.Popen:
    """The command line in a child process (its own process group, so a test can end it whole),
    its stderr to a file (:func:`_stderr`): not a pipe, which the process's own children would
    hold open after it is killed (a test reading it to the end would wait for them)."""
    err = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen([sys.executable, "-m", "medusa_sim.cli", "--quiet", *args], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=err, text=True, start_new_session=True)
    proc.err_file = err
    return proc


def _stderr(proc: subprocess.Popen) -> str:
    """What a :func:`_cli` process wrote to stderr so far."""
    proc.err_file.seek(0)
    return proc.err_file.read()


def _until(condition, proc: subprocess.Popen | None, what: str):
    """Wait for condition() to be truthy (its value returned); fail if proc ends first or the
    deadline passes."""
    end = time.monotonic() + DEADLINE_S
    while True:
        value = condition()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the process ended (exit {proc.returncode}) before {what}: {_stderr(proc)[-2000:]}")
        if time.monotonic() > end:
            pytest.fail(f"no {what} within {DEADLINE_S:.0f} s")
        time.sleep(0.01)


def _holds_lock(folder: Path, proc: subprocess.Popen) -> bool:
    """The process holds the folder's lock: its id is in the lock file (written once the lock is
    taken; the file alone may be there a moment before)."""
    try:
        return lock_path(folder).read_text().strip() == str(proc.pid)
    except OSError:
        return False


def _stat(pid: int) -> tuple[int, int, str] | None:
    """(parent pid, start time, state) of a live process, None if gone (zombies count as gone)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    state, ppid, start = fields[0], int(fields[1]), int(fields[19])
    return None if state in ("Z", "X") else (ppid, start, state)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _descendants(root: int) -> dict[int, tuple[int, str]]:
    """{pid: (start time, command line)} of root's live descendants."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (st := _stat(int(entry))) is not None:
            parents[int(entry)] = st
    found, frontier = {}, {root}
    while frontier:
        frontier = {pid for pid, (ppid, _, _) in parents.items() if ppid in frontier and pid not in found}
        found |= {pid: (parents[pid][1], _cmdline(pid)) for pid in frontier}
    return found


def _alive(procs: dict[int, tuple[int, str]]) -> list[str]:
    """The processes of a _descendants() answer still alive (same pid and start time)."""
    return [f"{pid} {cmd[:80]}" for pid, (start, cmd) in procs.items()
            if (st := _stat(pid)) is not None and st[1] == start]


def _kill_and_check_children_die(proc: subprocess.Popen, children: dict[int, tuple[int, str]]) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    end = time.monotonic() + DEADLINE_S
    while _alive(children) and time.monotonic() < end:
        time.sleep(0.05)
    left = _alive(children)
    for pid in children:  # a failing test cleans up after itself
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    assert not left, f"children alive {DEADLINE_S:.0f} s after their parent's SIGKILL: {left}"


# ----------------------------------------------------------------------------------------------
# the swap, and what a kill leaves
def test_a_folder_is_replaced_in_one_atomic_exchange(tmp_path) -> None:
    """The new folder takes the name and the old one the staging folder's in one system call
    (so no moment is without the output folder); where the system lacks the call, two renames
    give the same result."""
    out, stage = tmp_path / "D", tmp_path / ".D.staging-abcdefgh"
    out.mkdir()
    (out / "old.txt").write_text("old")
    stage.mkdir()
    (stage / "new.txt").write_text("new")
    if not exchange(out, stage):
        pytest.skip("renameat2(RENAME_EXCHANGE) is not supported here")
    exchange(out, stage)  # and back
    replace_folder(stage, out)
    assert [p.name for p in out.iterdir()] == ["new.txt"]
    assert [p.name for p in stage.iterdir()] == ["old.txt"], "not an exchange: the old folder is not at the stage"


def test_the_fallback_of_two_renames_replaces_the_folder(tmp_path, monkeypatch) -> None:
    """Without renameat2 (another system, or a file system that refuses the exchange) the folder
    is set aside, replaced and the set-aside copy removed: the result is the same, nothing left."""
    monkeypatch.setattr(folders, "_RENAMEAT2", None)
    out, stage = tmp_path / "D", tmp_path / ".D.staging-abcdefgh"
    out.mkdir()
    (out / "old.txt").write_text("old")
    stage.mkdir()
    (stage / "new.txt").write_text("new")
    replace_folder(stage, out)
    assert [p.name for p in out.iterdir()] == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["D"]


def test_a_kill_between_the_two_renames_is_repaired_by_the_next_writer(tmp_path, capsys) -> None:
    """A kill between the fallback's two renames left the previous run hidden in .D.old-* and no
    D: the next writer puts it back, removes the stale staging folders (beside D, and inside it
    from a killed `video D`), and says so in one line."""
    aside = tmp_path / ".D.old-k1ll3d_x"
    (aside / "D").mkdir(parents=True)
    (aside / "D" / "metrics.json").write_text("{}")
    (aside / "D" / ".D.staging-v1de0sxx").mkdir()
    (tmp_path / ".D.staging-abcdefgh").mkdir()
    (tmp_path / ".D.staging-not-ours").mkdir()  # not a name mkdtemp gives: another folder's, kept
    with exclusive(tmp_path / "D"):
        pass
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a run was killed while writing" in err[0] and "restored" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == [".D.staging-not-ours", "D"]
    assert [p.name for p in (tmp_path / "D").iterdir()] == ["metrics.json"]
    with exclusive(tmp_path / "D"):  # nothing left: nothing said
        pass
    assert capsys.readouterr().err == ""


def test_a_run_killed_while_writing_keeps_the_old_folder_and_its_leftovers_go_at_the_next_run(
        tmp_path, capsys) -> None:
    """SIGKILL while the new outputs are being built (the video encoding): the old folder is
    intact, the staging folder stays (nothing can remove it), and the next run into the folder
    removes it with one line and writes the folder."""
    out = tmp_path / "D"
    assert main(["--quiet", "run", "cpf", "--duration", "5", "--no-rrd", "--out", str(out)]) == 0
    before = sorted(p.name for p in out.iterdir())
    proc = _cli("run", "cpf", "--duration", "60", "--no-rrd", "--video", "--video-seconds", "300", "--size",
                "160x120", "--video-workers", "1", "--out", str(out))
    _until(lambda: any((s / "video.mp4").exists() for s in tmp_path.glob(".D.staging-*")), proc,
           "the video being encoded")
    os.killpg(proc.pid, signal.SIGKILL)  # the whole group: ffmpeg too (its own test is below)
    proc.wait()
    assert sorted(p.name for p in out.iterdir()) == before
    assert list(tmp_path.glob(".D.staging-*")), "the kill left no staging folder: nothing was tested"
    capsys.readouterr()
    assert main(["--quiet", "run", "cpf", "--duration", "5", "--no-rrd", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "a run was killed while writing" in err and ".D.staging-" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["D"]


# ----------------------------------------------------------------------------------------------
# one writer per folder
def test_a_second_writer_of_a_folder_is_refused_for_every_command(tmp_path) -> None:
    """While a process writes a folder (holds its lock), run, validate, sweep, video DIR,
    campaign (new or --resume) and benchmark into it are refused at once, exit 2, one line naming the holder;
    the lock goes with its holder and the folder can be written again."""
    d = tmp_path / "D"
    commands = [["run", "cpf", "--duration", "2"], ["validate", "cpf", "--duration", "2"],
                ["sweep", "cpf", "--duration", "2", "--current-speeds", "0"],
                ["campaign", "cpf", "--duration", "2", "--seeds", "0:2"],
                ["campaign", "cpf", "--duration", "2", "--seeds", "0:2", "--resume"],
                ["benchmark", "--tasks", "line_cross_current"]]
    argvs = [[*c, "--out", str(d)] for c in commands] + [["video", str(d)]]
    script = ("import sys; from medusa_sim.cli import main; "
              f"print([main(['--quiet', *a]) for a in {argvs!r}])")
    with exclusive(d):
        assert lock_path(d.absolute()).exists()
        done = subprocess.run([sys.executable, "-c", script], env=_env(), capture_output=True, text=True,
                              timeout=DEADLINE_S)
    assert done.stdout.strip() == str([2] * len(argvs)), done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == len(argvs), done.stderr
    assert all(f"another medusa-sim (process {os.getpid()}) is writing this folder" in line for line in lines), lines
    assert not d.exists() and list(tmp_path.iterdir()) == [], "the lock or a folder was left behind"
    assert main(["--quiet", "run", "cpf", "--duration", "2", "--no-rrd", "--out", str(d)]) == 0


def test_validate_and_sweep_called_from_python_are_refused_before_they_compute(tmp_path, monkeypatch) -> None:
    """The library's validate() and sweep() hold the folder's lock for the whole call, as the
    command line does: while another process writes the folder they are refused at once, without
    a simulation (they computed everything and were refused only when writing)."""
    from medusa_sim.errors import ConfigError
    from medusa_sim.output.compare import validate
    from medusa_sim.output.sweep import sweep
    from medusa_sim.sim import scenarios

    def never(*args, **kwargs):
        raise AssertionError("a simulation ran")

    monkeypatch.setattr("medusa_sim.output.compare.simulate", never)
    monkeypatch.setattr("medusa_sim.output.sweep.simulate", never)
    d = tmp_path / "D"
    holder = subprocess.Popen([sys.executable, "-c", "import sys; from medusa_sim.output.folders import exclusive; "
                               f"cm = exclusive({str(d)!r}); cm.__enter__(); print('held', flush=True); "
                               "sys.stdin.read()"], env=_env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        sc = scenarios.get("cpf", duration_s=2.0)
        with pytest.raises(ConfigError, match=f"process {holder.pid}"):
            validate(sc, d)
        with pytest.raises(ConfigError, match=f"process {holder.pid}"):
            sweep([({}, sc)], [], d, "kinematic")
    finally:
        holder.communicate("")
    assert not d.exists()


def test_a_campaign_resumed_while_it_runs_is_refused_and_the_run_goes_on(tmp_path) -> None:
    """Two processes, as two terminals would: a `campaign --resume` of a campaign folder that a
    campaign is writing is refused (exit 2, naming the writer's process) and leaves the folder
    alone (it would run the remaining points a second time, the part files of the two
    overwriting each other); the writer goes on and keeps its finished runs when stopped."""
    c = tmp_path / "C"
    argv = ["campaign", "cpf", "--mode", "kinematic", "--duration", "400", "--jobs", "1", "--seeds", "0:40",
            "--out", str(c)]
    first = _cli(*argv)
    _until(lambda: _holds_lock(c, first) and (c / "campaign.json").exists(), first, "the campaign folder written")
    second = subprocess.run([sys.executable, "-m", "medusa_sim.cli", "--quiet", *argv, "--resume"], env=_env(),
                            capture_output=True, text=True, timeout=DEADLINE_S)
    assert second.returncode == 2, second.stderr
    assert f"another medusa-sim (process {first.pid}) is writing this folder" in second.stderr, second.stderr
    assert first.poll() is None and _holds_lock(c, first), "the first campaign was disturbed"
    first.send_signal(signal.SIGTERM)
    assert first.wait(timeout=DEADLINE_S) == 143, _stderr(first)
    assert "add --resume to run the rest" in _stderr(first) and not lock_path(c).exists()


def test_a_lock_is_not_stale_after_its_holder_is_killed(tmp_path) -> None:
    """The kernel drops a killed holder's lock: its lock file stays but does not refuse the next
    writer, which removes it on the way out."""
    d = tmp_path / "D"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from medusa_sim.output.folders import "
                               f"exclusive; cm = exclusive({str(d)!r}); cm.__enter__(); print('held', flush=True); "
                               "sys.stdin.read()"], env=_env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    assert holder.stdout.readline().strip() == "held"
    holder.kill()
    holder.communicate()
    assert lock_path(d).exists()
    with exclusive(d):
        pass
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------------------
# no folder left behind
def test_a_failed_or_interrupted_run_leaves_no_parent_it_made(tmp_path, monkeypatch, capsys) -> None:
    """--out nest/a/b/out: a run that fails, or is stopped by SIGTERM in its simulation, removes
    the parents it created; parents that were there stay."""
    from medusa_sim.errors import DivergenceError

    (tmp_path / "kept").mkdir()

    def boom(*args, **kwargs):
        raise DivergenceError("auv0", 1.0, "injected")

    monkeypatch.setattr("medusa_sim.sim.scenario.simulate", boom)
    assert main(["--quiet", "run", "cpf", "--out", str(tmp_path / "kept" / "nest" / "a" / "b" / "out")]) == 2
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["kept"]
    proc = _cli("run", "cpf", "--duration", "20000", "--out", str(tmp_path / "nest" / "a" / "b" / "out"))
    _until(lambda: _holds_lock(tmp_path / "nest" / "a" / "b" / "out", proc), proc, "the lock taken")
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=DEADLINE_S) == 143, _stderr(proc)
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["kept"]


def test_an_out_that_cannot_be_written_is_refused_before_the_simulation(tmp_path, monkeypatch, capsys) -> None:
    """--out in /proc (no file can be made there), or a symbolic link to nothing: exit 2 with one
    line naming the folder, before any simulation (it ran whole and then failed with a
    traceback); nothing is left. A link to a folder writes that folder and keeps the link."""
    def never(*args, **kwargs):
        raise AssertionError("the simulation ran")

    monkeypatch.setattr("medusa_sim.sim.scenario.simulate", never)
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    for out, needle in [("/proc/medusa-x", "cannot write there"),
                        (str(tmp_path / "dangling"), "a symbolic link to nothing")]:
        assert main(["--quiet", "run", "cpf", "--out", out]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0] and out in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling"]
    monkeypatch.undo()
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "stale.txt").write_text("from an older run")
    (tmp_path / "link").symlink_to(tmp_path / "real")
    assert main(["--quiet", "run", "cpf", "--duration", "2", "--no-rrd", "--out", str(tmp_path / "link")]) == 0
    assert (tmp_path / "link").is_symlink() and (tmp_path / "link").resolve() == tmp_path / "real"
    assert (tmp_path / "real" / "metrics.json").exists() and not (tmp_path / "real" / "stale.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "link", "real"]


# ----------------------------------------------------------------------------------------------
# children die with their parent
def test_a_killed_video_takes_its_drawing_workers_the_resource_tracker_and_ffmpeg_with_it(tmp_path) -> None:
    """SIGKILL of a run while its two drawing processes draw: they, multiprocessing's resource
    tracker and the ffmpeg encoder all end (they lived on for ever, 320 MB a drawing process)."""
    proc = _cli("run", "cpf", "--duration", "60", "--no-rrd", "--video", "--video-seconds", "600", "--size",
                "160x120", "--video-workers", "2", "--out", str(tmp_path / "D"))

    def ready():
        found = _descendants(proc.pid)
        kinds = [("spawn_main" in c) + 2 * ("resource_tracker" in c) + 4 * ("ffmpeg" in c) for _, c in found.values()]
        return found if kinds.count(1) == 2 and 2 in kinds and 4 in kinds else None

    children = _until(ready, proc, "two drawing processes, the resource tracker and ffmpeg")
    _kill_and_check_children_die(proc, children)


@pytest.mark.parametrize("command", ["campaign", "sweep"])
def test_a_killed_pool_takes_its_workers_with_it(tmp_path, command) -> None:
    """SIGKILL of a campaign or a sweep while its two workers run points: the workers end (they
    lived on for ever, 255-310 MB each)."""
    speeds = ",".join(f"{0.01 * i:g}" for i in range(40))
    grid = ["--seeds", "0:40"] if command == "campaign" else ["--current-speeds", speeds]
    proc = _cli(command, "cpf", "--mode", "kinematic", "--duration", "400", "--jobs", "2", *grid,
                "--out", str(tmp_path / "C"))

    def ready():
        found = _descendants(proc.pid)
        workers = {p: v for p, v in found.items() if "medusa_sim.cli" in v[1]}  # forked: the parent's command
        return found if len(workers) == 2 else None

    children = _until(ready, proc, "two pool workers")
    _kill_and_check_children_die(proc, children)


def test_a_killed_ray_campaign_takes_its_local_cluster_with_it(tmp_path) -> None:
    """SIGKILL of a campaign on a local Ray cluster while its two workers run points: every
    process of the cluster ends, Ray's agents (DashboardAgent, RuntimeEnvAgent: they lived on
    for ever) included, and the watchdog that ended them too. The kill comes once the watchdog
    has taken the agents into watch (its log lists them)."""
    if importlib.util.find_spec("ray") is None:  # not imported here: importing Ray sets variables in os.environ
        pytest.skip("Ray comes with the cluster extra, which .ci/run installs")
    log = tmp_path / "reaper.log"
    err = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen([sys.executable, "-m", "medusa_sim.cli", "--quiet", "campaign", "cpf", "--mode",
                             "kinematic", "--duration", "400", "--jobs", "2", "--seeds", "0:40", "--executor", "ray",
                             "--out", str(tmp_path / "C")], env={**_env(), "MEDUSA_SIM_REAPER_LOG": str(log)},
                            stdout=subprocess.DEVNULL, stderr=err, text=True, start_new_session=True)
    proc.err_file = err

    def watched() -> set[int]:
        try:
            return {int(line.split()[0]) for line in log.read_text().splitlines()}
        except OSError:
            return set()

    def ready():
        found = _descendants(proc.pid)
        agents = {p for p, (_, c) in found.items() if c.startswith(("ray::DashboardAgent", "ray::RuntimeEnvAgent"))}
        workers = [p for p, (_, c) in found.items() if c.startswith("ray::run_point")]
        return found if len(agents) == 2 and len(workers) == 2 and agents <= watched() else None

    children = _until(ready, proc, "Ray's two agents watched and two workers running points")
    _kill_and_check_children_die(proc, children)

