"""The files medusa-sim ships beside its code, found with :mod:`importlib.resources` (never
relative to a source tree), so that an editable install and a wheel find the same files.

- the vehicle models: package data of the ``models`` package (the project's ``models/`` folder),
  one folder per model as mujoco_menagerie has them: ``models/medusa/`` holds ``medusa.xml`` (the
  vehicle alone), ``scene.xml`` (the environment), ``vehicle.toml`` (the hydrodynamic and thruster
  parameters), its ``README.md`` and its ``LICENSE``;
- the examples: package data of :mod:`medusa_sim.examples` (``survey.toml``,
  ``turn_in_current.csv``).

A file that is missing or cannot be read is a :class:`~medusa_sim.errors.ResourceError` naming it
(a broken install), which the command line prints as one line.
"""

from __future__ import annotations

import os
import sys
import tomllib
from importlib import resources
from pathlib import Path

from medusa_sim.errors import ResourceError

#: The package whose data are the vehicle models.
MODELS_PACKAGE = "models"
#: The model folder of MEDUSA, inside :data:`MODELS_PACKAGE`.
MEDUSA_MODEL = "medusa"
#: The package whose data are the examples.
EXAMPLES_PACKAGE = "medusa_sim.examples"
#: What every message about a broken install ends with.
REINSTALL = "medusa-sim's installation is incomplete; reinstall it (pip install --force-reinstall medusa-sim)"


def packaged_file(package: str, *parts: str) -> Path:
    """A file that ``package`` carries as package data, on the file system.

    Args:
        package: the package (:data:`MODELS_PACKAGE`, :data:`EXAMPLES_PACKAGE`).
        parts: the file's path inside the package, one folder per part.

    Raises:
        ResourceError: the package cannot be imported, is not on the file system (a zip), or
            the file is missing or cannot be read; the message names it.
    """
    where = "/".join((package.replace(".", "/"), *parts))
    try:
        root = resources.files(package)
    except (ImportError, TypeError) as exc:  # TypeError: a module of that name, not a package
        top = sys.modules.get(package.split(".")[0])
        found = getattr(top, "__file__", None)
        why = _missing_because(package, Path(found)) if found else REINSTALL
        raise ResourceError(f"packaged file {where}: package {package!r} not found ({exc}); {why}") from None
    target = root.joinpath(*parts)
    if not isinstance(target, Path):
        raise ResourceError(f"packaged file {where}: {package!r} is not installed as files on disk "
                            f"({type(target).__name__}); install medusa-sim unpacked")
    if not target.is_file():
        raise ResourceError(f"packaged file {target} is missing; {_missing_because(package, root)}")
    if not os.access(target, os.R_OK):
        raise ResourceError(f"packaged file {target} cannot be read (permission denied); {REINSTALL}")
    return target


def _missing_because(package: str, found: Path) -> str:
    """Why ``package``'s file is missing, ``found`` being where the package (its folder) or a
    module of its top-level name (its file) was found: a broken install, or, where that top-level
    package or module is not installed beside :mod:`medusa_sim` (a folder or module of the same
    name, such as a project's own ``models``, earlier on ``sys.path``), it shadowing medusa-sim's."""
    import medusa_sim

    depth = package.count(".")
    top = found if found.is_file() or depth == 0 else found.parents[depth - 1]
    ours = Path(medusa_sim.__file__).resolve().parent.parent
    if top.resolve().parent != ours:
        name = package.split(".")[0]
        return (f"the {name!r} imported is {top}, not medusa-sim's (in {ours}): a folder or module "
                f"named {name!r} earlier on sys.path (the current folder's, or PYTHONPATH's) shadows it")
    return REINSTALL


def model_file(name: str, model: str = MEDUSA_MODEL) -> Path:
    """One file of a model folder (``model_file("scene.xml")``).

    Raises:
        ResourceError: missing or unreadable (see :func:`packaged_file`).
    """
    return packaged_file(MODELS_PACKAGE, model, name)


def example_file(name: str) -> Path:
    """One of the examples' data files (``example_file("survey.toml")``).

    Raises:
        ResourceError: missing or unreadable (see :func:`packaged_file`).
    """
    return packaged_file(EXAMPLES_PACKAGE, name)


def read_text(path: Path) -> str:
    """A packaged file's text (UTF-8).

    Raises:
        ResourceError: it cannot be read or is not UTF-8 text, naming it.
    """
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ResourceError(f"packaged file {path} cannot be read ({exc.strerror}); {REINSTALL}") from None
    except UnicodeDecodeError as exc:
        raise ResourceError(f"packaged file {path} is not UTF-8 text ({exc.reason}); {REINSTALL}") from None


def read_toml(path: Path) -> dict:
    """A packaged TOML document.

    Raises:
        ResourceError: it cannot be read or is not valid TOML, naming it.
    """
    try:
        return tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError as exc:
        raise ResourceError(f"packaged file {path} is not valid TOML ({exc}); {REINSTALL}") from None
