"""Field metadata for the scenario schema: every field's unit, physical range and one-line
description, attached to the dataclass field that holds it.

The records that describe a scenario (vehicles, networks, filters, the run's settings) are frozen
dataclasses whose fields are declared with :func:`param`. The simulator's schema
(:mod:`medusa_sim.sim.schema`) reads TOML tables, command-line overrides, sweep and campaign keys
into them, checks each value against its range and writes the reference page of the scenario
file, all from this metadata, so a field is described in one place. Pure Python: the controllers
declare their own records with it without importing the simulator.
"""

from __future__ import annotations

import enum
import math
import typing
from dataclasses import MISSING, Field, dataclass, field, fields
from functools import cache
from typing import Any

from controllers.errors import ConfigError


@dataclass(frozen=True)
class Meta:
    """What a field means.

    Attributes:
        doc: one line: what the field is.
        unit: its unit ("m", "m/s", "deg", "1" for a ratio, "" for a name or a flag).
        ge, le: the inclusive bounds of its physical range (None: unbounded on that side).
        gt, lt: the exclusive bounds (None: none).
        flatten: a nested record whose fields sit in the parent's table (no table of its own).
        internal: held by the record but not a key of the scenario file (derived or Python-only).
        allow_inf: infinity is a value (a limit that never acts, a window that never ends).
    """

    doc: str
    unit: str = ""
    ge: float | None = None
    le: float | None = None
    gt: float | None = None
    lt: float | None = None
    flatten: bool = False
    internal: bool = False
    allow_inf: bool = False

    def violates(self, value: float) -> bool:
        """True when ``value`` is outside the range (NaN always is)."""
        if math.isnan(value):
            return True
        return ((self.ge is not None and value < self.ge) or (self.le is not None and value > self.le)
                or (self.gt is not None and value <= self.gt) or (self.lt is not None and value >= self.lt))

    def range_text(self, name: str) -> str:
        """The range as a sentence's clause, e.g. ``0 <= speed_mps <= 3 m/s``."""
        low = f"{_g(self.ge)} <= " if self.ge is not None else f"{_g(self.gt)} < " if self.gt is not None else ""
        high = f" <= {_g(self.le)}" if self.le is not None else f" < {_g(self.lt)}" if self.lt is not None else ""
        unit = f" {self.unit}" if self.unit not in ("", "1") else ""
        return f"{low}{name}{high}{unit}"

    @property
    def bounded(self) -> bool:
        """True when any bound is set."""
        return any(b is not None for b in (self.ge, self.le, self.gt, self.lt))


def _g(x: float) -> str:
    return f"{x:g}"


def param(default: Any = MISSING, *, doc: str, unit: str = "", ge: float | None = None, le: float | None = None,
          gt: float | None = None, lt: float | None = None, default_factory: Any = MISSING,
          flatten: bool = False, internal: bool = False, allow_inf: bool = False) -> Field:
    """A dataclass field with its :class:`Meta` (see the module docstring).

    Args:
        default: the default value (or give ``default_factory``).
        doc: one line: what the field is.
        unit: its unit.
        ge, le, gt, lt: the bounds of its physical range.
        default_factory: a factory for a mutable or record default.
        flatten: the nested record's fields sit in the parent's table.
        internal: not a key of the scenario file.
        allow_inf: infinity is a value.

    Returns:
        The field, for a dataclass body.
    """
    meta = {"meta": Meta(doc, unit, ge, le, gt, lt, flatten, internal, allow_inf)}
    if default_factory is not MISSING:
        return field(default_factory=default_factory, metadata=meta)
    return field(default=default, metadata=meta)


def meta_of(f: Field) -> Meta:
    """A field's :class:`Meta` (an undescribed field: an empty description, no range)."""
    return f.metadata.get("meta", Meta(""))


def check_ranges(record: Any, prefix: str) -> None:
    """Check every numeric field of a dataclass record against its :class:`Meta` range (for
    records built in Python or read outside the scenario schema, as the vehicle file's).

    Args:
        record: a dataclass instance whose fields are declared with :func:`param`.
        prefix: the table the fields sit in, for the message (``"thruster"``).

    Raises:
        ConfigError: a value that is not finite or outside its range, e.g.
            ``thruster.delay_s = 20: expected 0 <= delay_s <= 10 s``.
    """
    for f in fields(record):
        meta, value = meta_of(f), getattr(record, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if not math.isfinite(value) and not (meta.allow_inf and not meta.violates(value)):
            raise ConfigError(f"{prefix}.{f.name} = {value!r}: expected a finite number")
        if meta.violates(value):
            raise ConfigError(f"{prefix}.{f.name} = {value!r}: expected {meta.range_text(f.name)}")


def check_finite_arguments(arguments: dict[str, Any], prefix: str) -> None:
    """Check that every number of a table of constructor arguments (a law's or a controller's,
    whose meaning only its class knows) is finite, in nested lists and tables too.

    Args:
        arguments: the arguments by name.
        prefix: the table they sit in, for the message (``"law_args"``).

    Raises:
        ConfigError: a NaN or infinite number, e.g. ``law_args.gain = nan: expected a finite number``.
    """
    for name, value in arguments.items():
        where = f"{prefix}.{name}"
        if isinstance(value, dict):
            check_finite_arguments(value, where)
        elif isinstance(value, list | tuple):
            check_finite_arguments({f"{i}": v for i, v in enumerate(value)}, where)
        elif isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{where} = {value!r}: expected a finite number")


def coerce_enums(record: Any) -> None:
    """Turn the string given for each enum-typed field of a frozen dataclass into its member
    (``AUVNetwork(comm="continuous")`` holds ``AUVComm.CONTINUOUS``), so that code comparing
    members by identity sees the same value whether a record was read or built in Python.

    Raises:
        ConfigError: a string that names no member, naming the field and the members.
    """
    for name, kind in _enum_fields(type(record)):
        value = getattr(record, name)
        if isinstance(value, kind):
            continue
        try:
            object.__setattr__(record, name, kind(value))
        except ValueError:
            raise ConfigError(f"{name} = {value!r}: expected one of {[m.value for m in kind]}") from None


@cache
def _enum_fields(cls: type) -> tuple[tuple[str, type[enum.Enum]], ...]:
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name]) for f in fields(cls)
                 if isinstance(hints[f.name], type) and issubclass(hints[f.name], enum.Enum))
