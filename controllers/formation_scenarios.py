"""The nine thesis scenarios of SPEC section 6 (Chapters 3-7) as named factories.

Defaults are the thesis code's setups (its time grid, Euler steps, delta with the extra v,
metre-scaled CPF error); every factory takes keyword overrides of :class:`FormationSetup`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import fields, replace

from controllers.errors import ConfigError
from controllers.formation import CMFCSetup, FilterSetup, FormationSetup
from controllers.kinematics import TurnRateLimit
from controllers.paths import circle

QUARTER = math.pi / 4


def _auv_only(name: str, paths, starts, speeds, gains, **kw) -> FormationSetup:
    return FormationSetup(name=name, auv_paths=paths, auv_starts=starts, auv_speeds=speeds,
                          auv_gains=gains, asv_radius=1.0, asv_start_angles=(), asv_starts=(),
                          asv_speeds=(), asv_gains=(), **kw)


def pf(**overrides) -> FormationSetup:
    """3.2.3: one vehicle on R 25 about (10, 5) from (5, 0), 0.8 m/s, turn rate clipped to
    1.5 rad/s, 200 s (no trackers)."""
    base = _auv_only("pf", (circle((10.0, 5.0), 25.0),), ((5.0, 0.0, 0.0),), (0.8,), (0.0,),
                     auv_comm="none", auv_limit=TurnRateLimit("clip", 1.5), duration_s=200.0)
    return replace(base, **overrides)


def cpf(**overrides) -> FormationSetup:
    """4.1.3: two vehicles on R 25 and R 20 about the origin, continuous communication,
    0.5 and 0.4 m/s, k_xi 0.1, from (-10, -14) and (-10, -9), 200 s."""
    p0, p1 = circle((0.0, 0.0), 25.0), circle((0.0, 0.0), 20.0)
    base = _auv_only("cpf", (p0, p1), ((-10.0, -14.0, 0.0), (-10.0, -9.0, 0.0)),
                     (0.5, 0.5 * p1.length / p0.length), (0.1, 0.1), auv_comm="continuous",
                     duration_s=200.0)
    return replace(base, **overrides)


def cpf_etc(**overrides) -> FormationSetup:
    """4.2.2: R 25 and R 20, 0.5 and 0.4 m/s, k_xi 0.4 and 0.32, both from (0, 0), time trigger
    (Table 4.1), no turn limit, 300 s. The thesis reports 107 broadcasts."""
    p0, p1 = circle((0.0, 0.0), 25.0), circle((0.0, 0.0), 20.0)
    ratio = p1.length / p0.length
    base = _auv_only("cpf_etc", (p0, p1), ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), (0.5, 0.5 * ratio),
                     (0.4, 0.4 * ratio), auv_comm="etc", duration_s=300.0)
    return replace(base, **overrides)


def mpf(**overrides) -> FormationSetup:
    """5.3.1: one tracker (R 10, 0.7 m/s) on a circle moving with one target (R 25, 0.2 m/s)
    that it starts next to, at (-10, -10); 500 s."""
    base = FormationSetup(
        name="mpf", auv_paths=(circle((0.0, 0.0), 25.0),), auv_starts=((-10.0, -10.0, 0.0),),
        auv_speeds=(0.2,), auv_gains=(0.0,), asv_radius=10.0, asv_start_angles=(-math.pi / 2,),
        asv_starts=((-10.0, -10.0, 0.0),), asv_speeds=(0.7,), asv_gains=(0.0,),
        frame="auv_position", duration_s=500.0)
    return replace(base, **overrides)


def cmpf(**overrides) -> FormationSetup:
    """5.3.2: AUVs on R 15, 20, 25 at 0.12, 0.16, 0.20 m/s (k_xi equal to the speeds), complete
    graph, from (-4, -5), (-4, -10), (-4, -15); ASVs on R 7.5 circles (start angles -pi/2 and 0)
    moving with AUV 1's virtual target, non-rotating, 0.8 m/s, k_xi 0.5, from (0, -12), (5, -13);
    time trigger; 400 s. The thesis reports 46 AUV and 54 ASV broadcasts."""
    speeds = (0.12, 0.16, 0.20)
    base = FormationSetup(
        name="cmpf", auv_paths=tuple(circle((0.0, 0.0), r) for r in (15.0, 20.0, 25.0)),
        auv_starts=((-4.0, -5.0, 0.0), (-4.0, -10.0, 0.0), (-4.0, -15.0, 0.0)),
        auv_speeds=speeds, auv_gains=speeds, asv_radius=7.5,
        asv_start_angles=(-math.pi / 2, 0.0), asv_starts=((0.0, -12.0, 0.0), (5.0, -13.0, 0.0)),
        asv_speeds=(0.8, 0.8), asv_gains=(0.5, 0.5), frame="auv_virtual_target", frame_auv=1,
        duration_s=400.0)
    return replace(base, **overrides)


def ekf(**overrides) -> FormationSetup:
    """6.1.1: a target on R 25 at 0.2 m/s from (-2, -10); ASVs on R 7 circles about the EKF
    estimate, 0.6 m/s, k_xi 0.5, from (0, -12), (-1, -14); ranges from both every 2 s; the EKF
    starts at the true position with zero velocity; 500 s."""
    base = FormationSetup(
        name="ekf", auv_paths=(circle((0.0, 0.0), 25.0),), auv_starts=((-2.0, -10.0, 0.0),),
        auv_speeds=(0.2,), auv_gains=(0.0,), asv_radius=7.0, asv_start_angles=(-math.pi / 2, 0.0),
        asv_starts=((0.0, -12.0, 0.0), (-1.0, -14.0, 0.0)), asv_speeds=(0.6, 0.6),
        asv_gains=(0.5, 0.5), frame="ekf", filters=FilterSetup(), duration_s=500.0)
    return replace(base, **overrides)


def ckf(**overrides) -> FormationSetup:
    """6.2.1: a target on R 20 at 0.16 m/s navigating on its CKF estimate; DVL noise std 0.1 every
    step; an EKF fix fused at most every 5 s; ASVs on R 7 circles about the EKF estimate at
    0.7 m/s; 600 s."""
    base = ekf(name="ckf", auv_paths=(circle((0.0, 0.0), 20.0),), auv_speeds=(0.16,),
               asv_speeds=(0.7, 0.7), duration_s=600.0,
               filters=FilterSetup(ckf=True, navigate_on_ckf=True))
    return replace(base, **overrides)


def cmfc(**overrides) -> FormationSetup:
    """7.2.1: AUVs on R 40, 50, 60 at 0.16, 0.20, 0.24 m/s, k_xi 0.12, 0.15, 0.18, from (-40, -40),
    (-50, -50), (-60, -60) at gamma 0.125; ASVs on R 14 circles (start angles 0 and -pi/2), 0.6 m/s,
    k_xi 0.5, from (-99, -99), (-100, -100); the virtual centre rides the R 50 circle from
    gamma 0.125 at 0.2 m/s, k_xi_f 0.1, k_f = k_g = 1, k_s 0.01; AUVs fully connected, the ASVs a
    pair, one link circle - AUV 1 (elected); turn rate limit pi/4 rad/s for all; 1000 s."""
    paths = tuple(circle((0.0, 0.0), r) for r in (40.0, 50.0, 60.0))
    base = FormationSetup(
        name="cmfc", auv_paths=paths, auv_starts=((-40.0, -40.0, 0.0), (-50.0, -50.0, 0.0),
                                                  (-60.0, -60.0, 0.0)),
        auv_speeds=(0.16, 0.20, 0.24), auv_gains=(0.12, 0.15, 0.18),
        auv_s0=tuple(0.125 * p.length for p in paths), asv_radius=14.0,
        asv_start_angles=(0.0, -math.pi / 2),
        asv_starts=((-99.0, -99.0, 0.0), (-100.0, -100.0, 0.0)),
        asv_speeds=(0.6, 0.6), asv_gains=(0.5, 0.5), frame="virtual_circle", frame_auv=1,
        cmfc=CMFCSetup(paths[1], 0.125, 0.2, 0.1, 0.1, 1.0, 1.0, 0.01),
        auv_limit=TurnRateLimit("tanh", QUARTER), asv_limit=TurnRateLimit("clip", QUARTER),
        duration_s=1000.0)
    return replace(base, **overrides)


def cmfc_filters(**overrides) -> FormationSetup:
    """7.2.2: as cmfc but ASVs on R 18 circles at 0.5 m/s, k_xi 0.4; one EKF per AUV with ranges
    from both ASVs every 2 s; one CKF per AUV, fixes fused at most every 5 s and only while the
    circle and AUV 1 are within t_h = 0.05 in gamma; the AUVs navigate on their CKF estimates."""
    base = cmfc(name="cmfc_filters", asv_radius=18.0, asv_speeds=(0.5, 0.5), asv_gains=(0.4, 0.4),
                filters=FilterSetup(ckf=True, navigate_on_ckf=True, fixes_only_within_th=True))
    return replace(base, **overrides)


SCENARIOS: dict[str, Callable[..., FormationSetup]] = {
    "pf": pf, "cpf": cpf, "cpf_etc": cpf_etc, "mpf": mpf, "cmpf": cmpf, "ekf": ekf, "ckf": ckf,
    "cmfc": cmfc, "cmfc_filters": cmfc_filters}


def get(name: str, **overrides) -> FormationSetup:
    """A formation scenario by name, with overrides.

    Raises:
        ConfigError: unknown name or override.
    """
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; known: {sorted(SCENARIOS)}")
    known = {f.name for f in fields(FormationSetup)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise ConfigError(f"scenario {name!r}: unknown override(s) {bad}")
    return SCENARIOS[name](**overrides)
