"""The command-line reference generated from the parser (medusa_sim.tools.cli_reference)."""

from __future__ import annotations

import argparse

from medusa_sim.cli import _parser
from medusa_sim.tools import cli_reference


def test_every_subcommand_and_option_is_in_the_reference():
    """One section per subcommand, and every option of each in its table."""
    parser = _parser()
    page = cli_reference.markdown(parser)
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    sections = page.split("\n## ")
    for name, command in sub.choices.items():
        (section,) = [s for s in sections if s.startswith(f"`medusa-sim {name}`")]
        for action in command._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help", "--quiet"):
                    assert f"`{option}" in section, (name, option)
    assert "| `--version` |" in page and "`--quiet` may also follow the subcommand." in page


def test_a_small_parser_gives_this_page(monkeypatch):
    """Names with metavars, defaults only where typed, required options, hidden choices and
    %(default)s expanded; usage lines at the reference's width whatever COLUMNS says."""
    monkeypatch.setenv("COLUMNS", "30")
    parser = argparse.ArgumentParser(prog="tool", description="A tool.")
    parser.add_argument("--quiet", action="store_true", help="no bars")
    sub = parser.add_subparsers(dest="command", required=True)
    go = sub.add_parser("go", help="go somewhere")
    go.add_argument("where", help="a place | or another")
    go.add_argument("--out", required=True, help="folder")
    go.add_argument("--speed", type=float, default=0.5, metavar="MPS", help="at %(default)s m/s")
    go.add_argument("--mode", choices=("slow", "fast"), default="slow")
    go.add_argument("--law", choices=("a", "b"), metavar="NAME", default=None)
    go.add_argument("--fault", action="append", default=[], help="repeatable")
    go.add_argument("--video", action="store_true", help="draw it")
    sub.add_parser("stop", help="stop")
    page = cli_reference.markdown(parser)
    assert "| `where` |  | a place \\| or another |" in page
    assert "| `--out OUT` |  | required; folder |" in page
    assert "| `--speed MPS` | `0.5` | at 0.5 m/s |" in page
    assert "| `--mode {slow,fast}` | `slow` |  |" in page
    assert "| `--law NAME` |  | one of `a`, `b` |" in page
    assert "| `--fault FAULT` |  | repeatable |" in page
    assert "| `--video` |  | draw it |" in page
    assert "## `tool stop`\n\nstop\n\n```text\nusage: tool stop [-h]\n```\n\nNo arguments." in page
    assert "usage: tool go [-h] --out OUT [--speed MPS] [--mode {slow,fast}] [--law NAME] [--fault FAULT]" in page
    assert "COLUMNS" not in page and cli_reference.os.environ["COLUMNS"] == "30"


def test_main_writes_the_page(tmp_path, capsys):
    out = tmp_path / "cli.md"
    assert cli_reference.main(["--out", str(out)]) == 0
    assert capsys.readouterr().out == f"wrote {out}\n"
    assert out.read_text(encoding="utf-8").startswith("# Command-line reference\n")
