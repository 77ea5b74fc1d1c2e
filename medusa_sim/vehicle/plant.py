"""The MuJoCo plant: the one adapter between medusa-sim's NED world and MuJoCo's data.

MuJoCo integrates the whole model with its own RK4: the hull (the added mass that fits the joint
space is armature), the thruster lag (filter actuators) and the hydrodynamic force, which the
compiled passive callback of :mod:`medusa_sim.vehicle.passive` evaluates at every RK4 stage. The
force's readable numpy form is :func:`medusa_sim.vehicle.hydro.applied_force_ned`; the tests hold
the compiled one to it.

:meth:`MujocoPlant.advance` plans the physics steps of a control period as pieces. What MuJoCo
cannot see changes only at known times: the delayed thrust commands at their switch times, the
current's slope at its breakpoints, the faults on their steps. Between those times whole steps run
in one piece; a step that a switch or a breakpoint falls inside is cut there into two shorter RK4
steps. Every input is therefore exact and the scheme keeps RK4's fourth order. The pieces run in
one compiled call (:mod:`medusa_sim.vehicle.native_step`), or in Python for a plant with faults
(and with ``compiled = False``: the readable form, and the reference of the compiled one).
:meth:`MujocoPlant.start` and :meth:`MujocoPlant.wait` run a period on the plant's own thread
while the caller goes on (the dynamic adapter computes the period's commands meanwhile: they act
only after the thrusters' delay).
"""

from __future__ import annotations

import copy
import enum
import math
import sys
from collections.abc import Sequence
from typing import NamedTuple

import mujoco
import numpy as np

from controllers._lists import all_finite
from medusa_sim.errors import ConfigError, DivergenceError
from medusa_sim.rows import row_index
from medusa_sim.vehicle import frames
from medusa_sim.vehicle.currents import ConstantCurrent, Current
from medusa_sim.vehicle.frames import ned_to_body_velocity
from medusa_sim.vehicle.hydro import relative_body_velocity
from medusa_sim.vehicle.hydro_kernel import coefficient_block
from medusa_sim.vehicle.native_step import (
    DVL,
    FINITE,
    GPS,
    GYRO,
    NU_BODY,
    NU_R_BODY,
    PIECE_COLUMNS,
    PLAN_BUFFERS,
    SAMPLE_COLUMNS,
    STEPS,
    T_END,
    T_START,
    THRUST,
    TIMESTEP,
    PhysicsThread,
    addresses_of,
    run_pieces,
    threads_available,
)
from medusa_sim.vehicle.passive import CURRENT_FIELDS, Registration, installed
from medusa_sim.vehicle.scene import Scene
from medusa_sim.vehicle.thrusters import (
    THRUSTERS,
    DelayLine,
    ThrusterFault,
    percent_to_thrust,
    thrusts_from_modes,
)

#: The MJCF sensors (models/medusa/medusa.xml) the simulator's sensors read.
SENSORS = ("gps_position", "dvl_velocity", "imu_gyro")

#: Input changes within this fraction of a physics step of a step boundary are taken at the
#: boundary (times are floats: 1.5 s is not exactly 150 steps of 0.01 s).
SNAP_STEPS = 1e-6
#: Most pieces a compiled advance takes (a control period has four; more runs in Python).
MAX_PIECES = 64
#: What a multi-step call saves to find the step a divergence happened on (time, state, controls).
STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class _Plan(NamedTuple):
    """A period's compiled plan as written: its buffer, its pieces, and the end time [s]
    (``data.time`` after it, as the last piece sets it)."""

    buffer: int
    n_pieces: int
    t_end_s: float


class _Evaluated(enum.Enum):
    """What has been evaluated at the state as it is now: nothing (STALE), ``mj_forward``
    (FORWARD: sensordata current), or mj_forward and the compiled advance's end-state sample the
    properties answer from (SAMPLE)."""

    STALE = 0
    FORWARD = 1
    SAMPLE = 2


class _Flight(NamedTuple):
    """The period :meth:`MujocoPlant.start` began: from t0 to t1 [s] (data.time after it), and
    whether it runs on the thread (else it ran at once, in start)."""

    t0_s: float
    t1_s: float
    on_thread: bool


class _Prepared(NamedTuple):
    """A plan :meth:`MujocoPlant.prepare` wrote, and what it holds for: the period's start time
    [s] and steps, and the plant's inputs version when it was written."""

    t0_s: float
    n_steps: int
    inputs_version: int
    plan: _Plan


class SensorData(NamedTuple):
    """What the MJCF sensors read, in NED (see :meth:`MujocoPlant.read_sensors`)."""

    gps_position: np.ndarray
    dvl_velocity: np.ndarray
    gyro: np.ndarray


class MujocoPlant:
    """N MEDUSA vehicles in MuJoCo with Table 2.2 hydrodynamics, a current and thrusters.

    Attributes:
        scene: the compiled scene.
        model: the MjModel (the plant's own copy of the scene's).
        data: the MjData.
        current: the current field.
        dt: physics step [s].
        min_delay_s: the shortest thruster delay [s]: a command acts no earlier than this after
            it is given.
        compiled: advance in compiled code where it can (False: always in Python, the readable
            form the tests hold the compiled one to).
        threaded: run a period begun with :meth:`start` on the plant's own thread (False: in
            the caller's, at once). Its thread keeps a core busy while a run goes on, so worker
            processes that share the machine's cores with other runs (campaigns, sweeps) turn
            it off with :func:`medusa_sim.vehicle.workers.one_core_per_run`.
    """

    compiled: bool = True
    threaded: bool = True

    def __init__(
        self,
        scene: Scene,
        current: Current | None = None,
        faults: Sequence[ThrusterFault] = (),
    ) -> None:
        """Create the plant at the scene's start state.

        Args:
            scene: from :func:`medusa_sim.vehicle.scene.build_scene`.
            current: current field; None for still water.
            faults: thruster faults to inject.
        """
        self.scene = scene
        self._inputs_version = 0  # counts what can change a plan: commands, resets, the current
        # a copy of its own: faults change the gains, and a cut step changes opt.timestep (plants
        # sharing a scene may step in other threads)
        self.model = copy.copy(scene.model)
        self.data = mujoco.MjData(self.model)
        self._current = current if current is not None else ConstantCurrent()
        self.dt = float(self.model.opt.timestep)
        self.names = scene.names
        n = len(self.names)
        self._n = n
        self._arm = np.array([p.rigid.thruster_arm_m for p in scene.params])
        self._saved = np.empty(mujoco.mj_stateSize(self.model, STATE))
        self._registration = Registration(self.model, self.data, coefficient_block(scene.coeffs, self._arm))
        self._pose = self.data.qpos.reshape(n, 3)
        self._vel = self.data.qvel.reshape(n, 3)
        self._ctrl = self.data.ctrl.reshape(n, 2)
        self._act = self.data.act.reshape(n, 2)
        self._gain = self.model.actuator_gainprm[:, 0].reshape(n, 2)
        self._faults = sorted(self._check_faults(faults), key=lambda f: f.t_start_s)
        # each fault's physics steps, and the steps where one starts or ends (the thrusters'
        # state is rebuilt at each)
        self._fault_steps = [f.steps(self.dt) for f in self._faults]
        self._fault_events = sorted({k for window in self._fault_steps for k in window if k < sys.maxsize})
        self._thr = [p.thruster for p in scene.params]
        self._max_n = np.array([[tp.max_thrust_n] for tp in self._thr])
        self._min_n = -self._max_n
        self._dead_n = np.array([[float(percent_to_thrust(np.array(tp.dead_zone_pct), tp))] for tp in self._thr])
        groups: dict[float, list[int]] = {}
        for k, tp in enumerate(self._thr):
            groups.setdefault(tp.delay_s, []).append(k)
        self._delay_groups = [(DelayLine(d, 2 * len(ix)), row_index(ix)) for d, ix in groups.items()]
        self.min_delay_s = min(groups)
        self._gps_adr, self._dvl_adr, self._gyro_adr = (self._sensor_rows(s) for s in SENSORS)
        # the compiled advance's plans and inputs (native_step), two buffers: the thread runs one
        # while the next period is written in the other (prepare); and its thread once one is asked for
        self._pieces = np.zeros((PLAN_BUFFERS, MAX_PIECES, PIECE_COLUMNS))
        self._piece_ctrl = np.zeros((PLAN_BUFFERS, MAX_PIECES, 2 * n))
        self._piece_current = np.zeros((PLAN_BUFFERS, MAX_PIECES, CURRENT_FIELDS))
        self._current_end = np.zeros((PLAN_BUFFERS, 2))  # the current at each plan's end time (nu_r_body)
        self._buffer = 0  # the buffer of the plan last run (or running)
        self._prepared: _Prepared | None = None  # the next period's plan, written by prepare()
        self._addresses = addresses_of(self.model, self.data, self._registration.current)
        self._sample = np.zeros((n, SAMPLE_COLUMNS))  # the end state, as the kernel evaluates it
        self._sensordata_rows = np.hstack([self._gps_adr, self._dvl_adr, self._gyro_adr])
        self._thread: PhysicsThread | None = None
        self._evaluated = _Evaluated.STALE
        self._flight: _Flight | None = None  # the period begun by start(), until wait()
        self.reset()

    def _sensor_rows(self, sensor: str) -> np.ndarray:
        """(N, 3) indices into ``sensordata`` of one MJCF sensor of every vehicle."""
        rows = []
        for name in self.names:
            sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, f"{name}/{sensor}")
            if sid < 0:
                raise ConfigError(f"vehicle {name!r}: the MJCF has no sensor {sensor!r}")
            adr = int(self.model.sensor_adr[sid])
            rows.append(range(adr, adr + 3))
        return np.array(rows)

    def _check_faults(self, faults: Sequence[ThrusterFault]) -> list[ThrusterFault]:
        for f in faults:
            if f.vehicle not in self.names:
                raise ConfigError(f"fault.vehicle = {f.vehicle!r} is not in the scene {self.names}")
        return list(faults)

    # ----------------------------------------------------------------------------------------
    # state
    def reset(self) -> None:
        """Return to the scene's start keyframe, idle thrusters, no fault active yet."""
        self._refuse_in_flight("reset")
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "start")
        mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        self._gain[:] = 1.0
        self._stuck = np.zeros((self._n, 2), dtype=bool)
        self._any_stuck = False
        self._stuck_value = np.zeros((self._n, 2))
        self._next_event = 0
        self._held_n: dict[int, float] = {}  # a stuck fault's thrust, fixed when it starts
        for line, _ in self._delay_groups:
            line.reset()
        self._cmd = np.zeros((self._n, 2))
        self._inputs_version += 1
        self._new_current_piece(0.0)
        self._forward()

    def set_state(self, pose_ned: np.ndarray, nu_body: np.ndarray) -> None:
        """Overwrite the vehicles' pose and body velocity.

        Args:
            pose_ned: (N, 3) x, y [m], psi [rad].
            nu_body: (N, 3) u, v [m/s], r [rad/s] (ground velocity in the body frame).
        """
        self._refuse_in_flight("set_state")
        pose = np.asarray(pose_ned, dtype=float).reshape(self._n, 3)
        nu = np.asarray(nu_body, dtype=float).reshape(self._n, 3)
        self._pose[:] = pose
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        self._vel[:, 0] = c * nu[:, 0] - s * nu[:, 1]
        self._vel[:, 1] = s * nu[:, 0] + c * nu[:, 1]
        self._vel[:, 2] = nu[:, 2]
        self._forward()

    def set_thrust_state(self, thrust_n: np.ndarray) -> None:
        """Start from thrusters that have delivered these forces for ever (steady commands).

        Sets the lag states and the whole delay history to the given forces, e.g. to start a
        run in steady straight motion.

        Args:
            thrust_n: (N, 2) port and starboard thrust [N], within the thruster limits.
        """
        self._refuse_in_flight("set_thrust_state")
        f = self._checked(thrust_n, "n")
        self._act[:] = f
        self._cmd = f.copy()
        for line, ix in self._delay_groups:
            line.reset(f[ix].ravel())
        self._inputs_version += 1
        self._forward()

    @property
    def current(self) -> Current:
        """The current field (replacing it drops a prepared plan)."""
        return self._current

    @current.setter
    def current(self, current: Current) -> None:
        self._refuse_in_flight("current")
        self._current = current
        self._inputs_version += 1
        self._new_current_piece(float(self.data.time))
        self._evaluated = _Evaluated.STALE

    @property
    def in_flight(self) -> bool:
        """A period begun by :meth:`start` has not been waited for."""
        return self._flight is not None

    @property
    def t_s(self) -> float:
        """Simulation time [s]."""
        self._refuse_in_flight("t_s")
        return float(self.data.time)

    @property
    def pose_ned(self) -> np.ndarray:
        """(N, 3) x, y [m], psi [rad] (a copy)."""
        self._refuse_in_flight("pose_ned")
        return self._pose.copy()

    @property
    def vel_ned(self) -> np.ndarray:
        """(N, 3) ground velocity x_dot, y_dot [m/s] and r [rad/s] (a copy)."""
        self._refuse_in_flight("vel_ned")
        return self._vel.copy()

    @property
    def nu_body(self) -> np.ndarray:
        """(N, 3) body velocity over ground u, v [m/s], r [rad/s]."""
        self._refuse_in_flight("nu_body")
        if self._evaluated is _Evaluated.SAMPLE:
            return self._sample[:, NU_BODY].copy()
        return ned_to_body_velocity(self._pose[:, 2], self._vel)

    @property
    def nu_r_body(self) -> np.ndarray:
        """(N, 3) body velocity relative to the water u_r, v_r [m/s], r [rad/s]."""
        self._refuse_in_flight("nu_r_body")
        if self._evaluated is _Evaluated.SAMPLE:
            return self._sample[:, NU_R_BODY].copy()
        return relative_body_velocity(self._pose, self._vel, self.current.sample(self.t_s)[0])

    @property
    def thrust_n(self) -> np.ndarray:
        """(N, 2) thrust delivered now by the port and starboard thrusters [N]."""
        self._refuse_in_flight("thrust_n")
        if self._evaluated is _Evaluated.SAMPLE:
            return self._sample[:, THRUST].copy()
        return self._gain * self._act

    def read_sensors(self) -> SensorData:
        """The MJCF sensors of every vehicle at the current state (``sensordata``), in NED.

        Returns:
            gps_position (N, 3) NED position of the GPS antenna site [m]; dvl_velocity (N, 3) the
            velocimeter at the IMU site, body frame forward-starboard-down, over ground [m/s];
            gyro (N, 3) body angular rate, forward-starboard-down [rad/s] (z: the yaw rate r).
        """
        self._refuse_in_flight("read_sensors")
        if self._evaluated is _Evaluated.SAMPLE:  # a compiled advance evaluated them at its end, in the same operations
            sample = self._sample
            return SensorData(sample[:, GPS].copy(), sample[:, DVL].copy(), sample[:, GYRO].copy())
        # mj_step leaves sensordata at the start of the last step: evaluate it at the state now
        # (a pure function of the state; the next step recomputes everything it uses), unless an
        # advance just did
        if self._evaluated is _Evaluated.STALE:
            self._forward()
        data = self.data.sensordata
        return SensorData(frames.world_to_ned(data[self._gps_adr]), frames.flu_to_frd(data[self._dvl_adr]),
                          frames.flu_to_frd(data[self._gyro_adr]))

    # ----------------------------------------------------------------------------------------
    # commands
    def command_percent(self, pct: np.ndarray, at_s: float | None = None) -> None:
        """Command the thrusters in percent.

        Args:
            pct: (N, 2) port and starboard commands [%].
            at_s: time the command is issued [s], not before the current time; None: now.
        """
        pct = self._checked(pct, "pct")
        cmd = np.empty((self._n, 2))
        for k, tp in enumerate(self._thr):
            cmd[k] = percent_to_thrust(pct[k], tp)
        self._push(cmd, at_s)

    def command_thrust(self, thrust_n: np.ndarray, at_s: float | None = None) -> None:
        """Command the thrusters in newtons (through the same dead zone and limits).

        Args:
            thrust_n: (N, 2) port and starboard thrust commands [N].
            at_s: time the command is issued [s], not before the current time; None: now.
        """
        f = self._checked(thrust_n, "n")
        clipped = np.minimum(np.maximum(f, self._min_n), self._max_n)
        self._push(np.where(np.abs(clipped) < self._dead_n, 0.0, clipped), at_s)

    def command_modes(self, tau_u_n: np.ndarray, tau_r_nm: np.ndarray,
                      at_s: float | None = None) -> None:
        """Command common and differential modes (inverse of Eq. 2.18), then as thrusts.

        Args:
            tau_u_n: (N,) surge force, common mode [N].
            tau_r_nm: (N,) yaw moment, differential mode [N m].
            at_s: time the command is issued [s]; None: now.
        """
        fp, fs = thrusts_from_modes(tau_u_n, tau_r_nm, self._arm)
        self.command_thrust(np.stack([fp, fs], axis=1), at_s)

    def _checked(self, value: np.ndarray, unit: str) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.shape != (self._n, 2):
            raise ConfigError(f"thruster command: expected shape ({self._n}, 2), got {arr.shape}")
        if not all_finite(arr):
            k, j = np.argwhere(~np.isfinite(arr))[0]
            raise ConfigError(
                f"thrust_{THRUSTERS[j]}_{unit} of vehicle {self.names[k]!r} at t = {self._now():.3f} s "
                f"is {arr[k, j]}: commands must be finite")
        return arr

    def _now(self) -> float:
        """The plant's time, or the start of the period running on the thread."""
        return float(self.data.time) if self._flight is None else self._flight.t0_s

    def _push(self, cmd: np.ndarray, at_s: float | None) -> None:
        now = self._now()
        t = now if at_s is None else float(at_s)
        if not t >= now:
            raise ConfigError(f"thruster command at t = {t} s is before the plant time {now} s")
        if self._flight is not None and t + self.min_delay_s < self._flight.t1_s - SNAP_STEPS * self.dt:
            raise ConfigError(f"thruster command at t = {t} s would act at {t + self.min_delay_s} s, inside the "
                              f"period running on the plant's thread (until {self._flight.t1_s} s)")
        self._cmd = cmd
        for line, ix in self._delay_groups:
            line.push(t, cmd[ix].ravel())
        self._inputs_version += 1

    # ----------------------------------------------------------------------------------------
    # stepping
    def step(self) -> None:
        """Advance one physics step (see :meth:`advance`).

        Raises:
            DivergenceError: a state became non-finite.
        """
        self.advance(1)

    def advance(self, n_steps: int) -> None:
        """Advance n physics steps: whole steps between input changes in one ``mj_step`` call each,
        the steps that an input changes inside cut at the change (module docstring). Without
        faults the calls run in compiled code (:func:`medusa_sim.vehicle.native_step.run_pieces`),
        with them (their stuck thrust is read from the state as they start) in Python.

        Args:
            n_steps: physics steps (>= 0).

        Raises:
            DivergenceError: a state became non-finite (naming the vehicle and the step's time).
        """
        self._refuse_in_flight("advance")
        self._begin(n_steps, in_flight=False)

    def prepare(self, n_steps: int) -> None:
        """Plan the next period of n physics steps now, while the running one goes on, so that
        :meth:`start` has only to hand it to the thread.

        The next period begins where the one in flight ends (or now, if none is). :meth:`start`
        and :meth:`advance` use the plan if they advance that many steps from that time and
        nothing that goes into a plan has changed since: no command given, no reset or
        ``set_thrust_state``, the current not replaced (a current changed in place is not seen:
        replace it instead). Otherwise they plan again. A plant that advances in Python (faults,
        ``compiled`` off) prepares nothing.

        Args:
            n_steps: physics steps (>= 0).
        """
        self._prepared = None
        if not self.compiled or self._faults:
            return
        t0 = float(self.data.time) if self._flight is None else self._flight.t1_s
        plan = self._plan(t0, n_steps)
        if self._compilable(plan):
            written = self._write_plan(1 - self._buffer, t0, plan)
            self._prepared = _Prepared(t0, n_steps, self._inputs_version, written)

    def start(self, n_steps: int) -> None:
        """Begin advancing n physics steps on the plant's own thread (:meth:`wait` ends it).

        Until :meth:`wait` returns, nothing of the plant may be read or changed except commands
        given at the period's start or later (``at_s``) whose delayed effect falls after the
        period, and :meth:`prepare`. A plant with faults, or where the system has no thread
        support, advances here and now instead (with the same rules until :meth:`wait`).

        Args:
            n_steps: physics steps (>= 0).

        Raises:
            DivergenceError: (advancing here) a state became non-finite.
        """
        self._refuse_in_flight("start")
        self._begin(n_steps, in_flight=True)

    def _begin(self, n_steps: int, in_flight: bool) -> None:
        """Advance n steps from now: with the plan :meth:`prepare` wrote if it still holds, else
        one planned now; on the thread if ``in_flight`` (start) and it can run the plan, else
        here. With ``in_flight``, the period is then in flight (:meth:`wait` ends it) even when
        it ran here; it is set in flight before the thread is handed it, so that nothing reads or
        changes the state while the thread runs, even after a signal."""
        t0 = float(self.data.time)
        for line, _ in self._delay_groups:  # outputs from now on are at t0 or later
            line.forget(t0)
        written = self._prepared_for(t0, n_steps)
        self._prepared = None
        if written is None:  # not prepared (or no longer right): plan now
            plan = self._plan(t0, n_steps)
            if not self._compilable(plan):
                self._advance_in_python(t0, plan)
                self._flight = _Flight(t0, float(self.data.time), False) if in_flight else None
                return
            written = self._write_plan(1 - self._buffer, t0, plan)
        self._buffer = b = written.buffer
        self._evaluated = _Evaluated.STALE
        if in_flight and self.threaded and self._thread_ready():
            self._flight = _Flight(t0, written.t_end_s, True)
            self._thread.start(written.n_pieces, b)
            return
        with installed():
            result = run_pieces(self._addresses, self._pieces[b], self._piece_ctrl[b], self._piece_current[b],
                                written.n_pieces, self._sensordata_rows, self._current_end[b], self._sample)
        self._finish_plan(result)
        self._flight = _Flight(t0, written.t_end_s, False) if in_flight else None

    def _prepared_for(self, t0_s: float, n_steps: int) -> _Plan | None:
        """prepare()'s plan if it is the one of this period, with the inputs as they are now."""
        p = self._prepared
        if p is None or (p.t0_s, p.n_steps, p.inputs_version) != (t0_s, n_steps, self._inputs_version):
            return None
        return p.plan if self.compiled else None

    def _thread_ready(self) -> bool:
        """The plant has its thread, started now if it had none and one can help here (two cores
        and semaphores, :func:`native_step.threads_available`: looked at when it is started)."""
        if self._thread is not None and self._thread.alive:
            return True
        if not threads_available():
            return False
        operands = (self._addresses, self._pieces, self._piece_ctrl, self._piece_current, self._sensordata_rows,
                    self._current_end, self._sample)
        self._thread = PhysicsThread(operands, keep=(self.model, self.data, self._registration))
        return True

    def _advance_in_python(self, t0_s: float, plan: list[tuple[float, float]]) -> None:
        """Run the plan one ``mj_step`` call at a time (faults, ``compiled`` off)."""
        self._evaluated = _Evaluated.STALE
        k0 = round(t0_s / self.dt)
        with installed():
            for start, length in plan:
                self._run(k0, start, length)
        self._forward()  # as the compiled advance ends: the data evaluated at the end state

    def wait(self) -> None:
        """End the advance :meth:`start` began (a no-op if none runs).

        Raises:
            DivergenceError: a state became non-finite (naming the vehicle and the step's time).
        """
        if self._flight is None:
            return
        if not self._flight.on_thread:  # start() advanced it at once
            self._flight = None
            return
        result = self._thread.wait()  # a signal here leaves the period in flight, to be waited for again
        self._flight = None
        self._finish_plan(result)

    def close(self) -> None:
        """End the plant's thread, if it has one (also done when the plant is collected)."""
        try:
            self.wait()
        finally:
            if self._thread is not None:
                self._thread.close()
                self._thread = None
            self._flight = None

    def _refuse_in_flight(self, what: str) -> None:
        """The state is moving on the plant's thread: reading or changing it now would race."""
        if self._flight is not None:
            raise RuntimeError(f"MujocoPlant.{what}: a period started with start() is still running (call wait())")

    def _compilable(self, plan: list[tuple[float, float]]) -> bool:
        return self.compiled and not self._faults and len(plan) <= MAX_PIECES

    def _write_plan(self, buffer: int, t0_s: float, plan: list[tuple[float, float]]) -> _Plan:
        """The compiled advance's rows in a plan buffer: each piece's times, steps and inputs (as
        :meth:`_run` sets them), and the current at the end time (what nu_r_body will subtract)."""
        dt = self.dt
        k0 = round(t0_s / dt)
        t_end = (k0 + plan[-1][0] + plan[-1][1]) * dt if plan else t0_s  # data.time after the advance
        self._current_end[buffer] = self.current.sample(t_end)[0][:2]
        constant = self.current.is_constant  # then every row holds its one piece already (_new_current_piece)
        for row, (start, length) in enumerate(plan):
            t_start, t_mid, t_piece_end = self._piece_times(k0, start, length)
            piece = self._pieces[buffer, row]
            piece[T_START], piece[T_END] = t_start, t_piece_end
            piece[STEPS], piece[TIMESTEP] = (length, dt) if length == math.floor(length) else (0.0, length * dt)
            self._delayed_commands(t_mid, self._piece_ctrl[buffer, row].reshape(self._n, 2))
            if not constant:
                vc, vc_dot = self.current.sample(t_mid)
                current = self._piece_current[buffer, row]
                current[0], current[1:3], current[3:5] = t_mid, vc, vc_dot
        return _Plan(buffer, len(plan), t_end)

    def _finish_plan(self, result: int) -> None:
        """After a compiled advance: stop on a divergence (data.time is the diverged step's end)."""
        self._evaluated = _Evaluated.SAMPLE if result == FINITE else _Evaluated.STALE
        if result != FINITE:
            self._prepared = None
            self._diverged(self._vel, "non-finite velocity after the physics step")

    def _plan(self, t0_s: float, n_steps: int) -> list[tuple[float, float]]:
        """The calls of an advance from t0: (start, length) in steps from t0, each either a whole
        number of whole steps or a piece of one step, in order and covering [0, n_steps]."""
        t0, dt = t0_s, self.dt
        cuts = [(e - t0) / dt for e in self._input_changes(t0, t0 + n_steps * dt)]
        pieces, done = [], 0.0
        for cut in sorted({round(c) if abs(c - round(c)) < SNAP_STEPS else c for c in cuts} | {float(n_steps)}):
            if cut <= done:
                continue
            if done != math.floor(done):  # finish the step we are inside, or cut it again
                end = min(cut, math.floor(done) + 1.0)
                pieces.append((done, end - done))
                done = end
            whole = math.floor(cut) - done
            if whole > 0:
                pieces.append((done, float(whole)))
                done += whole
            if cut > done:
                pieces.append((done, cut - done))
                done = cut
        return pieces

    def _input_changes(self, t0_s: float, t1_s: float) -> list[float]:
        """Times in (t0, t1) where an input MuJoCo cannot see changes: a delayed command, the
        current's slope, a fault (on its step)."""
        times = [t for line, _ in self._delay_groups for t in line.switch_times(t0_s, t1_s)]
        times.extend(float(t) for t in self.current.breakpoints(t0_s, t1_s))
        times.extend(k * self.dt for k in self._fault_events if t0_s < k * self.dt < t1_s)
        return times

    def _run(self, k0: int, start: float, length: float) -> None:
        """One ``mj_step`` call: ``length`` whole steps, or one step of ``length`` times dt, from
        ``start`` steps after step k0, with the inputs held at the piece's values."""
        dt = self.dt
        t_start, t_mid, t_end = self._piece_times(k0, start, length)
        if self._fault_events:
            self._sync_faults(math.floor(k0 + start + SNAP_STEPS))
        self._delayed_commands(t_mid, self._ctrl)
        if self._any_stuck:
            self._ctrl[self._stuck] = self._stuck_value[self._stuck]
        if not self.current.is_constant:  # a constant current's piece is written once (reset)
            self._write_current_piece(t_mid)
        self.data.time = t_start
        whole = length == math.floor(length)
        if whole:
            if length > 1:  # saved to find the step a divergence happens on
                mujoco.mj_getState(self.model, self.data, self._saved, STATE)
            mujoco.mj_step(self.model, self.data, int(length))
        else:
            self.model.opt.timestep = length * dt
            try:
                mujoco.mj_step(self.model, self.data)
            finally:
                self.model.opt.timestep = dt
        # scene.xml disables MuJoCo's auto-reset, so a non-finite state or force (an overflow
        # in the damping, say) stays visible here.
        if not np.isfinite(self._vel).all():
            if whole and length > 1:  # the inputs were constant over the call: replay it step by step
                mujoco.mj_setState(self.model, self.data, self._saved, STATE)
                for _ in range(int(length)):
                    mujoco.mj_step(self.model, self.data)
                    if not np.isfinite(self._vel).all():
                        break
            self._diverged(self._vel, "non-finite velocity after the physics step")
        self.data.time = t_end

    def _piece_times(self, k0: int, start: float, length: float) -> tuple[float, float, float]:
        """A piece's start, middle (where its inputs are read) and end times [s]."""
        t_start = (k0 + start) * self.dt
        return t_start, t_start + 0.5 * length * self.dt, (k0 + start + length) * self.dt

    def _delayed_commands(self, t_s: float, out: np.ndarray) -> None:
        """(N, 2) out: the thrust commands the delay lines deliver at t [N]."""
        for line, ix in self._delay_groups:
            out[ix] = line.output(t_s).reshape(-1, 2)

    def _write_current_piece(self, t_s: float) -> None:
        """The current's linear piece about t that the callback evaluates at each stage."""
        vc, vc_dot = self.current.sample(t_s)
        piece = self._registration.current
        piece[0], piece[1:3], piece[3:5] = t_s, vc, vc_dot

    def _new_current_piece(self, t_s: float) -> None:
        """The current's piece at t for the callback (at a reset, or for a new current), written
        too in every row of both plan buffers: what a compiled plan holds when the current is
        constant (a varying current's plans write their own rows)."""
        self._write_current_piece(t_s)
        self._piece_current[:] = self._registration.current

    def _sync_faults(self, k: int) -> None:
        """Apply the faults' starts and ends up to physics step k (each on its nearest step)."""
        passed = self._next_event
        while self._next_event < len(self._fault_events) and self._fault_events[self._next_event] <= k:
            self._next_event += 1
        if self._next_event > passed:
            self._apply_faults(k)

    def _forward(self) -> None:
        """mj_forward with the hydrodynamic force (so qacc and qfrc_passive are the model's)."""
        with installed():
            mujoco.mj_forward(self.model, self.data)
        self._evaluated = _Evaluated.FORWARD

    def _diverged(self, values: np.ndarray, detail: str) -> None:
        """Name the first vehicle whose (N, 3) values are not finite and stop."""
        k = int(np.argwhere(~np.isfinite(values))[0][0])
        raise DivergenceError(self.names[k], self.t_s, detail)

    def _apply_faults(self, k: int) -> None:
        """The thrusters' gains and stuck values from the faults active on physics step k: a gain
        is the product of the remaining fractions of its active losses; the latest active stuck
        fault holds its thruster (at the thrust delivered when it started, unless it names one)."""
        self._gain[:] = 1.0
        self._stuck[:] = False
        for i, (fault, (k0, k1)) in enumerate(zip(self._faults, self._fault_steps, strict=True)):
            if not k0 <= k < k1:
                continue
            row = self.names.index(fault.vehicle)
            for j in fault.thruster_indices:
                if fault.kind == "loss":
                    self._gain[row, j] *= 1.0 - fault.fraction
                    continue
                key = 2 * i + j
                if key not in self._held_n:
                    self._held_n[key] = (float(self._act[row, j]) if fault.stuck_thrust_n is None
                                         else fault.stuck_thrust_n)
                self._stuck[row, j] = True
                self._stuck_value[row, j] = self._held_n[key]
        self._any_stuck = bool(self._stuck.any())

    def run_until(self, t_end_s: float) -> None:
        """Step until the simulation time reaches t_end (to within half a step).

        Args:
            t_end_s: end time [s].
        """
        n = int(math.floor((t_end_s - self.t_s) / self.dt + 0.5))
        self.advance(max(n, 0))
