"""The options of the training loop and of the agents it trains (SAC, MPO), apart from their torch
code (`loop.py`, `sac.py`, `mpo.py`, which import them from here): a command line that parses
them, and `mstactile train --help`, import no torch (as LeRobot's configuration_*.py beside its
modeling_*.py).
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

from maniskill_tactile.config import check_seed
from maniskill_tactile.run_folder import RunOptions

CHECKPOINT_FILE = "checkpoint.pt"  # the loop's checkpoint in a run folder (`loop.py` writes it)


def check_options(cfg, flag_prefix: str, positive=(), non_negative=(), at_least_one=(), fraction=()) -> None:
    """Refuse an agent option out of its range, naming its flag (`--sac.actor-lr`); `hidden`
    (layer sizes) is always checked. `fraction`: in [0, 1]."""
    def refuse(name, allowed):
        flag = f"--{flag_prefix}.{name.replace('_', '-')}"
        raise ValueError(f"{flag}={getattr(cfg, name)!r} is not allowed; it must be {allowed}")

    if not cfg.hidden or any(size < 1 for size in cfg.hidden):
        refuse("hidden", "one or more layer sizes >= 1")
    for names, allowed, ok in ((positive, "> 0", lambda v: v > 0), (non_negative, ">= 0", lambda v: v >= 0),
                               (at_least_one, ">= 1", lambda v: v >= 1), (fraction, "in [0, 1]", lambda v: 0 <= v <= 1)):
        for name in names:
            value = getattr(cfg, name)
            if not (math.isfinite(value) and ok(value)):
                refuse(name, allowed)


@dataclass
class SACConfig:
    hidden: list[int] = field(default_factory=lambda: [256, 256, 512])
    """hidden layer sizes of the actor and of each critic"""
    layer_norm: bool = False
    """LayerNorm before each hidden ReLU, in actor and critics"""
    num_critics: int = 2
    """critics in the ensemble; the target is their minimum"""
    actor_lr: float = 1e-4
    """actor learning rate (Adam)"""
    critic_lr: float = 1e-3
    """critic learning rate (Adam)"""
    alpha_lr: float = 1e-3
    """entropy temperature learning rate (Adam)"""
    init_alpha: float = 1.0
    """initial entropy temperature"""
    target_entropy: float | None = None
    """entropy the temperature aims at; None: -action_dim, or with `bc_fit_spread` the fit's own
    entropy on demo states"""
    tau: float = 0.005
    """polyak rate of the target critics"""
    n_step: int = 1
    """n of the n-step returns (the replay buffer assembles them)"""
    gamma: float = 0.99
    """discount (the replay buffer applies it)"""
    bc_weight: float = 0.0
    """weight of the behaviour-cloning loss on the demo rows of a batch (0: plain SAC)"""
    bc_q_filter: bool = True
    """clone only the demo rows whose action the critic values above the actor's (Nair et al.'s Q-filter)"""
    bc_pretrain_steps: int = 0
    """Adam steps of the actor on the behaviour-cloning loss alone, on batches of demo rows, before
    the first online update (DAPG's and Nair et al.'s BC initialization; 0: none)"""
    bc_pretrain_lr: float = 1e-3
    """learning rate of those steps (their own Adam, dropped after them)"""
    bc_pretrain_final_lr: float | None = None
    """the learning rate those steps decay to, along a cosine from bc_pretrain_lr (None: constant):
    a fit that ends on small steps, as a fit followed by SAC's smaller actor steps does"""
    bc_fit_spread: bool = False
    """the BC steps also fit the actor's spread (its log std, by the Gaussian likelihood of the demo
    actions around the fitted mean, held), so that online exploration starts at the demos' spread
    around the fit: left untrained, the std head starts near 1 in pre-tanh units, and that noise on
    every joint target takes a fit arm far off its path"""
    critic_warmup_steps: int = 0
    """after the fit, updates of the critics alone on batches of demo rows, the actor held: the
    critics first learn the fit policy's value, so the first online actor steps follow a critic
    that rates the demos' way to a grasp instead of its random initial one (0: none)"""
    overlap: bool = True
    """on a CPU, compute the critic's and the actor's gradients on two threads at once (the same
    numbers as one after the other; give torch half the cores, as `mstactile train` does)"""

    def check(self) -> None:
        check_options(self, "sac", positive=("actor_lr", "critic_lr", "alpha_lr", "init_alpha", "bc_pretrain_lr"),
                      non_negative=("bc_weight", "bc_pretrain_steps", "critic_warmup_steps"),
                      at_least_one=("num_critics", "n_step"),
                      fraction=("tau", "gamma"))
        final = self.bc_pretrain_final_lr
        if final is not None and not 0 < final <= self.bc_pretrain_lr:
            raise ValueError(f"--sac.bc-pretrain-final-lr={final!r} is not allowed; it must be above 0 and at most "
                             f"--sac.bc-pretrain-lr ({self.bc_pretrain_lr!r}), or None")
        if self.target_entropy is not None and not math.isfinite(self.target_entropy):
            raise ValueError(f"--sac.target-entropy={self.target_entropy!r} is not allowed; "
                             f"it must be a finite number or None")


@dataclass
class MPOConfig:
    hidden: list[int] = field(default_factory=lambda: [256, 256, 512])
    """hidden layer sizes of the policy and of the critic"""
    layer_norm: bool = False
    """LayerNorm before each hidden ReLU, in policy and critic"""
    num_samples: int = 20
    """actions sampled from the target policy per state (E-step and critic target)"""
    epsilon: float = 0.1
    """KL bound of the E-step's non-parametric policy (the temperature dual's constraint)"""
    epsilon_penalty: float = 1e-3
    """KL bound of the out-of-bound action penalty objective"""
    epsilon_mean: float = 1e-3
    """M-step KL bound on the policy mean"""
    epsilon_std: float = 1e-6
    """M-step KL bound on the policy std"""
    actor_lr: float = 1e-3
    """policy learning rate (Adam)"""
    critic_lr: float = 1e-3
    """critic learning rate (Adam)"""
    dual_lr: float = 1e-2
    """learning rate of the temperatures and Lagrange multipliers (Adam)"""
    init_temperature: float = 1.0
    """initial E-step temperatures"""
    init_alpha_mean: float = 1.0
    """initial Lagrange multiplier of the mean KL"""
    init_alpha_std: float = 10.0
    """initial Lagrange multiplier of the std KL"""
    init_std: float = 0.7
    """policy std at initialisation (for a zero pre-activation)"""
    min_std: float = 1e-4
    """smallest policy std"""
    target_update_period: int = 100
    """updates between copies of the online networks into the target networks"""
    n_step: int = 5
    """n of the n-step returns (the replay buffer assembles them)"""
    gamma: float = 0.99
    """discount (the replay buffer applies it)"""

    def check(self) -> None:
        check_options(self, "mpo", positive=("epsilon", "epsilon_penalty", "epsilon_mean", "epsilon_std", "actor_lr",
                                             "critic_lr", "dual_lr", "init_temperature", "init_alpha_mean",
                                             "init_alpha_std", "init_std", "min_std"),
                      at_least_one=("num_samples", "target_update_period", "n_step"), fraction=("gamma",))


@dataclass(kw_only=True)
class TrainRunOptions(RunOptions):
    """Where a training run goes, its step budget (a resume may raise it) and its progress bar."""

    out: Path = Path("train/runs/default")
    """run folder (checkpoints, buffers, TensorBoard, the final policy in OUT/policy)"""
    preset: str | None = None
    """a preset of maniskill_tactile/train/presets/ (its name) or a JSON file of options: on the command
    line they become its defaults (what it says wins)"""
    total_steps: int = 1_000_000
    """env steps to collect in all (each env of the vector env counts; a resume continues to it)"""
    progress: bool = True
    """show a progress bar"""

    def check(self) -> None:
        super().check()
        self.check_at_least_one("total_steps")


@dataclass
class LoopConfig:
    learning_starts: int = 5_000
    """env steps before the first gradient update (of uniformly random actions with `random_actions`)"""
    random_actions: bool = True
    """uniformly random actions before `learning_starts` (SAC's warm-up); off: the agent's own
    from the first step, for an agent already fit to demos, whose own actions explore near them"""
    updates_per_step: float = 1.0
    """gradient updates per env step (a vector step of E envs gets E times this)"""
    batch_size: int = 256
    """transitions per gradient update"""
    demo_share: float = 0.5
    """share of each batch drawn from the demo buffer; 0: demos pre-fill the online buffer instead"""
    seed: int = 0
    """seed of torch, numpy, python's random and the envs"""
    device: str = "cpu"
    """where batches go (the agent's device): cpu, cuda, cuda:N or auto"""
    checkpoint_every: int = 50_000
    """env steps between checkpoints (one is also written at the end)"""
    log_every: int = 1_000
    """env steps between TensorBoard points of losses and rates"""

    def check(self) -> None:
        def refuse(name, allowed):
            raise ValueError(f"--{name.replace('_', '-')}={getattr(self, name)!r} is not allowed; it must be {allowed}")

        for name in ("batch_size", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                refuse(name, ">= 1")
        for name in ("updates_per_step", "learning_starts"):
            if not getattr(self, name) >= 0:
                refuse(name, ">= 0")
        check_seed(self.seed)
        if not 0 <= self.demo_share <= 1:
            refuse("demo_share", "in [0, 1]")
        from maniskill_tactile.devices import resolve_device  # torch: imported here, so that `--help` stays light

        resolve_device(self.device)


# each algorithm's options, by the name `--algorithm` gives it (`policy.ALGORITHMS` adds its agent)
AGENT_CONFIGS = {"sac": SACConfig, "mpo": MPOConfig}
