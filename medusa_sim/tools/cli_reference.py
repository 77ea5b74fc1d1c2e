"""The command line's reference as Markdown, generated from its argparse parser, so that the
reference always says what the code accepts: the global options, then one section per
subcommand with its usage line, what it does, and a table of its arguments (name, default,
description).

    python -m medusa_sim.tools.cli_reference --out docs/cli.md
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

#: The width of the usage lines [columns].
WIDTH = 100
#: The arguments every subcommand repeats from the global ones; listed once, under the globals.
_GLOBAL_ONLY = {"-h", "--help", "--quiet"}


def _cell(text: str) -> str:
    """Text fit for one Markdown table cell (pipes escaped, on one line)."""
    return " ".join(text.split()).replace("|", "\\|")


def _name(action: argparse.Action) -> str:
    """An argument as typed: its option strings with the metavar, or a positional's name."""
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    takes_value = action.nargs != 0
    metavar = ""
    if takes_value:
        metavar = action.metavar or (("{" + ",".join(map(str, action.choices)) + "}") if action.choices
                                     else action.dest.upper())
        metavar = f" {metavar}"
    return ", ".join(f"`{option}{metavar}`" for option in action.option_strings)


def _default(action: argparse.Action) -> str:
    """The default as typed on the command line: none for flags, positionals and required
    options, nor where it is not a plain number or word (a parsed structure, an empty list)."""
    if (not action.option_strings or action.required or action.nargs == 0
            or not isinstance(action.default, int | float | str) or action.default == argparse.SUPPRESS):
        return ""
    return f"`{action.default}`"


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The argument's help with argparse's own expansions (``%(default)s``), plus its choices."""
    text = parser._get_formatter()._expand_help(action) if action.help else ""
    shown = action.option_strings and action.metavar is None  # the name shows them: {a,b}
    if action.choices and not shown and not isinstance(action.choices, dict):
        choices = ", ".join(f"`{c}`" for c in action.choices)
        text = f"{text} (one of {choices})" if text else f"one of {choices}"
    if action.required and action.option_strings:
        text = f"required; {text}" if text else "required"
    return _cell(text)


def _table(parser: argparse.ArgumentParser, actions: list[argparse.Action]) -> list[str]:
    rows = ["| argument | default | description |", "| --- | --- | --- |"]
    rows += [f"| {_name(a)} | {_default(a)} | {_help(parser, a)} |" for a in actions]
    return rows


def _subcommands(parser: argparse.ArgumentParser) -> tuple[argparse._SubParsersAction, dict[str, str]]:
    """The parser's subcommands action and each subcommand's one-line help."""
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return action, {choice.dest: choice.help or "" for choice in action._choices_actions}


def markdown(parser: argparse.ArgumentParser | None = None) -> str:
    """The reference of ``parser`` (default: medusa-sim's own) as one Markdown page, its usage
    lines wrapped at :data:`WIDTH` columns whatever the terminal's width."""
    if parser is None:
        from medusa_sim.cli import _parser

        parser = _parser()
    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(WIDTH)  # argparse's formatters take their width from it
    try:
        return _page(parser)
    finally:
        if columns is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = columns


def _page(parser: argparse.ArgumentParser) -> str:
    sub, helps = _subcommands(parser)
    lines = ["# Command-line reference", "",
             "Generated from the command line's own parser (`python -m medusa_sim.tools.cli_reference`).", "",
             f"```text\n{parser.format_usage().strip()}\n```", "", _cell(parser.description or ""), "",
             "## Global options", ""]
    lines += _table(parser, [a for a in parser._actions if a is not sub])
    lines += ["", "`--quiet` may also follow the subcommand.", ""]
    for name, command in sub.choices.items():
        actions = [a for a in command._actions if not set(a.option_strings) & _GLOBAL_ONLY]
        lines += [f"## `{parser.prog} {name}`", "", _cell(helps.get(name, "")), "",
                  f"```text\n{command.format_usage().strip()}\n```", ""]
        lines += _table(command, actions) if actions else ["No arguments."]
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Write the reference to ``--out`` (default: standard output)."""
    cli = argparse.ArgumentParser(prog="python -m medusa_sim.tools.cli_reference", description=__doc__.split("\n\n")[0])
    cli.add_argument("--out", default=None, help="Markdown file to write (default: standard output)")
    args = cli.parse_args(argv)
    text = markdown()
    if args.out is None:
        sys.stdout.write(text)
    else:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
