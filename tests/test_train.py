"""`mstactile train` as users run it: SAC and MPO smoke runs whose policy loads and acts, resume,
the frozen encoder on the image path, and bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from maniskill_tactile.cli.main import main
from maniskill_tactile.cpu_env import make_cpu_env
from maniskill_tactile.encoders.checkpoint import save_encoder
from maniskill_tactile.encoders.networks import ImageEncoder
from maniskill_tactile.encoders import load_encoder
from maniskill_tactile.episodes import run_episode
from maniskill_tactile.policies.planners import ScriptedPolicy
from maniskill_tactile.config import EnvConfig
from maniskill_tactile.run_folder import build_config
from maniskill_tactile.sensors.zoo import sensor
from maniskill_tactile.train.envs import POLICY_ACTION_HIGH, POLICY_ACTION_LOW, BatchedTrainingEnvs, make_training_envs
from maniskill_tactile.train.demos import fill_demonstrations
from maniskill_tactile.train.loop import LoopConfig, checkpoint_buffer
from maniskill_tactile.train.loop import train as train_loop
from maniskill_tactile.train.observation import PolicyInput
from maniskill_tactile.train.replay import ReplayBuffer
from maniskill_tactile.train.sac import SACAgent, SACConfig, half_the_cores
from maniskill_tactile.train.policy import load_trained_policy
from maniskill_tactile.train.stage import TrainConfig, TrainRunOptions, learner_threads, run_train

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


def logged(run: Path, tag: str) -> list[float]:
    events = EventAccumulator(str(run / "tb"), size_guidance={"scalars": 0})
    events.Reload()
    return [e.value for e in events.Scalars(tag)] if tag in events.Tags()["scalars"] else []


@pytest.mark.parametrize("algorithm,options", [("sac", []), ("mpo", []),
                                               ("sac", ["--sac.bc-weight", "1", "--sac.bc-pretrain-steps", "5"])],
                         ids=["sac", "mpo", "sac_bc"])
def test_smoke_run_writes_a_policy_that_loads_and_acts(algorithm, options, tmp_path):
    preset = {"sac": "smoke", "mpo": "smoke_mpo"}[algorithm]  # the later --preset wins
    assert train(tmp_path / "run", "--preset", preset, "--algorithm", algorithm, *options) == 0
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["algorithm"] == algorithm and ({"sac", "mpo"} - {algorithm}).isdisjoint(record)
    assert record[algorithm]["hidden"] == [64, 64]  # its preset's
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert state["counters"]["env_steps"] == 120 and state["counters"]["updates"] > 0
    assert logged(tmp_path / "run", "speed/env_steps_per_s")  # TensorBoard events
    if options:  # the demo rows reached the behaviour-cloning loss, first alone
        assert max(logged(tmp_path / "run", "agent/bc_share")) > 0
        assert len(logged(tmp_path / "run", "agent/bc_pretrain_loss")) == 1
        fit = json.loads((tmp_path / "run" / "policy_fit" / "policy.json").read_text())  # the fit alone, kept
        assert fit["env_steps"] == 0 and (tmp_path / "run" / "policy_fit" / "agent.pt").is_file()
    else:
        assert not (tmp_path / "run" / "policy_fit").exists()
    env = make_cpu_env(objects=OBJECTS, episode_steps=20, obs_mode="rgb")
    policy = load_trained_policy(tmp_path / "run" / "policy", env.unwrapped)
    record = run_episode(env, policy, seed=0, object_index=0)
    actions = record.steps["action"][:, 0].numpy()
    assert record.frames == 20 and np.isfinite(actions).all()
    assert (actions >= POLICY_ACTION_LOW - 1e-6).all() and (actions <= POLICY_ACTION_HIGH + 1e-6).all()
    env.close()


@pytest.mark.parametrize("algorithm,overlap,device,halves", [("sac", True, "cpu", True), ("sac", False, "cpu", False),
                                                            ("mpo", True, "cpu", False), ("sac", True, "cuda", False)])
def test_the_learner_gives_overlapped_sac_halves_half_the_cores_and_then_restores(algorithm, overlap, device, halves):
    before = torch.get_num_threads()
    cfg = TrainConfig(algorithm=algorithm, sac=SACConfig(overlap=overlap), loop=LoopConfig(device=device))
    with learner_threads(cfg):
        during = torch.get_num_threads()
    assert during == (half_the_cores() if halves else before)
    assert torch.get_num_threads() == before


def test_resume_continues_the_step_count_and_the_buffer(tmp_path):
    out = tmp_path / "run"
    assert train(out) == 0
    first = torch.load(out / "checkpoint.pt", weights_only=False)
    replay_rows = len(np.load(checkpoint_buffer(out, "replay"))["reward"])
    assert train(out, "--total-steps", "200", "--resume") == 0
    resumed = torch.load(out / "checkpoint.pt", weights_only=False)
    assert first["counters"]["env_steps"] == 120 and resumed["counters"]["env_steps"] == 200
    assert resumed["counters"]["updates"] > first["counters"]["updates"]
    assert len(np.load(checkpoint_buffer(out, "replay"))["reward"]) > replay_rows
    assert sorted(p.name for p in out.glob("replay*.npz")) == ["replay_0000000200.npz"]  # the old one removed


def test_resume_with_other_options_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert train(out, "--total-steps", "60", "--demo-episodes", "0") == 0
    assert train(out, "--total-steps", "60", "--demo-episodes", "0", "--tactile", "V", "--resume") == 2
    assert "(first difference: 'env.tactile', " in capsys.readouterr().err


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


@pytest.mark.parametrize("name, mode", [("uskin", "VK"), ("icub", "MK")])
def test_the_image_path_trains_and_evaluates_with_another_sensor(tiny_encoder, tmp_path, name, mode):
    """The frozen-encoder path sizes its tactile input from the env's sensor (every element of
    both fingers: 3 axes for VK, 1 for MK), and its evaluation runs the tactile ablation."""
    out = tmp_path / "run"
    assert train(out, "--encoder", str(tiny_encoder), "--tactile-sensor", name, "--tactile", mode,
                 "--demo-episodes", "1") == 0
    policy_env = make_cpu_env(objects=OBJECTS, episode_steps=20, tactile=mode, tactile_sensor=name, obs_mode="rgb")
    policy = load_trained_policy(out / "policy", policy_env.unwrapped)
    obs, _ = policy_env.unwrapped.reset(seed=0)
    width = 2 * sensor(name).count * (3 if mode.startswith("V") else 1)
    assert policy.input(obs).shape[1] == 16 * 5 + 8 * 5 + width * 5 + 1  # embeddings, proprioception, tactile, time
    policy_env.close()
    evaluation = tmp_path / "eval"
    assert main(["evaluate", "--policy", f"checkpoint:{out / 'policy'}", "--sets", "seen", "--episodes-per-object", "1",
                 "--videos", "1", "--out", str(evaluation)]) == 0
    results = json.loads((evaluation / "results.json").read_text())
    assert set(results["sets"][0]["tactile_ablation"]) == {"zero", "other"}
    assert list((evaluation / "videos").glob("*.mp4"))


def test_image_mode_with_the_object_pose_keeps_it_beside_the_embeddings(tiny_encoder, tmp_path):
    """--object-pose-input: the trained policy's input is [embeddings x F, noisy pose x F | ...],
    the pose being what the env perceives (no one-hot id), and the policy file says so."""
    out = tmp_path / "run"
    assert train(out, "--encoder", str(tiny_encoder), "--object-pose-input", "--demo-episodes", "1") == 0
    assert json.loads((out / "policy" / "policy.json").read_text())["object_pose_input"] is True
    env = make_cpu_env(objects=OBJECTS, episode_steps=20, obs_mode="rgb")
    base = env.unwrapped
    policy = load_trained_policy(out / "policy", base)
    obs, _ = base.reset(seed=1)
    for _ in range(3):  # a few steps, so that the frames of the pose memory differ
        obs = base.step(policy.act(obs))[0]
    x = policy.input(obs)
    assert x.shape[1] == 16 * 5 + 7 * 5 + 8 * 5 + 1 == policy.input.size
    assert torch.equal(x[:, 16 * 5:16 * 5 + 7 * 5], base.perceived_object_pose())
    env.close()


def test_an_evaluation_of_a_policy_retrained_in_place_is_not_resumed(tmp_path, capsys):
    """`evaluate --resume` compares a checkpoint policy by its weights, not its path: after the
    folder's weights changed (trained further, here the RL policy copied over its fit), the old
    episodes are another policy's, so the folder is refused and left as it was."""
    assert train(tmp_path / "run", "--sac.bc-weight", "1", "--sac.bc-pretrain-steps", "5") == 0
    fit, evaluation = tmp_path / "run" / "policy_fit", tmp_path / "eval"
    args = ["evaluate", "--policy", f"checkpoint:{fit}", "--sets", "seen", "--episodes-per-object", "1",
            "--videos", "0", "--tactile-ablation", "off", "--out", str(evaluation)]
    assert main(args) == 0
    assert main([*args, "--resume"]) == 0  # the same weights: nothing to run, resumed
    before = {path.name: path.read_bytes() for path in evaluation.iterdir() if path.is_file()}
    (fit / "agent.pt").write_bytes((tmp_path / "run" / "policy" / "agent.pt").read_bytes())
    capsys.readouterr()
    assert main([*args, "--resume"]) == 2
    err = capsys.readouterr().err
    assert "holds an evaluation made with other options (first difference: 'policy_fingerprint'" in err, err
    assert len(err.strip().splitlines()) == 1
    assert {path.name: path.read_bytes() for path in evaluation.iterdir() if path.is_file()} == before


@pytest.mark.parametrize("args,message", [
    (["--algorithm", "ppo"], "--algorithm='ppo' is not allowed"),
    (["--object-pose-input"], "--object-pose-input is for image mode (with --encoder)"),
    (["--preset", "no_such_preset"], "--preset='no_such_preset' is not a preset file"),
    (["--encoder", "/no/encoder"], "'/no/encoder' is not an encoder checkpoint"),
    (["--num-envs", "0"], "--num-envs=0 is not allowed"),
    (["--sim-backend", "physx_gpu"], "--sim-backend='physx_gpu' is not allowed; allowed: physx_cpu, physx_cuda"),
    (["--sac.bc-weight", "-1"], "--sac.bc-weight=-1.0 is not allowed; it must be >= 0"),
    (["--mpo.n-step", "0", "--algorithm", "mpo"], "--mpo.n-step=0 is not allowed; it must be >= 1"),
    (["--mpo.epsilon", "0.2", "--algorithm", "sac"], "--mpo.epsilon is an option of mpo, not allowed with --algorithm "
                                                     "sac; allowed: the --sac.* options"),
    (["--algorithm", "mpo", "--sac.bc-weight", "1"], "--sac.bc-weight is an option of sac, not allowed with "
                                                     "--algorithm mpo; allowed: the --mpo.* options"),
    (["--sac.bc-pretrain-steps", "-1"], "--sac.bc-pretrain-steps=-1 is not allowed; it must be >= 0"),
    (["--sac.bc-pretrain-lr", "0"], "--sac.bc-pretrain-lr=0.0 is not allowed; it must be > 0"),
    (["--sac.bc-pretrain-final-lr", "0.01"], "--sac.bc-pretrain-final-lr=0.01 is not allowed; it must be above 0 "
                                             "and at most --sac.bc-pretrain-lr (0.001), or None"),
    (["--sac.bc-pretrain-final-lr", "0"], "--sac.bc-pretrain-final-lr=0.0 is not allowed"),
    (["--demo-action-noise", "-0.1"], "--demo-action-noise=-0.1 is not allowed; it must be >= 0"),
    (["--demo-action-noise", "nan"], "--demo-action-noise=nan is not allowed; it must be a finite number"),
    (["--sac.bc-pretrain-steps", "9", "--demo-episodes", "0"], "--sac.bc-pretrain-steps=9 needs demos kept apart"),
    (["--sac.bc-pretrain-steps", "9", "--demo-share", "0"], "--sac.bc-pretrain-steps=9 needs demos kept apart"),
    (["--sac.bc-weight", "1", "--demo-episodes", "0"], "--sac.bc-weight=1 clones demos: --demo-episodes=0 must be > 0"),
    (["--sac.critic-warmup-steps", "5"], "--sac.critic-warmup-steps=5 warms the critics up on the fit policy"),
    (["--sac.critic-warmup-steps", "-1"], "--sac.critic-warmup-steps=-1 is not allowed; it must be >= 0"),
    (["--sac.bc-fit-spread"], "--sac.bc-fit-spread fits the spread in the BC steps: --sac.bc-pretrain-steps must be > 0"),
    *([(["--sim-backend", "physx_cuda"], "--sim-backend=physx_cuda needs a CUDA GPU")]
      if not torch.cuda.is_available() else []),
])
def test_bad_input_exits_2_with_one_line(args, message, tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "run"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("change,message", [(dict(wrist_camera_size=128), "takes 64x64 images; --wrist-camera-size is 128"),
                                            (dict(wrist_camera_fov=50.0), "was trained on a 90 degree wrist camera; "
                                                                          "--wrist-camera-fov is 50")])
def test_an_encoder_of_another_wrist_camera_is_refused(tiny_encoder, tmp_path, change, message):
    with pytest.raises(ValueError, match=message):
        run_train(build_config(TrainConfig, out=tmp_path / "run", encoder=tiny_encoder,
                               env=TrainConfig().env.replace(objects=tuple(OBJECTS), **change)))
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("change,message", [(dict(wrist_camera_size=32),
                                             "the encoder takes 64x64 images; the env's wrist_camera_size is 32"),
                                            (dict(wrist_camera_fov=60.0), "the encoder was trained on a 90 degree "
                                                                          "wrist camera; the env's wrist_camera_fov is 60")])
def test_the_policy_input_refuses_an_env_of_another_wrist_camera(tiny_encoder, change, message):
    env = make_cpu_env(objects=OBJECTS, episode_steps=20, obs_mode="rgb", **change)
    with pytest.raises(ValueError, match=message):
        PolicyInput(env.unwrapped, load_encoder(tiny_encoder))
    env.close()


def test_a_policy_refuses_an_env_it_was_not_trained_for(tmp_path):
    assert train(tmp_path / "run", "--total-steps", "40", "--demo-episodes", "0") == 0
    env = make_cpu_env(objects=OBJECTS, episode_steps=20, tactile="VK", obs_mode="rgb")
    with pytest.raises(ValueError, match="trained with tactile='E'; this env has tactile='VK'"):
        load_trained_policy(tmp_path / "run" / "policy", env.unwrapped)
    env.close()


@pytest.mark.parametrize("image", [False, True], ids=["state", "image"])
def test_batched_envs_give_the_worker_envs_transitions(image, tiny_encoder):
    """The GPU path's batched env (on physx_cpu: one env) and a CPU worker process: the same policy
    inputs, rewards, ends, final observations and demo actions, through an autoreset (a demo
    episode, then random actions)."""
    config = EnvConfig(objects=tuple(OBJECTS), episode_steps=12, tactile="V")
    encoder = str(tiny_encoder) if image else None
    workers = make_training_envs(config, 1, encoder, 0.01)
    batched = BatchedTrainingEnvs(config, 1, encoder, 0.01, sim_backend="physx_cpu")
    rng, middle = np.random.default_rng(0), (POLICY_ACTION_LOW + POLICY_ACTION_HIGH) / 2
    try:
        first_worker, _ = workers.reset(seed=3)
        first_batched, _ = batched.reset(seed=3)
        np.testing.assert_array_equal(first_worker, first_batched)
        ends = 0
        for step in range(20):
            demo = step < 12
            action = np.stack(workers.call("demo_action")) if demo else middle + rng.uniform(-0.3, 0.3, (1, 8))
            if demo:
                np.testing.assert_array_equal(batched.call("demo_action"), action)
            worker_step, batched_step = workers.step(action), batched.step(action)
            for worker_value, batched_value in zip(worker_step[:4], batched_step[:4]):
                np.testing.assert_array_equal(worker_value, batched_value)
            if worker_step[2].any():
                ends += 1
                np.testing.assert_array_equal(np.stack(worker_step[4]["final_obs"]), batched_step[4]["final_obs"])
                assert worker_step[4]["final_info"]["success"] == batched_step[4]["final_info"]["success"]
        assert ends == 1
    finally:
        workers.close()
        batched.close()


def test_the_loop_trains_on_batched_envs(tmp_path):
    config = EnvConfig(objects=tuple(OBJECTS), episode_steps=20)
    envs = BatchedTrainingEnvs(config, 1, None, 0.01, sim_backend="physx_cpu")
    obs_dim = envs.single_observation_space.shape[0]
    agent = SACAgent(obs_dim, 8, SACConfig(hidden=[32, 32]))
    replay = ReplayBuffer(obs_dim, 8, 1, 1000)
    try:
        counters = train_loop(envs, agent, replay, LoopConfig(learning_starts=20, batch_size=16, checkpoint_every=60,
                                                              log_every=20),
                              TrainRunOptions(out=tmp_path, total_steps=60, progress=False),
                              fill_demo=lambda buffer: fill_demonstrations(envs, buffer, 1, seed=0))
    finally:
        envs.close()
    assert counters["env_steps"] == 60 and counters["episodes"] == 3 and counters["updates"] == 40
    assert len(replay) == 60 and len(np.load(checkpoint_buffer(tmp_path, "demo"))["reward"]) == 20


def test_demo_action_noise_moves_the_states_and_keeps_the_scripted_labels():
    """DART demos: the same seeded episode with and without the noise on the executed arm targets
    stores the same (scripted) actions, while the arm, and so the observations, go elsewhere."""
    config = EnvConfig(objects=tuple(OBJECTS), episode_steps=20)
    stored = {}
    for noise in (0.0, 0.1):
        envs = BatchedTrainingEnvs(config, 1, None, 0.01, sim_backend="physx_cpu")
        buffer = ReplayBuffer(envs.single_observation_space.shape[0], 8, 1, 100)
        try:
            fill_demonstrations(envs, buffer, 1, seed=0, action_noise=noise)
        finally:
            envs.close()
        stored[noise] = buffer.state_dict()
    clean, noisy = stored[0.0], stored[0.1]
    assert len(clean["action"]) == len(noisy["action"]) == 20
    np.testing.assert_array_equal(clean["action"], noisy["action"])
    np.testing.assert_array_equal(clean["obs"][0], noisy["obs"][0])  # the same reset
    assert np.abs(clean["next_obs"] - noisy["next_obs"]).max(axis=1).min() > 1e-4  # every step went elsewhere


def test_the_image_memory_takes_each_env_step_once(tiny_encoder):
    """A batched env's partial reset re-observes the other envs without a step: their memory of
    embeddings must not take that frame twice; a reset starts it afresh."""
    env = make_cpu_env(objects=OBJECTS, episode_steps=20, obs_mode="rgb")
    base = env.unwrapped
    policy_input = PolicyInput(base, load_encoder(tiny_encoder))
    scripted = ScriptedPolicy(base)
    obs, _ = base.reset(seed=0)
    scripted.reset(0)
    first = policy_input(obs)
    for _ in range(3):
        obs = base.step(scripted.act(None))[0]
        stepped = policy_input(obs)
    assert not torch.equal(first, stepped)
    assert torch.equal(policy_input(obs), stepped)  # the same step observed again
    obs, _ = base.reset(seed=0)
    policy_input.forget()
    assert torch.equal(policy_input(obs), first)
    env.close()


def test_a_run_recorded_before_an_option_existed_resumes_as_a_run_of_its_default(tmp_path):
    out = tmp_path / "run"
    assert train(out, "--total-steps", "60", "--demo-episodes", "0") == 0
    record = json.loads((out / "run.json").read_text())
    del record["demo_policy"]  # as a run.json written before --demo-policy was added
    (out / "run.json").write_text(json.dumps(record))
    assert train(out, "--total-steps", "80", "--demo-episodes", "0", "--resume") == 0
    assert train(out, "--total-steps", "100", "--demo-episodes", "0", "--demo-policy", "reactive", "--resume") == 2


def test_a_sac_run_recorded_with_mpo_options_too_resumes(tmp_path):
    """A run.json written before a run recorded only its own algorithm's options holds SAC's
    and MPO's: the MPO block is dropped when it is read, whatever it says."""
    out = tmp_path / "run"
    assert train(out, "--total-steps", "60", "--demo-episodes", "0") == 0
    record = json.loads((out / "run.json").read_text())
    assert "mpo" not in record
    record["mpo"] = {"hidden": [64, 64], "epsilon": 0.2}  # an MPO option that was no part of the run
    (out / "run.json").write_text(json.dumps(record))
    assert train(out, "--total-steps", "80", "--demo-episodes", "0", "--resume") == 0
    assert torch.load(out / "checkpoint.pt", weights_only=False)["counters"]["env_steps"] == 80


def test_demos_from_the_reactive_planner_fill_the_buffer(tmp_path, capsys):
    out = tmp_path / "run"
    assert train(out, "--total-steps", "40", "--demo-episodes", "2", "--demo-policy", "reactive") == 0
    assert "demo injection: 2 reactive episodes" in capsys.readouterr().out
    assert main(["train", "--out", str(tmp_path / "bad"), "--demo-policy", "teleop"]) == 2
    assert not (tmp_path / "bad").exists()
