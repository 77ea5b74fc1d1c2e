"""The ``medusa-sim`` console script and ``python -m medusa_sim``: :func:`medusa_sim.cli.main`,
with a broken install (a packaged file missing or unreadable while the command line's modules
are imported, before :func:`medusa_sim.cli.main` can report it) printed as one line too."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from medusa_sim.errors import MedusaSimError


def main(argv: Sequence[str] | None = None) -> int:
    """:func:`medusa_sim.cli.main` (same arguments and exit statuses); 2 with one line on stderr
    where importing the command line fails on a packaged file."""
    try:
        from medusa_sim.cli import main as cli_main
    except MedusaSimError as exc:
        print(f"medusa-sim: error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line
        return 2
    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
