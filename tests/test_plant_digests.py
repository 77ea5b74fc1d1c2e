"""The MuJoCo plant's runs to the bit: short dynamic runs digested array by array against
``tests/data/plant_digests.json`` (what they were when the digests were written).

Regenerate the file (only when a change of the runs is intended), in the repository root:

    PYTHONPATH=$PWD .venv/bin/python tests/plant_digests.py
"""

from __future__ import annotations

import json

import pytest

from medusa_sim.vehicle.execution import BackgroundThread, InThread
from tests import plant_digests


@pytest.fixture(scope="module")
def stored() -> dict:
    return json.loads(plant_digests.DIGESTS_PATH.read_text())["runs"]


@pytest.mark.parametrize("execution", [BackgroundThread, InThread], ids=["background_thread", "in_thread"])
def test_the_runs_give_the_stored_digests(stored, execution):
    """Seven short dynamic runs (a line, a slow control period, a formation, faults, two
    currents, sensor noise) give the stored digests of every array they record, with the
    plant's periods on its own thread and in the run's thread alike."""
    got = plant_digests.compute(execution=execution)
    assert set(got) == set(stored)
    for name in stored:
        changed = sorted(k for k in stored[name] if got[name].get(k) != stored[name][k])
        assert not changed and set(got[name]) == set(stored[name]), f"{name}: {changed} changed"
