"""``python -m medusa_sim.bench.reference``: run the reference design (the tasks' own) over the
frozen version and store its figures, every task and seed, in ``reference_v1.json`` (what every
design's figures are normalised by). Run it after a change that moves the reference's figures
(the simulator's physics, a default of the stack); a change to the task set is a new version.

It refuses to store figures of a reference that fails a run (a reference must pass every task).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from controllers.errors import ConfigError
from medusa_sim.bench import score
from medusa_sim.bench.run import REFERENCE_COMMAND, REFERENCE_FILE, Design, collect, figures_of, task_of
from medusa_sim.bench.suite import load


def regenerate(out_file: Path, jobs: int | None = None, work_dir: str | None = None) -> dict:
    """Run the reference over the frozen version and write its figures to ``out_file``.

    Raises:
        ConfigError: the reference fails a run (naming it).
    """
    suite = load()
    with tempfile.TemporaryDirectory(dir=work_dir) as tmp:
        rows, _ = collect(suite, Design(), Path(tmp) / "reference", jobs=jobs)
    for row in rows:
        why = score.failure(row, suite.tasks[task_of(row)].figures, suite.max_filter_lost_s,
                            suite.diverged_min_m)
        if why:
            raise ConfigError(f"the reference fails task {task_of(row)}, seed {row['seed']}: {why}")
    data = {"version": suite.version, "definition_sha256": suite.definition_sha256,
            "scenarios_sha256": suite.scenarios_sha256(), "regenerate": REFERENCE_COMMAND,
            "figures": figures_of(rows)}
    tmp_file = out_file.with_suffix(".tmp")
    tmp_file.write_text(json.dumps(data, indent=1, sort_keys=True, allow_nan=False) + "\n")
    os.replace(tmp_file, out_file)
    return data


def main(argv: list[str] | None = None) -> int:
    """Regenerate the stored reference (default: the package's own file)."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.bench.reference", description=__doc__)
    parser.add_argument("--out", default=str(Path(__file__).with_name(REFERENCE_FILE)))
    parser.add_argument("--jobs", type=int, default=None)
    args = parser.parse_args(argv)
    data = regenerate(Path(args.out), args.jobs)
    print(f"wrote {args.out}: {sum(len(v) for v in data['figures'].values())} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
