"""Filter profiles: Chapter 6's noise models, guard and fix timing as one named preset.

``default``
    Physically consistent: each filter assumes the noise its sensor draws (R = range std^2,
    N = DVL std^2 per NED axis), the text's equations with a white-acceleration EKF process
    noise scaled to the AUVs' manoeuvres, an initial covariance that covers the initial
    uncertainty, the NIS guard that re-acquires a lost target from its ranges, and CKFs that
    fuse only fixes their EKF stands behind, at range instants. These are
    :class:`controllers.formation.FilterSetup`'s and :class:`SensorSetup`'s own defaults.

``thesis-code``
    What produced the thesis's Chapter 7 figures (the thesis's own simulation code, as delivered
    with the thesis): ranges drawn with std 0.01 m while the EKF assumes R = 0.01 m^2; EKF
    Q = 10 exp(-6) diag(10, 10, 1, 1) per step and P0 = Q (``ekf_p0`` unset); the DVL noise drawn on the speed along
    the heading (std 0.1 m/s) while the CKF assumes N = 0.1 I; the CKF's process noise adds the
    printed N term twice; a fix fused every 5.05 s at any step (the EKF's prediction between
    range sets); no gate and no consistency check (the code has neither). Beyond the filters,
    the two choices of the code that set its broadcast figures: every coordination estimate
    starts at 0 (:class:`controllers.formation.InitialEstimates`), and Eq. 7.10's tracker
    factor is not capped (``CMFCSetup.clip_tracker_factor``). Measured on cmfc_filters, seeds
    0-2: 28 / 312 / 39 broadcasts (AUVs / ASVs / link) against the code's 28 / 300 / 39; with the
    default's estimates and cap, 32 / 398 / 43.

A profile sets exactly the fields listed in :data:`PROFILE_FILTER_FIELDS`,
:data:`PROFILE_SENSOR_FIELDS`, :data:`PROFILE_FORMATION_FIELDS` and :data:`PROFILE_CMFC_FIELDS`;
what a scenario chooses beyond them (which filters, navigation on the CKF, t_h, the range
period, the initial offset) is left as it is.
"""

from __future__ import annotations

import math
from dataclasses import replace
from enum import StrEnum

import numpy as np

from controllers.errors import ConfigError
from controllers.filters import EKFGuard
from controllers.formation import CMFCSetup, FilterSetup, FormationSetup, InitialEstimates
from medusa_sim.sim.sensors import SensorSetup


class FilterProfile(StrEnum):
    """The filter profiles (see the module docstring)."""

    DEFAULT = "default"
    THESIS_CODE = "thesis-code"

    @classmethod
    def parse(cls, value: str, where: str = "profile") -> FilterProfile:
        """The profile named ``value``.

        Raises:
            ConfigError: an unknown name, naming the field.
        """
        try:
            return cls(value)
        except ValueError:
            raise ConfigError(f"{where} = {value!r}: expected one of {[m.value for m in cls]}") from None


def _matrix(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(x) for x in row) for row in m)


#: The thesis code's EKF process noise per step, 10 * exp(-6) * diag(10, 10, 1, 1) (SPEC 7.2;
#: evidently meant as 1e-6, but it is what produced the figures) [m^2, m^2/s^2].
THESIS_CODE_EKF_Q = _matrix(10.0 * math.exp(-6.0) * np.diag([10.0, 10.0, 1.0, 1.0]))

#: FilterSetup fields a profile sets, and their thesis-code values.
PROFILE_FILTER_FIELDS: dict[str, object] = {
    "range_variance_m2": 0.01,
    "ekf_q": THESIS_CODE_EKF_Q,
    "ekf_p0": None,  # P0 = Q
    "ekf_guard": EKFGuard(gate=False),
    "ckf_p0": None,  # P0 = W_nu
    "dvl_variance_m2ps2": 0.1,
    "dvl_noise": "code",
    "fix_period_s": 5.05,
    "fix_on_range_steps": False,
    "fix_needs_trusted_ekf": False,
    "ckf_fix_gate_probability": None,
}
#: SensorSetup fields a profile sets, and their thesis-code values.
PROFILE_SENSOR_FIELDS: dict[str, object] = {
    "range_std_m": 0.01,
    "dvl_std_mps": 0.1,
    "dvl_noise_axes": "surge",
}


#: FormationSetup fields (beyond the filters) a profile sets, and their thesis-code values.
PROFILE_FORMATION_FIELDS: dict[str, object] = {
    "initial_estimates": InitialEstimates.ZERO,
}
#: CMFCSetup fields a profile sets, and their thesis-code values.
PROFILE_CMFC_FIELDS: dict[str, object] = {
    "clip_tracker_factor": False,
}


def _profile_values(fields: dict[str, object], defaults: object, profile: FilterProfile) -> dict[str, object]:
    """``fields`` for thesis-code, else their values on ``defaults`` (an instance with the
    dataclass's defaults, or the class itself where every such field has a plain default)."""
    if profile is FilterProfile.THESIS_CODE:
        return dict(fields)
    return {k: getattr(defaults, k) for k in fields}


def formation_values(profile: FilterProfile) -> dict[str, object]:
    """The FormationSetup fields (beyond the filters) the profile sets."""
    return _profile_values(PROFILE_FORMATION_FIELDS, FormationSetup, profile)


def cmfc_values(profile: FilterProfile) -> dict[str, object]:
    """The CMFCSetup fields the profile sets."""
    return _profile_values(PROFILE_CMFC_FIELDS, CMFCSetup, profile)


def formation_for(setup: FormationSetup, profile: FilterProfile) -> FormationSetup:
    """``setup`` with the profile's fields set: its filters' (when it has filters), the
    networks' initial estimates and, with CMFC, the tracker factor's cap."""
    changes = formation_values(profile)
    if setup.filters is not None:
        changes["filters"] = filters_for(setup.filters, profile)
    if setup.cmfc is not None:
        changes["cmfc"] = replace(setup.cmfc, **cmfc_values(profile))
    return replace(setup, **changes)


def filters_for(setup: FilterSetup, profile: FilterProfile) -> FilterSetup:
    """``setup`` with the profile's fields set."""
    return replace(setup, **_profile_values(PROFILE_FILTER_FIELDS, FilterSetup(), profile))


def sensors_for(setup: SensorSetup, profile: FilterProfile) -> SensorSetup:
    """``setup`` with the profile's fields set (the default profile keeps the scenario's drawn
    noise and draws the DVL's per NED axis)."""
    if profile is FilterProfile.THESIS_CODE:
        return replace(setup, **PROFILE_SENSOR_FIELDS)
    return replace(setup, dvl_noise_axes=SensorSetup().dvl_noise_axes)


def profile_of(formation: FormationSetup, sensors: SensorSetup) -> str:
    """The profile a scenario's filters, sensors and networks are in: ``"default"`` or
    ``"thesis-code"`` when every field a profile sets has that profile's value, ``"custom"``
    otherwise (a profile and then a changed field); ``"none"`` without filters and with the
    default's networks. Derived, so it cannot go stale."""
    for profile in FilterProfile:
        same_sensors = formation.filters is None or sensors_for(sensors, profile) == sensors
        if formation_for(formation, profile) == formation and same_sensors:
            return "none" if formation.filters is None and profile is FilterProfile.DEFAULT else profile.value
    return "custom"
