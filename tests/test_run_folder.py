"""The run-folder helper and every stage's use of it: one wording, each status, --resume and
--overwrite excluding each other, a changed option refused by its name."""

import itertools
import json
import pickle
import re
from pathlib import Path

import pytest
import torch

from maniskill_tactile.cli.main import main
from maniskill_tactile.data import collect
from maniskill_tactile.data.shards import CONFIG_FILE, EPISODES_FILE
from maniskill_tactile.encoders import pretrain
from maniskill_tactile.encoders.checkpoint import ENCODER_FILE, TRAIN_STATE_FILE
from maniskill_tactile.evaluation import run as evaluation
from maniskill_tactile.evaluation.report import RESULTS_FILE
from maniskill_tactile.run_folder import DONE, EXCLUSIVE, FRESH, RESUMABLE, OtherOptions, RunFolder, build_config
from maniskill_tactile.train import stage as training
from maniskill_tactile.train.config import CHECKPOINT_FILE
from maniskill_tactile.train.policy import POLICY_FILE

BOX = "box:0.04x0.04x0.05"
STAGES = {"collect": collect.run_folder, "pretrain": pretrain.run_folder, "train": training.run_folder,
          "evaluate": evaluation.run_folder}


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def listing(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()} \
        if folder.exists() else {}


# ---------------------------------------------------------------- the helper, over every case
CASES = list(itertools.product(STAGES, ("empty", "missing", "theirs", "same", "other"), (FRESH, RESUMABLE, DONE),
                               (False, True), (False, True), (False, True)))


@pytest.mark.parametrize("stage,content,state,resume,overwrite,resume_done", CASES)
def test_every_stage_and_folder_gets_the_same_answer_in_the_same_words(stage, content, state, resume, overwrite,
                                                                      resume_done, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    folder = STAGES[stage](out)
    requested, kind = dict(seed=0, env=dict(tactile="V")), folder.stage
    if content != "missing":
        out.mkdir()
    if content == "theirs":
        (out / "notes.txt").write_text("keep")
    if content in ("same", "other"):
        (out / folder.record_files[0]).write_text(json.dumps(dict(requested, seed=1 if content == "other" else 0)))
        (out / "saved.bin").write_bytes(b"work")
    holds = content in ("same", "other")
    state = state if holds else FRESH  # a folder without the stage's record holds nothing of it
    before = listing(out)

    def ask(opening):
        return opening(requested, lambda: state, resume, overwrite, resume_done=resume_done)

    expected = None  # the error's words, or None where the run may start
    if resume and overwrite:
        expected = re.escape(EXCLUSIVE)
    elif overwrite:
        expected = f"--overwrite: '{out}' is not {kind}; refusing to delete it" if content == "theirs" else None
    elif state == DONE and not resume_done:
        expected = f"'{out}' holds {kind} that is finished; give another --out, or pass --overwrite to replace it"
    elif resume:
        if not holds:
            expected = f"--resume: '{out}' holds no {kind.split(' ', 1)[1]} to resume"
        elif content == "other" and state != FRESH:
            expected = (f"'{out}' holds {kind} made with other options \\(first difference: 'seed', 1 there, 0 asked\\); "
                        "pass --overwrite to replace it")
    elif content == "theirs":
        expected = f"'{out}' exists and is not {kind}; give another --out"
    elif holds:
        expected = (f"'{out}' holds {kind} made with other options \\(first difference: 'seed', 1 there, 0 asked\\)"
                    if content == "other" else f"'{out}' holds {kind}; pass --resume to continue it or --overwrite")
    if expected is not None:
        for opening in (folder.check, folder.open):
            with pytest.raises(ValueError, match=f"^{expected}") as error:
                ask(opening)
            assert "\n" not in str(error.value)
            assert listing(out) == before  # nothing half-made
        assert isinstance(error.value, OtherOptions) == ("other options" in expected)
        return
    assert ask(folder.check) == (state if resume else FRESH)
    assert listing(out) == before and out.exists() == (content != "missing")
    started_from = ask(folder.open)
    assert started_from == (state if resume else FRESH)
    kept = listing(out)
    assert json.loads(kept.pop(folder.record_files[0])) == requested
    continues = resume and state != FRESH
    assert kept == ({"saved.bin": b"work"} if continues else {})  # a fresh start keeps nothing of before
    assert ("has no checkpoint yet" in capsys.readouterr().out) == (resume and holds and state == FRESH)


def test_overwrite_refuses_a_folder_holding_the_working_directory(tmp_path, monkeypatch):
    folder = training.run_folder(tmp_path / "run")
    (tmp_path / "run" / "inside").mkdir(parents=True)
    (tmp_path / "run" / "run.json").write_text("{}")
    monkeypatch.chdir(tmp_path / "run" / "inside")
    with pytest.raises(ValueError, match="holds the working directory; refusing to delete it"):
        folder.open({}, lambda: RESUMABLE, False, True)
    assert (tmp_path / "run" / "run.json").is_file()


def test_an_output_folder_that_is_a_file_is_refused_by_name(tmp_path):
    (tmp_path / "file").write_text("")
    for make in STAGES.values():
        with pytest.raises(ValueError, match=re.escape(f"--out='{tmp_path / 'file'}' is a file, not a folder")):
            make(tmp_path / "file").check({}, lambda: FRESH, False, False)


def test_a_finished_collection_lives_in_meta_and_is_found_there(tmp_path):
    folder = collect.run_folder(tmp_path)
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / CONFIG_FILE).write_text("{}")
    assert folder.holds_run() and folder.record_path == tmp_path / "meta" / CONFIG_FILE


# ---------------------------------------------------------------- every stage's command line
@pytest.mark.parametrize("stage", ["collect", "pretrain", "train", "evaluate"])
def test_resume_and_overwrite_exclude_each_other_in_every_stage(stage, tmp_path, capsys):
    assert main([stage, "--out", str(tmp_path / "out"), "--resume", "--overwrite"]) == 2
    assert one_line_error(capsys) == f"mstactile: error: {EXCLUSIVE}"
    assert not (tmp_path / "out").exists()


def _stage_folder(stage: str, out: Path) -> list[str]:
    """A run of `stage` in `out` with seed 1 (its record and a save to continue from); -> the
    arguments that ask to resume it with seed 0."""
    out.mkdir()
    if stage == "collect":
        cfg = build_config(collect.CollectConfig, out=out, seed=1)
        (out / CONFIG_FILE).write_text(json.dumps(cfg.record()))
        return ["collect", "--out", str(out), "--resume"]
    if stage == "train":
        cfg = build_config(training.TrainConfig, out=out)
        record = cfg.record()
        record["loop"]["seed"] = 1
        (out / training.RUN_FILE).write_text(json.dumps(record))
        (out / CHECKPOINT_FILE).write_bytes(b"")
        return ["train", "--out", str(out), "--resume", "--device", "cpu"]
    cfg = build_config(evaluation.EvaluateConfig, out=out, sets=(BOX,))
    (out / "evaluation.json").write_text(json.dumps(evaluation.prepare(cfg).record() | {"seeds": [1]}))
    (out / evaluation.JOURNAL_FILE).write_text("")
    return ["evaluate", "--out", str(out), "--sets", BOX, "--resume"]


@pytest.mark.parametrize("stage,option", [("collect", "seed"), ("train", "loop.seed"), ("evaluate", "seeds")])
def test_a_changed_option_is_refused_naming_the_first_difference(stage, option, tmp_path, capsys):
    out = tmp_path / "out"
    args = _stage_folder(stage, out)
    before = listing(out)
    assert main(args) == 2
    err = one_line_error(capsys)
    kind = STAGES[stage](out).stage
    assert f"'{out}' holds {kind} made with other options (first difference: '{option}', " in err, err
    assert err.endswith("pass --overwrite to replace it"), err
    assert listing(out) == before
    assert main(args[:-1 if args[-1] == "--resume" else -3] + (["--device", "cpu"] if stage == "train" else [])) == 2
    assert f"(first difference: '{option}', " in one_line_error(capsys)


# ---------------------------------------------------------------- each stage's status
def test_collect_status(tmp_path):
    cfg = build_config(collect.CollectConfig, out=tmp_path / "ds", episodes=2)
    assert collect.status(cfg) == FRESH
    cfg.run.out.mkdir()
    (cfg.run.out / CONFIG_FILE).write_text(json.dumps(cfg.record()))
    assert collect.status(cfg) == RESUMABLE
    (cfg.run.out / "meta").mkdir()
    (cfg.run.out / CONFIG_FILE).rename(cfg.run.out / "meta" / CONFIG_FILE)
    (cfg.run.out / "meta" / "info.json").write_text("{}")
    (cfg.run.out / "meta" / EPISODES_FILE).write_text("{}\n{}\n")
    assert collect.status(cfg) == DONE
    with pytest.raises(OtherOptions, match="first difference: 'episodes', 2 there, 3 asked"):
        collect.status(build_config(collect.CollectConfig, out=cfg.run.out, episodes=3))
    with pytest.raises(OtherOptions, match="first difference: 'seed', 0 there, 4 asked"):
        collect.status(build_config(collect.CollectConfig, out=cfg.run.out, episodes=2, seed=4))


def test_pretrain_status(tmp_path):
    cfg = build_config(pretrain.PretrainConfig, out=tmp_path / "ck", steps=5)
    assert pretrain.status(cfg) == FRESH
    cfg.run.out.mkdir()
    (cfg.run.out / pretrain.CONFIG_FILE).write_text(json.dumps(cfg.record() | pretrain.content(cfg.run)))
    assert pretrain.status(cfg) == FRESH  # killed before its first checkpoint
    (cfg.run.out / TRAIN_STATE_FILE).write_bytes(b"")
    assert pretrain.status(cfg) == RESUMABLE
    (cfg.run.out / ENCODER_FILE).write_bytes(b"")
    (cfg.run.out / pretrain.REPORT_FILE).write_text("")
    assert pretrain.status(cfg) == DONE
    where_it_ran = build_config(pretrain.PretrainConfig, out=cfg.run.out, steps=5, device="cpu")
    assert pretrain.status(where_it_ran) == DONE
    with pytest.raises(OtherOptions, match="first difference: 'steps', 5 there, 6 asked"):
        pretrain.status(build_config(pretrain.PretrainConfig, out=cfg.run.out, steps=6))


def test_train_status(tmp_path):
    cfg = build_config(training.TrainConfig, out=tmp_path / "run")
    cfg.run.total_steps = 100
    assert training.status(cfg) == FRESH and training.trained_steps(cfg.run.out) is None
    cfg.run.out.mkdir()
    (cfg.run.out / training.RUN_FILE).write_text(json.dumps(cfg.record()))
    torch.save(dict(counters=dict(env_steps=40)), cfg.run.out / CHECKPOINT_FILE)
    assert training.status(cfg) == RESUMABLE and training.trained_steps(cfg.run.out) == 40
    torch.save(dict(counters=dict(env_steps=100)), cfg.run.out / CHECKPOINT_FILE)
    assert training.status(cfg) == RESUMABLE  # no policy written yet
    (cfg.run.out / training.POLICY_FOLDER).mkdir()
    (cfg.run.out / training.POLICY_FOLDER / POLICY_FILE).write_text("{}")
    assert training.status(cfg) == DONE and not training.wrote_fit_policy(cfg.run.out)
    cfg.run.total_steps = 200
    assert training.status(cfg) == RESUMABLE  # a larger budget continues it
    cfg.run.total_steps, cfg.loop.seed = 100, 3
    with pytest.raises(OtherOptions, match="first difference: 'loop.seed', 0 there, 3 asked"):
        training.status(cfg)
    cfg.run.total_steps = 200  # resumable, but of other options: refused as well
    with pytest.raises(OtherOptions, match="first difference: 'loop.seed', 0 there, 3 asked"):
        training.status(cfg)


def test_other_options_cross_process_boundaries_whole():
    """A run's refusal reaches the pipeline from a worker process or a Ray task by pickle."""
    error = OtherOptions("'out' holds a training run made with other options", "give another --out")
    copy = pickle.loads(pickle.dumps(error))
    assert type(copy) is OtherOptions and str(copy) == str(error) and copy.finding == error.finding


def test_evaluate_status(tmp_path):
    cfg = build_config(evaluation.EvaluateConfig, out=tmp_path / "eval", sets=(BOX,), episodes_per_object=2)
    assert evaluation.status(cfg) == FRESH
    cfg.run.out.mkdir()
    (cfg.run.out / "evaluation.json").write_text(json.dumps(evaluation.prepare(cfg).record()))
    (cfg.run.out / evaluation.JOURNAL_FILE).write_text("")
    assert evaluation.status(cfg) == RESUMABLE
    (cfg.run.out / RESULTS_FILE).write_text(json.dumps(dict(episodes_per_object=2, tactile_ablation=[])))
    assert evaluation.status(cfg) == DONE
    more = build_config(evaluation.EvaluateConfig, out=cfg.run.out, sets=(BOX,), episodes_per_object=3)
    assert evaluation.status(more) == RESUMABLE
    with pytest.raises(OtherOptions, match="first difference: 'seeds', \\[0\\] there, \\[1\\] asked"):
        evaluation.status(build_config(evaluation.EvaluateConfig, out=cfg.run.out, sets=(BOX,), episodes_per_object=2,
                                       seeds=(1,)))


def test_a_run_folder_names_its_stage_with_an_article():
    for make in STAGES.values():
        folder: RunFolder = make(Path("x"))
        assert folder.stage.split(" ", 1)[0] in ("a", "an")
