"""The suite's guard (tests/conftest.py, process_state_restored): a test that leaves MuJoCo's
callbacks, a signal handler, the CPU affinity or the environment changed fails, naming what it
left, and the test after it runs in the process as it was."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

LEAKS = '''
import os
import signal

import mujoco


def test_leaks_a_passive_callback():
    mujoco.set_mjcb_passive(lambda model, data: None)


def test_leaks_a_signal_handler():
    signal.signal(signal.SIGUSR1, lambda signum, frame: None)


def test_leaks_an_environment_variable():
    os.environ["MEDUSA_GUARD_PROBE"] = "1"


def test_leaks_the_cpu_affinity():
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def test_after_them_the_process_is_as_it_was():
    assert mujoco.get_mjcb_passive() is None
    assert signal.getsignal(signal.SIGUSR1) is signal.SIG_DFL
    assert "MEDUSA_GUARD_PROBE" not in os.environ
    assert len(os.sched_getaffinity(0)) == CORES


def test_a_change_put_back_is_no_leak(monkeypatch):
    monkeypatch.setenv("MEDUSA_GUARD_PROBE", "2")
    mujoco.set_mjcb_passive(lambda model, data: None)
    mujoco.set_mjcb_passive(None)
'''


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs two cores and CPU affinity (Linux) to take one away")
def test_a_test_that_leaks_fails_and_the_next_runs_as_if_alone(tmp_path) -> None:
    """Four tests that each leave one thing changed fail at their teardown, each message naming
    what it left; the test after them finds the process as it was, and a test whose changes are
    put back (by monkeypatch, or by hand) passes. Run in a pytest of its own, on a copy of the
    suite's conftest, in file order."""
    (tmp_path / "tests").mkdir()
    shutil.copy(TESTS / "conftest.py", tmp_path / "tests" / "conftest.py")
    (tmp_path / "tests" / "test_leaks.py").write_text(f"CORES = {len(os.sched_getaffinity(0))}\n" + LEAKS)
    env = {**os.environ, "PYTHONPATH": str(TESTS.parent), "MUJOCO_GL": "egl"}
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                           "-rE", str(tmp_path / "tests")], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    out = done.stdout
    # a leaking test passes its call and fails at its teardown: 6 passed (its 4 calls and the 2
    # clean tests), 4 errors (the 4 teardowns)
    assert "6 passed, 4 errors" in out, out[-3000:]
    errors = {block.split()[0]: block for block in out.split("ERROR at teardown of ")[1:]}
    for test, needle in [("a_passive_callback", "mujoco.mjcb_passive: None -> <function"),
                         ("a_signal_handler", "signal handler of SIGUSR1"),
                         ("an_environment_variable", "environment variable MEDUSA_GUARD_PROBE: None -> '1'"),
                         ("the_cpu_affinity", "CPU affinity")]:
        block = errors.get(f"test_leaks_{test}", "")
        assert "the test left the process changed" in block and needle in block, (test, out[-3000:])
