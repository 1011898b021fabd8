"""`mstactile train`: SAC or MPO on TactileGrasp-v1, from the frozen encoder's wrist-image
embedding (image mode, Experiment 4) or the noisy object pose and one-hot id (state mode), with
proprioception, a tactile mode and the time remaining, stacked over the last frames.

OUT holds run.json (the run's options: what --resume checks), the loop's checkpoint.pt, replay
buffers and TensorBoard logs (tb/), and policy/ (the latest policy, which `mstactile evaluate`
and `collect` load as `checkpoint:OUT/policy`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import tyro

from maniskill_tactile.config import EnvConfig, EnvOptions, check_all, deferred_checks
from maniskill_tactile.paths import load_torch_file, package_data
from maniskill_tactile.policies.record import POLICY_FILE
from maniskill_tactile.presets import load_preset, option_names, with_preset
from maniskill_tactile.records import compared_by_content, first_difference, with_defaults, with_fingerprint
from maniskill_tactile.run_folder import DONE, FRESH, RESUMABLE, RunFolder, Status, content
from maniskill_tactile.train.config import AGENT_CONFIGS as ALGORITHMS
from maniskill_tactile.train.config import CHECKPOINT_FILE, LoopConfig, MPOConfig, SACConfig, TrainRunOptions

PRESETS = package_data("maniskill_tactile.train", "presets")
RUN_FILE = "run.json"
POLICY_FOLDER = "policy"
FIT_POLICY_FOLDER = "policy_fit"  # the policy after the behaviour-cloning fit, before any online update


@dataclass
class TrainConfig:
    """Train a grasping policy (SAC or MPO) on TactileGrasp-v1 with a frozen image encoder (or the
    state input), tactile inputs and demo injection; checkpoints, resume, TensorBoard."""

    run: Annotated[TrainRunOptions, tyro.conf.OmitArgPrefixes] = field(default_factory=TrainRunOptions)
    """the run's folder, preset and step budget"""
    algorithm: str = "sac"
    """sac or mpo"""
    encoder: Path | None = None
    """frozen image encoder folder (`mstactile pretrain`): image mode; none: state mode (noisy object pose + id)"""
    object_pose_input: bool = False
    """image mode: the noisy object pose (x the frame stack) beside the embeddings (not the one-hot id,
    which names only training objects); state mode always has it"""
    env: EnvOptions = field(default_factory=EnvConfig)
    """the task's options"""
    num_envs: int = 2
    """envs: worker processes on physx_cpu (one env each; one per core is the fastest), batched on physx_cuda"""
    sim_backend: str = "physx_cpu"
    """physx_cpu (one process per env) or physx_cuda (one batched env of num_envs on the GPU; with --device cuda)"""
    demo_episodes: int = 20
    """scripted-grasp episodes written into the replay before learning (0: no demo injection)"""
    demo_policy: str = "scripted"
    """the demonstrating planner: scripted (open loop) or reactive (closes on contact, re-centres on
    one-sided contact, retries a lost grip)"""
    demo_noise: float = 0.0
    """grasp-position error of the demonstrations, metres (std)"""
    demo_action_noise: float = 0.0
    """std of a time-correlated noise on the demonstrations' executed arm joint targets, in the
    agents' [-1, 1] units; the replay keeps the scripted action (DART: the demos show the way back
    to the plan from states off it)"""
    reward_scale: float = 0.01
    """factor on the env's dense reward (its grasp reward reaches 1000)"""
    replay_capacity: int = 2_000_000
    """transitions the online replay buffer keeps (the paper's 2M)"""
    loop: Annotated[LoopConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=LoopConfig)
    """the training loop"""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC's options: with --algorithm sac only (refused under mpo)"""
    mpo: MPOConfig = field(default_factory=MPOConfig)
    """MPO's options: with --algorithm mpo only (refused under sac)"""

    @property
    def agent_config(self):
        return self.sac if self.algorithm == "sac" else self.mpo

    def record(self) -> dict:
        """What defines the run (a resume must match it, but for its step budget): of the agents'
        options, its algorithm's alone (the other's are refused: `check_algorithm_options`)."""
        data = content(self) | dict(env=self.env.to_dict())
        return {key: value for key, value in data.items() if key not in other_algorithms(self.algorithm)}

    def encoder_weights(self) -> str | None:
        """The fingerprint of the encoder's weights (None: state mode, no encoder)."""
        from maniskill_tactile.encoders.checkpoint import encoder_fingerprint

        return encoder_fingerprint(self.encoder) if self.encoder is not None else None

    def written(self) -> dict:
        """What run.json holds: the record, and the encoder's fingerprint beside its path."""
        return with_fingerprint(self.record(), "encoder", self.encoder_weights())

    def compared(self, out: Path) -> tuple[dict, dict]:
        """(this config's record, OUT's) as a resume compares them: an encoder of the weights the run
        recorded is the same encoder wherever it lies (a moved or copied pipeline folder names its own).
        OUT holding no run: its record is empty."""
        recorded = TrainConfig.recorded(out) if run_folder(out).holds_run() else {}
        return compared_by_content(self.record(), recorded, "encoder", self.encoder_weights())

    @staticmethod
    def recorded(out: Path) -> dict:
        """The record in OUT/run.json, options added since it was written at their defaults; the
        other algorithm's options, which a run.json holds that was written before a run recorded
        only its own, dropped (they never changed the run)."""
        record = json.loads((out / RUN_FILE).read_text())
        algorithm = record.get("algorithm", TrainConfig.algorithm)
        with deferred_checks():
            defaults = TrainConfig(run=TrainRunOptions(out=out), algorithm=algorithm).record()
        return with_defaults({k: v for k, v in record.items() if k not in other_algorithms(algorithm)}, defaults)


def other_algorithms(algorithm: str) -> tuple[str, ...]:
    """The algorithms a run of `algorithm` does not run: their options are no part of it."""
    return tuple(name for name in ALGORITHMS if name != algorithm)


def check_algorithm_options(algorithm: str, given: Iterable[str], where: str = "") -> None:
    """Refuse an option of another algorithm than the run's: the parser takes every algorithm's
    options, and the run would drop it unseen. `given`: the names of the options given, as the
    command line (`--mpo.epsilon`) or a preset (`mpo.epsilon`) spells them, whatever their
    value (one given at its default is refused too); `where`: whose options they are."""
    if algorithm not in ALGORITHMS:
        return  # check_options names the algorithm that is none
    for name in given:
        block = name.lstrip("-").partition(".")[0]
        if block in other_algorithms(algorithm):
            dashes = "--" if name.startswith("--") else ""
            raise ValueError(f"{where}{name} is an option of {block}, not allowed with {dashes}algorithm {algorithm}; "
                             f"allowed: the {dashes}{algorithm}.* options")


def check_preset_options(algorithm: str, preset: str) -> None:
    """The options of a preset count as given: a preset is options written in a file, and one of
    another algorithm would be dropped as unseen as on the command line (a preset for both
    algorithms is two presets, as smoke and smoke_mpo)."""
    check_algorithm_options(algorithm, option_names(load_preset(Path(preset), PRESETS)), f"preset {preset!r}: ")


def resolve(cfg: TrainConfig) -> TrainConfig:
    """The config with its preset applied, checked."""
    if cfg.run.preset is not None:
        check_preset_options(cfg.algorithm, cfg.run.preset)
    cfg = with_preset(cfg, PRESETS)
    check_options(cfg)
    from maniskill_tactile.devices import resolve_device  # torch: imported here, so that `--help` stays light

    cfg.loop.device = str(resolve_device(cfg.loop.device))  # "auto" named for the agent and the record
    if cfg.encoder is not None:
        from maniskill_tactile.encoders import load_encoder

        # A folder that is no encoder, or one of another wrist camera, is refused before any env starts.
        load_encoder(cfg.encoder).check_camera(cfg.env.wrist_camera_size, cfg.env.wrist_camera_fov,
                                               f"--encoder {str(cfg.encoder)!r}",
                                               ("--wrist-camera-size", "--wrist-camera-fov"))
    return cfg


def check_options(cfg: TrainConfig) -> None:
    """Every option's value, without the files it names (an encoder that may not exist yet:
    `mstactile experiment4` checks its runs before their encoder is pretrained)."""
    check_all(cfg)  # the preset's values too, and the run options
    if cfg.algorithm not in ALGORITHMS:
        raise ValueError(f"--algorithm={cfg.algorithm!r} is not allowed; allowed: {', '.join(ALGORITHMS)}")
    for name in other_algorithms(cfg.algorithm):  # of a config built in code, what differs is all that tells
        changed = first_difference(dataclasses.asdict(ALGORITHMS[name]()), dataclasses.asdict(getattr(cfg, name)))
        check_algorithm_options(cfg.algorithm, [f"--{name}.{changed.replace('_', '-')}"] if changed else [])
    for name in ("num_envs", "replay_capacity"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')}={getattr(cfg, name)} is not allowed; it must be >= 1")
    if cfg.demo_episodes < 0 or not cfg.demo_noise >= 0 or not cfg.reward_scale > 0:
        raise ValueError(f"--demo-episodes={cfg.demo_episodes}, --demo-noise={cfg.demo_noise}, "
                         f"--reward-scale={cfg.reward_scale}: they must be >= 0, >= 0 and > 0")
    from maniskill_tactile.policies.planners import DEMO_POLICIES

    if cfg.demo_policy not in DEMO_POLICIES:
        raise ValueError(f"--demo-policy={cfg.demo_policy!r} is not allowed; allowed: {', '.join(DEMO_POLICIES)}")
    if not cfg.demo_action_noise >= 0:
        raise ValueError(f"--demo-action-noise={cfg.demo_action_noise} is not allowed; it must be >= 0")
    from maniskill_tactile.train.envs import check_sim_backend  # gymnasium: imported here, so that `--help` stays light

    check_sim_backend(cfg.sim_backend)
    if cfg.algorithm == "sac" and cfg.sac.bc_pretrain_steps and not (cfg.demo_episodes and cfg.loop.demo_share):
        raise ValueError(f"--sac.bc-pretrain-steps={cfg.sac.bc_pretrain_steps} needs demos kept apart: "
                         f"--demo-episodes={cfg.demo_episodes} and --demo-share={cfg.loop.demo_share} must be > 0")
    if cfg.algorithm == "sac" and cfg.sac.critic_warmup_steps and not cfg.sac.bc_pretrain_steps:
        raise ValueError(f"--sac.critic-warmup-steps={cfg.sac.critic_warmup_steps} warms the critics up on the "
                         f"fit policy: --sac.bc-pretrain-steps must be > 0")
    if cfg.algorithm == "sac" and cfg.sac.bc_fit_spread and not cfg.sac.bc_pretrain_steps:
        raise ValueError("--sac.bc-fit-spread fits the spread in the BC steps: --sac.bc-pretrain-steps must be > 0")
    if cfg.algorithm == "sac" and cfg.sac.bc_weight and not cfg.demo_episodes:
        raise ValueError(f"--sac.bc-weight={cfg.sac.bc_weight:g} clones demos: --demo-episodes={cfg.demo_episodes} "
                         "must be > 0")
    if cfg.object_pose_input and cfg.encoder is None:
        raise ValueError("--object-pose-input is for image mode (with --encoder); state mode always has the pose")


def run_folder(out: Path) -> RunFolder:
    return RunFolder(out, "a training run", (RUN_FILE,))


def trained_steps(out: Path) -> int | None:
    """The env steps of OUT's last checkpoint; None without one."""
    if not (out / CHECKPOINT_FILE).is_file():
        return None
    state = load_torch_file(out / CHECKPOINT_FILE, "the training checkpoint", weights_only=False)
    return int(state["counters"]["env_steps"])


def status(cfg: TrainConfig) -> Status:
    """The status of `cfg`'s run in its OUT: done once a checkpoint has its step budget and the
    policy is written; a run of other options, finished or not, is refused (OtherOptions), so
    that a pipeline names it before the run starts."""
    out = cfg.run.out
    steps = trained_steps(out)
    if steps is None:
        return FRESH
    run_folder(out).refuse_other_options(*cfg.compared(out))
    if steps < cfg.run.total_steps or not (out / POLICY_FOLDER / POLICY_FILE).is_file():
        return RESUMABLE
    return DONE


def wrote_fit_policy(out: Path) -> bool:
    """Whether OUT holds the policy of the behaviour-cloning fit (written when a run starts afresh)."""
    return (out / FIT_POLICY_FOLDER / POLICY_FILE).is_file()


def prepare_out(cfg: TrainConfig) -> TrainConfig:
    """The output folder made ready (checked before any env starts); the config to run: a
    `--resume` of a run killed before its first checkpoint starts it over, as nothing of it can
    be continued."""
    run, folder = cfg.run, run_folder(cfg.run.out)
    requested, recorded = cfg.compared(run.out)
    started_from = folder.open(requested, lambda: RESUMABLE if (run.out / CHECKPOINT_FILE).is_file() else FRESH,
                               run.resume, run.overwrite, lambda: recorded, written=cfg.written())
    if started_from == FRESH and run.resume:
        cfg = dataclasses.replace(cfg, run=dataclasses.replace(run, resume=False))
    return cfg


def run_train(cfg: TrainConfig) -> int:
    from maniskill_tactile.train.demos import fill_demonstrations
    from maniskill_tactile.train.envs import make_training_envs
    from maniskill_tactile.train.loop import seed_everything, train
    from maniskill_tactile.train.policy import build_agent, save_policy
    from maniskill_tactile.train.replay import ReplayBuffer

    cfg = prepare_out(resolve(cfg))
    mode = f"image mode, encoder {cfg.encoder}" if cfg.encoder else "state mode"
    mode += ", object pose" if cfg.object_pose_input else ""
    print(f"training {cfg.algorithm} ({mode}, tactile {cfg.env.tactile}) on {len(cfg.env.object_ids)} objects, "
          f"{cfg.run.total_steps} env steps, {cfg.num_envs} envs, into {cfg.run.out.resolve()}")
    envs = make_training_envs(cfg.env, cfg.num_envs, str(cfg.encoder) if cfg.encoder else None,
                              cfg.reward_scale, cfg.demo_noise, cfg.sim_backend, cfg.demo_policy, cfg.object_pose_input)
    try:
        obs_dim, action_space = envs.single_observation_space.shape[0], envs.single_action_space
        seed_everything(cfg.loop.seed)  # before the networks are built: seeded weights
        agent_cfg = cfg.agent_config
        agent = build_agent(cfg.algorithm, obs_dim, action_space.shape[0], dataclasses.asdict(agent_cfg), cfg.loop.device)
        replay = ReplayBuffer(obs_dim, action_space.shape[0], cfg.num_envs, cfg.replay_capacity,
                              agent_cfg.n_step, agent_cfg.gamma)

        def fill_demo(buffer):
            result = fill_demonstrations(envs, buffer, cfg.demo_episodes, seed=cfg.loop.seed + 10**6,
                                         action_noise=cfg.demo_action_noise)
            rounded = (f" (--demo-episodes {cfg.demo_episodes}, rounded up to whole rounds of the {cfg.num_envs} envs)"
                       if result["demo_episodes"] != cfg.demo_episodes else "")
            print(f"demo injection: {result['demo_episodes']} {cfg.demo_policy} episodes{rounded}, success "
                  f"{result['demo_success_rate']:.0%}, {len(buffer)} transitions")

        def write_policy(env_steps: int, run_dir: Path, folder: str = POLICY_FOLDER):
            save_policy(run_dir / folder, cfg.algorithm, agent, agent_cfg, cfg.env, cfg.encoder,
                        cfg.object_pose_input, obs_dim, action_space.low, action_space.high, env_steps)

        with learner_threads(cfg):
            counters = train(envs, agent, replay, cfg.loop, cfg.run, fill_demo if cfg.demo_episodes else None,
                             write_policy, on_fit=lambda run_dir: write_policy(0, run_dir, FIT_POLICY_FOLDER))
    finally:
        envs.close()
    print(f"trained {counters['env_steps']} env steps, {counters['updates']} updates, {counters['episodes']} "
          f"episodes; policy in {(cfg.run.out / POLICY_FOLDER).resolve()}")
    return 0


@contextlib.contextmanager
def learner_threads(cfg: TrainConfig):
    """Torch threads for the learner while it trains: half the cores for SAC's two overlapped
    halves on a CPU (each half's operations then take half; all of them for both halves would
    make the threads wait on each other: slower updates on 2 cores); otherwise as they are."""
    import torch

    from maniskill_tactile.train.sac import half_the_cores, overlaps_halves

    before = torch.get_num_threads()
    if cfg.algorithm == "sac" and overlaps_halves(cfg.sac, cfg.loop.device):
        torch.set_num_threads(half_the_cores())
    try:
        yield
    finally:
        torch.set_num_threads(before)
