"""The package as a wheel installs it: its presets, protocols, pipelines and splits ship inside it,
so the stages find them from any working directory, not only from a checkout."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FIND_EVERYTHING = """
import maniskill_tactile, sys
from pathlib import Path
assert Path(maniskill_tactile.__file__).is_relative_to(sys.argv[1]), maniskill_tactile.__file__
from maniskill_tactile.data.collect import CollectConfig, PRESETS as DATA
from maniskill_tactile.encoders.pretrain import PRESETS as ENCODERS
from maniskill_tactile.evaluation import EvaluateConfig
from maniskill_tactile.evaluation.run import PROTOCOLS_DIR, apply_protocol
from maniskill_tactile.objects.splits import load_split, split_names
from maniskill_tactile.pipeline.plan import PIPELINES_DIR, build_plan, find_preset, load_preset
from maniskill_tactile.presets import with_preset
from maniskill_tactile.run_folder import build_config
from maniskill_tactile.train.stage import PRESETS as TRAIN, TrainConfig
for folder, least in ((DATA, 2), (ENCODERS, 1), (TRAIN, 3), (PROTOCOLS_DIR, 4), (PIPELINES_DIR, 4)):
    assert len(list(folder.glob("*.json"))) >= least, folder
    assert folder.is_relative_to(sys.argv[1]), folder
for name in (p.stem for p in PIPELINES_DIR.glob("*.json")):
    build_plan(load_preset(find_preset(name)), Path("run"), "cpu", progress=False)
for name in (p.stem for p in PROTOCOLS_DIR.glob("*.json")):
    apply_protocol(build_config(EvaluateConfig, protocol=name))
with_preset(build_config(TrainConfig, preset="smoke"), TRAIN)
with_preset(build_config(CollectConfig, out=Path("x"), preset=Path("collect_train10")), DATA)
assert {"train10", "train100", "heldout"} <= set(split_names()) and load_split("heldout").objects
print("found")
"""


@pytest.fixture(scope="module")
def installed_wheel(tmp_path_factory) -> Path:
    """The wheel `pip wheel .` builds, installed into a folder of its own (its dependencies are
    the venv's)."""
    folder = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                    str(folder / "dist"), str(ROOT)], check=True, capture_output=True, timeout=600)
    [wheel] = (folder / "dist").glob("maniskill_tactile-*.whl")
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(folder / "site"),
                    str(wheel)], check=True, capture_output=True, timeout=600)
    return folder / "site"


def run_installed(site: Path, cwd: Path, *args: str, timeout: int) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(site))  # ahead of the venv's editable install of the checkout
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_an_installed_wheel_finds_every_preset_protocol_and_split_from_another_folder(installed_wheel, tmp_path):
    done = run_installed(installed_wheel, tmp_path, "-c", FIND_EVERYTHING, str(installed_wheel), timeout=300)
    assert done.returncode == 0 and "found" in done.stdout, done.stderr[-2000:]


@pytest.mark.slow
def test_an_installed_wheel_runs_the_pipeline_from_another_folder(installed_wheel, tmp_path):
    """Every stage from the wheel's own package data (the quick preset: the main job's stages at
    the smallest scale; the main job itself runs from the checkout in test_main_job.py)."""
    done = run_installed(installed_wheel, tmp_path, "-m", "maniskill_tactile.cli.main", "experiment4", "--preset",
                         "quick", timeout=1800)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "runs" / "experiment4" / "quick" / "report" / "report.md").is_file()
