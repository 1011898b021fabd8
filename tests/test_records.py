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


@pytest.mark.parametrize("held, now, path, differs", [
    ("abc", "abc", "/new/run/encoder", None),  # the same content elsewhere: the same option
    ("abc", "abc", "/old/run/encoder", None),
    ("abc", "xyz", "/new/run/encoder", "encoder"),  # other content elsewhere: the path is named first
    ("abc", "xyz", "/old/run/encoder", "encoder_fingerprint"),  # other content under the same path
    ("abc", None, "/new/run/encoder", "encoder"),  # nothing there now
    ("abc", None, "/old/run/encoder", "encoder_fingerprint"),
    (None, "abc", "/new/run/encoder", "encoder"),  # a record of before the fingerprints: its path alone
    (None, "abc", "/old/run/encoder", None),
])
def test_a_path_option_is_compared_by_the_content_it_names(held, now, path, differs):
    recorded = {"encoder": "/old/run/encoder", "steps": 3} | ({"encoder_fingerprint": held} if held else {})
    requested, compared = compared_by_content({"encoder": path, "steps": 3}, recorded, "encoder", now)
    assert compared["encoder"] == "/old/run/encoder" and compared["steps"] == 3
    assert first_difference(compared, requested) == differs
    if differs is None:
        assert "encoder_fingerprint" not in compared  # the fingerprint is no option of its own


def test_a_file_fingerprint_is_its_content_wherever_it_lies(tmp_path):
    (tmp_path / "a").write_bytes(b"weights")
    (tmp_path / "b").write_bytes(b"weights")
    (tmp_path / "c").write_bytes(b"weightz")
    assert file_fingerprint(tmp_path / "a") == file_fingerprint(tmp_path / "b") != file_fingerprint(tmp_path / "c")
    assert file_fingerprint(tmp_path / "missing") is None
