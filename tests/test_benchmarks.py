"""The benchmark runner: one package, one command, one JSON format (the timings themselves are
measured by running the benchmarks, never by tests)."""

from __future__ import annotations

import json

import pytest

from medusa_sim import benchmarks
from medusa_sim.benchmarks.__main__ import main


@pytest.mark.parametrize("name", sorted(benchmarks.BENCHMARKS))
def test_every_benchmark_is_reachable_by_name(name, capsys):
    """Each registered benchmark imports and answers --help under the runner's name for it (a
    module that still parsed sys.argv, or was left out of the package, fails here)."""
    with pytest.raises(SystemExit) as done:
        benchmarks.module(name).main(["--help"])
    assert done.value.code == 0
    assert f"python -m medusa_sim.benchmarks {name}" in capsys.readouterr().out


def test_the_record_is_json_with_the_machine_and_the_figures(tmp_path, monkeypatch):
    """run_benchmark writes {benchmark, argv, medusa_sim, machine, figures}, the figures exactly
    as main returned them; a NaN figure is refused rather than written as invalid JSON, and
    leaves no file."""
    class Fake:
        @staticmethod
        def main(argv):
            return {"wall_s": 1.25, "argv_seen": argv}

    monkeypatch.setattr(benchmarks, "module", lambda name: Fake)
    path = tmp_path / "b.json"
    assert benchmarks.run_benchmark("run", ["--duration", "5"], path) == 0
    rec = json.loads(path.read_text())
    assert rec["benchmark"] == "run" and rec["argv"] == ["--duration", "5"]
    assert rec["figures"] == {"wall_s": 1.25, "argv_seen": ["--duration", "5"]}
    assert set(rec["machine"]) == {"cpus", "python", "platform"}
    Fake.main = staticmethod(lambda argv: {"wall_s": float("nan")})
    with pytest.raises(ValueError):
        benchmarks.run_benchmark("run", [], tmp_path / "nan.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.json"]


def test_the_runner_lists_and_refuses_unknown_names(capsys):
    """No name: the list, one line each; an unknown name: argparse's error naming the choices."""
    assert main([]) == 0
    listed = capsys.readouterr().out
    assert all(f"  {name} " in listed for name in benchmarks.BENCHMARKS)
    with pytest.raises(SystemExit) as done:
        main(["nosuch"])
    assert done.value.code == 2 and "nosuch" in capsys.readouterr().err
