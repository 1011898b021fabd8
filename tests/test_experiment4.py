"""`mstactile experiment4`: a tiny pipeline run to its report, killed during training and
continued; the same runs through a local Ray instance; bad input."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from maniskill_tactile.config import check_all
from maniskill_tactile.pipeline import Experiment4Config, run_experiment4
from maniskill_tactile.objects.splits import load_split
from maniskill_tactile.pipeline.plan import PIPELINES_DIR, build_plan, find_preset, load_preset, objects_of_seed
from maniskill_tactile.evaluation.stats import wilson_interval
from maniskill_tactile.pipeline.report import FILES, build_summary, compare, markdown
from maniskill_tactile.train.policy import check_policy_folder

TRAIN_STEPS = 40
FIRST_RUN = "E_10_s0"
SETS = {"10": ["box:0.04x0.04x0.05", "cylinder:0.022x0.09"], "100": ["box:0.04x0.04x0.05", "box:0.05x0.035x0.05"]}
HELD_OUT = ["cylinder:0.025x0.08", "box:0.03x0.05x0.06"]
PRESET = {
    "description": "a pipeline of seconds per step, for tests",
    "env": {"episode_steps": 15},
    "collect": {"env": {"objects": SETS["10"] + SETS["100"][1:]}, "policy": "scripted:0.025", "episodes": 2,
                "workers": 1},
    "pretrain": {"steps": 10, "batch_size": 16, "eval_every": 5, "save_every": 5},
    "train": {"algorithm": "sac", "tactile": ["E", "V"], "object_sets": SETS, "seeds": [0], "steps": TRAIN_STEPS,
              "options": {"num_envs": 1, "demo_episodes": 1, "replay_capacity": 1000,
                          "loop": {"learning_starts": 10, "batch_size": 16, "checkpoint_every": 10, "log_every": 10},
                          "sac": {"hidden": [32, 32]}}},
    "evaluate": {"heldout": HELD_OUT, "episodes_per_object": 1, "seeds": [0], "workers": 1, "videos": 1},
}
RUNS = [f"{t}_{label}_s0" for label in SETS for t in ("E", "V")]


def write_preset(folder: Path, **changes) -> Path:
    path = folder / "preset.json"
    path.write_text(json.dumps(PRESET | changes))
    return path


def invocations(out: Path) -> list[dict[str, dict]]:
    """steps.jsonl cut into the pipeline's invocations (each starts with data/train)."""
    calls = []
    for line in (out / "steps.jsonl").read_text().splitlines():
        record = json.loads(line)
        if record["step"] == "data/train":
            calls.append({})
        calls[-1][record["step"]] = record
    return calls


def env_steps(run_folder: Path) -> int:
    return torch.load(run_folder / "checkpoint.pt", weights_only=False)["counters"]["env_steps"]


def kill_during_first_training(preset: Path, out: Path, timeout_s: float = 600) -> int:
    """Start the pipeline in a process group, SIGKILL it all once the first run has a checkpoint
    short of its budget; returns that checkpoint's env steps."""
    code = (f"from pathlib import Path; from maniskill_tactile.pipeline import Experiment4Config, run_experiment4; "
            f"run_experiment4(Experiment4Config(preset={str(preset)!r}, out=Path({str(out)!r}), dispatch='inline'))")
    process = subprocess.Popen([sys.executable, "-c", code], start_new_session=True, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, env=os.environ | {"HF_HUB_OFFLINE": "1"})
    checkpoint = out / "train" / FIRST_RUN / "checkpoint.pt"
    deadline = time.monotonic() + timeout_s
    try:
        while not checkpoint.is_file():
            assert process.poll() is None, f"the pipeline exited with {process.returncode} before training"
            assert time.monotonic() < deadline, "no training checkpoint in time"
            time.sleep(0.05)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    return env_steps(checkpoint.parent)


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("experiment4")
    preset, out = write_preset(folder), folder / "run"
    killed_at = kill_during_first_training(preset, out)
    code = run_experiment4(Experiment4Config(preset=str(preset), out=out, dispatch="inline"))
    return folder, out, killed_at, code


def test_killed_during_training_it_continues_to_the_report(killed_and_resumed):
    _, out, killed_at, code = killed_and_resumed
    assert code == 0
    assert 0 < killed_at < TRAIN_STEPS, "the kill did not land during training"
    first, second = invocations(out)
    assert [first[s]["action"] for s in ("data/train", "encoder")] == ["started", "started"]
    assert f"eval/{FIRST_RUN}" not in first
    assert [second[s]["action"] for s in ("data/train", "encoder")] == ["skipped", "skipped"]
    assert second[f"train/{FIRST_RUN}"]["action"] == "resumed"
    assert second[f"train/{FIRST_RUN}"]["from_step"] == killed_at
    for name in RUNS:
        assert env_steps(out / "train" / name) == TRAIN_STEPS
        assert (out / "eval" / name / "results.json").is_file()
    for name in FILES:
        assert (out / "report" / name).stat().st_size > 0
    summary = json.loads((out / "report" / "summary.json").read_text())
    assert [r["name"] for r in summary["runs"]] == RUNS
    assert summary["baseline"]["policy"] == PRESET["collect"]["policy"]  # on the runs' held-out episodes
    assert summary["baseline"]["success"]["episodes"] == len(HELD_OUT)
    assert {(c["tactile"], c["objects"], c["role"]) for c in summary["cells"]} == \
        {(t, label, role) for t in ("E", "V") for label in SETS for role in ("seen", "held-out")}
    held_out = [c for c in summary["cells"] if c["role"] == "held-out"]
    assert all(c["episodes"] == len(HELD_OUT) for c in held_out)
    assert summary["verdict"] in ("agree", "disagree", "inconclusive")
    report = (out / "report" / "report.md").read_text()
    assert f"This run {'is inconclusive' if summary['verdict'] == 'inconclusive' else summary['verdict'] + 's'}" in report
    assert "| E | 10 |" in report and "| V | 100 |" in report


def test_a_finished_pipeline_reruns_nothing(killed_and_resumed):
    folder, out, _, _ = killed_and_resumed
    assert run_experiment4(Experiment4Config(preset=str(folder / "preset.json"), out=out, dispatch="inline")) == 0
    last = invocations(out)[-1]
    assert {record["action"] for record in last.values()} == {"skipped"}
    assert len(last) == 3 + 2 * len(RUNS)  # data, encoder, the baseline, then train + eval a run


def test_a_copied_pipeline_folder_reruns_nothing_and_uses_its_own_encoder(killed_and_resumed, tmp_path):
    """A run folder copied elsewhere (or moved: the copy's policies were saved in the original)
    is the same run: nothing reruns, and each policy reads the copy's encoder."""
    folder, out, _, _ = killed_and_resumed
    copy = tmp_path / "elsewhere" / "run"
    shutil.copytree(out, copy)
    assert run_experiment4(Experiment4Config(preset=str(folder / "preset.json"), out=copy, dispatch="inline")) == 0
    assert {record["action"] for record in invocations(copy)[-1].values()} == {"skipped"}
    for name in RUNS:
        assert check_policy_folder(copy / "train" / name / "policy")["encoder"] == (copy / "encoder").resolve()


def test_a_policy_reads_only_the_encoder_it_was_trained_on(killed_and_resumed, tmp_path):
    """Its folder moved alone, a policy reads the encoder where it lay; an encoder of other weights
    at its place from the policy is passed over, and with none of its weights anywhere it is refused."""
    _, out, _, _ = killed_and_resumed
    moved = tmp_path / "a" / "b" / "c" / "policy"
    shutil.copytree(out / "train" / FIRST_RUN / "policy", moved)
    assert check_policy_folder(moved)["encoder"] == (out / "encoder").resolve()
    record = json.loads((moved / "policy.json").read_text())
    other = (moved / record["encoder_from_policy"]).resolve()
    other.mkdir(parents=True)
    (other / "encoder.pt").write_bytes((out / "encoder" / "encoder.pt").read_bytes() + b"other weights")
    assert check_policy_folder(moved)["encoder"] == (out / "encoder").resolve()
    (moved / "policy.json").write_text(json.dumps(record | {"encoder": str(tmp_path / "gone")}))
    with pytest.raises(ValueError, match=r"holds no encoder checkpoint of its weights \(moved or deleted\?\)"):
        check_policy_folder(moved)


def test_a_finished_step_made_with_other_options_is_refused(killed_and_resumed, tmp_path):
    _, out, _, _ = killed_and_resumed
    preset = write_preset(tmp_path, pretrain=PRESET["pretrain"] | {"steps": 11})
    with pytest.raises(ValueError, match=r"step encoder: .* holds an encoder pretraining made with other options "
                                         r"\(first difference: 'steps', 10 there, 11 asked\); give another --out"):
        run_experiment4(Experiment4Config(preset=str(preset), out=out, dispatch="inline"))


def test_ray_dispatch_gives_the_same_report_files(killed_and_resumed):
    """Two train + evaluate runs (the uninterrupted '100' ones) through a local Ray instance, on
    the finished data and encoder of the inline pipeline."""
    pytest.importorskip("ray")
    folder, inline, _, _ = killed_and_resumed
    (folder / "ray").mkdir()
    preset = write_preset(folder / "ray", train=PRESET["train"] | {"object_sets": {"100": SETS["100"]}})
    out = folder / "ray" / "run"
    for step in ("data", "encoder"):
        shutil.copytree(inline / step, out / step)
    assert run_experiment4(Experiment4Config(preset=str(preset), out=out, dispatch="ray", workers=2)) == 0
    steps = invocations(out)[-1]
    assert [steps[s]["action"] for s in ("data/train", "encoder")] == ["skipped", "skipped"]
    ray_runs = ["E_100_s0", "V_100_s0"]
    assert {steps[f"train/{r}"]["action"] for r in ray_runs} == {"started"}
    assert sorted(p.name for p in (out / "report").iterdir()) == sorted(p.name for p in (inline / "report").iterdir())
    for name in ray_runs:
        assert sorted(p.name for p in (out / "eval" / name).iterdir()) == \
            sorted(p.name for p in (inline / "eval" / name).iterdir())
        ours, theirs = (json.loads((o / "eval" / name / "results.json").read_text()) for o in (out, inline))
        assert [(s["name"], s["role"], s["episodes"]) for s in ours["sets"]] == \
            [(s["name"], s["role"], s["episodes"]) for s in theirs["sets"]]
        # the same seeded run wherever it runs: the same episodes, to the float
        ours, theirs = ([json.loads(line) for line in (o / "eval" / name / "episodes.jsonl").read_text().splitlines()]
                        for o in (out, inline))
        key = lambda e: (e["set"], e["index"], e["ablation"])  # noqa: E731  (the journal's order is the workers')
        assert [(e["object"], e["success"], e["episode_return"]) for e in sorted(ours, key=key)] == \
            [(e["object"], e["success"], pytest.approx(e["episode_return"], rel=1e-6)) for e in sorted(theirs, key=key)]
        assert env_steps(out / "train" / name) == TRAIN_STEPS


@pytest.mark.parametrize("dispatch", ["ray", "processes"])
def test_a_refused_run_comes_back_as_its_one_line(killed_and_resumed, tmp_path, capsys, dispatch):
    """A run refused for other options (its finished training had other SAC sizes) comes back from
    a Ray task or a worker process as its own one-line error, without a remote traceback."""
    if dispatch == "ray":
        pytest.importorskip("ray")
    _, out, _, _ = killed_and_resumed
    options = PRESET["train"]["options"] | {"sac": {"hidden": [16, 16]}}
    preset = write_preset(tmp_path, train=PRESET["train"] | {"object_sets": {"10": SETS["10"]}, "tactile": ["E"],
                                                             "options": options})
    assert run_experiment4(Experiment4Config(preset=str(preset), out=out, dispatch=dispatch)) == 1
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("mstactile: error:")]
    assert len(errors) == 2, errors
    assert errors[0].startswith(f"mstactile: error: run {FIRST_RUN}: step train/{FIRST_RUN}: ")
    assert "made with other options (first difference: 'sac.hidden'" in errors[0]
    assert errors[1].startswith(f"mstactile: error: 1 run(s) failed ({FIRST_RUN})")


class _Unpicklable(RuntimeError):
    def __reduce__(self):
        raise TypeError("this error does not pickle")


class _Unrebuildable(RuntimeError):
    """Pickles, but does not unpickle: its exception arguments are not its __init__'s."""

    def __init__(self, finding: str, remedy: str):
        super().__init__(f"{finding}; {remedy}")


def _fail_or_double(item: int) -> int:
    if item == 1:
        raise _Unpicklable("Bad: 1 holds other options")
    if item == 2:
        raise ValueError("Bad: 2 is refused")
    if item == 4:
        raise _Unrebuildable("Bad: 4 holds other options", "give another --out")
    return 2 * item


def test_a_ray_task_comes_back_as_its_result_or_its_exception():
    """Each task's result, its own exception (it pickles), or, for one that does not pickle, its
    last line: what the pipeline prints for a failed run either way."""
    ray = pytest.importorskip("ray")
    from maniskill_tactile.pipeline.dispatch import ray_tasks

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # Ray's workers cannot import a test module
    ray.init(num_cpus=1, include_dashboard=False)
    try:
        results = dict(ray_tasks(_fail_or_double, [0, 1, 2, 3, 4], 1))
    finally:
        ray.shutdown()
    assert {k: v for k, v in results.items() if k in (0, 3)} == {0: 0, 3: 6}
    assert type(results[2]) is ValueError and str(results[2]) == "Bad: 2 is refused"
    for item, message in ((1, "Bad: 1 holds other options"), (4, "Bad: 4 holds other options; give another --out")):
        assert type(results[item]) is RuntimeError and str(results[item]).endswith(message), results[item]
        assert "\n" not in str(results[item])


@pytest.mark.parametrize("changes, message", [
    (dict(preset="no_such_preset"),
     "--preset='no_such_preset' is not allowed; presets: medium, paper, quick, small, tiny, zoo"),
    (dict(dispatch="slurm"), "--dispatch='slurm' is not allowed; allowed: ray, processes, inline"),
    (dict(workers=0), "--workers=0 is not allowed"),
    (dict(ray_address="bogus"), "--ray-address='bogus' is not allowed"),
    (dict(ray_address="10.0.0.1:6379", dispatch="inline"), "--ray-address='10.0.0.1:6379' is not allowed"),
])
def test_bad_input_is_one_line(tmp_path, changes, message):
    with pytest.raises(ValueError) as error:
        run_experiment4(Experiment4Config(out=tmp_path / "run", **changes))
    assert str(error.value).startswith(message) and "\n" not in str(error.value)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("path", sorted(PIPELINES_DIR.glob("*.json")), ids=lambda path: path.stem)
def test_no_shipped_preset_description_gives_a_wall_time(path):
    """The code and the machine make a wall time stale; the measured ones are in bench/results/."""
    description = load_preset(path)["description"]
    assert not re.search(r"\d\s*(min|minutes|hours?|h|s|seconds)\b", description), description


@pytest.mark.parametrize("name", ["quick", "tiny", "small", "medium", "paper"])
def test_every_shipped_preset_builds_its_checked_plan(name, tmp_path):
    """Each shipped pipeline preset names only options that exist, with allowed values (what the
    train stage checks before it runs), for every run of its grid."""
    plan = build_plan(load_preset(find_preset(name)), tmp_path / name, "cpu", progress=False)
    assert {run.tactile for run in plan.runs} == {"E", "V"}
    assert {run.objects_label for run in plan.runs} == ({"10"} if name == "tiny" else {"10", "100"})
    for run in plan.runs:
        check_all(run.train)
        assert run.train.encoder == (tmp_path / name / "encoder").resolve()
        assert ({"sac", "mpo"} - {run.train.algorithm}).isdisjoint(run.train.record())  # its algorithm's alone



def test_the_medium_preset_follows_the_papers_experiment_4():
    """Image + proprioception + tactile (no pose, no one-hot), a 10-object set drawn per seed,
    at least 3 training seeds per cell, at least 100 held-out episodes over at least 50 objects."""
    plan = build_plan(load_preset(find_preset("medium")), Path("/tmp/medium"), "cpu", progress=False)
    for run in plan.runs:
        assert run.train.encoder is not None and not run.train.object_pose_input
        assert run.train.env.frame_stack == 5
    cells = {(r.tactile, r.objects_label): [] for r in plan.runs}
    for run in plan.runs:
        cells[(run.tactile, run.objects_label)].append(run)
    assert all(len(runs) >= 3 for runs in cells.values())
    tens = {r.seed: r.train.env.object_ids for r in plan.runs if r.objects_label == "10"}
    assert len(set(tens.values())) == len(tens) and all(len(o) == 10 for o in tens.values())
    heldout = [o for s in plan.runs[0].evaluate.sets if s != "seen" for o in load_split(s).objects]
    assert len(set(heldout)) >= 50 and len(heldout) * plan.runs[0].evaluate.episodes_per_object >= 100


@pytest.mark.parametrize("changes, message", [
    (dict(evaluate=PRESET["evaluate"] | {"heldout": [SETS["10"][0]]}),
     "'evaluate': heldout shares 1 object(s) with the training or pretraining objects: box:0.04x0.04x0.05"),
    (dict(collect_heldout=PRESET["collect"] | {"env": {"objects": [HELD_OUT[0], SETS["10"][1]]}}),
     "'collect_heldout': heldout shares 1 object(s) with the pretraining objects: cylinder:0.022x0.09"),
    (dict(pretrain={"out": "elsewhere"}), "preset section 'pretrain' sets 'out', which the pipeline sets itself"),
    (dict(train=PRESET["train"] | {"steps": 0}), "steps for object set '10' is 0"),
    (dict(extra={}), "has the key 'extra'"),
    # each stage's own checks, before the first step: these once ran the collection and the pretraining first
    (dict(collect=PRESET["collect"] | {"episodes": 0}), "--episodes=0 is not allowed"),
    (dict(pretrain=PRESET["pretrain"] | {"learning_rate": 0}), "--learning-rate=0.0 is not allowed"),
    (dict(train=PRESET["train"] | {"algorithm": "ppo"}), "--algorithm='ppo' is not allowed"),
    (dict(train=PRESET["train"] | {"options": PRESET["train"]["options"] | {"mpo": {"hidden": [256, 256, 512]}}}),
     "preset section 'train.options': mpo.hidden is an option of mpo, not allowed with algorithm sac; "
     "allowed: the sac.* options"),
    (dict(train=PRESET["train"] | {"algorithm": "mpo"}),
     "preset section 'train.options': sac.hidden is an option of sac, not allowed with algorithm mpo"),
    (dict(train=PRESET["train"] | {"options": PRESET["train"]["options"] | {"loop": {"batch_size": 0}}}),
     "--batch-size=0 is not allowed"),
    (dict(evaluate=PRESET["evaluate"] | {"heldout": ["teapot"]}), "unknown split or object 'teapot'"),
    (dict(evaluate=PRESET["evaluate"] | {"seeds": [5000]}), "seed 5000 is not allowed"),
    (dict(evaluate=PRESET["evaluate"] | {"workers": 0}), "--workers=0 is not allowed"),
])
def test_bad_preset_is_one_line(tmp_path, changes, message):
    with pytest.raises(ValueError) as error:
        run_experiment4(Experiment4Config(preset=str(write_preset(tmp_path, **changes)), out=tmp_path / "run"))
    assert message in str(error.value) and "\n" not in str(error.value)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("seed", range(0, 400, 7))
def test_a_sampled_object_set_is_a_function_of_the_seed_and_disjoint_from_the_held_out_objects(seed):
    sample = {"sample": 10, "from": ["train100"]}
    drawn = objects_of_seed(sample, seed)
    assert drawn == objects_of_seed(dict(sample), seed)  # the same draw in any process
    assert len(set(drawn)) == 10 and set(drawn) <= set(load_split("train100").objects)
    assert not set(drawn) & set(load_split("heldout").objects)
    assert drawn != objects_of_seed(sample, seed + 1)


def test_each_training_seed_trains_on_its_own_sample_recorded_in_its_run(tmp_path):
    train = PRESET["train"] | {"object_sets": {"10": {"sample": 2, "from": ["train100"]}, "100": SETS["100"]},
                               "seeds": [0, 1, 2]}
    plan = build_plan(load_preset(write_preset(tmp_path, train=train)), tmp_path / "run", "cpu", progress=False)
    sampled = {run.seed: run.train.env.object_ids for run in plan.runs if run.objects_label == "10"}
    assert len(set(sampled.values())) == 3 and all(len(o) == 2 for o in sampled.values())
    assert all(run.train.record()["env"]["objects"] == list(sampled[run.seed]) for run in plan.runs
               if run.objects_label == "10")
    assert {run.train.env.object_ids for run in plan.runs if run.objects_label == "100"} == {tuple(SETS["100"])}


@pytest.mark.parametrize("object_set, seeds, message", [
    ({"sample": 3, "from": SETS["10"]}, [0], "sample 3 is not allowed; it must be an integer in [1, 2]"),
    ({"sample": 1, "from": SETS["10"]}, [0, 1, 2], "3 seeds ask for more distinct samples of 1 than the 2 objects allow"),
    ({"sample": 1}, [0], "it must be a list of object ids and split names, or"),
])
def test_a_sample_that_cannot_be_drawn_is_one_line(object_set, seeds, message, tmp_path):
    train = PRESET["train"] | {"object_sets": {"10": object_set, "100": SETS["100"]}, "seeds": seeds}
    with pytest.raises(ValueError) as error:
        run_experiment4(Experiment4Config(preset=str(write_preset(tmp_path, train=train)), out=tmp_path / "run"))
    assert message in str(error.value) and "\n" not in str(error.value)
    assert not (tmp_path / "run").exists()


def _rate(successes: int, episodes: int) -> dict:
    low, high = wilson_interval(successes, episodes)
    return dict(rate=successes / episodes, low=low, high=high, successes=successes, episodes=episodes)


@pytest.mark.parametrize("kept,reference,verdict", [
    ((0, 30), (0, 30), "inconclusive"),  # staying at 0%: nothing was kept
    ((95, 100), (96, 100), "agree"),
    ((2, 30), (27, 30), "disagree"),
    ((10, 30), (15, 30), "inconclusive"),
])
def test_a_stays_claim_needs_a_level_to_keep(kept, reference, verdict):
    assert compare("stays", _rate(*kept), _rate(*reference))["verdict"] == verdict


@pytest.mark.parametrize("a,b,verdict", [((20, 30), (5, 30), "agree"), ((5, 30), (20, 30), "disagree"),
                                         ((0, 30), (0, 30), "inconclusive"), ((12, 30), (10, 30), "inconclusive")])
def test_an_above_claim_needs_its_interval_above_0(a, b, verdict):
    assert compare("above", _rate(*a), _rate(*b))["verdict"] == verdict


def _results(role_successes: dict[str, tuple[int, int]]) -> dict:
    """An evaluation's results.json with these (successes, episodes) per role, one set a role."""
    return {"sets": [dict(name=role, role=role, episodes=n, success=_rate(k, n) | {"method": "Wilson"})
                     for role, (k, n) in role_successes.items()]}


def test_the_report_gives_the_fit_against_rl_and_the_detectable_v_minus_e_difference():
    runs = [dict(name=f"{t}_{label}_s{seed}", tactile=t, objects=label, seed=seed, env_steps=100,
                 results=_results({"seen": (5, 10), "held-out": (60 if t == "V" else 40, 100)}),
                 fit_results=_results({"held-out": (20, 100)}))
            for t in ("E", "V") for label in ("10", "100") for seed in (0, 1, 2)]
    summary = build_summary("test", runs)
    rows = {(r["tactile"], r["objects"]): r for r in summary["fit_versus_rl"]}
    assert rows[("V", "10")]["fit_alone"]["rate"] == pytest.approx(0.2)
    assert rows[("V", "10")]["after_rl"]["rate"] == pytest.approx(0.6)
    assert rows[("V", "10")]["rl_minus_fit"]["verdict"] == "agree"
    detectable = summary["detectable_v_minus_e"]["10"]
    assert 0.05 < detectable < 0.2  # 300 episodes a cell at 40-60%: about 11 points
    text = markdown(summary, [])
    assert "fit alone" in text and f"{detectable:.0%} with 10 training objects" in text


@pytest.mark.parametrize("successes, episodes", [(10, 30), (50, 100), (3, 100), (90, 100)])
@pytest.mark.parametrize("runs", [2, 3, 5])
def test_a_cell_of_runs_that_agree_keeps_their_sampling_error(successes, episodes, runs):
    """Runs that happen to give the same rate: the pooled interval is about Wilson's over all
    their episodes, not of zero width (as resampling whole runs alone would give)."""
    from maniskill_tactile.pipeline.report import cell

    pooled = cell([_rate(successes, episodes)] * runs)
    low, high = wilson_interval(successes * runs, episodes * runs)
    assert pooled["low"] < successes / episodes < pooled["high"]
    assert 0.6 < (pooled["high"] - pooled["low"]) / (high - low) < 1.4
