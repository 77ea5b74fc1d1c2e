"""A researcher's own controller or path-following law, named by a spec.

A spec is ``path/to/file.py:Class`` (a file, relative to the scenario file that names it, else
to the working folder), ``package.module:Class`` (an importable module), or a name an installed
package registers in the entry-point group ``medusa_sim.controllers`` or ``medusa_sim.laws``
(``medusa-sim list controllers|laws``).

The two kinds, and how they are built:

- a **controller** (:class:`controllers.interface.Controller`: ``reset`` and ``step``) drives every
  vehicle instead of the thesis's stack: ``Class(**args)`` with the scenario's
  ``[controller] args``;
- a **law** (:class:`controllers.pf.PathFollowingLaw`) replaces one AUV's path-following law
  inside the thesis's stack (CPF, ETC, CMFC and the filters around it):
  ``Class(path, speed_mps=..., s0_m=..., **law_args)``, with the AUV's path
  (:class:`controllers.paths.Path`), nominal speed and initial arc length.

Whatever fails (a spec that does not import, a missing class, a constructor or a ``step`` that
raises) is a :class:`PluginError` on one line naming the spec (and the time, for ``step``), so
the command line exits 2 before writing anything.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from controllers.errors import ConfigError
from controllers.fields import check_finite_arguments, param
from controllers.interface import Commands, Measurements, VehicleInfo

#: Entry-point groups installed packages register their designs in, by kind.
GROUPS = {"controller": "medusa_sim.controllers", "law": "medusa_sim.laws"}


class PluginError(ConfigError):
    """A plug-in that cannot be loaded, built or run."""


@dataclass(frozen=True)
class PluginOrigin:
    """Where a plug-in's class came from (what the run's records name).

    Attributes:
        spec: the spec as resolved (a file's path absolute).
        file: the source file it was loaded from (None: unknown, e.g. a compiled module).
        sha256: that file's SHA-256 (None without a file).
    """

    spec: str
    file: str | None
    sha256: str | None

    def record(self) -> dict[str, Any]:
        """The plain record of metrics.json and campaign.json."""
        return {"spec": self.spec, "file": self.file, "sha256": self.sha256}


def is_spec(text: str) -> bool:
    """True for a plug-in spec (``FILE.py:Class``, ``module:Class``) rather than a name."""
    return ":" in text


def resolve(spec: str, folder: Path | None) -> str:
    """The spec with a relative ``.py`` file made absolute: relative to ``folder`` (the scenario
    file's) when the file is there, else to the working folder. Other specs are unchanged."""
    module, sep, cls = spec.rpartition(":")
    if not sep or not module.endswith(".py"):
        return spec
    path = Path(module).expanduser()
    if not path.is_absolute():
        near = (folder / path) if folder is not None else None
        path = near if near is not None and near.is_file() else Path.cwd() / path
    return f"{path.resolve()}:{cls}"


def load_class(spec: str, kind: str) -> tuple[type, PluginOrigin]:
    """The class a spec names, and where it came from.

    Args:
        spec: ``FILE.py:Class``, ``module:Class`` or a registered name.
        kind: "controller" or "law" (the entry-point group of a name).

    Raises:
        PluginError: the file or module does not import, or has no such class, naming the spec.
    """
    if not is_spec(spec):
        return _registered(spec, kind)
    module_name, _, cls_name = spec.rpartition(":")
    if not module_name or not cls_name:
        raise PluginError(f"{kind} {spec!r}: expected FILE.py:Class or package.module:Class")
    module = _import_file(spec, module_name) if module_name.endswith(".py") else _import_module(spec, module_name)
    cls = getattr(module, cls_name, None)
    if not isinstance(cls, type):
        own = sorted(n for n, v in vars(module).items() if isinstance(v, type) and v.__module__ == module.__name__)
        raise PluginError(f"{kind} {spec!r}: {module_name} has no class {cls_name!r} (its classes: "
                          f"{', '.join(own) or 'none'})")
    return cls, _origin(spec, module)


def check_arguments(spec: str, kind: str, *args: Any, **kwargs: Any) -> None:
    """Check, without building it, that the class a spec names takes these arguments (a sweep
    or a campaign checks every point's plug-ins so before any run).

    Raises:
        PluginError: it cannot be loaded, or its constructor does not take them, naming the spec.
    """
    cls, _ = load_class(spec, kind)
    try:
        signature = inspect.signature(cls)
    except (TypeError, ValueError):
        return  # a constructor Python cannot describe: its own call will say
    try:
        signature.bind(*args, **kwargs)
    except TypeError as exc:
        raise PluginError(f"{kind} {spec!r}: {cls.__name__}({', '.join(f'{k}={v!r}' for k, v in kwargs.items())}): "
                          f"{exc}") from None


def _import_file(spec: str, file_name: str):
    path = Path(file_name)
    if not path.is_file():
        raise PluginError(f"{spec!r}: no file {file_name}")
    where = str(path.resolve()).encode()
    digest = hashlib.sha256(where + b"\0" + path.read_bytes()).hexdigest()[:16]
    name = f"medusa_sim_plugin_{path.stem}_{digest}"  # one module per file and content (a copy is its own)
    if name in sys.modules:
        return sys.modules[name]
    loader_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(loader_spec)
    folder = str(path.resolve().parent)
    sys.path.insert(0, folder)  # while it imports, the modules beside it can be imported by it
    try:
        loader_spec.loader.exec_module(module)
    except Exception as exc:
        raise PluginError(f"{spec!r}: importing {file_name} failed: {type(exc).__name__}: {exc}") from exc
    finally:
        sys.path.remove(folder)
    sys.modules[name] = module
    return module


def _import_module(spec: str, module_name: str):
    try:
        return importlib.import_module(module_name)
    except Exception as exc:
        raise PluginError(f"{spec!r}: importing {module_name} failed: {type(exc).__name__}: {exc}") from exc


def _origin(spec: str, module) -> PluginOrigin:
    file = getattr(module, "__file__", None)
    digest = hashlib.sha256(Path(file).read_bytes()).hexdigest() if file and Path(file).is_file() else None
    return PluginOrigin(spec, str(Path(file).resolve()) if file else None, digest)


def registered(kind: str) -> dict[str, str]:
    """The names installed packages register for ``kind``: {name: "module:Class"}."""
    return {ep.name: ep.value for ep in entry_points(group=GROUPS[kind])}


def _registered(name: str, kind: str) -> tuple[type, PluginOrigin]:
    found = [ep for ep in entry_points(group=GROUPS[kind]) if ep.name == name]
    if not found:
        raise PluginError(f"{kind} {name!r}: not a spec (FILE.py:Class or package.module:Class) and no installed "
                          f"package registers it (entry points {GROUPS[kind]}: {sorted(registered(kind))})")
    return load_class(found[0].value, kind)


def build(spec: str, kind: str, *args: Any, **kwargs: Any) -> tuple[Any, PluginOrigin]:
    """An instance of the class a spec names.

    Raises:
        PluginError: it cannot be loaded, or its constructor raises, naming the spec.
    """
    cls, origin = load_class(spec, kind)
    try:
        return cls(*args, **kwargs), origin
    except Exception as exc:
        raise PluginError(f"{kind} {spec!r}: {cls.__name__}({', '.join(f'{k}={v!r}' for k, v in kwargs.items())}) "
                          f"raised {type(exc).__name__}: {exc}") from exc


class GuardedController:
    """A plug-in controller whose failures name it: ``reset`` and ``step`` that raise become a
    :class:`PluginError` naming the spec and the time (the loop checks the commands' shape and
    finiteness itself). Everything else is the plug-in's own (``telemetry``, ``close``, ...)."""

    def __init__(self, inner: Any, origin: PluginOrigin) -> None:
        """Args: inner: the plug-in controller. origin: where its class came from."""
        self.inner, self.origin = inner, origin

    def reset(self, vehicles: tuple[VehicleInfo, ...], dt_s: float, first: Measurements) -> None:
        """The plug-in's reset."""
        try:
            self.inner.reset(vehicles, dt_s, first)
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(f"controller {self.origin.spec!r}: reset raised {type(exc).__name__}: {exc}") from exc

    def step(self, t_s: float, measurements: Measurements) -> Commands:
        """The plug-in's step."""
        try:
            return self.inner.step(t_s, measurements)
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(f"controller {self.origin.spec!r} at t = {t_s:.3f} s: step raised "
                              f"{type(exc).__name__}: {exc}") from exc

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


@dataclass(frozen=True)
class ControllerSetup:
    """A plug-in controller that drives every vehicle instead of the thesis's stack."""

    spec: str = param(doc="FILE.py:Class (relative to the scenario file), package.module:Class, or a "
                      "registered name (medusa-sim list controllers)")
    args: dict[str, Any] = param(default_factory=dict, doc="its constructor's keyword arguments")

    def __post_init__(self) -> None:
        check_finite_arguments(self.args, "controller.args")


class GuardedLaw:
    """A plug-in path-following law whose failures name it and its AUV (a
    :class:`PluginError`); its path and reference point are the plug-in's own."""

    def __init__(self, inner: Any, origin: PluginOrigin, vehicle: str) -> None:
        """Args: inner: the plug-in law. origin: where its class came from. vehicle: its AUV."""
        self.inner, self.origin, self.vehicle = inner, origin, vehicle

    def _call(self, what: str, *args: Any, **kwargs: Any) -> Any:
        try:
            return getattr(self.inner, what)(*args, **kwargs)
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(f"law {self.origin.spec!r} of {self.vehicle}: {what} raised "
                              f"{type(exc).__name__}: {exc}") from exc

    def locate(self, x: float, y: float) -> None:
        """The plug-in's locate."""
        self._call("locate", x, y)

    def reference(self, x: float, y: float):
        """The plug-in's reference."""
        return self._call("reference", x, y)

    def step(self, x: float, y: float, theta_m: float, v: float, dt: float, *, reference=None):
        """The plug-in's step."""
        return self._call("step", x, y, theta_m, v, dt, reference=reference)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)
