"""Loop margins of a path-following design, and a probe that checks them against the plant.

The answer (:func:`scenario_margins`, what ``validate`` prints) comes from the exact sampled-data
model of :mod:`medusa_sim.sim.sampled_loop`: the law, linearised numerically as a discrete system
at the control period (any law, a plug-in's too, with its memory), the turn-rate limit's slope,
the pose predictor where the scenario has one, the yaw-rate loop as built (its backward-
difference and Munk feedforward, the reference lag, the forward-Euler integrator), the
thrusters' delay split into whole periods plus the fraction, their lag, and the hull's sway-yaw
dynamics, all on a straight path at the vehicle's nominal speed. From it, per vehicle:

- phase and gain margins and the gain crossover, off L(e^{j w T}) broken at the yaw-rate command;
- the closed loop's dominant pole s = ln(z) / T (the one decaying slowest or growing fastest):
  its rate [1/s], time constant, frequency and damping ratio;
- ``ill_conditioned``: the loop's phase stays within ILL_PHASE_DEG of -180 deg over a decade
  about the crossover, so that a degree of model error flips the margin's sign; the dominant
  pole's rate then decides the predicted verdict.

:func:`probe` runs each AUV from 0.2 m off a straight path at its nominal speed on the plant,
fits the cross-track envelope's rate and puts it beside the dominant pole's.

What the continuous model below leaves out. Table 3.1's Lapierre at 0.8 m/s, fed the heading:
the continuous model says -1.4 deg, the exact one +2.2 deg at 0.79 rad/s with dominant poles
-0.016 +/- 0.79j (an e-fold decay in 64 s), and a run from 0.2 m off the line decays at that rate
(``validate pf_line --probe``: -0.0157 1/s predicted, -0.016 fitted). The difference is the
yaw-rate loop in sampled time. Its feedforward m_r (r_c,k - r_c,k-1) / T is a moment held over
one period, so the hull's yaw rate ramps to each new reference over that period: an extra half
period of lag on the feedforward path that the continuous T(s) (feedforward m_r s + d_r) does not
have; without the PI this alone puts the yaw response 2.5 deg behind the continuous one at the
crossover. With it, the rate arrives after the delay, the lag and that half period (0.53 s), while
the PI compares it with the reference 5 periods (0.50 s) old: the PI sees a derivative-like
error and adds lead. Net, the yaw response is 2.9 deg ahead of the continuous model's and 7 %
stronger at the crossover (psi / r_c: 1.457 at -106.0 deg exact, 1.356 at -108.9 deg continuous;
the 7 % is the gain a run measured, 1.14 against the continuous 1.07). Fed the course the two
agree better (-15.9 deg exact, -17.0 continuous) as the margin there is far from zero.

The continuous model (:func:`margins`, :func:`loop_response`) is kept as the readable reference
of the effects (``LoopForm`` switches them off one by one) and is what
:func:`scenario_margins` computes only when a ``form`` is given. It reads:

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
limits bound the growth), ``marginal`` in between; where the margin is ill-conditioned the
dominant pole's rate decides (``converged`` if it decays, ``limit_cycle`` if it grows).
A small positive margin (under ``SMALL_MARGIN_DEG``) is reported as fragile: large errors drive
the yaw rate into its limits, whose lag then sustains a limit cycle although the small-signal
loop is stable (the ``pf`` scenario from its 20 m start).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import control
import numpy as np

from controllers.errors import ConfigError
from controllers.paths import Line, Path
from controllers.pf import LapierreParams, LawSpec, PathFollowingLaw
from inner_loops.design import LoopGains, design
from inner_loops.loops import reference_lag_steps
from inner_loops.model import LoopModel
from medusa_sim.sim import plugins, sampled_loop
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
#: A loop whose phase stays within this of -180 deg over a decade about its crossover has an
#: ill-conditioned margin (its sign turns on a degree of model error) [deg].
ILL_PHASE_DEG = 10.0
#: Frequencies of the sampled model's response per decade (up to the Nyquist frequency).
SAMPLED_POINTS_PER_DECADE = 300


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
        k_theta: the law's linearised heading-error gain [1/s] (its instantaneous part).
        k_y: its cross-track gain [1/(m s)].
        pole_rate_per_s: real part of the closed loop's dominant pole [1/s] (negative: errors
            decay at this rate; positive: they grow; NaN for the continuous model).
        pole_freq_radps: its imaginary part, >= 0 [rad/s] (0: a real pole).
        damping_ratio: its damping ratio -Re(s) / |s|.
        time_constant_s: 1 / |pole_rate_per_s| [s] (the e-fold time of the decay or growth).
        ill_conditioned: the loop's phase stays within ILL_PHASE_DEG of -180 deg over a decade
            about the crossover; the dominant pole decides the predicted verdict.
        model: "sampled" (the exact sampled-data model, the answer) or "continuous" (the
            readable reference, computed only for an explicit ``form``).
    """

    phase_margin_deg: float
    gain_margin_db: float
    crossover_radps: float
    phase_crossover_radps: float
    predicted: str
    fragile: bool
    k_theta: float
    k_y: float
    pole_rate_per_s: float = math.nan
    pole_freq_radps: float = math.nan
    damping_ratio: float = math.nan
    time_constant_s: float = math.nan
    ill_conditioned: bool = False
    model: str = "continuous"

    def pole_text(self) -> str:
        """The dominant pole in a few words, e.g. "poles -0.016 +/- 0.79j 1/s (e-fold 64 s)"."""
        if not math.isfinite(self.pole_rate_per_s):
            return ""
        pair = f" +/- {self.pole_freq_radps:.2f}j" if self.pole_freq_radps > 0 else ""
        way = "decay" if self.pole_rate_per_s < 0 else "growth"
        return (f"pole{'s' if pair else ''} {self.pole_rate_per_s:.3f}{pair} 1/s "
                f"({way}, e-fold {self.time_constant_s:.0f} s)")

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
    """Which effects the continuous loop model carries (all by default; the form without the
    first two gives 7 deg heading-fed and -21 deg course-fed for Table 3.1's Lapierre).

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


#: The simplified form: the thrusters' delay and lag alone, the sideslip only in the fed angle.
SIMPLE_FORM = LoopForm(sideslip_on_cross_track=False, munk_residue=False)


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


def dominant_pole(poles_z: np.ndarray, period_s: float) -> complex:
    """The closed loop's dominant pole in the s plane, ln(z) / T of the eigenvalue decaying
    slowest (or growing fastest); poles at z = 0 (pure delays) are left out.

    Args:
        poles_z: eigenvalues in the z plane.
        period_s: T [s].

    Returns:
        s [1/s] with Im(s) >= 0.
    """
    z = np.asarray(poles_z, dtype=complex)
    z = z[np.abs(z) > 1e-9]
    s = np.log(z) / period_s
    best = s[np.argmax(s.real)]
    return complex(best.real, abs(best.imag))


def ill_conditioned(response: np.ndarray, omega: np.ndarray, crossover_radps: float) -> bool:
    """The phase of L stays within ILL_PHASE_DEG of -180 deg (mod 360) over a band of at least a
    decade that holds the crossover w_c (False without a crossover).

    Args:
        response: (K,) L on the increasing frequencies ``omega``.
        omega: (K,) [rad/s].
        crossover_radps: w_c [rad/s].
    """
    if not math.isfinite(crossover_radps):
        return False
    phase = np.degrees(np.unwrap(np.angle(response)))
    near = np.abs((phase + 360.0) % 360.0 - 180.0) <= ILL_PHASE_DEG  # within the band of -180 (mod 360)
    k = int(np.searchsorted(omega, crossover_radps))
    k = min(max(k, 0), len(omega) - 1)
    if not near[k]:
        return False
    lo, hi = k, k
    while lo > 0 and near[lo - 1]:
        lo -= 1
    while hi < len(omega) - 1 and near[hi + 1]:
        hi += 1
    return bool(omega[hi] / omega[lo] >= 10.0)


def sampled_margins(loop: sampled_loop.Loop, k_theta: float = math.nan, k_y: float = math.nan) -> LoopMargins:
    """Margins, dominant pole and verdict of an assembled sampled-data loop (module docstring).

    Args:
        loop: the loop (:func:`medusa_sim.sim.sampled_loop.assemble`).
        k_theta, k_y: the law's instantaneous gains, reported as they are.

    Returns:
        The margins (model "sampled").
    """
    t = loop.period_s
    top = math.log10(math.pi / t) - 1e-9
    omega = np.logspace(-3, top, int((top + 3) * SAMPLED_POINTS_PER_DECADE))
    resp = loop.response(omega)
    pm, gm_db, w_gc, w_pc = frequency_margins(resp, omega)
    pole = dominant_pole(loop.closed_loop_poles(), t)
    rate, freq = pole.real, pole.imag
    ill = ill_conditioned(resp, omega, w_gc)
    if ill:
        predicted = "converged" if rate < 0 else "limit_cycle"
    else:
        predicted = "marginal" if abs(pm) <= MARGINAL_DEG else "converged" if pm > 0 else "limit_cycle"
    fragile = predicted == "converged" and pm < SMALL_MARGIN_DEG
    damping = -rate / abs(pole) if abs(pole) > 0 else 1.0
    return LoopMargins(pm, gm_db, w_gc, w_pc, predicted, fragile, k_theta, k_y, rate, freq, damping,
                       1.0 / abs(rate) if rate != 0 else math.inf, ill, "sampled")


def _law_maker(auv, setup) -> Callable[[Path], PathFollowingLaw]:
    """A fresh law of one AUV on a given path (a built-in's or a plug-in's)."""
    if auv.builtin_law:
        spec = auv.law_spec()
        return lambda path: spec.build(path, auv.speed_mps, sampled_loop.LAW_S0_M, setup.pf)
    return lambda path: plugins.build(auv.law, "law", path, speed_mps=auv.speed_mps, s0_m=sampled_loop.LAW_S0_M,
                                      **auv.law_args)[0]


#: Why a scenario driven by a whole plug-in controller has no margins unless it can say its gains.
NO_MARGINS_WHY = ("no loop margins: a whole controller's laws are its own; give it a method "
                  "linearise(scenario, auv_index) -> (k_theta, k_y) (controllers/interface.py) to have them")


def controller_linearisation(scenario) -> Callable[[object, int], tuple[float, float]] | None:
    """A whole plug-in controller's own ``linearise(scenario, auv_index) -> (k_theta, k_y)``
    (a learned policy's), or None: for the thesis's stack (the AUVs' laws are linearised
    instead) and for a controller without one, whose laws are its own and which has no margins
    (:data:`NO_MARGINS_WHY`; the scenario's AUV laws, which it does not run, would give wrong ones).
    """
    if scenario.controller is None:
        return None
    linearise = getattr(scenario.default_controller(), "linearise", None)
    return linearise if callable(linearise) else None


def vehicle_loops(scenario, mode: str, model: LoopModel | None = None,
                  period_s: float | None = None) -> dict[str, tuple[sampled_loop.Loop, float, float]]:
    """Every AUV's exact sampled-data loop in a scenario and mode (:mod:`sampled_loop`), with the
    law's instantaneous gains.

    Args:
        scenario: a :class:`medusa_sim.sim.scenario.Scenario`.
        mode: "kinematic" or "dynamic".
        model: the vehicle's loop model (default: the scenario's hull).
        period_s: the control period (default: the mode's).

    Returns:
        AUV name -> (loop, k_theta [1/s], k_y [1/(m s)]); empty for a whole plug-in controller
        without a ``linearise(scenario, auv_index)`` method (:data:`NO_MARGINS_WHY`).
    """
    setup = scenario.formation
    dynamic = Mode.parse(mode) is Mode.DYNAMIC
    period = period_s if period_s is not None else (
        DYNAMIC_CONTROL_PERIOD_S if dynamic else scenario.run.grid(scenario.name)[0])
    dyn = scenario.dynamics
    if dynamic and model is None:
        model = medusa_loop_model(scenario.hull())
    gains = dyn.gains(model, period) if dynamic else None
    fed = sampled_loop.FedAngle(0.0 if not dynamic or dyn.pf_feedback is PFFeedback.HEADING else 1.0)
    limit = setup.turn_limits.auv
    turn_slope = (limit.apply_scalar(1e-6) - limit.apply_scalar(-1e-6)) / 2e-6
    out = {}
    linearise_controller = controller_linearisation(scenario)
    if scenario.controller is not None and linearise_controller is None:
        return out
    for i, (name, auv) in enumerate(zip(setup.vehicle_names()[0], setup.auv, strict=True)):
        if linearise_controller is not None:
            k_theta, k_y = linearise_controller(scenario, i)
            law = sampled_loop.static_law(k_theta, k_y)
        else:
            make = _law_maker(auv, setup)
            k_theta, k_y = linearise(make, auv.speed_mps)
            law = sampled_loop.law_state_space(make, auv.speed_mps, period)
        hull_speed = auv.speed_mps
        if dynamic and dyn.surge_ref_max_mps is not None:
            hull_speed = min(hull_speed, dyn.surge_ref_max_mps)
        predictor = (sampled_loop.predictor_jacobian(model, period, hull_speed, dyn.assumed_delay_s)
                     if dynamic and dyn.latency_compensation else None)
        loop = sampled_loop.assemble(law, hull_speed, period, model if dynamic else None, gains, fed, turn_slope,
                                     predictor, euler=not dynamic and scenario.run.method == "euler")
        out[name] = (loop, k_theta, k_y)
    return out


def scenario_margins(scenario, mode: str, model: LoopModel | None = None,
                     form: LoopForm | None = None, period_s: float | None = None) -> dict[str, LoopMargins]:
    """Every AUV's cross-track loop margins in a scenario and mode: the exact sampled-data
    model's (module docstring), or, given a ``form``, the continuous reference model's.

    Args:
        scenario: a :class:`medusa_sim.sim.scenario.Scenario`.
        mode: "kinematic" or "dynamic".
        model: the vehicle's loop model (default: the scenario's hull, from the MJCF's parameters).
        form: None for the exact model (the answer); a :class:`LoopForm` for the continuous
            model with those effects.
        period_s: the control period (default: the mode's).

    Returns:
        AUV name -> margins.
    """
    if form is None:
        return {name: sampled_margins(loop, k_theta, k_y)
                for name, (loop, k_theta, k_y) in vehicle_loops(scenario, mode, model, period_s).items()}
    setup = scenario.formation
    dynamic = Mode.parse(mode) is Mode.DYNAMIC
    if dynamic and model is None:
        model = medusa_loop_model(scenario.hull())  # the vehicle file read (None: MEDUSA's)
    feedback = scenario.dynamics.pf_feedback if dynamic else PFFeedback.HEADING
    if period_s is not None:
        period = period_s
    else:
        period = DYNAMIC_CONTROL_PERIOD_S if dynamic else scenario.run.grid(scenario.name)[0]
    gains = scenario.dynamics.gains(model, period) if dynamic else None
    out = {}
    names = setup.vehicle_names()[0]
    linearise_controller = controller_linearisation(scenario)
    if scenario.controller is not None and linearise_controller is None:
        return out  # as the exact model: no margins rather than those of a law it does not run
    for i, (name, auv) in enumerate(zip(names, setup.auv, strict=True)):
        if linearise_controller is not None:
            k_theta, k_y = linearise_controller(scenario, i)
        elif auv.builtin_law:
            k_theta, k_y = linearise_law(auv.law_spec(), auv.speed_mps, setup.pf)
        else:
            k_theta, k_y = linearise(lambda path, auv=auv: plugins.build(
                auv.law, "law", path, speed_mps=auv.speed_mps, s0_m=500.0, **auv.law_args)[0], auv.speed_mps)
        out[name] = margins(k_theta, k_y, auv.speed_mps, period, model if dynamic else None, feedback, form, gains)
    return out


#: The probe's start: this far to starboard of its path, heading along it [m].
PROBE_OFFSET_M = 0.2
#: The probe's paths: parallel lines North, this far apart [m].
PROBE_SPACING_M = 20.0
#: The fit stops where the envelope has grown past this [m] (the limits bound the growth beyond).
PROBE_MAX_ENVELOPE_M = 1.0
#: ... or decayed below this [m] (where the nonlinear terms are some 1e-14 m, and seven orders
#: of magnitude above the floating-point floor of positions some 100 m from the origin).
PROBE_MIN_ENVELOPE_M = 1e-7
#: The fit window spans this many predicted time constants, within PROBE_WINDOW_S.
PROBE_TIME_CONSTANTS = 3.0
#: Shortest and longest fit window [s].
PROBE_WINDOW_S = (20.0, 150.0)
#: The fit starts this late, past the start's large-signal transient (or at a quarter of the
#: time the envelope takes to leave its bounds, if sooner) [s].
PROBE_START_S = 10.0
#: ... and, for a decaying error, once its envelope stays below this fraction of the offset.
PROBE_SETTLED_FRACTION = 0.5
#: The window spans at least this many periods of an oscillating dominant pole.
PROBE_PERIODS = 3.0
#: The matrix pencil keeps singular values above this fraction of the largest, at most
#: PENCIL_MAX_MODES of them, and fits at most PENCIL_MAX_SAMPLES samples (the run decimated).
PENCIL_TOL = 1e-6
PENCIL_MAX_MODES = 10
PENCIL_MAX_SAMPLES = 600
#: A fitted mode counts if its amplitude at the window's start is at least this fraction of the
#: largest one's (the rest is the nonlinear terms' and the decimation's residue).
PENCIL_MIN_SHARE = 0.01
#: The probe agrees with the prediction within this fraction of it, or within PROBE_ABS_TOL_PER_S.
PROBE_REL_TOL = 0.2
#: [1/s].
PROBE_ABS_TOL_PER_S = 0.005


@dataclass(frozen=True)
class ProbeResult:
    """One AUV's probe: the fitted rate of its cross-track envelope beside the predicted one.

    Attributes:
        predicted_rate_per_s: the dominant closed-loop pole's real part [1/s].
        fitted_rate_per_s: the real part of the slowest mode fitted to the run's cross-track
            error (:func:`dominant_mode_fit`), the rate of its envelope [1/s] (negative: decay);
            where the window is shorter than PROBE_PERIODS periods or PROBE_WINDOW_S[0] (a growing
            error leaves the small-signal range within a few periods), the envelope's rate.
        fitted_freq_radps: that mode's frequency [rad/s] (0: a real mode; the predicted one for
            the envelope's fit).
        envelope_rate_per_s: a line through the logarithms of the peaks of |y1| (of |y1|
            itself for a real dominant pole) over the same window (:func:`envelope_rate`) [1/s]:
            the same figure where one mode dominates, a blend where two decay alike.
        ratio: fitted over predicted.
        window_s: (start, end) of the fit [s].
        method: "pencil" (the modes fitted) or "envelope" (the window too short for them).
        agrees: within PROBE_REL_TOL of the prediction or PROBE_ABS_TOL_PER_S.
        margins: the AUV's predicted margins.
    """

    predicted_rate_per_s: float
    fitted_rate_per_s: float
    fitted_freq_radps: float
    envelope_rate_per_s: float
    ratio: float
    window_s: tuple[float, float]
    method: str
    agrees: bool
    margins: LoopMargins

    def as_dict(self) -> dict:
        """JSON-safe (inf and NaN as None)."""
        out = {k: getattr(self, k) for k in ("predicted_rate_per_s", "fitted_rate_per_s", "fitted_freq_radps",
                                             "envelope_rate_per_s", "ratio", "method", "agrees")}
        out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
        return {**out, "window_s": list(self.window_s), "margins": self.margins.as_dict()}

    def summary(self) -> str:
        """One line: predicted and fitted rates, their ratio and the verdict of the comparison."""
        return (f"predicted {self.predicted_rate_per_s:+.4f} 1/s, probe {self.fitted_rate_per_s:+.4f} 1/s "
                f"({self.method}, ratio {self.ratio:.2f}; envelope {self.envelope_rate_per_s:+.4f} 1/s; "
                f"{self.window_s[0]:.0f}-{self.window_s[1]:.0f} s): {'agrees' if self.agrees else 'DISAGREES'}")


def envelope_rate(t_s: np.ndarray, y_m: np.ndarray, t0_s: float, t1_s: float,
                  oscillating: bool = True) -> tuple[float, int, tuple[float, float]]:
    """The growth or decay rate of |y|'s envelope over [t0, t1], cut where it leaves
    [PROBE_MIN_ENVELOPE_M, PROBE_MAX_ENVELOPE_M]: a least-squares line through the logarithms of
    the peaks of |y| where it oscillates and has at least three, else through log |y| itself
    (a real dominant pole).

    Args:
        t_s: (K,) times [s].
        y_m: (K,) cross-track error [m].
        t0_s, t1_s: the window [s].
        oscillating: the dominant pole is complex (fit the peaks).

    Returns:
        (rate [1/s], peaks used (0: log-linear), the window actually fitted [s]).

    Raises:
        ConfigError: fewer than three samples in the window.
    """
    a = np.abs(np.asarray(y_m, dtype=float))
    sel = (t_s >= t0_s) & (t_s <= t1_s)
    grown = np.flatnonzero(sel & (a > PROBE_MAX_ENVELOPE_M))
    if grown.size:
        sel &= t_s < t_s[grown[0]]
    idx = np.flatnonzero(sel)
    k = idx[1:-1]
    peaks = k[(a[k] >= a[k - 1]) & (a[k] > a[k + 1])]
    # the envelope: the peaks of an oscillating error, the samples of a monotonic one, until the floor
    by_peaks = oscillating and peaks.size >= 3
    env = peaks if by_peaks else idx
    low = np.flatnonzero(a[env] < PROBE_MIN_ENVELOPE_M)
    if low.size:
        env = env[:low[0]]
    if env.size < 3:
        raise ConfigError(f"probe: fewer than three points of the cross-track envelope in {t0_s:.1f}-{t1_s:.1f} s "
                          f"between {PROBE_MIN_ENVELOPE_M:g} and {PROBE_MAX_ENVELOPE_M:g} m")
    tp, ap, n = t_s[env], a[env], int(env.size) if by_peaks else 0
    rate = float(np.polyfit(tp, np.log(ap), 1)[0])
    return rate, n, (float(tp[0]), float(tp[-1]))


def dominant_mode_fit(t_s: np.ndarray, y_m: np.ndarray) -> tuple[complex, np.ndarray, np.ndarray]:
    """The modes of a sampled free response, y(t) = sum_i c_i exp(s_i t), by the matrix pencil
    method (from the data alone: no model), and the slowest of those that carry at least
    PENCIL_MIN_SHARE of the largest amplitude.

    Args:
        t_s: (K,) uniformly spaced times [s].
        y_m: (K,) the response [m].

    Returns:
        (the dominant mode s [1/s] with Im(s) >= 0, every mode s_i, their amplitudes |c_i| at
        t_s[0]).

    Raises:
        ConfigError: too few samples (fewer than 12).
    """
    step = max(1, math.ceil(len(t_s) / PENCIL_MAX_SAMPLES))
    t, y = np.asarray(t_s, dtype=float)[::step], np.asarray(y_m, dtype=float)[::step]
    if len(y) < 12:
        raise ConfigError(f"probe: {len(y)} samples of the cross-track error are too few to fit its modes")
    n = len(y)
    lag = n // 3
    hank = np.array([y[i:i + lag + 1] for i in range(n - lag)])
    _, sv, vt = np.linalg.svd(hank, full_matrices=False)
    order = max(1, min(int(np.sum(sv > PENCIL_TOL * sv[0])), PENCIL_MAX_MODES))
    v = vt[:order].T
    z = np.linalg.eigvals(np.linalg.pinv(v[:-1]) @ v[1:]).astype(complex)
    z = z[np.abs(z) > 1e-12]
    modes = np.log(z) / (t[1] - t[0])
    basis = np.exp(np.outer(t - t[0], modes))
    amps = np.abs(np.linalg.lstsq(basis, y.astype(complex), rcond=None)[0])
    strong = amps >= PENCIL_MIN_SHARE * amps.max()
    best = modes[strong][np.argmax(modes[strong].real)]
    return complex(best.real, abs(best.imag)), modes, amps


def _probe_scenario(scenario, duration_s: float):
    """Every AUV of the scenario on its own straight line North, PROBE_OFFSET_M to starboard of
    it at its nominal speed, with its law, gains, turn-rate limit and the scenario's dynamics and
    hull; no current, no trackers, no coordination."""
    from dataclasses import replace

    from controllers.formation import AUVComm, AUVNetwork, FormationSetup
    from controllers.path_specs import LineSpec
    from medusa_sim.sim.run_settings import RunSettings
    from medusa_sim.sim.scenario import Scenario

    setup = scenario.formation
    length = 2.0 * max(a.speed_mps for a in setup.auv) * duration_s + 100.0
    auvs = tuple(replace(a, path=LineSpec((0.0, i * PROBE_SPACING_M), length), s0_m=0.0, k_xi=0.0,
                         start=(0.0, i * PROBE_SPACING_M + PROBE_OFFSET_M, 0.0)) for i, a in enumerate(setup.auv))
    formation = FormationSetup(name=f"{setup.name}_probe", auv=auvs, turn_limits=setup.turn_limits, pf=setup.pf,
                               auv_network=AUVNetwork(comm=AUVComm.NONE))
    run = RunSettings(duration_s=duration_s, dt_s=scenario.run.dt_s, method=scenario.run.method)
    return Scenario(formation, run, dynamics=scenario.dynamics, vehicle=scenario.vehicle)


def _run_probe(sc, mode: Mode, period_s: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(t (K,), pose (K, N, 3)) of the probe scenario, the hulls started at their speeds."""
    from medusa_sim.sim.scenario import simulate

    if mode is Mode.KINEMATIC:
        res = simulate(sc, mode, control_period_s=period_s)
        return res.t_s, res.pose_ned
    from medusa_sim.sim.dynamic import MujocoAdapter
    from medusa_sim.sim.loop import run_loop
    from medusa_sim.sim.scenario import control_grid
    from medusa_sim.sim.sensors import SensorSuite

    dt, n_steps = control_grid(sc, mode, period_s)
    vehicles = sc.formation.vehicles()
    sensors = SensorSuite(sc.sensors, list(range(len(vehicles))), [], dt, sc.run.seed)
    limits = [sc.formation.turn_limits.auv] * len(vehicles)
    plant = MujocoAdapter(vehicles, np.array(sc.formation.starts_rad(), dtype=float), limits, dt, sc.current_field(),
                          sensors, (), sc.dynamics, sc.hull())
    speeds = np.array([a.speed_mps for a in sc.formation.auv])
    if sc.dynamics.surge_ref_max_mps is not None:
        speeds = np.minimum(speeds, sc.dynamics.surge_ref_max_mps)
    plant.start_moving(speeds)
    series = run_loop(plant, sc.default_controller(), n_steps).series
    return np.arange(n_steps) * dt, series["pose_ned"]


def probe(scenario, mode: str = "dynamic", period_s: float | None = None) -> dict[str, ProbeResult]:
    """Check every AUV's predicted dominant pole on the plant: each starts PROBE_OFFSET_M off a
    straight path at its nominal speed (its own law and gains, no current; all in one run), and
    the rate of its cross-track error's slowest mode is fitted (:func:`dominant_mode_fit`, from
    the run alone) beside the prediction. The fit window starts at PROBE_START_S (for a
    decaying error, not before its envelope stays under PROBE_SETTLED_FRACTION of the offset:
    past the large-signal part, where the nonlinear terms slow a thin-margin loop) and spans
    PROBE_TIME_CONSTANTS predicted time constants (and PROBE_PERIODS periods), within
    PROBE_WINDOW_S and before the envelope leaves its bounds; the run lasts until the slowest
    AUV's window closes.

    Args:
        scenario: a :class:`medusa_sim.sim.scenario.Scenario`.
        mode: "dynamic" (the MuJoCo hulls) or "kinematic".
        period_s: the control period (default: the mode's).

    Returns:
        AUV name -> the probe.
    """
    run_mode = Mode.parse(mode)
    loops = vehicle_loops(scenario, run_mode.value, period_s=period_s)
    if not loops:  # nothing predicted (a whole controller without its linearisation): nothing to check
        return {}
    plans = {}
    for name, (loop, k_theta, k_y) in loops.items():
        m = sampled_margins(loop, k_theta, k_y)
        rate = m.pole_rate_per_s
        # the envelope leaves its bounds about this late: the window ends there at the latest
        bound = PROBE_MAX_ENVELOPE_M if rate > 0 else PROBE_MIN_ENVELOPE_M
        leaves = math.log(bound / PROBE_OFFSET_M) / rate if rate else math.inf
        start = min(PROBE_START_S, 0.25 * leaves)
        periods = 2 * math.pi / m.pole_freq_radps * PROBE_PERIODS if m.pole_freq_radps > 0 else 0.0
        window = min(max(PROBE_TIME_CONSTANTS * m.time_constant_s, periods, PROBE_WINDOW_S[0]), PROBE_WINDOW_S[1])
        # a decaying error is fitted once it has halved (out of the large-signal regime): about
        # ln 2 / |rate| in, twice that allowed for
        settle = 2.0 * math.log(1.0 / PROBE_SETTLED_FRACTION) / -rate if rate < 0 else 0.0
        plans[name] = (m, start, window, min(start + settle + window, leaves))
    duration = math.ceil(max(plan[-1] for plan in plans.values())) + 1.0
    t, pose = _run_probe(_probe_scenario(scenario, duration), run_mode, period_s)
    out = {}
    for i, (name, (m, start, window_s, _)) in enumerate(plans.items()):
        y1 = pose[:, i, 1] - i * PROBE_SPACING_M
        if m.pole_rate_per_s < 0:
            big = np.flatnonzero(np.abs(y1) > PROBE_SETTLED_FRACTION * PROBE_OFFSET_M)
            if big.size and big[-1] + 1 < len(t):
                start = max(start, float(t[big[-1] + 1]))
        env, _, window = envelope_rate(t, y1, start, start + window_s, oscillating=m.pole_freq_radps > 0)
        sel = (t >= window[0]) & (t <= window[1])
        periods = PROBE_PERIODS * 2 * math.pi / m.pole_freq_radps if m.pole_freq_radps > 0 else 0.0
        if window[1] - window[0] >= 0.8 * max(periods, PROBE_WINDOW_S[0]):  # 0.8: the peaks' span, not the plan's
            mode_s = dominant_mode_fit(t[sel], y1[sel])[0]
            rate, freq, method = mode_s.real, mode_s.imag, "pencil"
        else:  # too short for the modes to separate (a growing error soon leaves the small-signal range)
            rate, freq, method = env, m.pole_freq_radps, "envelope"
        predicted = m.pole_rate_per_s
        agrees = abs(rate - predicted) <= max(PROBE_REL_TOL * abs(predicted), PROBE_ABS_TOL_PER_S)
        out[name] = ProbeResult(predicted, rate, freq, env, rate / predicted if predicted else math.nan, window,
                                method, agrees, m)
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


def probe_cases() -> dict[str, object]:
    """The designs the probe is held to (tests/test_probe.py) and that the probe table lists, one
    scenario each: every built-in law (:class:`controllers.pf.LawName`) with its bench gains on
    ``pf_line`` (fed the heading), the example plug-in law (``medusa_sim/examples/my_law.py``'s
    CourseLOS, its default gains), farol's Lapierre and inner loops (``pf_farol``), and Table
    3.1's Lapierre fed the course (a growing error).

    Returns:
        case name -> :class:`medusa_sim.sim.scenario.Scenario`.
    """
    from pathlib import Path as FilePath

    from controllers.pf import LawName
    from medusa_sim import examples
    from medusa_sim.sim.config import apply_overrides
    from medusa_sim.sim.scenarios import get

    line = get("pf_line")
    cases: dict[str, object] = {law.value: apply_overrides(line, pf_law=law.value) for law in LawName}
    cases["CourseLOS (example)"] = apply_overrides(
        line, pf_law=f"{FilePath(examples.__file__).parent / 'my_law.py'}:CourseLOS")
    cases["pf_farol"] = get("pf_farol")
    cases["lapierre fed the course"] = apply_overrides(line, pf_feedback=PFFeedback.COURSE_WATER.value)
    return cases


PROBE_TABLE_HEADER = ("case", "fed", "PM [deg]", "crossover [rad/s]", "ill-cond.", "predicted pole [1/s]",
                      "probe rate [1/s]", "method", "ratio", "envelope [1/s]", "window [s]", "agrees")


def probe_rows(cases: dict[str, object] | None = None) -> list[tuple[str, str, ProbeResult]]:
    """(case, fed angle, its AUV's probe) for each case (default: :func:`probe_cases`), on the
    dynamic plant."""
    cases = probe_cases() if cases is None else cases
    rows = []
    for name, sc in cases.items():
        for p in probe(sc, "dynamic").values():
            rows.append((name, str(sc.dynamics.pf_feedback), p))
    return rows


def probe_table(rows: list[tuple[str, str, ProbeResult]]) -> str:
    """The probe-vs-prediction table (Markdown) of :func:`probe_rows`."""
    lines = ["| " + " | ".join(PROBE_TABLE_HEADER) + " |", "|" + "---|" * len(PROBE_TABLE_HEADER)]
    for name, fed, p in rows:
        m = p.margins
        pole = f"{m.pole_rate_per_s:+.4f}" + (f" +/- {m.pole_freq_radps:.3f}j" if m.pole_freq_radps > 0 else "")
        ill = "yes" if m.ill_conditioned else "no"
        cells = (name, fed, f"{m.phase_margin_deg:+.1f}", f"{m.crossover_radps:.3f}", ill, pole,
                 f"{p.fitted_rate_per_s:+.4f}", p.method, f"{p.ratio:.2f}", f"{p.envelope_rate_per_s:+.4f}",
                 f"{p.window_s[0]:.0f}-{p.window_s[1]:.0f}", "yes" if p.agrees else "NO")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m medusa_sim.sim.margins --probe-table``: probe every case of :func:`probe_cases`
    on the hulls and print the probe-vs-prediction table; exit 1 if one disagrees."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if args != ["--probe-table"]:
        print("usage: python -m medusa_sim.sim.margins --probe-table", file=sys.stderr)
        return 2
    rows = probe_rows()
    print(probe_table(rows), end="")
    return 0 if all(p.agrees for _, _, p in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
