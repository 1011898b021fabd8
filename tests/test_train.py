"""`mstactile train` as users run it: SAC and MPO smoke runs whose policy loads and acts, resume,
the frozen encoder on the image path, and bad input."""

from pathlib import Path

import numpy as np
import pytest
import torch

from maniskill_tactile.cli.main import main
from maniskill_tactile.cpu_env import make_cpu_env
from maniskill_tactile.encoders.checkpoint import save_encoder
from maniskill_tactile.encoders.networks import ImageEncoder
from maniskill_tactile.episodes import run_episode
from maniskill_tactile.train.envs import POLICY_ACTION_HIGH, POLICY_ACTION_LOW
from maniskill_tactile.train.policy import load_trained_policy
from maniskill_tactile.train.stage import TrainConfig, run_train

OBJECTS = ["box:0.04x0.04x0.05", "cylinder:0.022x0.09"]
SMALL = ["--preset", "smoke", "--episode-steps", "20", "--total-steps", "120", "--learning-starts", "40",
         "--checkpoint-every", "80", "--log-every", "40", "--no-progress"]


def train(out: Path, *args: str) -> int:
    return main(["train", "--out", str(out), *SMALL, *args])


@pytest.fixture(scope="module")
def tiny_encoder(tmp_path_factory) -> Path:
    """A randomly initialized conv encoder saved as a pretraining checkpoint (the image path's
    contract is the frozen module, not what it learned)."""
    folder = tmp_path_factory.mktemp("encoder")
    torch.manual_seed(0)
    save_encoder(ImageEncoder("conv", 64, 16), folder)
    return folder


@pytest.mark.parametrize("algorithm", ["sac", "mpo"])
def test_smoke_run_writes_a_policy_that_loads_and_acts(algorithm, tmp_path):
    assert train(tmp_path / "run", "--algorithm", algorithm) == 0
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert state["counters"]["env_steps"] == 120 and state["counters"]["updates"] > 0
    assert list((tmp_path / "run" / "tb").iterdir())  # TensorBoard events
    env = make_cpu_env(objects=OBJECTS, episode_steps=20, obs_mode="rgb")
    policy = load_trained_policy(tmp_path / "run" / "policy", env.unwrapped)
    record = run_episode(env, policy, seed=0, object_index=0)
    actions = record.steps["action"][:, 0].numpy()
    assert record.frames == 20 and np.isfinite(actions).all()
    assert (actions >= POLICY_ACTION_LOW - 1e-6).all() and (actions <= POLICY_ACTION_HIGH + 1e-6).all()
    env.close()


def test_resume_continues_the_step_count_and_the_buffer(tmp_path):
    out = tmp_path / "run"
    assert train(out) == 0
    first = torch.load(out / "checkpoint.pt", weights_only=False)
    replay_rows = len(np.load(out / "replay.npz")["reward"])
    assert train(out, "--total-steps", "200", "--resume") == 0
    resumed = torch.load(out / "checkpoint.pt", weights_only=False)
    assert first["counters"]["env_steps"] == 120 and resumed["counters"]["env_steps"] == 200
    assert resumed["counters"]["updates"] > first["counters"]["updates"]
    assert len(np.load(out / "replay.npz")["reward"]) > replay_rows


def test_resume_with_other_options_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert train(out, "--total-steps", "60", "--demo-episodes", "0") == 0
    assert train(out, "--total-steps", "60", "--demo-episodes", "0", "--tactile", "V", "--resume") == 2
    assert "option 'env.tactile' differs" in capsys.readouterr().err


def test_encoder_stays_frozen_and_the_image_path_goes_through_it(tiny_encoder, tmp_path):
    before = torch.load(tiny_encoder / "encoder.pt", weights_only=True)["state_dict"]
    out = tmp_path / "run"
    assert train(out, "--encoder", str(tiny_encoder), "--tactile", "V", "--demo-episodes", "1") == 0
    policy_env = make_cpu_env(objects=OBJECTS, episode_steps=20, tactile="V", obs_mode="rgb")
    policy = load_trained_policy(out / "policy", policy_env.unwrapped)
    encoder = policy.input.encoder
    assert not encoder.training and not any(p.requires_grad for p in encoder.parameters())
    encoder.train()
    assert not encoder.training  # train() cannot unfreeze it
    for name, value in encoder.encoder.state_dict().items():
        assert torch.equal(value, before[name]), name  # bit-identical after training
    obs, _ = policy_env.unwrapped.reset(seed=0)
    x = policy.input(obs)
    embedding = encoder.embed(obs["sensor_data"]["hand_camera"]["rgb"])
    assert x.shape[1] == 16 * 5 + 8 * 5 + 6 * 5 + 1  # embeddings, proprioception, tactile V, time
    assert torch.equal(x[:, -16 - 8 * 5 - 6 * 5 - 1:-8 * 5 - 6 * 5 - 1], embedding)  # the newest frame's embedding
    policy_env.close()


@pytest.mark.parametrize("args,message", [
    (["--algorithm", "ppo"], "--algorithm='ppo' is not allowed"),
    (["--preset", "no_such_preset"], "--preset='no_such_preset' is not a preset file"),
    (["--encoder", "/no/encoder"], "'/no/encoder' is not an encoder checkpoint"),
    (["--num-envs", "0"], "--num-envs=0 is not allowed"),
])
def test_bad_input_exits_2_with_one_line(args, message, tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "run"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "run").exists()


def test_an_encoder_of_another_image_size_is_refused(tiny_encoder, tmp_path):
    with pytest.raises(ValueError, match="takes 64x64 images; --wrist-camera-size is 128"):
        run_train(TrainConfig(out=tmp_path / "run", encoder=tiny_encoder,
                              env=TrainConfig().env.replace(objects=tuple(OBJECTS), wrist_camera_size=128)))


def test_a_policy_refuses_an_env_it_was_not_trained_for(tmp_path):
    assert train(tmp_path / "run", "--total-steps", "40", "--demo-episodes", "0") == 0
    env = make_cpu_env(objects=OBJECTS, episode_steps=20, tactile="VK", obs_mode="rgb")
    with pytest.raises(ValueError, match="trained with tactile='E'; this env has tactile='VK'"):
        load_trained_policy(tmp_path / "run" / "policy", env.unwrapped)
    env.close()
