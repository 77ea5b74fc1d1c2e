"""Paths as scenario data: one record per path type, each building its :class:`~controllers.paths.Path`.

A scenario states a path by its type and dimensions (``{type = "circle", centre = [0, 0],
radius_m = 25}``); the records here are that statement, typed and described field by field
(:mod:`controllers.fields`), and :meth:`build` makes the geometry the laws follow. Angles are in
degrees here, as a user writes them, and in radians in the paths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar

from controllers.errors import ConfigError
from controllers.fields import param
from controllers.paths import Arc, CompositePath, Lemniscate, Line, Path, circle, lawn_mower


@dataclass(frozen=True)
class LineSpec:
    """A straight segment."""

    kind: ClassVar[str] = "line"
    start: tuple[float, float] = param(doc="(x, y) of its start, North and East", unit="m")
    length_m: float = param(doc="its length", unit="m", gt=0.0)
    heading_deg: float = param(0.0, doc="its direction, from North towards East", unit="deg")

    def build(self) -> Path:
        """The segment."""
        return Line(tuple(self.start), math.radians(self.heading_deg), self.length_m)


@dataclass(frozen=True)
class CircleSpec:
    """A full circle, run periodically."""

    kind: ClassVar[str] = "circle"
    centre: tuple[float, float] = param(doc="(x, y) of its centre", unit="m")
    radius_m: float = param(doc="its radius", unit="m", gt=0.0)
    start_angle_deg: float = param(-90.0, doc="polar angle of its start about the centre, from North", unit="deg")
    clockwise: bool = param(True, doc="run from North towards East (turning to starboard)")

    def build(self) -> Path:
        """The circle."""
        return circle(tuple(self.centre), self.radius_m, math.radians(self.start_angle_deg), self.clockwise)


@dataclass(frozen=True)
class ArcSpec:
    """An arc of a circle."""

    kind: ClassVar[str] = "arc"
    centre: tuple[float, float] = param(doc="(x, y) of its centre", unit="m")
    radius_m: float = param(doc="its radius", unit="m", gt=0.0)
    start_angle_deg: float = param(doc="polar angle of its start about the centre, from North", unit="deg")
    sweep_deg: float = param(doc="signed angle it sweeps (positive: North towards East)", unit="deg")

    def build(self) -> Path:
        """The arc."""
        return Arc(tuple(self.centre), self.radius_m, math.radians(self.start_angle_deg), math.radians(self.sweep_deg))


@dataclass(frozen=True)
class LawnMowerSpec:
    """Parallel legs joined by semicircles, turning alternately (the first turn to starboard)."""

    kind: ClassVar[str] = "lawn_mower"
    start: tuple[float, float] = param(doc="(x, y) of the first leg's start", unit="m")
    leg_length_m: float = param(doc="length of each leg", unit="m", gt=0.0)
    spacing_m: float = param(doc="distance between legs (the turns' diameter)", unit="m", gt=0.0)
    n_legs: int = param(doc="number of legs", ge=1, le=10_000)
    heading_deg: float = param(0.0, doc="direction of the first leg, from North", unit="deg")

    def build(self) -> Path:
        """The lawn-mower."""
        return lawn_mower(tuple(self.start), self.leg_length_m, self.spacing_m, self.n_legs,
                          math.radians(self.heading_deg))


@dataclass(frozen=True)
class LemniscateSpec:
    """Bernoulli's lemniscate, a closed figure-eight."""

    kind: ClassVar[str] = "lemniscate"
    centre: tuple[float, float] = param(doc="(x, y) of its crossing point", unit="m")
    a_m: float = param(doc="its half-width", unit="m", gt=0.0)

    def build(self) -> Path:
        """The lemniscate."""
        return Lemniscate(tuple(self.centre), self.a_m)


@dataclass(frozen=True)
class CompositeSpec:
    """Sections joined end to end (each a path table; they must meet in position and tangent)."""

    kind: ClassVar[str] = "composite"
    sections: tuple[PathSpec, ...] = param(doc="the sections, in order (path tables)")
    closed: bool = param(False, doc="the last section ends where the first begins (run periodically)")

    def build(self) -> Path:
        """The joined path."""
        if not self.sections:
            raise ConfigError("a composite path needs at least one section")
        return CompositePath([s.build() for s in self.sections], self.closed)


PathSpec = LineSpec | CircleSpec | ArcSpec | LawnMowerSpec | LemniscateSpec | CompositeSpec

#: Every path type by its ``type`` name in a scenario file.
PATH_TYPES: dict[str, type] = {c.kind: c for c in (LineSpec, CircleSpec, ArcSpec, LawnMowerSpec, LemniscateSpec,
                                                     CompositeSpec)}


class BuiltPath:
    """Mixin for records that hold a path spec in ``path``: the path, built once."""

    @cached_property
    def geometry(self) -> Path:
        """The path the spec describes (built on first use, then kept)."""
        return self.path.build()
