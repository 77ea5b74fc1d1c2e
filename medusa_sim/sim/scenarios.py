"""The scenario registry (``register``, ``get``, ``names``) and its scenarios: the nine thesis
setups (each with its section of the thesis), single-vehicle path-following benches on a line and
a lawn-mower, and a cooperative survey.

Defaults of the thesis scenarios are the thesis code's setups (its time grid, Euler steps, delta
with the extra v, metre-scaled CPF error). Each factory returns a :class:`Scenario`; override any
field with :func:`get` (``get("cmfc", duration_s=300)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

from controllers.errors import ConfigError
from controllers.filters import EKF_R_M2
from controllers.formation import (
    ASVSetup,
    AUVNetwork,
    AUVSetup,
    CMFCSetup,
    FilterSetup,
    FormationSetup,
    FrameSource,
    TrackerSetup,
    TurnLimits,
)
from controllers.kinematics import TurnRateLimit
from controllers.path_specs import CircleSpec, LawnMowerSpec, LineSpec, PathSpec
from controllers.pf import LapierreParams, LawName, LawSpec
from medusa_sim.sim.dynamic_setup import DynamicSetup
from medusa_sim.sim.run_settings import CurrentSetup, RunSettings
from medusa_sim.sim.scenario import Scenario
from medusa_sim.sim.sensors import SensorSetup
from medusa_sim.vehicle.thrusters import ThrusterFault

SCENARIOS: dict[str, Callable[..., Scenario]] = {}


def register(name: str) -> Callable[[Callable[..., Scenario]], Callable[..., Scenario]]:
    """Register a scenario factory under ``name`` (a decorator, as dm_control's suite)."""

    def add(factory: Callable[..., Scenario]) -> Callable[..., Scenario]:
        if name in SCENARIOS:
            raise ConfigError(f"scenario {name!r} is registered twice")
        SCENARIOS[name] = factory
        return factory

    return add


def get(name: str, **overrides) -> Scenario:
    """A registered scenario by name, with field overrides (see :meth:`Scenario.with_overrides`).

    Raises:
        ConfigError: unknown name or field.
    """
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; known: {sorted(SCENARIOS)}")
    base = SCENARIOS[name]()
    return base.with_overrides(**overrides) if overrides else base


def names() -> list[str]:
    """The registered scenarios' names."""
    return sorted(SCENARIOS)


QUARTER = math.pi / 4
#: The thesis's ranges: every 2 s from both ASVs, std sqrt(R) with R = 0.01 m^2 (Section 6.1.1).
THESIS_RANGES = SensorSetup(ranges=True, range_period_s=2.0, range_std_m=math.sqrt(EKF_R_M2))

#: Gains each law uses on the single-vehicle benches (``pf``, ``pf_line``, ``pf_lawn_mower``) at
#: 0.8 m/s, chosen so that every law converges on the kinematic and the dynamic plant (see
#: tests/test_laws.py). Lapierre keeps Table 3.1 (the dynamic loop with it is the validation
#: issue's subject); ``lapierre_dynamic`` is gamma = 0.3, which converges on the hulls.
PF_LAW_GAINS: dict[str, LawSpec] = {
    "lapierre": LawSpec.of(LawName.LAPIERRE),
    "lapierre_dynamic": LawSpec.of(LawName.LAPIERRE, gamma=0.3),
    "los_enclosure": LawSpec.of(LawName.LOS_ENCLOSURE, radius=8.0, heading_gain=1.0),
    "los_lookahead": LawSpec.of(LawName.LOS_LOOKAHEAD, lookahead_m=6.0, heading_gain=1.0),
    "los_circular": LawSpec.of(LawName.LOS_CIRCULAR, lookahead_m=6.0, heading_gain=1.0),
    "ilos": LawSpec.of(LawName.ILOS, k1=0.2, k2=0.01, heading_gain=1.0),
    "micaelli_samson": LawSpec.of(LawName.MICAELLI_SAMSON, lambda_theta=0.3),
}


def pf_law(name: str) -> LawSpec:
    """The bench gains of a law (:data:`PF_LAW_GAINS`), or the law with its defaults."""
    if name in PF_LAW_GAINS:
        return PF_LAW_GAINS[name]
    return LawSpec.of(name, where="--pf-law")


def _auv_only(name: str, auvs: tuple[AUVSetup, ...], **kw) -> FormationSetup:
    return FormationSetup(name=name, auv=auvs, **kw)


def _single(name: str, path: PathSpec, start, duration_s: float, law: str) -> Scenario:
    spec = pf_law(law)
    auv = AUVSetup(path, start, 0.8, law=spec.name.value, law_args=dict(spec.gains))
    return Scenario(_auv_only(name, (auv,), auv_network=AUVNetwork(comm="none"),
                              turn_limits=TurnLimits(auv=TurnRateLimit("clip", 1.5))),
                    RunSettings(duration_s=duration_s))


@register("pf")
def pf(law: str = "lapierre") -> Scenario:
    """3.2.3: one vehicle on R 25 about (10, 5) from (5, 0), 0.8 m/s, turn rate clipped to
    1.5 rad/s, 200 s (no trackers); ``law`` names the law (with its bench gains)."""
    return _single("pf", CircleSpec((10.0, 5.0), 25.0), (5.0, 0.0, 0.0), 200.0, law)


#: The real MEDUSA stack's path following (DSOR's farol, farol_bringup control.yaml of the
#: MEDUSA vehicles). Its Lapierre form
#:     r = c_c u_P + delta_dot - k1 psi~ - k2 y1 u_d (sin psi_e - sin delta) / psi~,
#:     u_P = u_d cos psi_e + k3 s1,   delta = -theta tanh(k_delta y1),   psi~ = psi_e - delta,
#: is this project's (Eqs. 3.56-3.70, delta in the text's form) term by term:
#:     farol k1 (heading error) = our k2,   farol k2 (Lyapunov weight) = our gamma,
#:     farol k3 (virtual target) = our k1,  farol theta = our theta_a,  k_delta = k_delta.
FAROL_LAPIERRE = LapierreParams(gamma=0.3, k1=0.3, k2=1.0, k_delta=1.0, theta_a=0.8, delta_form="text")
#: farol's inner loops, in SI units: yaw-rate PI 0.16 and 0.0444 N m per deg/s
#: (x 180 / pi), error clamped to +-3 deg/s, moment +-14 N m; surge PI 6.03 N s/m and
#: 0.997 N/m; surge reference capped at 0.7 m/s; minimum turning radius 5 m; fed the yaw.
FAROL_DYNAMICS = DynamicSetup(
    pf_feedback="heading", inner_gains=(6.03, 0.997, math.degrees(0.16), math.degrees(0.0444)),
    min_turn_radius_m=5.0, surge_ref_max_mps=0.7, yaw_error_clamp_radps=math.radians(3.0),
    yaw_moment_limit_nm=14.0)


@register("pf_farol")
def pf_farol() -> Scenario:
    """The pf circle (R 25 m about (10, 5) from (5, 0), 200 s) with the real MEDUSA stack's law,
    gains and inner loops (:data:`FAROL_LAPIERRE`, :data:`FAROL_DYNAMICS`); 0.7 m/s, the
    stack's surge cap."""
    base = _single("pf_farol", CircleSpec((10.0, 5.0), 25.0), (5.0, 0.0, 0.0), 200.0, "lapierre")
    auv = replace(base.formation.auv[0], speed_mps=0.7)
    return base.with_overrides(pf=FAROL_LAPIERRE, auv=(auv,), dynamics=FAROL_DYNAMICS)


@register("pf_line")
def pf_line(law: str = "lapierre") -> Scenario:
    """One vehicle on a 300 m line heading North from the origin, starting 5 m to port of it
    at 30 degrees, 0.8 m/s, 200 s."""
    return _single("pf_line", LineSpec((0.0, 0.0), 300.0), (0.0, -5.0, 30.0), 200.0, law)


@register("pf_lawn_mower")
def pf_lawn_mower(law: str = "lapierre") -> Scenario:
    """One vehicle on a lawn-mower (4 legs of 100 m North-South, 20 m apart) from 3 m off its
    start, 0.8 m/s, 500 s (the whole survey is 400 m of legs and 94 m of turns)."""
    return _single("pf_lawn_mower", LawnMowerSpec((0.0, 0.0), 100.0, 20.0, 4), (-2.0, -3.0, 0.0), 500.0, law)


@register("cpf")
def cpf() -> Scenario:
    """4.1.3: two vehicles on R 25 and R 20 about the origin, continuous communication,
    0.5 and 0.4 m/s, k_xi 0.1, from (-10, -14) and (-10, -9), 200 s."""
    p0, p1 = CircleSpec((0.0, 0.0), 25.0), CircleSpec((0.0, 0.0), 20.0)
    v1 = 0.5 * p1.build().length / p0.build().length
    auvs = (AUVSetup(p0, (-10.0, -14.0, 0.0), 0.5, 0.1), AUVSetup(p1, (-10.0, -9.0, 0.0), v1, 0.1))
    return Scenario(_auv_only("cpf", auvs, auv_network=AUVNetwork(comm="continuous")), RunSettings(duration_s=200.0))


@register("cpf_etc")
def cpf_etc() -> Scenario:
    """4.2.2: R 25 and R 20, 0.5 and 0.4 m/s, k_xi 0.4 and 0.32, both from (0, 0), time trigger
    (Table 4.1), no turn limit, 300 s. The thesis reports 107 broadcasts."""
    p0, p1 = CircleSpec((0.0, 0.0), 25.0), CircleSpec((0.0, 0.0), 20.0)
    ratio = p1.build().length / p0.build().length
    auvs = (AUVSetup(p0, (0.0, 0.0, 0.0), 0.5, 0.4), AUVSetup(p1, (0.0, 0.0, 0.0), 0.5 * ratio, 0.4 * ratio))
    return Scenario(_auv_only("cpf_etc", auvs), RunSettings(duration_s=300.0))


@register("mpf")
def mpf() -> Scenario:
    """5.3.1: one tracker (R 10, 0.7 m/s) on a circle moving with one target (R 25, 0.2 m/s)
    that it starts next to, at (-10, -10); 500 s."""
    return Scenario(FormationSetup(
        name="mpf", auv=(AUVSetup(CircleSpec((0.0, 0.0), 25.0), (-10.0, -10.0, 0.0), 0.2),),
        asv=(ASVSetup((-10.0, -10.0, 0.0), 0.7, 0.0, -90.0),),
        trackers=TrackerSetup(10.0, FrameSource.AUV_POSITION)), RunSettings(duration_s=500.0))


@register("cmpf")
def cmpf() -> Scenario:
    """5.3.2: AUVs on R 15, 20, 25 at 0.12, 0.16, 0.20 m/s (k_xi equal to the speeds), complete
    graph, from (-4, -5), (-4, -10), (-4, -15); ASVs on R 7.5 circles (start angles -pi/2 and 0)
    moving with AUV 1's virtual target, non-rotating, 0.8 m/s, k_xi 0.5, from (0, -12), (5, -13);
    time trigger; 400 s. The thesis reports 46 AUV and 54 ASV broadcasts."""
    auvs = tuple(AUVSetup(CircleSpec((0.0, 0.0), r), (-4.0, y, 0.0), v, v)
                 for r, y, v in ((15.0, -5.0, 0.12), (20.0, -10.0, 0.16), (25.0, -15.0, 0.20)))
    asvs = (ASVSetup((0.0, -12.0, 0.0), 0.8, 0.5, -90.0), ASVSetup((5.0, -13.0, 0.0), 0.8, 0.5, 0.0))
    return Scenario(FormationSetup(name="cmpf", auv=auvs, asv=asvs,
                                   trackers=TrackerSetup(7.5, FrameSource.AUV_VIRTUAL_TARGET, 1)),
                    RunSettings(duration_s=400.0))


def _ekf_setup(name: str = "ekf", radius_m: float = 25.0, auv_speed_mps: float = 0.2,
               asv_speed_mps: float = 0.6, filters: FilterSetup | None = None) -> FormationSetup:
    auv = AUVSetup(CircleSpec((0.0, 0.0), radius_m), (-2.0, -10.0, 0.0), auv_speed_mps)
    asvs = (ASVSetup((0.0, -12.0, 0.0), asv_speed_mps, 0.5, 0.0),  # start angles as the thesis code's
            ASVSetup((-1.0, -14.0, 0.0), asv_speed_mps, 0.5, -90.0))
    return FormationSetup(name=name, auv=(auv,), asv=asvs, trackers=TrackerSetup(7.0, FrameSource.EKF),
                          filters=filters if filters is not None else FilterSetup())


@register("ekf")
def ekf() -> Scenario:
    """6.1.1: a target on R 25 at 0.2 m/s from (-2, -10); ASVs on R 7 circles about the EKF
    estimate (start angles 0 and -pi/2), 0.6 m/s, k_xi 0.5, from (0, -12), (-1, -14); ranges from
    both every 2 s; the EKF starts at the true position with zero velocity; 500 s."""
    return Scenario(_ekf_setup(), RunSettings(duration_s=500.0), THESIS_RANGES)


@register("ckf")
def ckf() -> Scenario:
    """6.2.1: a target on R 20 at 0.16 m/s navigating on its CKF estimate; DVL noise std 0.1 every
    step; an EKF fix fused at most every 5 s; ASVs on R 7 circles about the EKF estimate at
    0.7 m/s; 600 s."""
    setup = _ekf_setup("ckf", 20.0, 0.16, 0.7, FilterSetup(ckf=True, navigate_on_ckf=True))
    return Scenario(setup, RunSettings(duration_s=600.0), replace(THESIS_RANGES, dvl=True, dvl_std_mps=0.1))


def _cmfc_setup(name: str = "cmfc", radius_m: float = 14.0, asv_speed_mps: float = 0.6, asv_k_xi: float = 0.5,
                filters: FilterSetup | None = None) -> FormationSetup:
    paths = tuple(CircleSpec((0.0, 0.0), r) for r in (40.0, 50.0, 60.0))
    auvs = tuple(AUVSetup(p, (-r, -r, 0.0), v, k, 0.125 * p.build().length)
                 for p, r, v, k in zip(paths, (40.0, 50.0, 60.0), (0.16, 0.20, 0.24), (0.12, 0.15, 0.18), strict=True))
    asvs = (ASVSetup((-99.0, -99.0, 0.0), asv_speed_mps, asv_k_xi, 0.0),
            ASVSetup((-100.0, -100.0, 0.0), asv_speed_mps, asv_k_xi, -90.0))
    return FormationSetup(
        name=name, auv=auvs, asv=asvs, trackers=TrackerSetup(radius_m, FrameSource.VIRTUAL_CIRCLE, 1),
        cmfc=CMFCSetup(paths[1], 0.125, 0.2, 0.1, 0.1, 1.0, 1.0, 0.01), filters=filters,
        turn_limits=TurnLimits(TurnRateLimit("tanh", QUARTER), TurnRateLimit("clip", QUARTER)))


@register("cmfc")
def cmfc() -> Scenario:
    """7.2.1: AUVs on R 40, 50, 60 at 0.16, 0.20, 0.24 m/s, k_xi 0.12, 0.15, 0.18, from (-40, -40),
    (-50, -50), (-60, -60) at gamma 0.125; ASVs on R 14 circles (start angles 0 and -pi/2), 0.6 m/s,
    k_xi 0.5, from (-99, -99), (-100, -100); the virtual centre rides the R 50 circle from
    gamma 0.125 at 0.2 m/s, k_xi_f 0.1, k_f = k_g = 1, k_s 0.01; AUVs fully connected, the ASVs a
    pair, one link circle - AUV 1 (elected); turn rate limit pi/4 rad/s for all; 1000 s."""
    return Scenario(_cmfc_setup(), RunSettings(duration_s=1000.0))


@register("cmfc_filters")
def cmfc_filters() -> Scenario:
    """7.2.2: as cmfc but ASVs on R 18 circles at 0.5 m/s, k_xi 0.4; one EKF per AUV with ranges
    from both ASVs every 2 s; one CKF per AUV, fixes fused at most every 5 s and only while the
    circle and AUV 1 are within t_h = 0.05 in gamma; the AUVs navigate on their CKF estimates."""
    setup = _cmfc_setup("cmfc_filters", 18.0, 0.5, 0.4,
                        FilterSetup(ckf=True, navigate_on_ckf=True, fixes_only_within_th=True))
    return Scenario(setup, RunSettings(duration_s=1000.0), replace(THESIS_RANGES, dvl=True, dvl_std_mps=0.1))


@register("cmfc_filters_motor_loss")
def cmfc_filters_motor_loss() -> Scenario:
    """The extreme case of the thesis's own simulation code: cmfc_filters with
    the trackers on R 20 circles, t_h = 0.01, and AUV 1's motors off from 500 to 700 s (both
    thrusters, total loss; a kinematic run stops the unicycle). The thesis code's DVL kept
    reporting the commanded speed while the AUV stood still, so its CKF diverged; here the DVL
    measures the vehicle, and the formation, the filters and the stalled AUV recover after 700 s.
    1000 s, as cmfc_filters."""
    base = cmfc_filters()
    setup = replace(base.formation, name="cmfc_filters_motor_loss", trackers=replace(base.formation.trackers,
                    radius_m=20.0), filters=replace(base.formation.filters, t_h=0.01))
    motors_off = ThrusterFault("auv1", "both", 500.0, "loss", 1.0, t_end_s=700.0)
    return replace(base, formation=setup).with_overrides(faults=(motors_off,))


@register("survey")
def survey() -> Scenario:
    """A cooperative seismic survey laid out as the thesis's application (Chapter 7): three AUVs on
    interleaved lawn-mowers (3 legs of 120 m running North-South, each AUV's legs 60 m apart, the
    three shifted 20 m East of one another, so that together they sweep nine lines 20 m apart),
    coordinated by event-triggered CPF (time trigger, Table 4.1) at 0.5 m/s, k_xi 0.2; two ASVs
    90 degrees apart on an R 40 circle about the middle AUV's virtual target (MPF, non-rotating,
    0.6 m/s, k_xi 0.5) range them every 2 s for one EKF each; each AUV navigates on its CKF (DVL
    std 0.05 m/s, fixes every 5 s). In a 0.1 m/s current towards the East; 1100 s (the legs and
    turns are 549 m long).

    The radius is set by the ranging geometry: the two range circles cross at the angle the
    trackers subtend at the AUV, which reaches 180 degrees (no fix across the baseline, and the
    fix's mirror image merges with it) on the chord joining them, 0.71 R from the centre. The
    outer AUVs ride 20 m off the centre: on R 30 (chord 21.2 m) they came within 6.5 degrees of
    it and the EKFs of seeds 0-9 were lost 6-124 s after 200 s; on R 40 (chord 28.3 m) the
    crossing angle stays above 33 degrees (docs/survey-example.md).

    What of CMFC carries over: the moving frame rides the elected AUV's virtual target along any
    path, so MPF, the EKFs and the CKFs need no circle; the virtual circle of Chapter 7 rides a
    path of its own, so on a lawn-mower its role is taken by the elected AUV's target here.
    """
    legs, spacing, n_legs, shift = 120.0, 60.0, 3, 20.0
    auvs = tuple(AUVSetup(LawnMowerSpec((0.0, shift * k), legs, spacing, n_legs), (-5.0, shift * k - 3.0, 0.0), 0.5,
                          0.2) for k in range(3))
    radius = 40.0  # [m] the outer AUVs, 20 m off the centre, stay 8.3 m inside the trackers' chord
    asvs = (ASVSetup((0.0, shift - radius, 0.0), 0.6, 0.5, -90.0), ASVSetup((radius, shift, 0.0), 0.6, 0.5, 0.0))
    setup = FormationSetup(
        name="survey", auv=auvs, asv=asvs, trackers=TrackerSetup(radius, FrameSource.AUV_VIRTUAL_TARGET, 1),
        turn_limits=TurnLimits(TurnRateLimit("clip", QUARTER), TurnRateLimit("clip", QUARTER)),
        filters=FilterSetup(ckf=True, navigate_on_ckf=True))
    sensors = SensorSetup(ranges=True, range_period_s=2.0, range_std_m=0.1, dvl=True, dvl_std_mps=0.05)
    return Scenario(setup, RunSettings(duration_s=1100.0, current=CurrentSetup(speed_mps=0.1, direction_deg=90.0)),
                    sensors)


# The benchmark's tasks (medusa_sim/bench/v1.toml) are registry scenarios too, bench_v1_NAME; they
# start from the scenarios above, so they are registered after them.
from medusa_sim.bench.suite import _register as _register_bench  # noqa: E402

_register_bench()
