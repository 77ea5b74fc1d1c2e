"""A watchdog that ends a local Ray cluster's processes if the process that started it dies.

Run as a script (``python -I reaper.py DRIVER_PID``) by :func:`medusa_sim.output.campaign`'s Ray
session, its standard input a pipe from the driver. Ray ties its GCS server and raylet to the
driver, but the raylet's agents (``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``) outlive a
driver killed by SIGKILL or the OOM killer, for ever. No process can ask the kernel to kill
another's children when it dies, so this one watches: once a second it notes the driver's
descendants that are Ray's and were not there when it started; when the pipe closes (the
driver ended: the kernel closes it however the driver dies) with the driver gone, it kills those
still alive (the same process: pid and start time) and exits. When the driver closes the pipe
itself after its ``ray.shutdown()``, it exits and kills nothing.

Standard library only, and no import of the package (it starts in some 20 ms).
"""

from __future__ import annotations

import os
import select
import signal
import sys

#: How often the driver's descendants are looked at [s] (besides when the driver asks).
SCAN_S = 1.0
#: The environment variable naming :func:`main`'s ``log``.
LOG_VARIABLE = "MEDUSA_SIM_REAPER_LOG"


def _processes() -> dict[int, tuple[int, int]]:
    """{pid: (parent pid, start time in clock ticks)} of every live process."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as fh:
                text = fh.read()
        except OSError:
            continue
        fields = text[text.rindex(b")") + 2:].split()
        found[int(entry)] = (int(fields[1]), int(fields[19]))
    return found


def _is_rays(pid: int) -> bool:
    """Whether the process is Ray's (its command names Ray: ``ray::...`` or a file of the ray package)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            command = fh.read()
    except OSError:
        return False
    return command.startswith(b"ray::") or b"/ray/" in command


def descendants(root: int) -> dict[int, int]:
    """{pid: start time} of the live descendants of ``root``."""
    table = _processes()
    found: dict[int, int] = {}
    frontier = {root}
    while frontier:
        frontier = {pid for pid, (parent, _) in table.items() if parent in frontier and pid not in found}
        found.update({pid: table[pid][1] for pid in frontier})
    return found


def main(driver: int, log: str | None = None) -> None:
    """Watch ``driver`` until the standard input closes (see the module docstring); anything the
    driver writes to it asks for a look now (it writes once Ray is started). ``log``: a file
    where each process taken into watch is written as a line (``pid start``), for diagnosis and
    for tests (that a process is watched before they kill the driver)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C reaches the whole group: the driver's end is the signal
    me = os.getpid()
    before = set(descendants(driver))
    known: dict[int, int] = {}
    while True:
        ready, _, _ = select.select([0], [], [], SCAN_S)
        if ready and not os.read(0, 4096):
            break
        new = {pid: start for pid, start in descendants(driver).items()
               if pid != me and pid not in before and pid not in known and _is_rays(pid)}
        known.update(new)
        if log and new:
            with open(log, "a") as fh:
                fh.writelines(f"{pid} {start}\n" for pid, start in new.items())
    if os.getppid() == driver:  # the driver closed the pipe itself: Ray was shut down
        return
    table = _processes()
    for pid, start in known.items():
        if pid in table and table[pid][1] == start:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


if __name__ == "__main__":
    main(int(sys.argv[1]), os.environ.get(LOG_VARIABLE))
