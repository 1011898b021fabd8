"""Resume checks: the first option that differs between a recorded run and a rerun."""

from pathlib import Path

import pytest

from maniskill_tactile.records import compared_by_content, file_fingerprint, first_difference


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


@pytest.mark.parametrize("held, now, differs", [
    ("abc", "abc", None),  # the same content elsewhere: the same option
    ("abc", "xyz", "encoder"),  # other content: the path differs, and is named
    ("abc", None, "encoder"),  # nothing there now
    (None, "abc", "encoder"),  # a record of before the fingerprints: its path alone
])
def test_a_path_option_is_compared_by_the_content_it_names(held, now, differs):
    recorded = {"encoder": "/old/run/encoder", "steps": 3} | ({"encoder_fingerprint": held} if held else {})
    requested, compared = compared_by_content({"encoder": "/new/run/encoder", "steps": 3}, recorded, "encoder", now)
    assert "encoder_fingerprint" not in compared and compared["encoder"] == "/old/run/encoder"
    assert first_difference(compared, requested) == differs


def test_a_file_fingerprint_is_its_content_wherever_it_lies(tmp_path):
    (tmp_path / "a").write_bytes(b"weights")
    (tmp_path / "b").write_bytes(b"weights")
    (tmp_path / "c").write_bytes(b"weightz")
    assert file_fingerprint(tmp_path / "a") == file_fingerprint(tmp_path / "b") != file_fingerprint(tmp_path / "c")
    assert file_fingerprint(tmp_path / "missing") is None
