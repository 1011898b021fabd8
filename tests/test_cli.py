"""`mstactile` as a user runs it: help, the rollout job's outputs, and bad input."""

import json
import os
import subprocess
import sys
from pathlib import Path

import imageio.v2 as imageio
import pytest

MSTACTILE = str(Path(sys.executable).with_name("mstactile"))


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([MSTACTILE, *args], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "HF_HUB_OFFLINE": "1"})


@pytest.mark.parametrize("args", [["--help"], ["rollout", "--help"]])
def test_help(args):
    result = run(*args)
    assert result.returncode == 0 and "usage: mstactile" in result.stdout


def test_rollout_writes_videos_and_tactile_plot(tmp_path):
    result = run("rollout", "--objects", "box:0.04x0.04x0.05", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert str(tmp_path) in result.stdout
    stem = tmp_path / "00_00_box_0.04x0.04x0.05"
    wrist = imageio.mimread(f"{stem}_wrist.mp4")
    outside = imageio.mimread(f"{stem}_outside.mp4")
    assert len(wrist) == len(outside) == 100  # one frame per control step
    assert Path(f"{stem}_tactile.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["episodes"][0]["success"] is True
    assert summary["episodes"][0]["texture"].startswith("procedural:")


@pytest.mark.parametrize("args,message", [
    (["--tactile", "VZ"], "unknown tactile mode 'VZ'"),
    (["--taxel-count", "4"], "K=4 is not allowed"),
    (["--objects", "cone:1"], "unknown object id 'cone:1'"),
    (["--texture-folder", "/no/textures"], "texture folder '/no/textures' does not exist"),
    (["--episodes-per-object", "0"], "--episodes-per-object=0 is not allowed"),
])
def test_bad_input_is_one_line_exit_2(args, message, tmp_path):
    result = run("rollout", "--out", str(tmp_path / "out"), *args)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # nothing is written for a job that cannot run
