"""Resume checks: the first option that differs between a recorded run and a rerun."""

from pathlib import Path

import pytest

from maniskill_tactile.records import first_difference


@pytest.mark.parametrize("recorded,requested,expected", [
    ({"a": 1, "b": {"c": [1, 2]}}, {"a": 1, "b": {"c": (1, 2)}}, None),  # JSON's lists are tuples
    ({"out": "x/y"}, {"out": Path("x/y")}, None),  # and its strings paths
    ({"a": 1, "b": {"c": 2, "d": 3}}, {"a": 1, "b": {"c": 2, "d": 4}}, "b.d"),
    ({"env": {"tactile": "V"}}, {"env": {"tactile": "E", "finger_collision": "pad"}}, "env.finger_collision"),
    ({"z": 1, "a": 2}, {"z": 2, "a": 3}, "a"),  # sorted order: the first by name
    ({"a": {"b": 1}}, {"a": 5}, "a"),
])
def test_first_difference(recorded, requested, expected):
    assert first_difference(recorded, requested) == expected
