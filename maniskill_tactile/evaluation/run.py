"""`mstactile evaluate`: a policy's grasp success on object sets, with confidence intervals.

OUT holds the evaluation's options (evaluation.json), one line per finished episode
(episodes.jsonl: a killed evaluation, rerun with the same options and --resume, runs only the
episodes still missing), and the report: results.json, results.md, plots and videos/ (report.py, video.py).
A policy with tactile inputs is evaluated a second and a third time with them ablated
(ablation.py), its normal pass's tactile inputs recorded in tactile_inputs/.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from maniskill_tactile.atomic import write_bytes
from maniskill_tactile.config import EnvConfig
from maniskill_tactile.evaluation.config import EvaluateConfig
from maniskill_tactile.evaluation.ablation import OPTION_VALUES, RECORDINGS_DIR, ablation_modes, recording_path
from maniskill_tactile.evaluation.plan import (NO_ABLATION, OTHER, EpisodeJob, ObjectSet, ablation_jobs, check_held_out,
                                               check_seeds, episode_jobs, object_sets, result_key, set_role)
from maniskill_tactile.evaluation.report import PLOTS, RESULTS_FILE, build_results, write_report
from maniskill_tactile.evaluation.workers import run_jobs
from maniskill_tactile.paths import package_data
from maniskill_tactile.presets import apply_preset, load_preset
from maniskill_tactile.run_folder import DONE, FRESH, RESUMABLE, RunFolder, Status
from maniskill_tactile.policies.record import POLICY_FILE, policy_fingerprint
from maniskill_tactile.records import compared_by_content, with_fingerprint
from maniskill_tactile.policies.specs import policy_env_config, policy_loader, policy_tactile, policy_train_objects

PROTOCOLS_DIR = package_data("maniskill_tactile.evaluation", "protocols")
PROTOCOL_FIELDS = ("sets", "episodes_per_object", "seeds")
RECORD_FILE, JOURNAL_FILE, VIDEO_DIR = "evaluation.json", "episodes.jsonl", "videos"


@dataclass
class Evaluation:
    """A checked EvaluateConfig, resolved into what runs."""

    cfg: EvaluateConfig
    sets: list[tuple[ObjectSet, str | None]]  # with their role against a checkpoint's training objects
    env: EnvConfig
    ablations: tuple[str, ...]  # the tactile ablation passes beside the normal one
    jobs: list[EpisodeJob]
    out: Path

    def record(self) -> dict:
        """What defines the episodes' results (a continued evaluation must match it)."""
        return dict(policy=self.cfg.policy, sets={s.name: list(s.objects) for s, _ in self.sets},
                    seeds=list(self.cfg.seeds), env=self.env.to_dict())

    def written(self) -> dict:
        """What evaluation.json holds: the record, and a trained policy's fingerprint beside its spec."""
        return with_fingerprint(self.record(), "policy", policy_fingerprint(self.cfg.policy))

    def compared(self) -> tuple[dict, dict]:
        """(this evaluation's record, OUT's) as a rerun compares them: a trained policy of the weights
        the evaluation recorded is the same policy wherever it lies (a moved or copied pipeline folder).
        OUT holding no evaluation: its record is empty."""
        folder = run_folder(self.out)
        recorded = folder.recorded() if folder.holds_run() else {}
        return compared_by_content(self.record(), recorded, "policy", policy_fingerprint(self.cfg.policy))


def policy_name(spec: str) -> str:
    prefix, _, argument = spec.partition(":")
    return Path(argument).resolve().name if prefix == "checkpoint" else spec.replace(":", "-")


def apply_protocol(cfg: EvaluateConfig) -> EvaluateConfig:
    """`cfg` with its protocol's sets, episodes and seeds where `cfg` still has the defaults: the
    presets' rule (on the command line the protocol's values become the parser's defaults)."""
    name = cfg.run.protocol
    if name is None:
        return cfg
    options = load_preset(Path(name), PROTOCOLS_DIR, option="--protocol")
    options.pop("description", None)
    for key in options:
        if key not in PROTOCOL_FIELDS:
            raise ValueError(f"--protocol={name!r} has option {key!r}; allowed: {', '.join(PROTOCOL_FIELDS)}")
    cfg = apply_preset(cfg, options, f"protocol {name!r}")
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, protocol=None))


def _env_config(cfg: EvaluateConfig, objects: list[str], trained: EnvConfig | None) -> EnvConfig:
    default = EnvConfig()
    if cfg.env.objects != default.objects:
        raise ValueError(f"--objects={list(cfg.env.objects)} is not allowed for evaluate; name the objects with --sets")
    if trained is None:
        return cfg.env.replace(objects=tuple(objects))
    given, defaults = cfg.env.to_dict(), default.to_dict()
    changed = [k for k in given if given[k] != defaults[k]]
    if changed:
        raise ValueError(f"--{changed[0].replace('_', '-')} is not allowed with a checkpoint policy; its env options "
                         f"are those it was trained for ({POLICY_FILE}, or a LeRobot policy's dataset)")
    return trained.replace(objects=tuple(objects))


def run_folder(out: Path) -> RunFolder:
    return RunFolder(out, "an evaluation", (RECORD_FILE,))


def _has_every_pass(results: dict, evaluation: Evaluation) -> bool:
    """Whether finished results hold every episode the evaluation asks for (results made before
    the tactile ablation lack its passes: the evaluation then runs them, keeping its normal ones)."""
    return results["episodes_per_object"] == evaluation.cfg.episodes_per_object and \
        results.get("tactile_ablation", []) == list(evaluation.ablations)


def _files_status(evaluation: Evaluation) -> Status:
    results = evaluation.out / RESULTS_FILE
    if results.is_file() and _has_every_pass(json.loads(results.read_text()), evaluation):
        return DONE
    return RESUMABLE if (evaluation.out / JOURNAL_FILE).is_file() else FRESH


def status(cfg: EvaluateConfig) -> Status:
    """The status of `cfg`'s evaluation in its OUT; a finished one of other options is refused
    (OtherOptions)."""
    evaluation = prepare(cfg)
    state = _files_status(evaluation)
    if state == DONE:
        run_folder(evaluation.out).refuse_other_options(*evaluation.compared())
    return state


def check_options(cfg: EvaluateConfig, train_objects: tuple[str, ...] | None,
                  trained: EnvConfig | None) -> tuple[EvaluateConfig, list[ObjectSet], EnvConfig]:
    """Every option's value for a policy trained on `train_objects` in `trained` (None: a policy
    that was not trained), without reading the policy: -> (the config with its protocol applied,
    its object sets, the env). `mstactile experiment4` checks its evaluations before training."""
    cfg.run.check()
    if cfg.episodes_per_object < 1:
        raise ValueError(f"--episodes-per-object={cfg.episodes_per_object} is not allowed; it must be >= 1")
    if cfg.videos < 0:
        raise ValueError(f"--videos={cfg.videos} is not allowed; it must be >= 0")
    if cfg.tactile_ablation not in OPTION_VALUES:
        raise ValueError(f"--tactile-ablation={cfg.tactile_ablation!r} is not allowed; allowed: {', '.join(OPTION_VALUES)}")
    cfg = apply_protocol(cfg)
    sets = object_sets(tuple(cfg.sets), train_objects)
    check_held_out(sets, train_objects)
    check_seeds(tuple(cfg.seeds), cfg.episodes_per_object, sets)
    return cfg, sets, _env_config(cfg, list(dict.fromkeys(o for s in sets for o in s.objects)), trained)


def prepare(cfg: EvaluateConfig) -> Evaluation:
    """Check every option (the held-out refusal before any policy is loaded); reads and writes no output folder."""
    train_objects = policy_train_objects(cfg.policy)  # a bad spec is named here, before the sets are resolved
    trained_env = policy_env_config(cfg.policy)
    cfg, sets, env = check_options(cfg, train_objects, trained_env)
    ablations = ablation_modes(cfg.tactile_ablation, cfg.policy)
    policy_loader(cfg.policy)
    out = cfg.run.out if cfg.run.out is not None else Path("eval/results") / policy_name(cfg.policy)
    jobs = episode_jobs(sets, tuple(cfg.seeds), cfg.episodes_per_object, cfg.videos)
    evaluation = Evaluation(cfg, [(s, set_role(s, train_objects)) for s in sets], env, ablations,
                            jobs + ablation_jobs(jobs, ablations), out)
    return evaluation


def read_journal(path: Path) -> dict[tuple, dict]:
    """Finished episodes by job key (set, seed, index, ablation); a line cut short by a kill is
    dropped. Lines written before the tactile ablation existed are of the normal pass."""
    if not path.is_file():
        return {}
    data = path.read_bytes()
    complete = data[:data.rfind(b"\n") + 1]
    if len(complete) < len(data):
        write_bytes(path, complete)
    records = [{"ablation": NO_ABLATION} | json.loads(line) for line in complete.decode().splitlines()]
    return {result_key(r): r for r in records}


def run_evaluate(cfg: EvaluateConfig) -> int:
    evaluation = prepare(cfg)
    cfg, out = evaluation.cfg, evaluation.out
    folder = run_folder(out)
    requested, recorded = evaluation.compared()
    folder.open(requested, lambda: _files_status(evaluation), cfg.run.resume, cfg.run.overwrite, lambda: recorded,
                written=evaluation.written())
    journal = out / JOURNAL_FILE
    done = read_journal(journal)
    recordings = out / RECORDINGS_DIR if evaluation.ablations else None
    # a normal episode whose recording is missing runs again (to the same result) for the "other" pass
    todo = [job for job in evaluation.jobs if job.key not in done or (
        recordings is not None and job.ablation == NO_ABLATION and not recording_path(recordings, job).is_file())]
    ablation = f", tactile ablation: {', '.join(evaluation.ablations)}" if evaluation.ablations else ""
    print(f"evaluating {cfg.policy} on {', '.join(s.name for s, _ in evaluation.sets)}{ablation}: {len(todo)} of "
          f"{len(evaluation.jobs)} episodes to run ({len(evaluation.jobs) - len(todo)} already done), "
          f"{cfg.run.workers} worker(s), into {out.resolve()}")
    phases = [[job for job in todo if job.ablation != OTHER], [job for job in todo if job.ablation == OTHER]]
    start = time.perf_counter()
    try:
        with open(journal, "a") as lines:
            for finished, result in enumerate(run_jobs(cfg.policy, evaluation.env, phases, cfg.run.workers,
                                                       out / VIDEO_DIR, recordings), 1):
                lines.write(json.dumps(result) + "\n")
                lines.flush()
                done[result_key(result)] = result
                if finished % 10 == 0 or finished == len(todo):
                    print(f"  {finished}/{len(todo)} episodes ({time.perf_counter() - start:.0f} s)", flush=True)
    except (RuntimeError, KeyboardInterrupt) as exc:
        reason = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"error: {exc}"
        print(f"mstactile: {reason}; {len(done)} finished episodes kept in {journal}; rerun the same command "
              "with --resume to continue", file=sys.stderr)
        return 130 if isinstance(exc, KeyboardInterrupt) else 1
    header = dict(policy=cfg.policy, policy_name=policy_name(cfg.policy), env=evaluation.env.to_dict(),
                  policy_tactile=policy_tactile(cfg.policy, evaluation.env.tactile),
                  seeds=list(cfg.seeds), episodes_per_object=cfg.episodes_per_object,
                  tactile_ablation=list(evaluation.ablations))
    results = build_results(header, evaluation.sets, [done[job.key] for job in evaluation.jobs])
    write_report(out, results)
    for s in results["sets"]:
        success = s["success"]
        role = f" ({s['role']})" if s["role"] else ""
        print(f"{s['name']}{role}: success {success['rate']:.0%} "
              f"[{success['low']:.0%}, {success['high']:.0%}] over {s['episodes']} episodes, "
              f"grasp reward {s['grasp_reward']:.0f}")
        for mode, ablated in s["tactile_ablation"].items():
            drop = ablated["drop"]
            print(f"  tactile inputs {mode}: success {ablated['success']['rate']:.0%}, drop {drop['difference']:+.0%} "
                  f"[{drop['low']:+.0%}, {drop['high']:+.0%}]")
    print(f"wrote results.json, results.md, {len(PLOTS)} plots and {len(results['videos'])} video(s) to "
          f"{out.resolve()} ({time.perf_counter() - start:.0f} s)")
    return 0
