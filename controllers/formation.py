"""The layered formation system of Chapters 5-7: AUV targets and ASV trackers, all layers.

:class:`FormationController` holds every law's state (PF virtual targets, CPF/ETC estimators of
both networks, the CMFC link, the virtual circle, EKFs on the ASVs, CKFs on the AUVs) and turns
measured poses into speed and turn-rate commands once per control step. It never sees a plant:
:func:`run` drives it on the kinematic plant; the dynamic runner drives the same object through
the inner loops. Scenario factories for ``mpf``, ``cmpf``, ``ekf``, ``ckf``, ``cmfc`` and
``cmfc_filters`` are in :mod:`controllers.formation_scenarios`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.cmfc import VirtualCircle, elected_target_speed, scpf_speed, tracker_speed
from controllers.cpf import ContinuousCPF, CPFParams, Graph
from controllers.errors import ConfigError
from controllers.etc import Channel, EventTriggeredCPF, TimeTrigger
from controllers.filters import EKF_Q, EKF_R_M2, STATE_DIM, ComplementaryKF, FilterBank, RangeEKF
from controllers.kinematics import KinematicPlant, TurnRateLimit
from controllers.mpf import FrameState, MovingPathTracker
from controllers.paths import Path, circle
from controllers.pf import LapierreParams, LapierrePF, frenet_at

FRAMES = ("auv_position", "auv_virtual_target", "ekf", "virtual_circle")


def thesis_step(duration_s: float) -> tuple[float, int]:
    """The thesis code's time grid: numpy.linspace(0, T, 20 T) gives dt = T / (20 T - 1).

    Returns:
        (dt [s], number of updates).
    """
    n = int(round(20 * duration_s))
    return duration_s / (n - 1), n
NO_FRAME = FrameState(0.0, 0.0)  # placeholder when a scenario has no trackers


@dataclass(frozen=True)
class CMFCSetup:
    """Chapter 7 parameters (Table 7.4).

    Attributes:
        path: the path the virtual circle's centre rides.
        gamma0: the centre's initial coordination state.
        speed_profile: the centre's v_p [m/s].
        k_xi_circle: k_xi_f of the circle [m/s].
        k_xi_target: k_xi_f of the elected AUV [m/s].
        k_f: circle slow-down gain on the trackers' mean distance [1/m].
        k_g: trackers' wait-for-alignment gain.
        k_s: SCPF gain [1/m].
    """

    path: Path
    gamma0: float
    speed_profile: float
    k_xi_circle: float = 0.1
    k_xi_target: float = 0.1
    k_f: float = 1.0
    k_g: float = 1.0
    k_s: float = 0.01


@dataclass(frozen=True)
class FilterSetup:
    """Chapter 6 sensing and filtering.

    Attributes:
        range_period_s: period of the range measurements (2 s in the thesis code) [s].
        range_std_m: range noise std (sqrt of R = 0.01) [m].
        measuring_trackers: indices of the ASVs that measure ranges.
        ekf_initial_offset: (2,) offset of the EKFs' initial position from the truth [m].
        pre_estimation_s: time the AUVs hold still while the ASVs circle them (6.1.1); the EKFs
            know it and keep their velocity at zero meanwhile [s].
        ckf: True to run a CKF on every AUV.
        dvl_std_mps: DVL noise std per axis [m/s].
        fix_period_s: minimum time between two fixes fused by a CKF [s].
        navigate_on_ckf: AUVs follow their paths on their CKF position.
        dvl_noise: how the CKF models the DVL noise ("input" or "printed", see ComplementaryKF).
        gps_std_m: std of the ASVs' GPS positions the EKFs take as the trackers' positions [m].
        fixes_only_within_th: fixes are sent only while |gamma_circle - gamma_elected| < t_h.
        t_h: that threshold (Section 7.2.2).
    """

    range_period_s: float = 2.0
    range_std_m: float = math.sqrt(EKF_R_M2)
    measuring_trackers: tuple[int, ...] = (0, 1)
    ekf_initial_offset: tuple[float, float] = (0.0, 0.0)
    pre_estimation_s: float = 0.0
    ckf: bool = False
    dvl_std_mps: float = 0.1
    fix_period_s: float = 5.0
    navigate_on_ckf: bool = False
    fixes_only_within_th: bool = False
    t_h: float = 0.05
    dvl_noise: str = "input"
    gps_std_m: float = 0.0


@dataclass(frozen=True)
class FormationSetup:
    """One formation scenario (see :mod:`controllers.formation_scenarios` for the six of SPEC 6).

    Attributes mirror the thesis code's setups; lengths in m, speeds in m/s, angles in rad.
    ``asv_start_angles`` are the polar angles of s = 0 of each tracker's circle about the frame
    origin, so equal gammas keep the trackers that far apart in phase. ``auv_delay_s`` and
    ``auv_loss`` apply to the acoustic links: the AUV network and the circle-elected AUV link (the
    ASVs talk over WiFi, Section 7.2). ``FilterSetup.gps_std_m`` is the ASVs' GPS noise on the
    tracker positions the EKFs use.
    """

    name: str
    auv_paths: tuple[Path, ...]
    auv_starts: tuple[tuple[float, float, float], ...]
    auv_speeds: tuple[float, ...]
    auv_gains: tuple[float, ...]
    asv_radius: float
    asv_start_angles: tuple[float, ...]
    asv_starts: tuple[tuple[float, float, float], ...]
    asv_speeds: tuple[float, ...]
    asv_gains: tuple[float, ...]
    frame: str = "auv_virtual_target"
    frame_auv: int = 0
    auv_comm: str = "etc"
    auv_delay_s: float = 0.0
    auv_loss: float = 0.0
    rotating: bool = False
    auv_s0: tuple[float, ...] = ()
    auv_adjacency: np.ndarray | None = None
    asv_adjacency: np.ndarray | None = None
    trigger: TimeTrigger = field(default_factory=TimeTrigger)
    cmfc_trigger: TimeTrigger | None = None
    auv_limit: TurnRateLimit = field(default_factory=TurnRateLimit)
    asv_limit: TurnRateLimit = field(default_factory=TurnRateLimit)
    pf: LapierreParams = field(default_factory=lambda: LapierreParams(delta_form="code"))
    cmfc: CMFCSetup | None = None
    filters: FilterSetup | None = None
    current_ned: tuple[float, float] = (0.0, 0.0)
    duration_s: float = 100.0
    dt: float | None = None
    method: str = "euler"
    seed: int = 0
    error_units: str = "metres"

    def __post_init__(self) -> None:
        na, ns = len(self.auv_paths), len(self.asv_starts)
        if na == 0 or len(self.auv_starts) != na or len(self.auv_speeds) != na or len(self.auv_gains) != na:
            raise ConfigError(f"{self.name}: AUV paths, starts, speeds and gains must match")
        if len(self.asv_start_angles) != ns or len(self.asv_speeds) != ns or len(self.asv_gains) != ns:
            raise ConfigError(f"{self.name}: asv_start_angles has {len(self.asv_start_angles)} entries, "
                              f"but there are {ns} trackers (one phase per tracker)")
        if self.auv_comm not in ("etc", "continuous", "none"):
            raise ConfigError(f"{self.name}: auv_comm = {self.auv_comm!r}: 'etc', 'continuous' or 'none'")
        if self.cmfc is not None and ns == 0:
            raise ConfigError(f"{self.name}: CMFC needs at least one tracker")
        if self.frame not in FRAMES:
            raise ConfigError(f"{self.name}: frame = {self.frame!r}, expected one of {FRAMES}")
        if not 0 <= self.frame_auv < na:
            raise ConfigError(f"{self.name}: elected / framed AUV {self.frame_auv} does not exist "
                              f"(there are {na} AUVs)")
        if self.frame == "virtual_circle" and self.cmfc is None:
            raise ConfigError(f"{self.name}: a virtual-circle frame needs the cmfc parameters")
        if self.frame == "ekf" and self.filters is None:
            raise ConfigError(f"{self.name}: an EKF frame needs the filter parameters")
        if self.filters is not None:
            bad = [i for i in self.filters.measuring_trackers if not 0 <= i < ns]
            if bad:
                raise ConfigError(f"{self.name}: measuring tracker(s) {bad} do not exist")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f"{self.name}: duration_s must be > 0")

    def vehicle_names(self) -> tuple[list[str], list[str]]:
        """Names of the AUVs (auv0..) and the ASVs (asv0..), in the scenario's order."""
        return ([f"auv{i}" for i in range(len(self.auv_paths))],
                [f"asv{k}" for k in range(len(self.asv_starts))])

    def grid(self) -> tuple[float, int]:
        """(dt, number of updates)."""
        if self.dt is None:
            return thesis_step(self.duration_s)
        return self.dt, int(round(self.duration_s / self.dt)) + 1

    def period_steps(self, period_s: float, what: str) -> int:
        """Control steps per sensing period (the period is rounded to whole steps, >= 1)."""
        dt, _ = self.grid()
        n = max(1, int(round(period_s / dt)))
        if abs(n * dt - period_s) > 0.5 * dt + 1e-9:
            raise ConfigError(f"{self.name}: {what} = {period_s} s cannot be sampled at dt = {dt} s")
        return n


@dataclass
class StepCommands:
    """Commands of one control step.

    One float per vehicle in plain lists (made every control step, read by the plant as lists).

    Attributes:
        auv_speed: (Na,) [m/s]. auv_omega: (Na,) [rad/s]. asv_speed: (Ns,) [m/s].
        asv_omega: (Ns,) [rad/s]. asv_heading: (Ns,) heading references [rad].
    """

    auv_speed: list[float]
    auv_omega: list[float]
    asv_speed: list[float]
    asv_omega: list[float]
    asv_heading: list[float]


def _graph(adjacency: np.ndarray | None, n: int) -> Graph:
    """A network's graph: the given adjacency, or complete (the scenarios' default)."""
    return Graph(adjacency if adjacency is not None else np.ones((n, n)) - np.eye(n))


class FormationController:
    """All the layers' state and laws; see the module docstring."""

    def __init__(self, setup: FormationSetup, auv_pose: np.ndarray, asv_pose: np.ndarray) -> None:
        self.setup = s = setup
        self.dt, _ = setup.grid()
        na, ns = len(s.auv_paths), len(s.asv_starts)
        self.na, self.ns = na, ns
        self.rng = np.random.default_rng(s.seed)
        s0 = np.array(s.auv_s0 if s.auv_s0 else [0.0] * na, dtype=float)
        self.auv_laws = [LapierrePF(p, s.pf, float(x)) for p, x in zip(s.auv_paths, s0, strict=True)]
        # per-vehicle constants as plain floats: the step does scalar arithmetic on them
        self.auv_len = [float(p.length) for p in s.auv_paths]
        self.auv_vp = [float(v) for v in s.auv_speeds]
        adj_a = _graph(s.auv_adjacency, na).adjacency
        self.net_auv = self.cont_auv = None
        if na > 1 and s.auv_comm == "etc":
            self.net_auv = self._network(adj_a, self.auv_vp, s.auv_gains, self.auv_len, s0 / self.auv_len,
                                         1, delay=s.auv_delay_s, loss=s.auv_loss)
        elif na > 1 and s.auv_comm == "continuous":
            self.cont_auv = ContinuousCPF(Graph(adj_a), CPFParams(
                tuple(self.auv_vp), tuple(s.auv_gains), tuple(self.auv_len), s.error_units))
        self.asv_paths = [circle((0.0, 0.0), s.asv_radius, a) for a in s.asv_start_angles]
        self.asv_len = [float(p.length) for p in self.asv_paths]
        self.asv_vp = [float(v) for v in s.asv_speeds]
        self.trackers = [MovingPathTracker(p, s.rotating, s.pf) for p in self.asv_paths]
        self.net_asv = self._network(_graph(s.asv_adjacency, ns).adjacency, self.asv_vp, s.asv_gains,
                                     self.asv_len, np.zeros(ns), 2) if ns > 1 else None
        # the trackers' relative turn-rate clip (the thesis's ASV limit); a tanh limit has none
        self._asv_turn_clip = s.asv_limit.limit_radps if s.asv_limit.kind == "clip" else math.inf
        self.circle = self.net_f = None
        if s.cmfc is not None:
            c = s.cmfc
            self.circle = VirtualCircle(c.path, c.speed_profile, c.k_f, c.gamma0)
            lengths = np.array([c.path.length, s.auv_paths[s.frame_auv].length])
            g0 = np.array([c.gamma0, s0[s.frame_auv] / lengths[1]])
            self.net_f = self._network(np.array([[0.0, 1.0], [1.0, 0.0]]),
                                       np.array([c.speed_profile, self.auv_vp[s.frame_auv]]),
                                       (c.k_xi_circle, c.k_xi_target), lengths, g0, 3,
                                       s.cmfc_trigger, delay=s.auv_delay_s, loss=s.auv_loss)
        self.ekfs: list[RangeEKF] = []
        self.ckfs: list[ComplementaryKF] = []
        f = s.filters
        if f is not None:
            off = np.array(f.ekf_initial_offset, dtype=float)
            self.ekfs = [RangeEKF(np.r_[auv_pose[i, :2] + off, 0.0, 0.0], self.dt, EKF_Q)
                         for i in range(na)]
            self.range_every = s.period_steps(f.range_period_s, "range_period_s")
            self.fix_every = s.period_steps(f.fix_period_s, "fix_period_s")
            if f.ckf:
                unknown_current = np.zeros(2)  # the AUVs do not know the current a priori
                self.ckfs = [ComplementaryKF(np.r_[auv_pose[i, :2], unknown_current], self.dt,
                                             dvl_noise=f.dvl_noise)
                             for i in range(na)]
            self.last_fix_step = np.full(na, -10**9)
            self.ekf_bank = FilterBank(self.ekfs)
            self.ckf_bank = FilterBank(self.ckfs) if self.ckfs else None
        # the AUVs follow their paths on their CKF estimates (else on the truth)
        self.navigate_on_ckf = bool(self.ckfs) and s.filters.navigate_on_ckf
        self.last: dict = {}
        self.last_auv_omega = [0.0] * na  # the AUVs' last turn-rate commands (a rotating frame's rate)
        self._networks = [n for n in (self.net_auv, self.net_asv, self.net_f) if n is not None]
        self._no_fire_auv, self._no_fire_asv, self._no_fire_f = (np.zeros(m, dtype=bool) for m in (na, ns, 2))
        for z in (self._no_fire_auv, self._no_fire_asv, self._no_fire_f):
            z.flags.writeable = False  # shared "nobody broadcast" rows
        if ns:
            frame0 = self.frame(0.0, auv_pose, np.zeros((na, 2)))
            for k, tr in enumerate(self.trackers):
                tr.start(frame0, float(asv_pose[k, 0]), float(asv_pose[k, 1]), float(asv_pose[k, 2]))
        self.step_index = 0

    def _network(self, adj, vp, gains, lengths, gamma0, seed_offset, trigger=None, delay=0.0,
                 loss=0.0) -> EventTriggeredCPF:
        params = CPFParams(tuple(vp), tuple(gains), tuple(lengths), self.setup.error_units)
        chan = Channel(len(vp), delay, loss, seed=self.setup.seed + seed_offset)
        trig = trigger if trigger is not None else self.setup.trigger
        return EventTriggeredCPF(Graph(adj), params, trig, chan, gamma0)

    # ------------------------------------------------------------------------------------------
    def nav_position(self, auv_pose: np.ndarray) -> np.ndarray:
        """(Na, 2) the positions the AUVs navigate on (CKF estimates or the truth)."""
        if self.navigate_on_ckf:
            return self.ckf_bank.x[:, :2, 0]
        return auv_pose[:, :2]

    def frame(self, t: float, auv_pose: np.ndarray, auv_vel: np.ndarray) -> FrameState:
        """The trackers' moving frame now (NaN origin when there are no trackers)."""
        s, k = self.setup, self.setup.frame_auv
        if s.frame == "virtual_circle":
            return self.circle.frame()
        if s.frame == "ekf":
            x = self.ekfs[k].x
            return FrameState(x[0], x[1], x[2], x[3])
        if s.frame == "auv_position":
            th = auv_pose[k, 2]
            return FrameState(auv_pose[k, 0], auv_pose[k, 1], auv_vel[k, 0], auv_vel[k, 1],
                              th if s.rotating else 0.0,
                              self.last_auv_omega[k] if s.rotating else 0.0)
        law = self.auv_laws[k]
        x, y, th, kappa, c, sn = law.target()
        v = self.auv_vp[k]
        return FrameState(x, y, v * c, v * sn,
                          th if s.rotating else 0.0, v * kappa if s.rotating else 0.0)

    def step(self, t: float, auv_pose: np.ndarray, asv_pose: np.ndarray,
             auv_vel: np.ndarray) -> StepCommands:
        """Every layer once, at time t.

        Args:
            t: time [s].
            auv_pose: (Na, 3) true AUV poses (each AUV only uses its own heading and, unless it
                navigates on its CKF, its own position).
            asv_pose: (Ns, 3) ASV poses (GPS).
            auv_vel: (Na, 2) AUV ground velocities, for a frame on an AUV's position [m/s].

        Returns:
            The commands for this step.
        """
        s, dt, cm = self.setup, self.dt, self.setup.cmfc
        auv_l = auv_pose.tolist()
        on_ckf = self.navigate_on_ckf
        nav_l = self.nav_position(auv_pose).tolist() if on_ckf else auv_l  # x, y (, psi) per AUV
        vp_a, vp_s = self.auv_vp, self.asv_vp
        # AUVs: coordination states, virtual targets and distances to them (navigated and true)
        g_a, geom_a, e_f_a, e_true_a = [], [], [], []
        for law, length, nav, pose in zip(self.auv_laws, self.auv_len, nav_l, auv_l):
            g_a.append(law.s / length)
            tp = law.target()
            geo = frenet_at(tp, nav[0], nav[1])
            geom_a.append(geo)
            e_f_a.append(math.hypot(geo[0], geo[1]))
            if on_ckf:
                s1, y1, _, _ = frenet_at(tp, pose[0], pose[1])
                e_true_a.append(math.hypot(s1, y1))
        if not on_ckf:
            e_true_a = e_f_a
        fired_a = self._no_fire_auv
        v_a = vp_a
        if self.net_auv is not None:
            fired_a = self.net_auv.communicate(t, g_a)
            v_a = self.net_auv.command(g_a)[0]
        elif self.cont_auv is not None:
            v_a = self.cont_auv.command(g_a)[0]
        fired_f = self._no_fire_f
        v_cf = (0.0, 0.0)
        if cm is not None:
            g_f = [self.circle.gamma, g_a[s.frame_auv]]
            fired_f = self.net_f.communicate(t, g_f)
            v_f = self.net_f.command(g_f)[0]
            vp_f = self.net_f.params.speed_profiles
            v_cf = (v_f[0] - vp_f[0], v_f[1] - vp_f[1])
        if cm is None:
            speed_a = list(v_a)
        else:
            speed_a = []
            for vp, v, e in zip(vp_a, v_a, e_f_a):
                speed_a.append(scpf_speed(vp, v - vp, e, cm.k_s))
            i = s.frame_auv
            speed_a[i] = elected_target_speed(vp_a[i], v_a[i] - vp_a[i], v_cf[1], e_f_a[i], cm.k_s)
        pre = s.filters is not None and t < s.filters.pre_estimation_s
        if pre:
            speed_a = [0.0] * self.na
        omega_a = []
        for law, v, nav, pose, geo in zip(self.auv_laws, speed_a, nav_l, auv_l, geom_a):
            out = law.command(nav[0], nav[1], pose[2], v, geometry=geo)
            omega_a.append(out.omega)
            law.advance(out.s_dot, dt)
        frame = self.frame(t, auv_pose, auv_vel) if self.ns else NO_FRAME  # on last step's omega
        self.last_auv_omega = omega_a
        # ASVs: coordination states, then each tracker's distance to its target on the moving path
        asv_l = asv_pose.tolist()
        g_s, tgt_s, e_f_s = [], [], []
        for tr, length, pose in zip(self.trackers, self.asv_len, asv_l):
            g_s.append(tr.law.s / length)
            tp = tr.law.target()
            tgt_s.append(tp)
            xr, yr = frame.to_frame(pose[0], pose[1])
            s1, y1, _, _ = frenet_at(tp, xr, yr)
            e_f_s.append(math.hypot(s1, y1))
        fired_s = self._no_fire_asv
        v_s = vp_s
        if self.net_asv is not None:
            fired_s = self.net_asv.communicate(t, g_s)
            v_s = self.net_asv.command(g_s)[0]
        gamma_err = 0.0
        if cm is not None:
            gamma_err = self.circle.gamma - self.net_f.estimate(0, 1)
            speed_s = []
            for vp, v, e in zip(vp_s, v_s, e_f_s):
                speed_s.append(tracker_speed(vp, v - vp, gamma_err, e, cm.k_g, cm.k_s))
        else:
            speed_s = list(v_s)
        if pre:
            speed_s = list(vp_s)
        lim = self._asv_turn_clip
        u_s, r_s, psi_s = [], [], []
        for tr, pose, v, tp in zip(self.trackers, asv_l, speed_s, tgt_s):
            c = tr.step(frame, pose[0], pose[1], pose[2], v, dt, lim, tp)
            u_s.append(c.speed)
            r_s.append(c.yaw_rate)
            psi_s.append(c.heading)
        if self.circle is not None:
            self.circle.step(sum(e_f_s) / self.ns, v_cf[0], dt)
        for net in self._networks:
            net.propagate(dt)
        self.last = {"auv_gamma": g_a, "asv_gamma": g_s, "fired_auv": fired_a, "fired_asv": fired_s,
                     "fired_f": fired_f, "pf_error_auv": e_true_a, "e_f_asv": e_f_s, "gamma_err": gamma_err,
                     "frame": frame}
        return StepCommands(speed_a, omega_a, u_s, r_s, psi_s)

    def sense(self, auv_pose: np.ndarray, asv_pose: np.ndarray, auv_water_vel: np.ndarray) -> None:
        """Filters after the plant step: EKF prediction and ranges, CKF prediction and fixes.

        Args:
            auv_pose: (Na, 3) true AUV poses now.
            asv_pose: (Ns, 3) ASV poses now.
            auv_water_vel: (Na, 2) AUV velocities through the water in NED, what a DVL in water
                track measures (the kinematic model: v (cos psi, sin psi)) [m/s].
        """
        self.step_index += 1
        f = self.setup.filters
        if f is None:
            return
        self.ekf_bank.predict()
        range_step = self.step_index % self.range_every == 0  # ranges now, and the fixes made of them
        if range_step:
            q = asv_pose[list(f.measuring_trackers), :2]
            q_gps = q + f.gps_std_m * self.rng.standard_normal(q.shape) if f.gps_std_m > 0 else q
            for i, ekf in enumerate(self.ekfs):
                d = np.hypot(auv_pose[i, 0] - q[:, 0], auv_pose[i, 1] - q[:, 1])
                z = d + f.range_std_m * self.rng.standard_normal(len(d))
                ekf.update(z, q_gps, f.range_std_m**2)
        if self.step_index * self.dt < f.pre_estimation_s:
            for ekf in self.ekfs:  # the targets are known to hold still: a static-target filter
                ekf.hold_still()
        if not self.ckfs:
            return
        # DVL: the velocity through the water plus white noise, v + std z with z ~ N(0, I) drawn in
        # row order (the same numbers as rng.normal(v, std), without its per-call argument checks)
        self.ckf_bank.predict(auv_water_vel + f.dvl_std_mps * self.rng.standard_normal(auv_water_vel.shape))
        if not range_step:
            return
        if f.fixes_only_within_th and self.circle is not None:  # fixes sent only while aligned
            k = self.setup.frame_auv
            if abs(self.circle.gamma - self.auv_laws[k].s / self.auv_len[k]) >= f.t_h:
                return
        for i, ckf in enumerate(self.ckfs):
            if self.step_index - self.last_fix_step[i] >= self.fix_every:
                ekf = self.ekfs[i]
                ckf.update(ekf.x[:2], ekf.P[:2, :2])
                self.last_fix_step[i] = self.step_index


@dataclass(frozen=True)
class FormationRun:
    """Typed time series of a kinematic formation run (K steps, Na AUVs, Ns ASVs).

    Attributes:
        setup: what was run.
        t: (K,) [s].
        auv_pose: (K, Na, 3). asv_pose: (K, Ns, 3).
        auv_speed, auv_omega: (K, Na) commands. asv_speed, asv_omega: (K, Ns) commands.
        auv_gamma: (K, Na). asv_gamma: (K, Ns). circle_gamma: (K,) (NaN without CMFC).
        auv_pf_error: (K, Na) distance of each AUV's true position to its virtual target [m].
        asv_pf_error: (K, Ns) distance of each tracker to its virtual target on the moving circle.
        frame_xy: (K, 2) the moving frame's origin.
        broadcasts_auv: (K, Na). broadcasts_asv: (K, Ns). broadcasts_cmfc: (K, 2) (circle, elected).
        ekf_x: (K, Na, 4), ekf_p: (K, Na, 4, 4) (NaN without filters).
        ckf_x: (K, Na, 4), ckf_p: (K, Na, 4, 4) (NaN without CKFs).
        gamma_error: (K,) gamma_circle - the trackers' estimate of the elected AUV's gamma.
        deliveries_auv: (M, 5) the AUV network's messages: t_sent, t_delivered (NaN if lost),
            sender, receiver, delivered (1) or lost (0).
    """

    setup: FormationSetup
    t: np.ndarray
    auv_pose: np.ndarray
    asv_pose: np.ndarray
    auv_speed: np.ndarray
    auv_omega: np.ndarray
    asv_speed: np.ndarray
    asv_omega: np.ndarray
    auv_gamma: np.ndarray
    asv_gamma: np.ndarray
    circle_gamma: np.ndarray
    auv_pf_error: np.ndarray
    asv_pf_error: np.ndarray
    frame_xy: np.ndarray
    broadcasts_auv: np.ndarray
    broadcasts_asv: np.ndarray
    broadcasts_cmfc: np.ndarray
    ekf_x: np.ndarray
    ekf_p: np.ndarray
    ckf_x: np.ndarray
    ckf_p: np.ndarray
    gamma_error: np.ndarray
    deliveries_auv: np.ndarray

    def all_vehicles(self, quantity: str) -> np.ndarray:
        """(K, Na + Ns, ...) a per-vehicle series of both groups, AUVs first: ``quantity`` is one
        of "pose", "speed", "omega", "gamma", "pf_error" (the ``auv_*`` and ``asv_*`` fields)."""
        return np.concatenate([getattr(self, f"auv_{quantity}"), getattr(self, f"asv_{quantity}")], axis=1)

    def settle_time(self, series: np.ndarray, threshold: float) -> float:
        """First time after which |series| stays below threshold everywhere (inf if never)."""
        bad = np.abs(series).reshape(len(self.t), -1).max(axis=1) >= threshold
        if not bad.any():
            return float(self.t[0])
        last = int(np.flatnonzero(bad)[-1])
        return math.inf if last == len(self.t) - 1 else float(self.t[last + 1])

    def auv_coordination_error(self) -> np.ndarray:
        """(K, Na) true coordination error L_D gamma of the AUV network (gamma units)."""
        return self.auv_gamma @ _graph(self.setup.auv_adjacency, self.auv_gamma.shape[1]).normalised_laplacian.T

    def asv_coordination_error(self) -> np.ndarray:
        """(K, Ns) the same for the trackers' network."""
        return self.asv_gamma @ _graph(self.setup.asv_adjacency, self.asv_gamma.shape[1]).normalised_laplacian.T

    def ekf_error(self) -> np.ndarray:
        """(K, Na) EKF position error [m]."""
        return np.hypot(*(self.ekf_x[:, :, :2] - self.auv_pose[:, :, :2]).transpose(2, 0, 1))

    def ckf_error(self) -> np.ndarray:
        """(K, Na) CKF position error [m]."""
        return np.hypot(*(self.ckf_x[:, :, :2] - self.auv_pose[:, :, :2]).transpose(2, 0, 1))


class KinematicBackend:
    """Both groups on the kinematic plant (Eq. 2.24), the current uniform (constant or sampled).

    Attributes:
        plant: one plant for every vehicle, AUVs first, each with its group's turn-rate limit.
        pose: (Na + Ns, 3) every vehicle's pose, AUVs first (the plant's array).
        auv_pose: (Na, 3) AUV poses, a view of the plant's (always current).
        asv_pose: (Ns, 3) ASV poses, the same.
    """

    def __init__(self, setup: FormationSetup, current=None) -> None:
        """Args: setup; current: an object with ``sample(t) -> (V_c, V_c_dot)`` or None for the
        setup's constant ``current_ned``."""
        self.na, self.ns = len(setup.auv_starts), len(setup.asv_starts)
        poses = np.array(list(setup.auv_starts) + list(setup.asv_starts), dtype=float)
        limits = [setup.auv_limit] * self.na + [setup.asv_limit] * self.ns
        self.plant = KinematicPlant(poses, limits, setup.current_ned, setup.method)
        self.current = current
        # the plant's pose array, which its step writes in place, and views of it
        self.pose: np.ndarray = self.plant.pose
        self.auv_pose: np.ndarray = self.plant.pose[: self.na]
        self.asv_pose: np.ndarray = self.plant.pose[self.na:]
        self._auv_water = self.plant.water_velocity_ned[: self.na]

    def measured(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controllers see: on the unicycle, the poses themselves."""
        return self.auv_pose, self.asv_pose

    def advance(self, t: float, cmd: StepCommands, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Apply one control step's commands.

        Returns:
            (AUV velocity through the water, AUV ground velocity), each (Na, 2) NED [m/s]; the
            first is a view of the plant's, valid until the next advance.
        """
        if self.current is not None:
            self.plant.current_ned = np.asarray(self.current.sample(t)[0], dtype=float)
        self.plant.step(cmd.auv_speed + cmd.asv_speed, cmd.auv_omega + cmd.asv_omega, dt)
        water = self._auv_water  # a view of the plant's, updated by its step
        return water, water + self.plant.current_ned


def run(setup: FormationSetup, backend=None) -> FormationRun:
    """Run a formation scenario, by default on the kinematic plant.

    Args:
        setup: the scenario.
        backend: an object with ``pose`` (all vehicles, AUVs first), ``auv_pose`` and
            ``asv_pose`` (the truth, recorded), ``measured()`` (the poses the controllers see) and
            ``advance(t, commands, dt)`` (see :class:`KinematicBackend`); the dynamic runner
            passes its MuJoCo backend.

    Returns:
        The time series, one row per control step.
    """
    dt, n_t = setup.grid()
    na, ns = len(setup.auv_paths), len(setup.asv_starts)
    plant = backend if backend is not None else KinematicBackend(setup)
    ctl = FormationController(setup, plant.auv_pose.copy(), plant.asv_pose.copy())
    z = lambda *shape: np.full(shape, np.nan)  # noqa: E731
    # Rows written every step, allocated up front. Per-vehicle series hold both groups in one row
    # (AUVs first) and the filters are recorded as their banks' rows: fewer, wider writes per step.
    # They are split into the FormationRun fields after the loop.
    both = {q: z(n_t, na + ns) for q in ("gamma", "pf_error", "speed", "omega")}
    pose = z(n_t, na + ns, 3)
    filt = {q: z(n_t, na, FilterBank.row_width(STATE_DIM)) for q in ("ekf", "ckf")}  # banks' rows
    rec = {"circle_gamma": z(n_t), "frame_xy": z(n_t, 2), "gamma_error": z(n_t)}
    fired = {"broadcasts_auv": np.zeros((n_t, na), bool), "broadcasts_asv": np.zeros((n_t, ns), bool),
             "broadcasts_cmfc": np.zeros((n_t, 2), bool)}
    auv_vel = np.zeros((na, 2))
    r_g, r_e, r_u, r_w = both["gamma"], both["pf_error"], both["speed"], both["omega"]
    r_ekf, r_ckf = filt["ekf"], filt["ckf"]
    r_cg, r_fr, r_ge = rec["circle_gamma"], rec["frame_xy"], rec["gamma_error"]
    f_a, f_s, f_f = fired["broadcasts_auv"], fired["broadcasts_asv"], fired["broadcasts_cmfc"]
    for k in range(n_t):
        t = k * dt
        pose[k] = plant.pose
        if ctl.circle is not None:
            r_cg[k] = ctl.circle.gamma
        if ctl.ekfs:
            r_ekf[k] = ctl.ekf_bank.rows
        if ctl.ckfs:
            r_ckf[k] = ctl.ckf_bank.rows
        cmd = ctl.step(t, *plant.measured(), auv_vel)
        last = ctl.last
        r_g[k] = last["auv_gamma"] + last["asv_gamma"]  # the states the step started from
        r_e[k] = last["pf_error_auv"] + last["e_f_asv"]
        r_ge[k], r_fr[k] = last["gamma_err"], last["frame"][:2]
        f_a[k], f_s[k], f_f[k] = last["fired_auv"], last["fired_asv"], last["fired_f"]
        r_u[k], r_w[k] = cmd.auv_speed + cmd.asv_speed, cmd.auv_omega + cmd.asv_omega
        water, auv_vel = plant.advance(t, cmd, dt)
        ctl.sense(plant.auv_pose, plant.asv_pose, water)
    for q, series in (("pose", pose), *both.items()):
        rec[f"auv_{q}"], rec[f"asv_{q}"] = np.ascontiguousarray(series[:, :na]), np.ascontiguousarray(series[:, na:])
    for q, series in filt.items():
        rec[f"{q}_x"], rec[f"{q}_p"] = FilterBank.split(series, STATE_DIM)
    deliveries = np.array(ctl.net_auv.channel.deliveries if ctl.net_auv is not None else [],
                          dtype=float).reshape(-1, 5)
    return FormationRun(setup, np.arange(n_t) * dt, **rec, **fired, deliveries_auv=deliveries)
