"""What a run recorded of its controller, as one record with named fields.

The formation controller's per-step telemetry (:class:`controllers.formation.FormationTelemetry`)
becomes, over a run of K control instants, one (K, ...) array per field: this record. The
metrics, the Rerun log, the video and the offsets read these fields by name; a field the run's
controller does not report is None (a single path follower has no EKF, a plug-in controller may
have no gamma). A plug-in controller's own telemetry fields of other names are kept in
:attr:`ControlRecord.other`, by name, for the user's analysis.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ControlRecord:
    """The controller's telemetry over a run, one (K, ...) array per field (None: not reported).

    N is the number of vehicles (AUVs, then ASVs), Na the AUVs'.

    Attributes:
        gamma: (K, N) each vehicle's coordination state s / L the step started from [-].
        pf_error_m: (K, N) distance of each AUV's true position to its law's reference point, and
            of each tracker to its virtual target on the moving circle [m].
        broadcasts_auv: (K, Na) who broadcast at each step on the AUV network (bool).
        broadcasts_asv: (K, Ns) the same for the trackers (bool).
        broadcasts_cmfc: (K, 2) the circle and the elected AUV on the formation link (bool).
        circle_gamma: (K,) the trackers' virtual circle's gamma (NaN without CMFC) [-].
        frame_xy: (K, 2) the trackers' moving frame's origin, north and east [m].
        frame_angle_rad: (K,) the moving frame's orientation [rad].
        gamma_error: (K,) the circle's gamma minus the trackers' estimate of the elected AUV's [-].
        ekf: (K, Na, 20) the EKF bank's rows [x | vec P] (the state's units: m, m/s).
        ckf: (K, Na, 20) the CKF bank's rows.
        filter_counts: (K, Na, len(FilterCount)) counters so far, columns named by
            :class:`controllers.formation.FilterCount`.
        other: a plug-in controller's telemetry fields of other names, (K, ...) each.
    """

    gamma: np.ndarray | None = None
    pf_error_m: np.ndarray | None = None
    broadcasts_auv: np.ndarray | None = None
    broadcasts_asv: np.ndarray | None = None
    broadcasts_cmfc: np.ndarray | None = None
    circle_gamma: np.ndarray | None = None
    frame_xy: np.ndarray | None = None
    frame_angle_rad: np.ndarray | None = None
    gamma_error: np.ndarray | None = None
    ekf: np.ndarray | None = None
    ckf: np.ndarray | None = None
    filter_counts: np.ndarray | None = None
    other: Mapping[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def from_series(cls, series: Mapping[str, np.ndarray]) -> ControlRecord:
        """The record of a run's recorded telemetry series (a field name's series is that
        field; any other name goes to :attr:`other`).

        Args:
            series: name -> (K, ...) array, as the loop recorded the controller's telemetry.
        """
        named = set(NAMED_FIELDS)
        return cls(**{k: v for k, v in series.items() if k in named},
                   other={k: v for k, v in series.items() if k not in named})

    def arrays(self) -> Iterator[tuple[str, np.ndarray]]:
        """Every recorded series, named fields first (in their order), then :attr:`other`'s."""
        for name in NAMED_FIELDS:
            value = getattr(self, name)
            if value is not None:
                yield name, value
        yield from self.other.items()

    def __bool__(self) -> bool:
        """Whether anything was recorded."""
        return next(self.arrays(), None) is not None

    def replace(self, **changes: np.ndarray | None) -> ControlRecord:
        """A copy with the given fields changed."""
        return dataclasses.replace(self, **changes)


#: The record's named fields (those of the formation controller's telemetry), in order.
NAMED_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(ControlRecord) if f.name != "other")
