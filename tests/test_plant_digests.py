"""The MuJoCo plant's runs to the bit: short dynamic runs digested array by array against
``tests/data/plant_digests.json`` (what they were when the digests were written).

Regenerate the file (only when a change of the runs is intended), in the repository root:

    PYTHONPATH=$PWD .venv/bin/python tests/plant_digests.py
"""

from __future__ import annotations

import json

import pytest

from tests import plant_digests


@pytest.fixture(scope="module")
def stored() -> dict:
    return json.loads(plant_digests.DIGESTS_PATH.read_text())["runs"]


def test_the_runs_give_the_stored_digests(stored):
    """Seven short dynamic runs (a line, a slow control period, a formation, faults, two
    currents, sensor noise) give the stored digests of every array they record."""
    got = plant_digests.compute()
    assert set(got) == set(stored)
    for name in stored:
        changed = sorted(k for k in stored[name] if got[name].get(k) != stored[name][k])
        assert not changed and set(got[name]) == set(stored[name]), f"{name}: {changed} changed"
