"""The options of `mstactile experiment4`, apart from the pipeline that runs it (`experiment4.py`,
which imports them from here): `mstactile experiment4 --help` then imports no stage, nor torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class Experiment4Config:
    """Experiment 4 of Zhang et al. from one command: collect the pretraining data, pretrain the
    wrist-image encoder, train tactile E and V policies on 10 and 100 objects (several seeds),
    evaluate each on its seen and on held-out objects, write one report. Resumable. A preset may
    add sensors of the zoo, or train on the state input (no encoder: the zoo preset)."""

    preset: str = "tiny"
    """tiny (the main job: the shortest run found that learns to grasp), quick (every stage at the smallest
    scale), small, medium, paper (the paper's scale), zoo (the sensors), or a .json path"""
    out: Path | None = None
    """run folder (default: runs/experiment4/<preset name>)"""
    dispatch: str = "ray"
    """how the independent train + evaluate runs are executed: ray, processes (worker processes), inline"""
    ray_address: str | None = None
    """with --dispatch ray: a running cluster's address (its nodes must share the run folder); default: a local instance"""
    workers: int = 1
    """train + evaluate runs at once (each keeps the preset's num_envs cores busy)"""
    device: str = "auto"
    """cpu, cuda, cuda:N or auto (cuda when available) for pretraining and the learners"""
