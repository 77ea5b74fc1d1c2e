"""Loop margins of a path-following design, from its linearisation about the path (python-control).

The cross-track loop of one vehicle on a straight path at speed v, broken at the yaw-rate
command omega (small errors: y1 the cross-track error, theta the heading error):

    law (linearised numerically about y1 = theta = 0):  omega = -(k_theta theta_fed + k_y y1)
    heading:  psi = r / s;   course:  chi = G_beta(s) psi;   cross-track:  y1 = v chi / s

so that

    L(s) = H(s) T(s) [k_theta F(s) / s + k_y v G_beta(s) / s^2],

with F = 1 when the law is fed the heading and F = G_beta when it is fed the course (through the
water, or over the ground: the same in still water). The blocks:

- H(s) = (1 - exp(-s T_c)) / (s T_c), the zero-order hold of the control period T_c (its
  continuous-time response, good below the Nyquist frequency);
- T(s), the yaw rate's response to its command: 1 on the kinematic plant; on the dynamics the
  inner loop as designed (``inner_loops.loops.InnerLoops``): the torque
  tau = A(s) [G_r^-1 r_ref - m_uv u v + C(s) (D(s) r_ref - r)] reaches the hull through the
  thrusters A(s) = exp(-s tau_d) / (tau_l s + 1) (the delay exact, not a Pade fit), with the
  model feedforward G_r^-1 = m_r s + d_r, the Munk moment's cancellation with the sway measured
  now, the PI C(s) = K_p + K_i / s fed the reference D(s) = exp(-s N T_c) one delay plus lag
  ago. On the hull m_r r_dot + d_r r = tau + m_uv u v and the sway v = S(s) r,
  S = -m_u u / (m_v s + d_v), so

      T = A (G_r^-1 + C D) / (G_r^-1 + A C + m_uv u S (A - 1)).

  Without the Munk term T = A if D = A: the thrusters' delay and lag. The Munk moment's
  cancellation arrives one delay late, and its residue gives the yaw response some 5 deg of
  lead and 7 % of gain at the crossover (measured in a run: 1.14 at -16.0 deg at 0.77 rad/s;
  this model 1.07 at -16.0 deg; A alone 0.99 at -21.3 deg);
- G_beta(s), heading to course through the sway equation m_v v_dot + m_u u r + d_v v = 0
  (Eq. 2.19 linearised at surge u, no current): beta = v / u = -m_u r / (m_v s + d_v), so
  chi / psi = ((m_v - m_u) s + d_v) / (m_v s + d_v) = (0.2 s + 1) / (0.94 s + 1) for MEDUSA;
  1 on the kinematic plant (no sideslip).

The rational part is a python-control transfer function; the delay and the hold multiply its
frequency response, and python-control's ``stability_margins`` reads the margins off the
resulting frequency-response data. A Pade (order 6) model of the same loop gives the closed-loop
poles for comparison.

The predicted verdict is the small-signal one: ``converged`` with a phase margin above
``MARGINAL_DEG``, ``limit_cycle`` below -``MARGINAL_DEG`` (the yaw-rate and yaw-acceleration
limits bound the growth), ``marginal`` in between.
A small positive margin (under ``SMALL_MARGIN_DEG``) is reported as such: large errors drive the
yaw rate into its limits, whose lag then sustains a limit cycle although the small-signal loop
is stable (the ``pf`` scenario from its 20 m start).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import control
import numpy as np

from controllers.paths import Line, Path
from controllers.pf import LapierreParams, LawSpec, PathFollowingLaw
from inner_loops.design import LoopGains, design
from inner_loops.loops import reference_lag_steps
from inner_loops.model import LoopModel
from medusa_sim.sim import plugins
from medusa_sim.sim.dynamic_setup import DYNAMIC_CONTROL_PERIOD_S, PFFeedback
from medusa_sim.sim.loop import Mode

#: Within this phase margin of zero the model cannot call the verdict [deg]: the simulated
#: inner loop differs from its linear model by a few degrees (its gain 1.14 against 1.07 at
#: the crossover), and a loop that close to the limit decays or grows over minutes.
MARGINAL_DEG = 3.0
#: Below this phase margin a stable loop is reported as fragile [deg].
SMALL_MARGIN_DEG = 15.0
#: Frequencies of the response [rad/s].
OMEGA_RADPS = np.logspace(-3, 2, 20001)


@dataclass(frozen=True)
class LoopMargins:
    """One vehicle's cross-track loop margins.

    Attributes:
        phase_margin_deg: phase margin [deg] (negative: unstable small-signal loop).
        gain_margin_db: gain margin [dB] (inf if the phase never crosses -180 deg).
        crossover_radps: gain crossover [rad/s].
        phase_crossover_radps: phase crossover (-180 deg) [rad/s] (NaN if none).
        predicted: "converged", "marginal" or "limit_cycle" (small-signal; module docstring).
        fragile: a stable loop with less than SMALL_MARGIN_DEG of phase margin (large errors may
            limit-cycle on the yaw-rate limits).
        k_theta: the law's linearised heading-error gain [1/s].
        k_y: its cross-track gain [1/(m s)].
    """

    phase_margin_deg: float
    gain_margin_db: float
    crossover_radps: float
    phase_crossover_radps: float
    predicted: str
    fragile: bool
    k_theta: float
    k_y: float

    def as_dict(self) -> dict:
        """JSON-safe (inf and NaN as None)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


def linearise_law(spec: LawSpec, speed_mps: float, lapierre: LapierreParams | None = None,
                  eps: float = 1e-4) -> tuple[float, float]:
    """(k_theta, k_y) of omega = -(k_theta theta + k_y y1) for a law on a straight path, by
    central differences of its command about the path, from a fresh law (its own state held: a
    step of 1 ns). Exact for laws whose command is a function of the errors (Lapierre, farol's
    form, Micaelli-Samson); the LOS family's heading-reference feedforward (HeadingP's
    psi_ref_dot, zero on a fresh law) and ILOS's integral are left out, so their margins are
    those of the proportional part only.

    Args:
        spec: the law and its gains.
        speed_mps: the vehicle's speed v [m/s].
        lapierre: Lapierre's base gains (the scenario's ``pf``).
        eps: the perturbation [m, rad].

    Returns:
        (k_theta [1/s], k_y [1/(m s)]).
    """
    return linearise(lambda path: spec.build(path, speed_mps, 500.0, lapierre), speed_mps, eps)


def linearise(make_law: Callable[[Path], PathFollowingLaw], speed_mps: float, eps: float = 1e-4) -> tuple[float, float]:
    """(k_theta, k_y) of any law (a plug-in's too), as :func:`linearise_law` computes them.

    Args:
        make_law: a fresh law on a given path, its reference point 500 m along it.
        speed_mps: the vehicle's speed v [m/s].
        eps: the perturbation [m, rad].

    Returns:
        (k_theta [1/s], k_y [1/(m s)]).
    """
    def omega(y1: float, theta: float) -> float:
        law = make_law(Line((0.0, 0.0), 0.0, 1000.0))
        law.locate(500.0, 0.0)
        return float(law.step(500.0, y1, theta, speed_mps, 1e-9)[0])

    k_y = -(omega(eps, 0.0) - omega(-eps, 0.0)) / (2 * eps)
    k_theta = -(omega(0.0, eps) - omega(0.0, -eps)) / (2 * eps)
    return k_theta, k_y


def course_over_heading(model: LoopModel) -> control.TransferFunction:
    """G_beta(s) = ((m_v - m_u) s + d_v) / (m_v s + d_v), course over heading from the sway
    equation (module docstring)."""
    return control.tf([model.m_v - model.m_u, model.d_v_lin], [model.m_v, model.d_v_lin])


def yaw_rate_response(model: LoopModel, gains: LoopGains, speed_mps: float, period_s: float,
                      omega: np.ndarray) -> np.ndarray:
    """T(j omega), the yaw rate's response to its command through the inner loop as designed
    (module docstring), at surge ``speed_mps``.

    Returns:
        (len(omega),) complex response.
    """
    s = 1j * omega
    actuator = np.exp(-s * model.delay_s) / (model.lag_s * s + 1.0)
    pi = gains.kp_r + gains.ki_r / s
    inverse = model.m_r * s + model.d_r_lin
    lag_steps = reference_lag_steps(model, period_s)
    reference = np.exp(-s * lag_steps * period_s)
    sway = -model.m_u * speed_mps / (model.m_v * s + model.d_v_lin)
    munk = model.m_uv * speed_mps * sway * (actuator - 1.0)
    return actuator * (inverse + pi * reference) / (inverse + actuator * pi + munk)


@dataclass(frozen=True)
class LoopForm:
    """Which effects the dynamic loop model carries (all by default; SPEC section 8's figures,
    7 deg heading-fed and -21 deg course-fed, are those of the form without either).

    Attributes:
        sideslip_on_cross_track: the cross-track error integrates the course (y1_dot = v chi),
            not the heading; without it only the fed angle sees G_beta.
        munk_residue: the inner loop's late Munk cancellation (T as in the module docstring);
            without it T = A, the thrusters' delay and lag.
        latency_compensated: the law is fed the pose one delay plus lag ahead
            (``inner_loops.predictor``), modelled as an ideal predictor: T = 1.
    """

    sideslip_on_cross_track: bool = True
    munk_residue: bool = True
    latency_compensated: bool = False


#: SPEC section 8's simplified form.
SPEC_FORM = LoopForm(sideslip_on_cross_track=False, munk_residue=False)


def loop_response(k_theta: float, k_y: float, speed_mps: float, period_s: float,
                  model: LoopModel | None, feedback: PFFeedback, omega: np.ndarray = OMEGA_RADPS,
                  form: LoopForm = LoopForm(), gains: LoopGains | None = None
                  ) -> tuple[control.TransferFunction, np.ndarray]:
    """The loop L: its rational part (the law and the kinematics, with G_beta) and its exact
    frequency response (times the hold and the inner loop T).

    Args:
        k_theta, k_y: the linearised law.
        speed_mps: v [m/s].
        period_s: control period T_c [s] (the hold).
        model: the vehicle's loop model (None: the kinematic plant, T = G_beta = 1).
        feedback: what the law is fed.
        omega: frequencies [rad/s].
        form: the effects modelled (:class:`LoopForm`).
        gains: the inner loops' gains (default: the design's).

    Returns:
        (rational part of L, (len(omega),) complex response of L).
    """
    s = control.tf("s")
    g_beta = 1 if model is None else course_over_heading(model)
    fed = g_beta if feedback is not PFFeedback.HEADING else 1
    on_cross_track = g_beta if form.sideslip_on_cross_track or feedback is not PFFeedback.HEADING else 1
    rational = k_theta * fed / s + k_y * speed_mps * on_cross_track / s**2
    jw = 1j * omega
    response = control.frequency_response(rational, omega).complex * (1.0 - np.exp(-jw * period_s)) / (jw * period_s)
    # latency compensated: an ideal predictor, the law acts on the pose its command will meet
    if model is not None and not form.latency_compensated:
        if form.munk_residue:
            gains = gains if gains is not None else design(model, period_s=period_s)
            response = response * yaw_rate_response(model, gains, speed_mps, period_s, omega)
        else:
            response = response * np.exp(-jw * model.delay_s) / (model.lag_s * jw + 1.0)
    return rational, response


def frequency_margins(response: np.ndarray, omega: np.ndarray = OMEGA_RADPS) -> tuple[float, float, float, float]:
    """Margins of a loop given by its frequency response (python-control's stability_margins
    on frequency-response data).

    Args:
        response: (len(omega),) complex L(j omega).
        omega: its frequencies [rad/s].

    Returns:
        (phase margin [deg], gain margin [dB] (inf without a phase crossover), gain crossover
        [rad/s], phase crossover [rad/s] (NaN without one)).
    """
    gm, pm, _, w_pc, w_gc, _ = control.stability_margins(control.frd(response, omega))
    gm_db = 20 * math.log10(gm) if math.isfinite(gm) and gm > 0 else math.inf
    return float(pm), gm_db, float(w_gc), float(w_pc) if math.isfinite(w_pc) else math.nan


def margins(k_theta: float, k_y: float, speed_mps: float, period_s: float, model: LoopModel | None,
            feedback: PFFeedback, form: LoopForm = LoopForm(), gains: LoopGains | None = None) -> LoopMargins:
    """The margins of one loop (module docstring; ``gains``: the inner loops', default the
    design's).

    Returns:
        The margins and the predicted verdict.
    """
    omega = OMEGA_RADPS[OMEGA_RADPS < math.pi / period_s]
    _, resp = loop_response(k_theta, k_y, speed_mps, period_s, model, feedback, omega, form=form, gains=gains)
    pm, gm_db, w_gc, w_pc = frequency_margins(resp, omega)
    predicted = "marginal" if abs(pm) <= MARGINAL_DEG else "converged" if pm > 0 else "limit_cycle"
    return LoopMargins(pm, gm_db, w_gc, w_pc, predicted, MARGINAL_DEG < pm < SMALL_MARGIN_DEG, k_theta, k_y)


def scenario_margins(scenario, mode: str, model: LoopModel | None = None,
                     form: LoopForm | None = None, period_s: float | None = None) -> dict[str, LoopMargins]:
    """Every AUV's cross-track loop margins in a scenario and mode.

    Args:
        scenario: a :class:`medusa_sim.sim.scenario.Scenario`.
        mode: "kinematic" or "dynamic".
        model: the vehicle's loop model (default: the MEDUSA's, from the MJCF's parameters).
        form: the effects modelled (default: all, the latency compensation as the scenario's).
        period_s: the control period (default: the mode's).

    Returns:
        AUV name -> margins.
    """
    setup = scenario.formation
    dynamic = Mode.parse(mode) is Mode.DYNAMIC
    if dynamic and model is None:
        model = medusa_loop_model(scenario.hull())  # the vehicle file read (None: MEDUSA's)
    feedback = scenario.dynamics.pf_feedback if dynamic else PFFeedback.HEADING
    if period_s is not None:
        period = period_s
    else:
        period = DYNAMIC_CONTROL_PERIOD_S if dynamic else scenario.run.grid(scenario.name)[0]
    if form is None:
        form = LoopForm(latency_compensated=dynamic and scenario.dynamics.latency_compensation)
    gains = scenario.dynamics.gains(model, period) if dynamic else None
    out = {}
    names = setup.vehicle_names()[0]
    # a plug-in controller that can be linearised about its paths (a learned policy) gives its own gains
    linearise_controller = (getattr(scenario.default_controller(), "linearise", None)
                            if scenario.controller is not None else None)
    for i, (name, auv) in enumerate(zip(names, setup.auv, strict=True)):
        if callable(linearise_controller):
            k_theta, k_y = linearise_controller(scenario, i)
        elif auv.builtin_law:
            k_theta, k_y = linearise_law(auv.law_spec(), auv.speed_mps, setup.pf)
        else:
            k_theta, k_y = linearise(lambda path, auv=auv: plugins.build(
                auv.law, "law", path, speed_mps=auv.speed_mps, s0_m=500.0, **auv.law_args)[0], auv.speed_mps)
        out[name] = margins(k_theta, k_y, auv.speed_mps, period, model if dynamic else None, feedback, form, gains)
    return out


def medusa_loop_model(hull=None) -> LoopModel:
    """The MEDUSA's loop model as the dynamic runs build it (the MJCF's rigid body, Table 2.2,
    the DSOR thruster; or ``hull``, a vehicle file's)."""
    from controllers.interface import Role, Steering, VehicleInfo
    from medusa_sim.sim.dynamic import vehicle_specs
    from medusa_sim.vehicle.scene import build_scene
    from medusa_sim.vehicle.tracking import loop_model

    probe = (VehicleInfo("auv0", Role.AUV, Steering.YAW_RATE),)
    return loop_model(build_scene(vehicle_specs(probe, hull=hull)).params[0])
