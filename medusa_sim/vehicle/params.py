"""Vehicle parameters: the one typed place for every hydrodynamic and thruster number.

Rigid-body facts (mass, yaw inertia, thruster positions) come from the MJCF geometry
(the ``medusa`` model's ``medusa.xml``, :mod:`medusa_sim.resources`) and are read back from the compiled model by
:func:`medusa_sim.vehicle.scene.rigid_body_from_model`. The hydrodynamic and thruster numbers live,
with their units and sources, in the model folder's ``vehicle.toml``; the defaults of
:class:`HydroParams` and :class:`ThrusterParams` are read from it here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from medusa_sim import resources
from medusa_sim.errors import ConfigError, ResourceError, require_finite

#: MEDUSA's own parameter file (the format of every vehicle file, :mod:`vehicle_file`).
MEDUSA_VEHICLE_TOML = resources.model_file("vehicle.toml")


_MEDUSA = resources.read_toml(MEDUSA_VEHICLE_TOML)


def _model_table(section: str, names: tuple[str, ...]) -> dict[str, float]:
    """One table of MEDUSA's vehicle file, checked to hold exactly ``names`` as numbers."""
    table = _MEDUSA.get(section, {})
    if set(table) != set(names) or not all(isinstance(v, float | int) for v in table.values()):
        raise ResourceError(f"packaged file {MEDUSA_VEHICLE_TOML}: [{section}] must give exactly {names} as numbers; "
                            f"{resources.REINSTALL}")
    return {k: float(v) for k, v in table.items()}


_HYDRO = _model_table("hydro", ("x_udot_kg", "y_vdot_kg", "n_rdot_kgm2", "x_u_kgps", "y_v_kgps", "n_r_kgm2ps",
                                "x_uu_kgpm", "y_vv_kgpm", "n_rr_kgm2"))
_THRUSTER = _model_table("thruster", ("dead_zone_pct", "max_pct", "rpm_per_pct", "thrust_coeff_n_per_rpm2",
                                      "lag_pole_radps", "delay_s"))


@dataclass(frozen=True)
class HydroParams:
    """Table 2.2 of the thesis (SNAME notation: every derivative is <= 0); the defaults are
    MEDUSA's, read from the model's ``vehicle.toml``.

    Attributes:
        x_udot_kg: surge added mass derivative X_udot [kg].
        y_vdot_kg: sway added mass derivative Y_vdot [kg].
        n_rdot_kgm2: yaw added inertia derivative N_rdot [kg m^2].
        x_u_kgps: linear surge damping X_u [kg/s].
        y_v_kgps: linear sway damping Y_v [kg/s].
        n_r_kgm2ps: linear yaw damping N_r [kg m^2/s] (printed kg m/s in Table 2.2).
        x_uu_kgpm: quadratic surge damping X_|u|u [kg/m].
        y_vv_kgpm: quadratic sway damping Y_|v|v [kg/m]; Table 2.2 prints +0.01,
            the thesis's erratum 5 (docs/thesis.md) and DSOR's source model give -0.01 (negligible either way).
        n_rr_kgm2: quadratic yaw damping N_|r|r [kg m^2].
    """

    x_udot_kg: float = _HYDRO["x_udot_kg"]
    y_vdot_kg: float = _HYDRO["y_vdot_kg"]
    n_rdot_kgm2: float = _HYDRO["n_rdot_kgm2"]
    x_u_kgps: float = _HYDRO["x_u_kgps"]
    y_v_kgps: float = _HYDRO["y_v_kgps"]
    n_r_kgm2ps: float = _HYDRO["n_r_kgm2ps"]
    x_uu_kgpm: float = _HYDRO["x_uu_kgpm"]
    y_vv_kgpm: float = _HYDRO["y_vv_kgpm"]
    n_rr_kgm2: float = _HYDRO["n_rr_kgm2"]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            require_finite(f"hydro.{f.name}", value)
            if value > 0.0:
                raise ConfigError(
                    f"hydro.{f.name} = {value}: SNAME derivatives must be <= 0; a positive value "
                    "is a negative added mass or damping coefficient"
                )

    @property
    def added_mass(self) -> tuple[float, float, float]:
        """Diagonal of M_A = diag(-X_udot, -Y_vdot, -N_rdot) [kg, kg, kg m^2]."""
        return (-self.x_udot_kg, -self.y_vdot_kg, -self.n_rdot_kgm2)


@dataclass(frozen=True)
class ThrusterParams:
    """DSOR MEDUSA thruster model (from DSOR's vehicle configurations; docs/thesis.md); the
    defaults are read from the model's ``vehicle.toml``.

    Command in percent -> saturation -> dead zone -> RPM = rpm_per_pct * pct ->
    force = thrust_coeff * RPM |RPM| -> transport delay -> first-order lag on the force.

    Attributes:
        dead_zone_pct: commands with |pct| below this give no thrust [%].
        max_pct: saturation of the command [%].
        rpm_per_pct: RPM per percent of command [rpm/%].
        thrust_coeff_n_per_rpm2: force per RPM^2 [N/rpm^2].
        lag_pole_radps: pole of the first-order lag on the delivered force [rad/s].
        delay_s: transport delay between command and propeller [s].
    """

    dead_zone_pct: float = _THRUSTER["dead_zone_pct"]
    max_pct: float = _THRUSTER["max_pct"]
    rpm_per_pct: float = _THRUSTER["rpm_per_pct"]
    thrust_coeff_n_per_rpm2: float = _THRUSTER["thrust_coeff_n_per_rpm2"]
    lag_pole_radps: float = _THRUSTER["lag_pole_radps"]
    delay_s: float = _THRUSTER["delay_s"]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            require_finite(f"thruster.{f.name}", value)
            if value < 0.0:
                raise ConfigError(f"thruster.{f.name} = {value} must be >= 0")
        for name in ("max_pct", "rpm_per_pct", "thrust_coeff_n_per_rpm2", "lag_pole_radps"):
            if getattr(self, name) == 0.0:
                raise ConfigError(f"thruster.{name} must be > 0")
        if self.dead_zone_pct >= self.max_pct:
            raise ConfigError("thruster.dead_zone_pct must be below thruster.max_pct")

    @property
    def max_thrust_n(self) -> float:
        """Thrust at full command [N] (36 N for MEDUSA)."""
        rpm = self.rpm_per_pct * self.max_pct
        return self.thrust_coeff_n_per_rpm2 * rpm * rpm

    @property
    def lag_time_constant_s(self) -> float:
        """Time constant of the first-order lag, 1 / pole [s]."""
        return 1.0 / self.lag_pole_radps


@dataclass(frozen=True)
class RigidBody:
    """Rigid-body facts of one hull, read from the compiled MJCF.

    Attributes:
        mass_kg: total mass m [kg].
        iz_kgm2: yaw inertia about the centre of mass I_z [kg m^2].
        thruster_arm_m: l, lateral distance of each thruster from the centreline [m].
        thruster_x_m: longitudinal position of the thrusters (negative: aft of the CoM) [m].
    """

    mass_kg: float
    iz_kgm2: float
    thruster_arm_m: float
    thruster_x_m: float

    def __post_init__(self) -> None:
        for f in fields(self):
            require_finite(f"rigid.{f.name}", getattr(self, f.name))
        for name in ("mass_kg", "iz_kgm2", "thruster_arm_m"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"rigid.{name} = {getattr(self, name)} must be > 0")


@dataclass(frozen=True)
class VehicleParams:
    """Everything the dynamics of one vehicle need.

    Attributes:
        rigid: rigid-body facts from the MJCF.
        hydro: Table 2.2 hydrodynamic derivatives.
        thruster: DSOR thruster model.
    """

    rigid: RigidBody
    hydro: HydroParams = field(default_factory=HydroParams)
    thruster: ThrusterParams = field(default_factory=ThrusterParams)

    @property
    def mass_matrix_diag(self) -> tuple[float, float, float]:
        """Diagonal of M_RB + M_A: (m_u, m_v, m_r) of Eq. 2.20 [kg, kg, kg m^2]."""
        ma = self.hydro.added_mass
        return (self.rigid.mass_kg + ma[0], self.rigid.mass_kg + ma[1], self.rigid.iz_kgm2 + ma[2])
