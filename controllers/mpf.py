"""Moving path following (Chapter 5): a path fixed in a frame that moves with a target.

Frame {P}: origin O(t) with velocity v_O, optionally rotating with angle theta_P and rate
omega_P. A tracker's inertial position is p = O + R(theta_P) p_rel (Eq. 5.1), so its velocity is

    p_dot = v_O + R(theta_P) (omega_P x p_rel) + R(theta_P) v_rel            (Eq. 5.6)

(Eq. 5.3 when the frame does not rotate). The tracker runs Lapierre's law in {P} on a virtual
unicycle, exactly the thesis's kinematic tracker (its relative position and course are the law's
state, integrated with the law's own commands), and the vehicle is asked to fly that unicycle's
inertial velocity plus a bounded correction towards it:

    p_dot_d = p_dot_virtual + sat(K_track (p_virtual - p)),

as surge speed |p_dot_d| and heading atan2(p_dot_d), the heading's rate as a feed-forward yaw
rate. On the kinematic plant the correction stays near zero and the trackers behave as the
thesis's; on a dynamic vehicle it absorbs the thruster latency, where feeding the measured
position straight into the law (with the course as the law's state) makes the law chase its own
lag and circle. R(theta) maps {P} to the
NED plane (the usual rotation, written with the opposite sign convention in Eq. 5.4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from controllers.angles import wrap
from controllers.errors import ConfigError
from controllers.paths import Path
from controllers.pf import HeadingP, LapierreParams, LapierrePF, PFOutput, frenet_at


class _FrameFields(NamedTuple):
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    angle: float = 0.0
    rate: float = 0.0


class FrameState(_FrameFields):
    """The moving frame at one instant (an immutable record, checked finite when made).

    Attributes:
        x: origin North [m].
        y: origin East [m].
        vx: origin velocity North [m/s].
        vy: origin velocity East [m/s].
        angle: theta_P, orientation of {P} [rad] (0 for a non-rotating frame).
        rate: omega_P [rad/s] (0 for a non-rotating frame).
    """

    __slots__ = ()

    def __new__(cls, x: float, y: float, vx: float = 0.0, vy: float = 0.0, angle: float = 0.0,
                rate: float = 0.0) -> FrameState:
        if not math.isfinite(x + y + vx + vy + angle + rate):
            raise ConfigError(f"moving frame is not finite: x={x}, y={y}, vx={vx}, vy={vy}, "
                              f"angle={angle}, rate={rate}")
        return super().__new__(cls, x, y, vx, vy, angle, rate)

    def to_frame(self, x: float, y: float) -> tuple[float, float]:
        """Inertial position -> p_rel in {P}."""
        dx, dy = x - self.x, y - self.y
        if self.angle == 0.0:  # non-rotating: the same numbers as the rotation by 0, cheaper
            return dx, dy
        c, s = math.cos(self.angle), math.sin(self.angle)
        return c * dx + s * dy, -s * dx + c * dy


class MPFCommand(NamedTuple):
    """What a moving-path tracker asks of its vehicle at one control step.

    Attributes:
        velocity: (p_dot_x, p_dot_y), the inertial velocity to fly [m/s].
        speed: |p_dot| [m/s].
        heading: atan2(p_dot) [rad].
        yaw_rate: yaw-rate command for a kinematic vehicle (heading loop with feed-forward) [rad/s].
        pf: the path-following output in the frame (virtual target, errors).
    """

    velocity: tuple[float, float]
    speed: float
    heading: float
    yaw_rate: float
    pf: PFOutput


@dataclass
class MovingPathTracker:
    """One tracker on a path fixed in a moving frame (Eqs. 5.1-5.6).

    Attributes:
        path: the path in {P} coordinates (e.g. a circle about the frame's origin).
        rotating: True to follow a rotating frame (5.4-5.6), False for 5.1-5.3.
        params: Lapierre gains.
        theta_rel: course of the virtual unicycle in {P} [rad] (state).
        heading_loop: turns the heading command into a yaw rate for a kinematic vehicle.
        k_track: gain of the correction towards the virtual unicycle [1/s].
        max_correction_mps: bound on that correction [m/s].
        xv, yv: the virtual unicycle's inertial position [m] (state; it moves with the frame's
            velocity plus its own, Euler-integrated as the thesis code does).
        free_course: turn the vehicle onto the commanded inertial course within the step
            (yaw rate wrap(psi_d - psi) / dt, no heading loop), for a kinematic vehicle without
            an inertial turn-rate limit: the thesis code's tracker, whose inertial velocity is
            the frame's plus its own in the frame and whose inertial course is not a state.
            False: the heading loop (a vehicle that turns at a finite rate).
        law: the Lapierre law in the frame (its s is the tracker's virtual target).
    """

    path: Path
    rotating: bool = False
    params: LapierreParams = field(default_factory=LapierreParams)
    theta_rel: float = 0.0
    s0: float = 0.0
    heading_loop: HeadingP = field(default_factory=lambda: HeadingP(1.0))
    k_track: float = 0.2
    max_correction_mps: float = 0.5
    xv: float = 0.0
    yv: float = 0.0
    free_course: bool = False
    law: LapierrePF = field(init=False)

    def __post_init__(self) -> None:
        self.law = LapierrePF(self.path, self.params, self.s0)

    def start(self, frame: FrameState, x: float, y: float, heading: float) -> None:
        """Place the virtual unicycle on the vehicle: its position and its course in {P}."""
        self.xv, self.yv = x, y
        self.theta_rel = wrap(heading - (frame.angle if self.rotating else 0.0))

    def step(self, frame: FrameState, x: float, y: float, heading: float, v_rel: float,
             dt: float, turn_limit: float = math.inf,
             target: tuple[float, float, float, float, float, float] | None = None,
             v_dot: float = 0.0, law_frame: FrameState | None = None) -> MPFCommand:
        """Command for this control step, then advance the law's state by dt.

        Args:
            frame: the frame now.
            x: tracker North [m].
            y: tracker East [m].
            heading: tracker heading [rad].
            v_rel: the tracker's speed along its path in {P} (from its CPF layer) [m/s].
            dt: control step [s].
            turn_limit: clip on the relative turn rate (the thesis's ASV limit) [rad/s].
            target: the law's virtual-target frame ``law.target()``, if the caller has it.
            v_dot: the rate of v_rel, for the law's delta (the thesis code's; 0 by default) [m/s^2].
            law_frame: the frame the law measures the tracker's position in (default ``frame``;
                the previous step's for the thesis code's order, see
                ``controllers.formation.TrackerSetup.law_frame``); the motion takes ``frame``'s.

        Returns:
            The command.
        """
        xr, yr = (frame if law_frame is None else law_frame).to_frame(self.xv, self.yv)
        law = self.law
        out = law.command(xr, yr, self.theta_rel, v_rel, v_dot,
                          geometry=frenet_at(law.target() if target is None else target, xr, yr))
        vx_rel, vy_rel = v_rel * math.cos(self.theta_rel), v_rel * math.sin(self.theta_rel)
        if self.rotating:
            vx_rel -= frame.rate * yr
            vy_rel += frame.rate * xr
        if frame.angle == 0.0:  # a non-rotating frame: R = I (the same numbers, no trigonometry)
            px, py = frame.vx + vx_rel, frame.vy + vy_rel
        else:
            c, s = math.cos(frame.angle), math.sin(frame.angle)
            px = frame.vx + c * vx_rel - s * vy_rel
            py = frame.vy + s * vx_rel + c * vy_rel
        ref_x, ref_y = self.xv, self.yv
        cx, cy = self.k_track * (ref_x - x), self.k_track * (ref_y - y)
        norm = math.hypot(cx, cy)
        if norm > self.max_correction_mps:
            cx, cy = cx * self.max_correction_mps / norm, cy * self.max_correction_mps / norm
        px, py = px + cx, py + cy
        speed = math.hypot(px, py)
        psi_d = math.atan2(py, px) if speed > 1e-9 else heading
        law.advance(out.s_dot, dt)
        self.xv, self.yv = ref_x + (px - cx) * dt, ref_y + (py - cy) * dt
        self.theta_rel = wrap(self.theta_rel + max(-turn_limit, min(turn_limit, out.omega)) * dt)
        if self.free_course:  # onto the course within the step, the step after led by its rate
            ff = 0.0 if self.heading_loop.previous_ref is None else wrap(psi_d - self.heading_loop.previous_ref)
            self.heading_loop.previous_ref = psi_d
            omega = (wrap(psi_d - heading) + ff) / dt
        else:
            omega = self.heading_loop.omega(psi_d, heading, dt)
        return MPFCommand((px, py), speed, psi_d, omega, out)

