"""``medusa-sim list`` and ``medusa-sim --version``: what can be named on the command line and in a
scenario file (scenarios, path-following laws, controllers, filter profiles), one line each, the
line drawn from the entry's own docstring (its first sentence), and the installed version.

A kind of entry is one line of :data:`KINDS`: its name and a function that returns each entry's
name and docstring.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import re
from collections.abc import Callable, Mapping
from importlib import metadata

#: The distribution whose metadata give ``--version``.
DISTRIBUTION = "medusa-sim"


def version() -> str:
    """The installed distribution's version (its metadata), or a note that there is none."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown (not installed: no package metadata)"


def _docs(entries: Mapping[str, object]) -> dict[str, str]:
    """Each entry's name and docstring (empty where it has none)."""
    return {name: inspect.getdoc(obj) or "" for name, obj in entries.items()}


def _scenarios() -> dict[str, str]:
    """The registered scenarios (:mod:`medusa_sim.sim.scenarios`): the factory's docstring."""
    return _docs(importlib.import_module("medusa_sim.sim.scenarios").SCENARIOS)


def _laws() -> dict[str, str]:
    """The path-following laws: the built-in ones (:class:`controllers.pf.LawName`, the docstring
    of the class :meth:`controllers.pf.LawSpec.build` makes of each) and those installed packages
    register (entry-point group ``medusa_sim.laws``; :mod:`medusa_sim.sim.plugins`)."""
    from controllers.paths import Line
    from controllers.pf import LawName, LawSpec

    probe = Line((0.0, 0.0), 0.0, 1.0)
    return _docs({law.value: type(LawSpec(law).build(probe, 1.0)) for law in LawName}) | _registered("law")


def _controllers() -> dict[str, str]:
    """The controllers that can drive a run: ``formation``, the thesis's layered stack (its
    layers, CPF, ETC, MPF, CMFC and the filters, are set by the scenario), and those installed
    packages register (entry-point group ``medusa_sim.controllers``)."""
    from controllers.formation import FormationController

    return _docs({"formation": FormationController}) | _registered("controller")


def _registered(kind: str) -> dict[str, str]:
    """The plug-ins of ``kind`` installed packages register: name -> its class's docstring."""
    from medusa_sim.sim import plugins

    out = {}
    for name in plugins.registered(kind):
        try:
            out[name] = plugins.load_class(name, kind)[0].__doc__ or ""
        except plugins.PluginError as exc:
            out[name] = f"(cannot be loaded: {exc})"
    return out


def _profiles() -> dict[str, str]:
    """The filter profiles (:class:`medusa_sim.sim.profiles.FilterProfile`): each one's entry in
    the module docstring's list (a line ````name```` and the paragraph indented under it)."""
    profiles = importlib.import_module("medusa_sim.sim.profiles")
    lines = (profiles.__doc__ or "").splitlines()
    docs = {}
    for profile in profiles.FilterProfile:
        start = lines.index(f"``{profile.value}``") + 1 if f"``{profile.value}``" in lines else len(lines)
        body = []
        for line in lines[start:]:
            if not line.startswith(" "):
                break
            body.append(line.strip())
        docs[profile.value] = "\n".join(body)
    return docs


#: The kinds ``medusa-sim list`` knows, in the order it prints them: kind -> entry name -> docstring.
KINDS: dict[str, Callable[[], dict[str, str]]] = {
    "scenarios": _scenarios,
    "laws": _laws,
    "controllers": _controllers,
    "profiles": _profiles,
}

_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")  # :class:`x.Y` (a Sphinx role) -> x.Y
_LITERAL = re.compile(r"``([^`]+)``")
_SENTENCE_END = re.compile(r"(?<=[.!?])\s+(?=[A-Z])")


#: What a kind whose entries are not all there is takes besides them (printed after its list).
PLUG_IN_KINDS = {
    "laws": "(and your own: FILE.py:Class or package.module:Class, e.g. --pf-law my_law.py:CourseLOS)",
    "controllers": "(and your own: FILE.py:Class or package.module:Class, e.g. --controller my_ctl.py:MyController)",
}


def summary(doc: str) -> str:
    """A docstring's first sentence on one line, without reStructuredText markup (``""`` for none)."""
    paragraph = " ".join(doc.strip().split("\n\n")[0].split())
    text = _LITERAL.sub(r"\1", _ROLE.sub(r"\1", paragraph))
    return _SENTENCE_END.split(text, maxsplit=1)[0]


def entries(kind: str) -> list[tuple[str, str]]:
    """``kind``'s entries as (name, one-line description), sorted by name."""
    return sorted((name, summary(doc)) for name, doc in KINDS[kind]().items())


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """The ``list`` subcommand, on the command line's subparsers."""
    cmd = sub.add_parser("list", parents=parents, help=f"what can be named ({', '.join(KINDS)}), one line "
                         "each")
    cmd.add_argument("kind", nargs="?", choices=tuple(KINDS), default=None, help="one kind (default: all)")


def run(args: argparse.Namespace) -> None:
    """Print the entries of ``args.kind`` (every kind under its heading when None)."""
    kinds = list(KINDS) if args.kind is None else [args.kind]
    for kind in kinds:
        rows = entries(kind)
        indent = "  " if len(kinds) > 1 else ""
        if len(kinds) > 1:
            print(f"{kind}:")
        width = max(len(name) for name, _ in rows)
        for name, text in rows:
            print(f"{indent}{name:<{width}}  {text}".rstrip())
        if kind in PLUG_IN_KINDS:
            print(f"{indent}{PLUG_IN_KINDS[kind]}")
