"""What ``medusa-sim identify`` is asked to do (plain data: the command line reads its defaults
without importing the fit)."""

from __future__ import annotations

from dataclasses import dataclass

from medusa_sim.vehicle.vehicle_file import VehicleFile

#: Default held-out stretch at the end of the last log [s].
DEFAULT_HOLDOUT_S = 60.0
#: A held-out position RMS above this is a bad fit [m] (the model cannot explain the logs).
BAD_FIT_HOLDOUT_RMS_M = 1.0


@dataclass(frozen=True)
class IdentifyOptions:
    """What ``identify`` does.

    Attributes:
        fit_current: estimate a constant current (else ``current_ned`` is assumed).
        current_ned: the assumed current, NED [m/s].
        holdout_s: held-out stretch at the end of the last log [s] (0: none).
        period_s: the fit's sample period [s].
        prior: the vehicle file whose rigid body is used and whose derivatives start the fit
            and stand where the logs do not identify them (None: MEDUSA's).
        bad_fit_rms_m: the held-out position RMS above which the fit is bad [m].
    """

    fit_current: bool = False
    current_ned: tuple[float, float] = (0.0, 0.0)
    holdout_s: float = DEFAULT_HOLDOUT_S
    period_s: float = 0.1
    prior: VehicleFile | None = None
    bad_fit_rms_m: float = BAD_FIT_HOLDOUT_RMS_M
