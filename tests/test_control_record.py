"""The run's control record names every field the formation controller reports."""

import numpy as np

from controllers.formation import FormationTelemetry
from medusa_sim.sim.control_record import NAMED_FIELDS, ControlRecord
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get


def test_the_record_has_a_field_for_every_formation_telemetry_field():
    """The two types agree name for name and in order: a telemetry field the record lacked would
    fall into ``other`` and the metrics, the log and the video would not see it."""
    assert NAMED_FIELDS == FormationTelemetry._fields


def test_a_formation_run_fills_the_fields_and_leaves_other_empty():
    """cmfc_filters reports every field (filters and trackers): each is a (K, ...) series and
    nothing is left to ``other``; a plug-in's unknown field goes there, not to a named field."""
    res = simulate(get("cmfc_filters", duration_s=2.0), "kinematic")
    k = len(res.t_s)
    names = [name for name, _ in res.control.arrays()]
    assert names == list(NAMED_FIELDS) and not res.control.other
    assert all(rows.shape[0] == k for _, rows in res.control.arrays())
    record = ControlRecord.from_series({"gamma": res.control.gamma, "lookahead_m": np.zeros(k)})
    assert record.ekf is None and list(record.other) == ["lookahead_m"]
    assert not ControlRecord() and record
