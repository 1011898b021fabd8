"""A trained policy's folder, and the policy that acts from it in a plain TactileGrasp-v1 env.

DIR/policy.json   the algorithm and its config, the training EnvConfig and objects, the encoder
                  folder (image mode: its path, its path from DIR and its weights' fingerprint) or
                  null (state mode), whether image mode's input has the object pose, the action
                  box, the env steps trained
DIR/agent.pt      the agent's state_dict (networks, optimizers: what `mstactile train` writes)

`mstactile evaluate --policy checkpoint:DIR` and `mstactile collect --policy checkpoint:DIR` load it.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import torch

from maniskill_tactile.atomic import torch_save, write_json
from maniskill_tactile.config import EnvConfig, check_policy_input
from maniskill_tactile.paths import load_torch_file
from maniskill_tactile.policies.record import POLICY_FILE, WEIGHTS_FILE, checkpoint_record
from maniskill_tactile.records import fingerprint_key, with_fingerprint
from maniskill_tactile.train.mpo import MPOAgent, MPOConfig
from maniskill_tactile.train.observation import PolicyInput
from maniskill_tactile.train.sac import SACAgent, SACConfig

ALGORITHMS = {"sac": (SACConfig, SACAgent), "mpo": (MPOConfig, MPOAgent)}


def build_agent(algorithm: str, obs_dim: int, action_dim: int, options: dict, device: str = "cpu"):
    if algorithm not in ALGORITHMS:
        raise ValueError(f"--algorithm={algorithm!r} is not allowed; allowed: {', '.join(ALGORITHMS)}")
    config_class, agent_class = ALGORITHMS[algorithm]
    return agent_class(obs_dim, action_dim, config_class(**options), device)


def save_policy(folder: Path, algorithm: str, agent, agent_config, env_config: EnvConfig, encoder: Path | None,
                object_pose_input: bool, obs_dim: int, action_low: np.ndarray, action_high: np.ndarray,
                env_steps: int):
    from maniskill_tactile.encoders.checkpoint import encoder_fingerprint

    folder.mkdir(parents=True, exist_ok=True)
    torch_save(agent.state_dict(), folder / WEIGHTS_FILE)
    record = dict(algorithm=algorithm, agent=dataclasses.asdict(agent_config), env=env_config.to_dict(),
                  train_objects=list(env_config.object_ids), encoder=str(Path(encoder).resolve()) if encoder else None,
                  object_pose_input=object_pose_input, obs_dim=obs_dim, action_low=action_low.tolist(),
                  action_high=action_high.tolist(), env_steps=env_steps)
    if encoder:
        from_policy = os.path.relpath(Path(encoder).resolve(), folder.resolve())
        record = with_fingerprint(record | {"encoder_from_policy": from_policy}, "encoder", encoder_fingerprint(encoder))
    write_json(folder / POLICY_FILE, record)


def policy_encoder(folder: Path, record: dict) -> Path | None:
    """The encoder folder of the policy in `folder` (None: state mode): where it lies from the
    policy folder, so that a moved or copied pipeline folder uses its own, else where it lay when
    the policy was saved; either only if it holds the weights the policy was trained on.
    ValueError when neither does."""
    from maniskill_tactile.encoders.checkpoint import encoder_fingerprint

    if not record["encoder"]:
        return None
    places = [folder / record["encoder_from_policy"]] if "encoder_from_policy" in record else []
    wanted = record.get(fingerprint_key("encoder"))  # policies saved before it: any encoder checkpoint there
    for place in [*places, Path(record["encoder"])]:
        found = encoder_fingerprint(place)
        if found is not None and wanted in (None, found):
            return place.resolve()
    raise ValueError(f"the trained policy {str(folder)!r} reads its images through the encoder "
                     f"{record['encoder']!r}, which holds no encoder checkpoint of its weights (moved or deleted?)")


class TrainedPolicy:
    """Acts deterministically (the policy's mean) from the env's batched observations."""

    def __init__(self, env, agent, encoder, object_pose: bool, action_low: np.ndarray, action_high: np.ndarray):
        self.input = PolicyInput(env, encoder, object_pose)
        self.agent = agent
        self.low = torch.as_tensor(action_low, device=env.device)
        self.high = torch.as_tensor(action_high, device=env.device)

    def reset(self, seed: int) -> None:  # a new episode: the input's memory refills with its first frame
        self.input.forget()

    def act(self, obs) -> torch.Tensor:
        action = self.agent.act(self.input(obs), deterministic=True).to(self.low.device)
        return self.low + (action + 1) * 0.5 * (self.high - self.low)


def check_policy_folder(folder: str | Path) -> dict:
    """The policy.json of a trained policy's folder, checked as far as it can be without an env:
    its weights file, algorithm, sizes and encoder folder (a worker would fail on them later,
    after a collection or evaluation has started), with `encoder` the folder found
    (`policy_encoder`). ValueError naming what is wrong."""
    folder = Path(folder)
    record = checkpoint_record(str(folder))
    where = f"the trained policy {str(folder)!r}"
    if not (folder / WEIGHTS_FILE).is_file():
        raise ValueError(f"{where} has no {WEIGHTS_FILE} (its weights) beside its {POLICY_FILE}")
    if record["algorithm"] not in ALGORITHMS:
        raise ValueError(f"{where}: algorithm {record['algorithm']!r} is not one of {', '.join(ALGORITHMS)}")
    missing = [key for key in ("agent", "obs_dim", "action_low", "action_high", "encoder") if key not in record]
    if missing:
        raise ValueError(f"{where}: its {POLICY_FILE} lacks the key {missing[0]!r}")
    record["encoder"] = policy_encoder(folder, record)
    return record


def load_trained_policy(folder: str | Path, env) -> TrainedPolicy:
    """The policy in `folder`, acting in `env` (the ManiSkill env, whose options must match its training's)."""
    folder = Path(folder)
    record = check_policy_folder(folder)
    check_policy_input(record["env"], env.config, f"the policy in {str(folder)!r}")
    encoder = None
    if record["encoder"]:
        from maniskill_tactile.encoders.checkpoint import load_encoder

        encoder = load_encoder(record["encoder"], device=env.device)
    low, high = np.asarray(record["action_low"], np.float32), np.asarray(record["action_high"], np.float32)
    agent = build_agent(record["algorithm"], record["obs_dim"], len(low), record["agent"])
    agent.load_state_dict(load_torch_file(folder / WEIGHTS_FILE, "the trained policy's weights", weights_only=False))
    object_pose = record.get("object_pose_input", False)  # policies saved before the option have no pose
    return TrainedPolicy(env, agent, encoder, object_pose, low, high)
