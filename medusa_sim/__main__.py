"""The ``medusa-sim`` console script and ``python -m medusa_sim``: :func:`medusa_sim.cli.main`,
with a broken install (a packaged file missing or unreadable while the command line's modules
are imported, before :func:`medusa_sim.cli.main` can report it) printed as one line too, and a
reader of the output that goes away (``medusa-sim list | head -3``) ending the command quietly."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Sequence

from medusa_sim.errors import MedusaSimError

#: The exit status when the output's reader has gone: that of a process killed by SIGPIPE, which
#: is what a pipeline's other programs report in that case.
BROKEN_PIPE_STATUS = 128 + signal.SIGPIPE


def main(argv: Sequence[str] | None = None) -> int:
    """:func:`medusa_sim.cli.main` (same arguments and exit statuses); 2 with one line on stderr
    where importing the command line fails on a packaged file; :data:`BROKEN_PIPE_STATUS`, with
    nothing on stderr, where standard output's reader has closed it."""
    try:
        from medusa_sim.cli import main as cli_main
    except MedusaSimError as exc:
        print(f"medusa-sim: error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line
        return 2
    try:
        status = cli_main(argv)
        sys.stdout.flush()  # here, not at exit, where a closed pipe would print a warning
    except BrokenPipeError:
        # What is still buffered goes nowhere: the interpreter's final flush then finds no pipe.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return BROKEN_PIPE_STATUS
    return status


if __name__ == "__main__":
    sys.exit(main())
