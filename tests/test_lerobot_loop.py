"""The LeRobot loop as a user runs it: collect a dataset with the V mode folded into
observation.state, train ACT on it with LeRobot's own CLI, roll the checkpoint back into
TactileGrasp-v1 through the `lerobot:DIR` policy (in process and through `mstactile collect`)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from maniskill_tactile.cpu_env import make_cpu_env
from maniskill_tactile.data.schema import state_names, tactile_names
from maniskill_tactile.episodes import episode_plan, run_episode
from maniskill_tactile.policies.lerobot import read_checkpoint, tactile_spec
from maniskill_tactile.policies.planners import ScriptedPolicy
from maniskill_tactile.policies.specs import load_policy
from maniskill_tactile.tactile import TactileSpec

BIN = Path(sys.executable).parent
OBJECT, STEPS = "box:0.04x0.04x0.05", 30
CHUNK, ACTION_STEPS = 10, 7  # 7 does not divide the episode: a queue left over would show
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}
# ACT made small and offline: no ImageNet download for its ResNet-18
TRAIN_ARGS = ["--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
              "--policy.pretrained_backbone_weights=null", f"--policy.chunk_size={CHUNK}",
              f"--policy.n_action_steps={ACTION_STEPS}", "--policy.dim_model=32", "--policy.n_heads=2",
              "--policy.dim_feedforward=64", "--policy.n_encoder_layers=1", "--policy.n_vae_encoder_layers=1",
              "--policy.latent_dim=8", "--dataset.repo_id=mstactile/x", "--dataset.video_backend=pyav",
              "--steps=2", "--batch_size=2", "--save_freq=2", "--num_workers=0", "--eval_freq=0",
              "--wandb.enable=false"]


def run(*command: str) -> subprocess.CompletedProcess:
    result = subprocess.run(command, capture_output=True, text=True, timeout=600, env=ENV)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def collect(out: Path, *args: str):
    run(str(BIN / "mstactile"), "collect", "--objects", OBJECT, "--episode-steps", str(STEPS),
        "--state-tactile", "V", "--out", str(out), *args)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(dataset folder, the pretrained_model folder of a 2-step ACT training on it)."""
    root = tmp_path_factory.mktemp("loop")
    collect(root / "ds", "--episodes", "2")
    run(str(BIN / "lerobot-train"), *TRAIN_ARGS, f"--dataset.root={root / 'ds'}", f"--output_dir={root / 'train'}")
    return root / "ds", root / "train" / "checkpoints" / "000002" / "pretrained_model"


@pytest.fixture(scope="module")
def env():
    env = make_cpu_env(objects=[OBJECT], obs_mode="rgb", tactile="E", episode_steps=STEPS)
    yield env
    env.close()


@pytest.mark.slow
def test_checkpoint_inputs_hold_the_folded_tactile_state_and_no_ground_truth(trained):
    dataset, checkpoint = trained
    inputs = json.loads((checkpoint / "config.json").read_text())["input_features"]
    names = json.loads((dataset / "meta" / "info.json").read_text())["features"]["observation.state"]["names"]
    assert inputs["observation.state"]["shape"] == [len(names)]
    assert names == state_names(TactileSpec.parse("V"))
    assert names[-6:] == [f"tactile_{f}_f{a}" for f in ("left", "right") for a in "xyz"]
    assert "observation.images.wrist" in inputs
    assert not [key for key in inputs if key.startswith("privileged.")]
    assert read_checkpoint(str(checkpoint)).state_tactile.modes == ("V",)


@pytest.fixture(scope="module")
def policy(trained, env):
    return load_policy(f"lerobot:{trained[1]}", env.unwrapped)


def observe_inputs(policy):
    """A run_episode callback recording the policy's input batch at each step."""
    return lambda base, obs: {k: v.clone() for k, v in policy.observation(obs).items() if k != "task"}


@pytest.mark.slow
def test_lerobot_policy_inputs_are_what_the_collection_wrote(trained, env, policy):
    """The scripted grasp of collection episode 0 again, with the LeRobot policy's inputs built at
    each step: the dataset's rows, the wrist image as LeRobot's reader decodes it."""
    record = run_episode(env, ScriptedPolicy(env.unwrapped), *episode_plan(0, 0, 1), observe_inputs(policy))
    dataset = LeRobotDataset("mstactile/x", root=trained[0], video_backend="pyav")
    rows = dataset.hf_dataset.filter(lambda row: row["episode_index"] == 0)
    assert sorted(policy.builders) == sorted(json.loads((trained[1] / "config.json").read_text())["input_features"])
    for key in policy.builders:
        if key != "observation.images.wrist":
            np.testing.assert_allclose(record.steps[key][:, 0].numpy(), np.stack(rows[key]), atol=1e-5, err_msg=key)
    assert np.abs(np.stack(rows["observation.state"])[:, -6:]).max() > 1  # the grasp loaded the V columns
    for frame in (0, STEPS - 1):  # the video is lossy: near, and nearer than in another layout (BGR, upside down)
        built, decoded = record.steps["observation.images.wrist"][frame, 0], dataset[frame]["observation.images.wrist"]
        error = (built - decoded).abs().mean()
        assert built.shape == decoded.shape and error < 0.05
        assert error < 0.5 * min((built.flip(0) - decoded).abs().mean(), (built.flip(1) - decoded).abs().mean())


@pytest.fixture(scope="module")
def rolled_out(env, policy):
    """Collection episode 0 rolled out in this process through `lerobot:DIR`, twice: (the
    policy's inputs and actions of the first, the model's chunk predictions per episode). On one
    torch thread, as a collection worker runs: the same float sums, so the same episode."""
    chunks, predict = [], policy.policy.predict_action_chunk
    policy.policy.predict_action_chunk = lambda batch: (chunks.append(1), predict(batch))[1]
    records, calls, threads = [], [], torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(2):
            chunks.clear()
            records.append(run_episode(env, policy, *episode_plan(0, 0, 1), observe_inputs(policy)))
            calls.append(len(chunks))
    finally:
        torch.set_num_threads(threads)
    return records[0], calls


@pytest.mark.slow
def test_lerobot_policy_acts_in_its_chunks_and_resets_them(rolled_out):
    record, calls = rolled_out
    assert record.frames == STEPS and record.steps["action"].shape == (STEPS, 1, 8)
    assert np.isfinite(record.steps["action"].numpy()).all()
    assert calls == [-(-STEPS // ACTION_STEPS)] * 2  # one chunk per 7 steps; reset emptied the queue


@pytest.mark.slow
def test_collect_with_the_lerobot_policy_records_what_it_saw_and_did(trained, rolled_out, tmp_path):
    collect(tmp_path / "rolled", "--episodes", "1", "--policy", f"lerobot:{trained[1]}")
    data = LeRobotDataset("mstactile/rolled", root=tmp_path / "rolled", video_backend="pyav").hf_dataset
    record, _ = rolled_out
    for key in ("observation.state", "action"):
        np.testing.assert_allclose(np.stack(data[key]), record.steps[key][:, 0].numpy(), atol=1e-6, err_msg=key)


def test_a_folder_that_is_no_lerobot_checkpoint_is_refused(tmp_path):
    with pytest.raises(ValueError, match="config.json' does not exist"):
        load_policy(f"lerobot:{tmp_path}", None)
    result = subprocess.run([str(BIN / "mstactile"), "collect", "--policy", f"lerobot:{tmp_path}", "--out",
                             str(tmp_path / "out")], capture_output=True, text=True, timeout=120, env=ENV)
    assert result.returncode == 2 and "pretrained_model" in result.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("config", ["not json", "{}", '{"input_features": 3}', '{"input_features": {"a": {}}}'])
def test_a_checkpoint_whose_config_is_not_lerobots_is_one_line(tmp_path, config):
    from maniskill_tactile.policies.lerobot import CHECKPOINT_FILES

    for name in CHECKPOINT_FILES:
        (tmp_path / name).write_text("{}")
    (tmp_path / "config.json").write_text(config)
    with pytest.raises(ValueError, match="config.json' is not what lerobot-train writes there") as info:
        read_checkpoint(str(tmp_path))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("mode,k", [("V", 12), ("VK", 5), ("B", 12), ("MK+V", 9), ("VK+BK+M", 12)])
def test_a_tactile_mode_is_read_back_from_its_column_names(mode, k):
    spec = TactileSpec.parse(mode, k)
    assert tactile_spec(tactile_names(spec), "here") == spec
    with pytest.raises(ValueError, match="not those of a mode"):
        tactile_spec(tactile_names(spec)[1:], "here")


def fake_checkpoint(folder: Path, collection_env: dict, state_tactile: str | None = None) -> Path:
    """A `pretrained_model` folder that read_checkpoint accepts (no weights are loaded before the
    env checks), trained on a dataset collected in `collection_env`, with `state_tactile` folded
    into its observation.state."""
    from maniskill_tactile.data.schema import ACTION_NAMES
    from maniskill_tactile.data.shards import CONFIG_FILE
    from maniskill_tactile.policies.lerobot import CHECKPOINT_FILES

    dataset, checkpoint = folder / "dataset", folder / "pretrained_model"
    (dataset / "meta").mkdir(parents=True)
    checkpoint.mkdir()
    for name in CHECKPOINT_FILES:
        (checkpoint / name).write_text("{}")
    names = state_names(TactileSpec.parse(state_tactile) if state_tactile else None)
    (checkpoint / "config.json").write_text(json.dumps({"input_features": {"observation.state": {"shape": [len(names)]}}}))
    (checkpoint / "train_config.json").write_text(json.dumps({"dataset": {"root": str(dataset), "repo_id": "x"}}))
    (dataset / "meta" / "info.json").write_text(json.dumps({"features": {
        "action": {"names": list(ACTION_NAMES)}, "observation.state": {"names": names}}}))
    (dataset / "meta" / CONFIG_FILE).write_text(json.dumps({"env": collection_env}))
    return checkpoint


@pytest.mark.parametrize("stage, option, value", [
    ("evaluate", "--tactile-pad-range", "50"), ("evaluate", "--wrist-camera-fov", "60"),
    ("collect", "--tactile-pad-range", "50"), ("collect", "--episode-steps", "20"),
])
def test_a_lerobot_policy_is_held_to_the_env_of_its_dataset(stage, option, value, tmp_path, capsys):
    from maniskill_tactile.cli.main import main
    from maniskill_tactile.config import EnvConfig
    from maniskill_tactile.policies.specs import policy_env_config

    collected = EnvConfig(objects=("box:0.04x0.04x0.05",), tactile="V")
    spec = f"lerobot:{fake_checkpoint(tmp_path, collected.to_dict())}"
    assert policy_env_config(spec).to_dict() == collected.to_dict()
    sets = ["--sets", "box:0.04x0.04x0.05"] if stage == "evaluate" else ["--objects", "box:0.04x0.04x0.05",
                                                                           "--tactile", "V"]
    assert main([stage, "--policy", spec, "--out", str(tmp_path / "out"), *sets, option, value]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and (option in error or option[2:].replace("-", "_") in error), error
    assert not (tmp_path / "out").exists()


def test_a_lerobot_policy_reports_the_tactile_input_it_reads(tmp_path):
    from maniskill_tactile.config import EnvConfig
    from maniskill_tactile.policies.specs import policy_tactile

    spec = f"lerobot:{fake_checkpoint(tmp_path, EnvConfig().to_dict(), state_tactile='V')}"
    assert policy_tactile(spec, "E") == "V"  # folded into its state, whatever the env's own mode
    assert policy_tactile("scripted", "V") == "E"


def test_a_lerobot_policy_with_tactile_inputs_refuses_another_sensor(tmp_path):
    """Its tactile inputs are built from the paper's taxels so far: on another sensor's env they
    would be other readings under the paper's names (datasets/README.md)."""
    from maniskill_tactile.config import EnvConfig
    from maniskill_tactile.policies.lerobot import LeRobotPolicy

    collected = EnvConfig(objects=(OBJECT,), tactile_sensor="uskin")
    checkpoint = read_checkpoint(str(fake_checkpoint(tmp_path, collected.to_dict(), state_tactile="V")))
    env = make_cpu_env(objects=[OBJECT], obs_mode="state", tactile="E", tactile_sensor="uskin")
    with pytest.raises(ValueError, match="reads from the paper's taxels only so far; this env has tactile_sensor='uskin'"):
        LeRobotPolicy(checkpoint, env.unwrapped)
    env.close()
