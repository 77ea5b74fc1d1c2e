"""Campaigns: a grid times seeds, streamed to Parquet, resumable, on a process pool or Ray."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest

from medusa_sim.cli import main
from medusa_sim.errors import ConfigError
from medusa_sim.output.campaign import WALL_CLOCK_COLUMNS, parse_seeds, read_rows

#: 8 points: two message-loss probabilities times four seeds of cpf_etc, 20 s on the hulls.
EIGHT = ["campaign", "cpf_etc", "--param", "comms.loss=0,0.3", "--seeds", "0:4", "--duration", "20",
         "--mode", "dynamic"]


def _table(folder):
    """The campaign table without the wall-clock columns, as JSON text (NaN-safe equality)."""
    rows = pq.read_table(folder / "campaign.parquet").to_pylist()
    return json.dumps([{k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in rows],
                      sort_keys=True)


def test_parse_seeds():
    """A:B is seeds A to B-1; a list is itself; empty, negative or repeated seeds are refused."""
    assert parse_seeds("0:4") == [0, 1, 2, 3]
    assert parse_seeds("7") == [7] and parse_seeds("1,5,9") == [1, 5, 9]
    for bad in ("3:3", "-1:2", "a:b", "1,1"):
        with pytest.raises(ConfigError, match="--seeds"):
            parse_seeds(bad)


def test_eight_points_locally_and_on_ray_give_identical_tables(tmp_path):
    """The same 8-point campaign on the local process pool (2 workers) and on a local Ray cluster
    (2 CPUs) gives the same table, bit for bit apart from the wall-clock columns: a row depends
    only on its point (scenario, parameters, seed), not on the executor or the finishing order.
    The rows are in grid order (loss slowest, then seed) and each run's seed is its own."""
    pytest.importorskip("ray", reason="Ray comes with the cluster extra, which .ci/run installs")
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert main(["--quiet", *EIGHT, "--jobs", "2", "--out", str(local)]) == 0
    assert main(["--quiet", *EIGHT, "--executor", "ray", "--jobs", "2", "--out", str(on_ray)]) == 0
    assert _table(local) == _table(on_ray)
    rows = pq.read_table(local / "campaign.parquet").to_pylist()
    assert [(r["param.comms.loss"], r["seed"]) for r in rows] == [(loss, s) for loss in (0, 0.3) for s in range(4)]
    assert all(r["status"] == "ok" and r["verdict"] is not None for r in rows)
    assert len({r["cross_track_rms_last_quarter_m"] for r in rows}) > 4, "seeds and loss must change the runs"
    for name in ("campaign.md", "campaign.png", "campaign.json"):
        assert (local / name).stat().st_size > 0


def test_an_interrupted_campaign_keeps_its_rows_and_resume_runs_only_the_rest(tmp_path, monkeypatch):
    """Interrupted after 3 of 8 runs (a KeyboardInterrupt from the progress bar, as Ctrl-C would
    arrive), the folder keeps those 3 rows; --resume runs exactly the 5 others (counted by the
    simulations it starts) and the table equals an uninterrupted campaign's."""
    from medusa_sim.sim import progress, scenario

    args = [*EIGHT[:4], "--seeds", "0:4", "--duration", "10", "--mode", "kinematic", "--jobs", "1"]
    whole = tmp_path / "whole"
    assert main(["--quiet", *args, "--out", str(whole)]) == 0

    class Interrupting(progress.Progress):
        def step(self, n=1):
            super().step(n)
            if self.value >= 3:
                raise KeyboardInterrupt

    out = tmp_path / "cut"
    monkeypatch.setattr(progress, "Progress", Interrupting)
    assert main(["--quiet", *args, "--out", str(out)]) == 130
    assert len(read_rows(out)) == 3
    monkeypatch.undo()

    started = []
    real = scenario.simulate

    def counting(sc, *a, **k):
        started.append(sc.formation.seed)
        return real(sc, *a, **k)

    monkeypatch.setattr(scenario, "simulate", counting)
    assert main(["--quiet", *args, "--resume", "--out", str(out)]) == 0
    assert len(started) == 5
    assert _table(out) == _table(whole)


def test_failed_and_timed_out_runs_are_rows_and_the_exit_code_says_so(tmp_path, monkeypatch):
    """A run that raises is a row with status failed and its error; past --timeout, status
    timeout. The others run; the exit code is 1 when any failed."""
    from medusa_sim.sim import scenario

    real = scenario.simulate

    def flaky(sc, *a, **k):
        if sc.formation.seed == 1:
            raise ValueError("made to fail")
        return real(sc, *a, **k)

    monkeypatch.setattr(scenario, "simulate", flaky)
    out = tmp_path / "flaky"
    assert main(["--quiet", "campaign", "cpf", "--seeds", "0:3", "--duration", "10", "--mode", "kinematic",
                 "--jobs", "1", "--out", str(out)]) == 1
    rows = pq.read_table(out / "campaign.parquet").to_pylist()
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert rows[1]["error"] == "ValueError: made to fail" and rows[1]["verdict"] is None
    monkeypatch.undo()
    slow = tmp_path / "slow"
    assert main(["--quiet", "campaign", "cpf", "--seeds", "0:2", "--mode", "kinematic", "--timeout", "1e-6",
                 "--jobs", "1", "--out", str(slow)]) == 1
    rows = pq.read_table(slow / "campaign.parquet").to_pylist()
    assert [r["status"] for r in rows] == ["timeout", "timeout"]
    assert "timeout" in rows[0]["error"]


def test_campaign_refuses_bad_input_before_running(tmp_path, capsys):
    """A bad parameter value, a --seed, an occupied folder or a resume of a different campaign:
    exit 2 with the field named, and nothing run."""
    out = tmp_path / "c"
    assert main(["--quiet", "campaign", "cpf", "--param", "comms.loss=2", "--out", str(out)]) == 2
    assert "comms.loss" in capsys.readouterr().err and not out.exists()
    assert main(["--quiet", "campaign", "cpf", "--seed", "3", "--out", str(out)]) == 2
    assert "--seeds" in capsys.readouterr().err
    assert main(["--quiet", "campaign", "cpf", "--seeds", "0:1", "--duration", "5", "--mode", "kinematic",
                 "--out", str(out)]) == 0
    assert main(["--quiet", "campaign", "cpf", "--seeds", "0:1", "--duration", "5", "--mode", "kinematic",
                 "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["--quiet", "campaign", "cpf", "--seeds", "0:1", "--duration", "6", "--mode", "kinematic",
                 "--resume", "--out", str(out)]) == 2
    assert "options differ" in capsys.readouterr().err
