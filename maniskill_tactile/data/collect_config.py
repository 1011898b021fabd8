"""The options of `mstactile collect`, apart from the code that runs it (`collect.py`, which imports
them from here): `mstactile collect --help` then imports no env, policy or torch.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import tyro

from maniskill_tactile.config import EnvConfig, EnvOptions
from maniskill_tactile.run_folder import RunOptions, content


@dataclass(kw_only=True)
class CollectRunOptions(RunOptions):
    """Where a collection goes and runs, and its episode count (a resume may raise it)."""

    out: Path
    """output folder: becomes the LeRobot dataset root"""
    preset: Path | None = None
    """a preset of maniskill_tactile/data/presets/ (its name, e.g. collect_train10) or a JSON file of
    options: on the command line they become its defaults (what it says wins)"""
    episodes: int = 10
    workers: int = 1
    """worker processes, one env each (one per core is the fastest)"""
    shard_episodes: int = 100
    """episodes per intermediate LeRobot shard: fewer shards merge faster; a kill -9 leaves the
    episodes of unfinished shards in OUT/journal, which --resume writes"""

    def check(self) -> None:
        super().check()
        self.check_at_least_one("episodes", "workers", "shard_episodes")


@dataclass
class CollectConfig:
    """Collect vision + tactile episodes from TactileGrasp-v1 into a LeRobot dataset (v3.0)."""

    run: Annotated[CollectRunOptions, tyro.conf.OmitArgPrefixes]
    """the collection's folder, preset, episode count and workers"""
    env: EnvOptions = field(default_factory=EnvConfig)
    """the task's options"""
    policy: str = "scripted"
    """scripted (the antipodal grasp from the mesh), scripted:NOISE (its grasp-position error std,
    metres), reactive, reactive:NOISE (the touch-reactive planner: closes on contact, re-centres,
    retries; the same error), random, checkpoint:DIR (a policy of `mstactile train`), lerobot:DIR (a LeRobot
    policy checkpoint's pretrained_model folder, trained on a dataset of this schema)"""
    record_tactile: tuple[str, ...] = ("V", "VK")
    """tactile modes recorded as their own features, beside the full per-taxel field"""
    state_tactile: str | None = None
    """a tactile mode (e.g. V) also appended to observation.state, which LeRobot's stock policies
    (ACT, diffusion) read; they ignore the observation.tactile* features"""
    noisy_pose_observation: bool = False
    """record the noisy object pose (what the state-based experiments perceive) as
    observation.environment_state; off for image-based datasets (Experiment 4)"""
    seed: int = 0
    """episode i uses seed + i"""
    images: bool = False
    """store wrist frames as PNG images instead of video"""
    video_codec: str = "libsvtav1"
    """libsvtav1 (AV1, LeRobot's default) or h264: the same picture quality and file size; h264
    takes less CPU, but its files can differ from run to run for the same frames, and so then does
    an encoder trained on them (datasets/README.md)"""

    def record(self) -> dict:
        """What defines the dataset's content (resume must match it; episodes may grow)."""
        from maniskill_tactile.data.schema import SCHEMA_VERSION  # its module imports torch: here, so `--help` stays light

        data = content(self) | dict(env=self.env.to_dict(), schema_version=SCHEMA_VERSION)
        return json.loads(json.dumps(data))  # as it reads back from the file (tuples become lists)
