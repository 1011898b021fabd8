"""A pipeline preset (a JSON file of eval/pipelines/) turned into the config of every step.

Sections of a preset, each holding the options of one stage (as that stage's own presets do):

    env              EnvConfig options shared by the collections and the training runs
    collect          CollectConfig options of the pretraining data (objects, weak scripted policy, episodes)
    collect_heldout  optional: a second collection on held-out objects, only probed by the pretraining report
    pretrain         PretrainConfig options (data, out are the pipeline's)
    train            the grid: algorithm, tactile modes, object_sets {label: objects}, seeds,
                     steps (one number or {label: number}), options (TrainConfig options of every run)
    evaluate         heldout (split names or object ids), episodes_per_object, seeds, workers, videos

Every path is absolute, inside the run folder: data/<collection>, encoder/, train/<run>, eval/<run>.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from maniskill_tactile.data.collect import CollectConfig
from maniskill_tactile.data.collect import validate as check_collection
from maniskill_tactile.devices import resolve_device
from maniskill_tactile.encoders.pretrain import PretrainConfig
from maniskill_tactile.encoders.pretrain import validate as check_pretraining
from maniskill_tactile.evaluation import EvaluateConfig
from maniskill_tactile.evaluation.run import check_options as check_evaluation
from maniskill_tactile.objects.splits import expand_objects
from maniskill_tactile.presets import apply_preset
from maniskill_tactile.train.stage import POLICY_FOLDER, TrainConfig
from maniskill_tactile.train.stage import check_options as check_training

PIPELINES_DIR = Path(__file__).resolve().parents[2] / "eval" / "pipelines"
SECTIONS = ("description", "env", "collect", "collect_heldout", "pretrain", "train", "evaluate")
TRAIN_KEYS = ("algorithm", "tactile", "object_sets", "seeds", "steps", "options")
EVALUATE_KEYS = ("heldout", "episodes_per_object", "seeds", "workers", "videos")
# options a section may not set: the pipeline sets them for every step
PIPELINE_OWNED = {
    "collect": ("out", "resume", "overwrite"),
    "pretrain": ("data", "heldout_data", "out", "preset", "device", "resume", "overwrite"),
    "train.options": ("out", "preset", "algorithm", "encoder", "overwrite"),
    "train.options.env": ("objects", "tactile"),
    "train.options.loop": ("total_steps", "seed", "device", "resume", "progress"),
}


@dataclass(frozen=True)
class TrainRun:
    """One independent run of the grid: train a policy, then evaluate it."""

    name: str
    """E_10_s0: tactile mode, object-set label, training seed"""
    tactile: str
    objects_label: str
    seed: int
    train: TrainConfig
    evaluate: EvaluateConfig


@dataclass(frozen=True)
class Plan:
    collections: dict[str, CollectConfig]
    """data/<name>: 'train' (pretraining data) and, when the preset has it, 'heldout' (probed only)"""
    pretrain: PretrainConfig
    runs: tuple[TrainRun, ...]
    cpus_per_run: int
    """CPU cores a train + evaluate run keeps busy (its env processes): what a Ray task asks for"""


def find_preset(preset: str) -> Path:
    """A preset of eval/pipelines/ by name, or a path to a JSON file."""
    path = Path(preset)
    if path.suffix == ".json" and path.is_file():
        return path
    if (PIPELINES_DIR / f"{preset}.json").is_file() and "/" not in preset:
        return PIPELINES_DIR / f"{preset}.json"
    names = ", ".join(sorted(p.stem for p in PIPELINES_DIR.glob("*.json")))
    raise ValueError(f"--preset={preset!r} is not allowed; presets: {names} (or a path to a .json file)")


def load_preset(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"preset {str(path)!r} is not valid JSON: {exc}") from None
    _check_keys(f"preset {str(path)!r}", data, SECTIONS)
    for section in ("collect", "pretrain", "train", "evaluate"):
        if section not in data:
            raise ValueError(f"preset {str(path)!r} lacks the section {section!r}; sections: {', '.join(SECTIONS)}")
    return data


def build_plan(preset: dict, out: Path, device: str, progress: bool) -> Plan:
    """Every step's config; bad values raise ValueError here, before anything runs."""
    out = out.resolve()
    device = str(resolve_device(device))
    shared_env = preset.get("env", {})
    collections = {"train": _collection(preset["collect"], shared_env, out / "data" / "train", "collect")}
    if "collect_heldout" in preset:
        collections["heldout"] = _collection(preset["collect_heldout"], shared_env, out / "data" / "heldout",
                                             "collect_heldout")
    _refuse_owned("pretrain", preset["pretrain"])
    pretrain = apply_preset(PretrainConfig(data=(collections["train"].out,), out=out / "encoder", device=device,
                                           heldout_data=(collections["heldout"].out,) if "heldout" in collections else ()),
                            preset["pretrain"], "preset section 'pretrain'")
    runs = _runs(preset["train"], preset["evaluate"], shared_env, out, pretrain.out, device, progress)
    _check_held_out(runs, collections)
    _check_every_step(collections, pretrain, runs)
    return Plan(collections, pretrain, runs, cpus_per_run=runs[0].train.num_envs)


def _check_every_step(collections: dict[str, CollectConfig], pretrain: PretrainConfig, runs) -> None:
    """Each stage's own checks of its option values, before the first step runs (the files a step
    reads, the encoder and the policies, do not exist yet)."""
    for cfg in collections.values():
        check_collection(cfg)
    check_pretraining(pretrain)
    for run in runs:
        check_training(run.train)
        check_evaluation(run.evaluate, run.train.env.object_ids, run.train.env)


def _collection(section: dict, shared_env: dict, out: Path, where: str) -> CollectConfig:
    _refuse_owned("collect", section, where)
    cfg = apply_preset(CollectConfig(out=out), section, f"preset section {where!r}")
    return apply_preset(cfg, {"env": shared_env}, "preset section 'env'")


def _runs(train: dict, evaluate: dict, shared_env: dict, out: Path, encoder: Path, device: str,
          progress: bool) -> tuple[TrainRun, ...]:
    _check_keys("preset section 'train'", train, TRAIN_KEYS)
    _check_keys("preset section 'evaluate'", evaluate, EVALUATE_KEYS)
    options = train.get("options", {})
    _refuse_owned("train.options", options)
    _refuse_owned("train.options.env", options.get("env", {}))
    _refuse_owned("train.options.loop", options.get("loop", {}))
    base = apply_preset(TrainConfig(), options, "preset section 'train.options'")
    base = apply_preset(base, {"env": shared_env}, "preset section 'env'")
    object_sets, steps = train.get("object_sets", {}), train.get("steps")
    tactile_modes, seeds = train.get("tactile", ["E", "V"]), train.get("seeds", [0])
    if not object_sets or not tactile_modes or not seeds:
        raise ValueError("preset section 'train' needs object_sets {label: [objects]}, tactile [modes] and seeds [ints]")
    eval_options = {k: tuple(v) if isinstance(v, list) else v for k, v in evaluate.items() if k != "heldout"}
    heldout = tuple(evaluate.get("heldout", ()))
    if not heldout:
        raise ValueError("preset section 'evaluate' needs heldout: split names or object ids the policies never train on")
    runs = []
    for label, objects in object_sets.items():
        budget = steps.get(label) if isinstance(steps, dict) else steps
        if not isinstance(budget, int) or budget < 1:
            raise ValueError(f"preset section 'train': steps for object set {label!r} is {budget!r}; it must be an "
                             "integer >= 1 (one number, or {label: number})")
        for tactile in tactile_modes:
            for seed in seeds:
                name = f"{tactile.replace('+', '-')}_{label}_s{seed}"
                train_cfg = dataclasses.replace(
                    base, out=out / "train" / name, algorithm=train.get("algorithm", base.algorithm), encoder=encoder,
                    env=base.env.replace(objects=tuple(objects), tactile=tactile),
                    loop=dataclasses.replace(base.loop, total_steps=budget, seed=seed, device=device, progress=progress))
                evaluate_cfg = EvaluateConfig(policy=f"checkpoint:{train_cfg.out / POLICY_FOLDER}",
                                              sets=("seen", *heldout), out=out / "eval" / name, **eval_options)
                runs.append(TrainRun(name, tactile, str(label), seed, train_cfg, evaluate_cfg))
    return tuple(runs)


def _check_held_out(runs: tuple[TrainRun, ...], collections: dict[str, CollectConfig]) -> None:
    """The held-out objects must be new to every policy and to the encoder (evaluate checks only
    sets named like a held-out split, not object ids; pretrain checks its held-out data only
    after the collections)."""
    pretraining = set(collections["train"].env.object_ids)
    if "heldout" in collections:
        _refuse_shared(collections["heldout"].env.object_ids, pretraining, "collect_heldout", "pretraining")
    seen = pretraining | {o for r in runs for o in r.train.env.object_ids}
    _refuse_shared(expand_objects([s for s in runs[0].evaluate.sets if s != "seen"]), seen, "evaluate",
                   "training or pretraining")


def _refuse_shared(heldout, seen: set[str], section: str, what: str) -> None:
    shared = [o for o in heldout if o in seen]
    if shared:
        raise ValueError(f"preset section {section!r}: heldout shares {len(shared)} object(s) with the {what} "
                         f"objects: {', '.join(shared[:5])}")


def _check_keys(where: str, data: dict, allowed: tuple[str, ...]) -> None:
    if not isinstance(data, dict):
        raise ValueError(f"{where} is {type(data).__name__}; it must be a JSON object")
    unknown = [k for k in data if k not in allowed]
    if unknown:
        raise ValueError(f"{where} has the key {unknown[0]!r}; allowed: {', '.join(allowed)}")


def _refuse_owned(kind: str, section: dict, where: str | None = None) -> None:
    owned = [k for k in section if k in PIPELINE_OWNED[kind]]
    if owned:
        raise ValueError(f"preset section {where or kind!r} sets {owned[0]!r}, which the pipeline sets itself "
                         f"(it sets {', '.join(PIPELINE_OWNED[kind])})")
