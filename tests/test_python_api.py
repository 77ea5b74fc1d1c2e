"""docs/python-api.md: every Python block of the page runs as written, in order, in a fresh
folder (the page promises it; a block that stops working fails here)."""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "python-api.md"


def test_every_python_block_of_the_api_page_runs(tmp_path, monkeypatch, capsys):
    """The blocks share one namespace, as a reader's session would; the last ones write a run
    folder and a sweep, which must then hold their files."""
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)
    assert len(blocks) >= 5
    (tmp_path / "medusa_sim" / "examples").mkdir(parents=True)
    shutil.copy(ROOT / "medusa_sim" / "examples" / "my_law.py", tmp_path / "medusa_sim" / "examples")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"{PAGE.name} block {i + 1}", "exec"), namespace)
    assert (tmp_path / "out" / "my_line" / "scenario.toml").is_file()
    assert (tmp_path / "out" / "my_sweep" / "sweep.csv").is_file()
    assert (tmp_path / "out" / "my_campaign" / "campaign.parquet").is_file()
    assert namespace["back"].channels == {} and namespace["circling"].channel_units == {"range_from_start_m": "m"}
    # the page's circler: surge 0.5 m/s at 0.05 rad/s is a circle of 10 m; after 60 s it has turned
    # 3 rad, its chord from the start 2 R sin(1.5) = 19.95 m (0.1 m: the Euler steps and the last
    # sample's 0.5 m/s x one control period)
    away = namespace["circling"].channels["range_from_start_m"]
    assert abs(away.max() - 20.0 * math.sin(1.5)) < 0.1, away.max()
    out = capsys.readouterr().out
    assert "PM " in out and "CourseLOS" in out
