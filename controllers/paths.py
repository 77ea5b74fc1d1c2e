"""Planar paths with known curvature, parameterised by arc length s (thesis Section 2.6.2).

Conventions: the plane is the NED horizontal plane (x North, y East); the tangent angle
theta_c is measured from x towards y (the heading convention psi); the curvature is signed,
positive when the path turns towards increasing theta_c (to starboard). Closed paths are periodic
in s; open paths continue straight along their end tangents beyond [0, L], so a virtual target
that overshoots an end stays well defined.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controllers.angles import wrap
from controllers.errors import ConfigError

TWO_PI = 2.0 * math.pi


class Path:
    """Interface of every path: position, tangent angle and curvature as functions of s."""

    length: float
    closed: bool

    def frame(self, s: float) -> tuple[float, float, float, float, float, float]:
        """The Serret-Frenet frame at arc length s, everything in one call (each path implements it).

        Args:
            s: arc length [m] (any real for closed paths).

        Returns:
            (x [m], y [m], theta_c [rad], curvature [1/m], cos theta_c, sin theta_c): the point,
            its tangent angle and curvature, and the tangent's direction, which each path has
            without further trigonometry (a law rotates into this frame every control step).
        """
        raise NotImplementedError

    def point(self, s: float) -> tuple[float, float, float, float]:
        """(x [m], y [m], theta_c [rad], curvature [1/m]) at arc length s: :meth:`frame` without
        the tangent's cos and sin."""
        return self.frame(s)[:4]

    def position(self, s: float) -> tuple[float, float]:
        """(x, y) at s [m]."""
        x, y, _, _ = self.point(s)
        return x, y

    def curvature(self, s: float) -> float:
        """Signed curvature at s [1/m]."""
        return self.point(s)[3]

    @property
    def max_curvature(self) -> float:
        """The largest |curvature| along the path [1/m] (Micaelli-Samson's tube is 1 / this)."""
        raise NotImplementedError

    def sample(self, n: int = 400) -> np.ndarray:
        """(n, 2) points along one length of the path, for drawing."""
        return np.array([self.position(s) for s in np.linspace(0.0, self.length, n)])

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """(K,) distance of each point (K, 2) to the path, the nearest point anywhere on it [m].

        Lines and arcs (and so compositions of them) have it in closed form; this general form
        measures it to a polyline of 4001 points along the path, whose chords depart from the path
        by at most kappa h^2 / 8 (h = L / 4000: under 0.1 mm for a lemniscate of a = 50 m).
        """
        return _polyline_distance(self.sample(4001), np.asarray(xy, dtype=float))

    def closest(self, x: float, y: float, s_hint: float | None = None) -> float:
        """Arc length of the point of the path closest to (x, y).

        A global search on a grid of the path, refined by Newton on d/ds |p(s) - q|^2; with a hint,
        only a neighbourhood of the hint is searched (tracking a moving point).

        Args:
            x: North coordinate [m].
            y: East coordinate [m].
            s_hint: previous closest arc length, if known.

        Returns:
            s [m] (in [0, L) for closed paths).
        """
        if s_hint is None:
            grid = np.linspace(0.0, self.length, 400, endpoint=not self.closed)
        else:
            span = min(self.length, 20.0)
            grid = s_hint + np.linspace(-span / 2, span / 2, 41)
            if not self.closed:
                grid = np.clip(grid, 0.0, self.length)
        pts = np.array([self.position(s) for s in grid])
        s = float(grid[np.argmin((pts[:, 0] - x) ** 2 + (pts[:, 1] - y) ** 2)])
        for _ in range(20):
            px, py, _, kappa, tx, ty = self.frame(s)
            dx, dy = px - x, py - y
            grad = dx * tx + dy * ty
            # d/ds of (p - q).t = 1 + (p - q).n kappa, with n = (-ty, tx)
            hess = 1.0 + kappa * (-dx * ty + dy * tx)
            step = -grad / hess if hess > 0.1 else -grad
            s += max(-5.0, min(5.0, step))
            if not self.closed:
                s = min(max(s, 0.0), self.length)
            if abs(step) < 1e-12:
                break
        return s % self.length if self.closed else s


@dataclass(frozen=True)
class Line(Path):
    """A straight segment from ``start`` with heading ``angle_rad`` and the given length.

    Attributes:
        start: (x, y) of s = 0 [m].
        angle_rad: tangent angle theta_c [rad].
        length: segment length [m].
    """

    start: tuple[float, float]
    angle_rad: float
    length: float
    closed: bool = False

    def __post_init__(self) -> None:
        _check_length("line", self.length)
        object.__setattr__(self, "_cs", (math.cos(self.angle_rad), math.sin(self.angle_rad)))

    @property
    def max_curvature(self) -> float:
        """A line has none."""
        return 0.0

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Distance to the segment: to the foot of the perpendicular, or to the nearer end."""
        c, si = self._cs
        d = np.asarray(xy, dtype=float) - np.asarray(self.start, dtype=float)
        along = np.clip(d[:, 0] * c + d[:, 1] * si, 0.0, self.length)
        return np.hypot(d[:, 0] - along * c, d[:, 1] - along * si)

    def frame(self, s: float) -> tuple[float, float, float, float, float, float]:
        c, si = self._cs
        return self.start[0] + s * c, self.start[1] + s * si, self.angle_rad, 0.0, c, si


@dataclass(frozen=True)
class Arc(Path):
    """An arc of a circle; ``sweep_rad`` = 2 pi with ``closed`` makes a full, periodic circle.

    Attributes:
        centre: (x, y) of the centre [m].
        radius: radius [m] (> 0).
        start_angle_rad: polar angle of s = 0 about the centre, from x towards y [rad].
        sweep_rad: signed angle swept; positive runs from x towards y (turning to starboard).
        closed: True for a full circle (requires |sweep| = 2 pi).
    """

    centre: tuple[float, float]
    radius: float
    start_angle_rad: float
    sweep_rad: float
    closed: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ConfigError(f"arc.radius = {self.radius} must be a finite number > 0")
        _check_length("arc", abs(self.sweep_rad) * self.radius)
        if self.closed and not math.isclose(abs(self.sweep_rad), TWO_PI):
            raise ConfigError("a closed arc must sweep 2 pi")
        d = 1.0 if self.sweep_rad > 0 else -1.0
        # the per-call constants of frame(), formed once
        for name, value in (("_length", abs(self.sweep_rad) * self.radius), ("_dir", d),
                            ("_kappa", d / self.radius), ("_quarter", d * math.pi / 2),
                            ("_cx", float(self.centre[0])), ("_cy", float(self.centre[1]))):
            object.__setattr__(self, name, value)

    @property
    def length(self) -> float:  # type: ignore[override]
        """Arc length |sweep| R [m]."""
        return self._length

    @property
    def direction(self) -> float:
        """+1 for a starboard (x towards y) turn, -1 for a port turn."""
        return self._dir

    @property
    def max_curvature(self) -> float:
        """1 / R."""
        return 1.0 / self.radius

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """| |p - c| - R | where the point's polar angle lies within the sweep, else the distance to
        the nearer end."""
        d = np.asarray(xy, dtype=float) - np.array([self._cx, self._cy])
        radial = np.abs(np.hypot(d[:, 0], d[:, 1]) - self.radius)
        if self.closed:
            return radial
        swept = np.mod(self._dir * (np.arctan2(d[:, 1], d[:, 0]) - self.start_angle_rad), TWO_PI)
        ends = np.array([self.position(0.0), self.position(self.length)])
        to_end = np.min(np.hypot(xy[:, None, 0] - ends[None, :, 0], xy[:, None, 1] - ends[None, :, 1]), axis=1)
        return np.where(swept <= abs(self.sweep_rad), radial, to_end)

    def frame(self, s: float) -> tuple[float, float, float, float, float, float]:
        if self.closed:
            s = s % self._length
        d, r = self._dir, self.radius
        phi = self.start_angle_rad + d * s / r
        c_phi, s_phi = math.cos(phi), math.sin(phi)
        # theta_c = phi + d pi/2: its cos and sin are -d sin(phi) and d cos(phi)
        return (self._cx + r * c_phi, self._cy + r * s_phi, wrap(phi + self._quarter), self._kappa,
                -d * s_phi, d * c_phi)


def circle(centre: tuple[float, float], radius: float, start_angle_rad: float = -math.pi / 2,
           clockwise: bool = True) -> Arc:
    """A full circle (periodic), by default starting at (cx, cy - R) and running x towards y.

    Args:
        centre: (x, y) [m].
        radius: [m].
        start_angle_rad: polar angle of s = 0 [rad] (the thesis code's: -pi/2).
        clockwise: True runs from x towards y (clockwise seen from above in NED, turning to
            starboard); False the other way.

    Returns:
        The closed arc.
    """
    return Arc(tuple(centre), radius, start_angle_rad, TWO_PI if clockwise else -TWO_PI, closed=True)


class CompositePath(Path):
    """Sections joined end to end (position and tangent continuous), e.g. a lawn-mower.

    Attributes:
        sections: the sections in order.
        closed: whether the last section ends where the first begins (then periodic).
    """

    def __init__(self, sections: Sequence[Path], closed: bool = False) -> None:
        """Join sections, checking that they connect.

        Args:
            sections: at least one section.
            closed: True to make the path periodic (its end must meet its start).

        Raises:
            ConfigError: an empty list, a section that is not a Path, or a gap or kink between
                sections larger than 1 mm / 1 mrad.
        """
        if not sections:
            raise ConfigError("a composite path needs at least one section")
        for k, sec in enumerate(sections):
            if not isinstance(sec, Path):
                raise ConfigError(f"path section {k}: unknown section type {type(sec).__name__}")
        ends = [(sec.point(0.0), sec.point(sec.length)) for sec in sections]
        pairs = list(zip(range(len(sections) - 1), range(1, len(sections)), strict=True))
        if closed:
            pairs.append((len(sections) - 1, 0))
        for a, b in pairs:
            end, start = ends[a][1], ends[b][0]
            gap = math.hypot(end[0] - start[0], end[1] - start[1])
            kink = abs(math.remainder(end[2] - start[2], TWO_PI))
            if gap > 1e-3 or kink > 1e-3:
                raise ConfigError(f"path sections {a} and {b} do not join (gap {gap:.3g} m, "
                                  f"kink {kink:.3g} rad)")
        self.sections = tuple(sections)
        self.closed = closed
        self._starts = np.cumsum([0.0] + [sec.length for sec in sections]).tolist()
        self.length = self._starts[-1]

    @property
    def max_curvature(self) -> float:
        """The largest of the sections'."""
        return max(sec.max_curvature for sec in self.sections)

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """The nearest of the sections' distances."""
        return np.min([sec.distance(xy) for sec in self.sections], axis=0)

    def frame(self, s: float) -> tuple[float, float, float, float, float, float]:
        if self.closed:
            s = s % self.length
        elif s < 0.0 or s > self.length:
            end = 0.0 if s < 0.0 else self.length
            x, y, th, _, c, sn = self.frame(end)
            d = s - end
            return x + d * c, y + d * sn, th, 0.0, c, sn
        k = min(bisect.bisect_right(self._starts, s) - 1, len(self.sections) - 1)
        return self.sections[k].frame(s - self._starts[k])


def lawn_mower(start: tuple[float, float], leg_length: float, spacing: float, n_legs: int,
               heading_rad: float = 0.0) -> CompositePath:
    """A lawn-mower survey: n_legs parallel legs joined by semicircles, turning alternately.

    Args:
        start: (x, y) of the first leg's start [m].
        leg_length: length of each straight leg [m].
        spacing: distance between legs (the turn diameter) [m].
        n_legs: number of legs (>= 1).
        heading_rad: direction of the first leg [rad].

    Returns:
        The open composite path; its curvature jumps between 0 and +-2 / spacing.
    """
    if n_legs < 1:
        raise ConfigError(f"lawn_mower.n_legs = {n_legs} must be >= 1")
    sections: list[Path] = []
    pos, th = start, heading_rad
    for k in range(n_legs):
        leg = Line(pos, th, leg_length)
        sections.append(leg)
        if k == n_legs - 1:
            break
        ex, ey, _, _ = leg.point(leg_length)
        d = 1.0 if k % 2 == 0 else -1.0  # first turn to starboard
        r = spacing / 2
        cx, cy = ex - d * r * math.sin(th), ey + d * r * math.cos(th)
        turn = Arc((cx, cy), r, math.atan2(ey - cy, ex - cx), d * math.pi)
        sections.append(turn)
        px, py, th, _ = turn.point(turn.length)
        pos = (px, py)
    return CompositePath(sections)


class Lemniscate(Path):
    """Bernoulli's lemniscate, a closed figure-eight with smoothly varying curvature.

    x = cx + a cos t / (1 + sin^2 t), y = cy + a sin t cos t / (1 + sin^2 t); the arc length is
    tabulated once on a dense grid of t and inverted by cubic Hermite interpolation (arc-length
    error ~1e-9 relative); derivatives in s are central differences in t.

    Attributes:
        centre: (x, y) of the crossing point [m].
        a: half-width [m] (> 0).
    """

    closed = True

    def __init__(self, centre: tuple[float, float], a: float, n_table: int = 20001) -> None:
        """Tabulate the arc length.

        Args:
            centre: crossing point [m].
            a: half-width [m].
            n_table: number of table points.
        """
        if not (math.isfinite(a) and a > 0):
            raise ConfigError(f"lemniscate.a = {a} must be a finite number > 0")
        self.centre, self.a = tuple(centre), float(a)
        t = np.linspace(0.0, TWO_PI, n_table)
        st, ct = np.sin(t), np.cos(t)
        xy = self.a * np.stack([ct, st * ct]) / (1.0 + st * st)
        seg = np.hypot(*np.diff(xy, axis=1))
        # chord lengths underestimate the arc by O(h^2); Richardson with the half grid fixes it
        coarse = np.hypot(*(xy[:, 2::2] - xy[:, :-2:2]))
        fine = seg[0::2] + seg[1::2]
        corr = fine + (fine - coarse) / 3.0
        cum = np.zeros(n_table)
        cum[2::2] = np.cumsum(corr)
        cum[1::2] = cum[:-1:2] + seg[0::2] * corr / fine
        self._t, self._s = t, cum
        self._s_list = cum.tolist()  # bisect on a list: a scalar lookup without numpy overhead
        self._dtds = 1.0 / np.hypot(*self._dxy(t))
        self.length = float(cum[-1])

    def _xy(self, t: float) -> tuple[float, float]:
        st, ct = math.sin(t), math.cos(t)
        den = 1.0 + st * st
        return self.a * ct / den, self.a * st * ct / den

    def _dxy(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        st, ct = np.sin(t), np.cos(t)
        den2 = (1.0 + st * st) ** 2
        dx = -self.a * st * (3.0 - st * st) / den2
        dy = self.a * ((ct * ct - st * st) * (1.0 + st * st) - 2.0 * st * st * ct * ct) / den2
        return dx, dy

    def _t_of_s(self, s: float) -> float:
        """Cubic Hermite inversion of the table, with slopes dt/ds = 1 / |r'(t)|."""
        k = min(bisect.bisect_right(self._s_list, s) - 1, len(self._s) - 2)
        s0, s1 = self._s[k], self._s[k + 1]
        h = s1 - s0
        u = (s - s0) / h
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        return float(h00 * self._t[k] + h10 * h * self._dtds[k] + h01 * self._t[k + 1]
                     + h11 * h * self._dtds[k + 1])

    @property
    def max_curvature(self) -> float:
        """3 / a, at the two far ends of the lobes (curvature 3 r / a^2 at distance r from the centre)."""
        return 3.0 / self.a

    def frame(self, s: float) -> tuple[float, float, float, float, float, float]:
        t = self._t_of_s(s % self.length)
        e = 1e-4
        (x0, y0), (xm, ym), (xp, yp) = self._xy(t), self._xy(t - e), self._xy(t + e)
        dx, dy = (xp - xm) / (2 * e), (yp - ym) / (2 * e)
        ddx, ddy = (xp - 2 * x0 + xm) / e**2, (yp - 2 * y0 + ym) / e**2
        speed = math.hypot(dx, dy)
        kappa = (dx * ddy - dy * ddx) / speed**3
        return self.centre[0] + x0, self.centre[1] + y0, math.atan2(dy, dx), kappa, dx / speed, dy / speed


def _check_length(kind: str, length: float) -> None:
    if not (math.isfinite(length) and length > 0.0):
        raise ConfigError(f"{kind}: path length {length} must be a finite number > 0")


def _polyline_distance(pts: np.ndarray, xy: np.ndarray, chunk: int = 256) -> np.ndarray:
    """(K,) distance of points (K, 2) to the polyline through pts (M, 2), in chunks of points."""
    a, seg = pts[:-1], np.diff(pts, axis=0)
    seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-300)
    out = np.empty(len(xy))
    for k in range(0, len(xy), chunk):
        q = xy[k:k + chunk, None, :] - a[None]
        u = np.clip(np.einsum("kij,ij->ki", q, seg) / seg_len2, 0.0, 1.0)
        gap = q - u[..., None] * seg[None]
        out[k:k + chunk] = np.sqrt(np.min(np.einsum("kij,kij->ki", gap, gap), axis=1))
    return out

