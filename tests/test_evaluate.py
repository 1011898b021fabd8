"""`mstactile evaluate` (run_evaluate, as the CLI calls it): intervals, baselines on real envs,
the held-out refusal, bad input, workers and resuming."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from maniskill_tactile.config import EnvConfig
from maniskill_tactile.data.collect import CollectConfig, run_collect
from maniskill_tactile.evaluation import EvaluateConfig, run_evaluate
from maniskill_tactile.evaluation.report import PLOTS, plot_success_comparison
from maniskill_tactile.evaluation.run import JOURNAL_FILE, read_journal
from maniskill_tactile.evaluation.stats import Z_95, bootstrap_groups, wilson_interval
from maniskill_tactile.evaluation.video import TactilePanel, video_frames
from maniskill_tactile.objects import splits
from maniskill_tactile.run_folder import build_config
from maniskill_tactile.sensors.zoo import sensor

BOXES = ["box:0.04x0.04x0.05", "box:0.03x0.06x0.04"]
CYLINDERS = ["cylinder:0.022x0.09", "cylinder:0.02x0.07"]
REPORT_FILES = ["evaluation.json", JOURNAL_FILE, "results.json", "results.md", *PLOTS]


# ---------------------------------------------------------------- statistics
def test_wilson_interval_known_values_and_edges():
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(0, 10) == (0.0, pytest.approx(0.2775, abs=1e-4))
    assert wilson_interval(10, 10) == (pytest.approx(0.7225, abs=1e-4), 1.0)
    # the bounds are where the score test |p - p0| / sqrt(p0 (1 - p0) / n) reaches z
    low, high = wilson_interval(81, 263)
    for bound in (low, high):
        assert abs(81 / 263 - bound) / math.sqrt(bound * (1 - bound) / 263) == pytest.approx(Z_95)
    with pytest.raises(ValueError, match="trials=0"):
        wilson_interval(0, 0)


@pytest.mark.parametrize("seeds", [2, 3, 5])
@pytest.mark.parametrize("successes", [3, 10, 20])
def test_the_bootstrap_over_seeds_keeps_each_seeds_sampling_error(seeds, successes):
    """Seeds that happen to agree: about Wilson's interval over all their episodes, not of zero
    width (as resampling whole seeds alone gives); seeds that disagree widen it."""
    agree = [[True] * successes + [False] * (40 - successes)] * seeds
    low, high = bootstrap_groups(agree)
    wilson = wilson_interval(successes * seeds, 40 * seeds)
    assert low < successes / 40 < high and 0.6 < (high - low) / (wilson[1] - wilson[0]) < 1.4
    spread = [[True] * 40, [False] * 40] * (seeds // 2) + [[True] * 20 + [False] * 20] * (seeds % 2)
    low_spread, high_spread = bootstrap_groups(spread)
    assert high_spread - low_spread > high - low


def test_video_frame_lights_the_pressed_taxel():
    fields = np.zeros((3, 2, 50, 3), np.float32)
    fields[1, 0, 7] = (0, 2.0, 0)  # left finger, inner pad, row 2, centre column
    paper = sensor("paper")
    frames = video_frames(np.zeros((3, 64, 64, 3), np.uint8), fields, paper)
    assert len(frames) == 3 and frames[0].shape == (256, 576, 3)
    x, y = TactilePanel(paper).centres[7].astype(int) + (256, 0)  # that taxel's cell of the left panel
    assert frames[1][y, x].sum() > 3 * frames[0][y, x].sum() + 100
    x, y = TactilePanel(paper).centres[8].astype(int) + (256, 0)  # its neighbour in the row stays dark
    assert frames[1][y, x].sum() == frames[0][y, x].sum()


# ---------------------------------------------------------------- real evaluations
@pytest.fixture(scope="module")
def two_sets(tmp_path_factory):
    """Splits 'boxes' and 'cylinders' of two objects each, beside the real ones."""
    folder = tmp_path_factory.mktemp("splits")
    for path in splits.splits_dir().glob("*.json"):
        (folder / path.name).write_text(path.read_text())
    for name, objects in (("boxes", BOXES), ("cylinders", CYLINDERS)):
        (folder / f"{name}.json").write_text(splits.Split(name, "test", 0, tuple(objects), ()).to_json())
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MSTACTILE_SPLITS_DIR", str(folder))
        yield ("boxes", "cylinders")


def evaluate(out: Path, policy: str, sets, workers: int = 1, **options) -> dict:
    cfg = build_config(EvaluateConfig, out=out, workers=workers, policy=policy, sets=tuple(sets), episodes_per_object=1,
                       videos=1, env=EnvConfig(episode_steps=40), **options)
    assert run_evaluate(cfg) == 0
    return json.loads((out / "results.json").read_text())


@pytest.fixture(scope="module")
def baselines(two_sets, tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    return root, {policy: evaluate(root / policy, policy, two_sets) for policy in ("scripted", "random")}


def test_baselines_write_every_report_file_with_sensible_numbers(baselines):
    root, results = baselines
    for policy, result in results.items():
        assert all((root / policy / name).is_file() for name in REPORT_FILES)
        assert [s["name"] for s in result["sets"]] == ["boxes", "cylinders"]
        for s in result["sets"]:
            assert s["episodes"] == 2 and s["objects"] == 2 and len(s["per_object"]) == 2
            assert 0 <= s["success"]["low"] <= s["success"]["rate"] <= s["success"]["high"] <= 1
            assert s["success"]["method"] == "Wilson"
            assert 0 <= s["grasp_reward"] <= 1000
            assert set(s["reward_terms"]) == {"touch", "approach", "force", "penalty", "grasp_reward"}
            assert all(o["grasp_candidates"] > 0 for o in s["per_object"])
        (video,) = result["videos"]  # the first episode: the first box
        assert video.startswith("videos/boxes_") and (root / policy / video).stat().st_size > 10_000
        assert "| boxes |" in (root / policy / "results.md").read_text()
    boxes = {policy: result["sets"][0] for policy, result in results.items()}
    assert boxes["scripted"]["success"]["rate"] > boxes["random"]["success"]["rate"]
    assert boxes["scripted"]["grasp_reward"] > boxes["random"]["grasp_reward"]
    assert boxes["scripted"]["reward_terms"]["touch"] > boxes["random"]["reward_terms"]["touch"]
    plot_success_comparison([root / p / "results.json" for p in results], root / "comparison.png")
    assert (root / "comparison.png").stat().st_size > 5_000


def test_two_workers_give_the_results_of_one(baselines, two_sets, tmp_path):
    root, results = baselines
    assert evaluate(tmp_path / "two", "scripted", two_sets, workers=2) == results["scripted"]
    assert read_journal(tmp_path / "two" / JOURNAL_FILE) == read_journal(root / "scripted" / JOURNAL_FILE)


def test_a_cut_journal_is_continued(baselines, two_sets, tmp_path):
    root, results = baselines
    out = tmp_path / "resumed"
    out.mkdir()
    (out / "evaluation.json").write_text((root / "scripted" / "evaluation.json").read_text())
    lines = (root / "scripted" / JOURNAL_FILE).read_text().splitlines(keepends=True)
    (out / JOURNAL_FILE).write_text("".join(lines[:3]) + lines[3][:40])  # a kill in the middle of a line
    assert evaluate(out, "scripted", two_sets, resume=True) == results["scripted"]
    assert len((out / JOURNAL_FILE).read_text().splitlines()) == 4


# ---------------------------------------------------------------- checkpoints and bad input
def write_checkpoint(folder: Path, train_objects: list[str]) -> Path:
    folder.mkdir(parents=True)
    record = dict(algorithm="sac", env=EnvConfig(objects=("train10",), tactile="V").to_dict(), encoder=None,
                  train_objects=train_objects)
    (folder / "policy.json").write_text(json.dumps(record))
    return folder


def test_held_out_set_sharing_training_objects_is_refused(tmp_path):
    shared = splits.load_split("heldout").objects[3]
    checkpoint = write_checkpoint(tmp_path / "ckpt", [*splits.load_split("train10").objects, shared])
    cfg = build_config(EvaluateConfig, out=tmp_path / "out", policy=f"checkpoint:{checkpoint}", sets=("seen", "heldout"))
    with pytest.raises(ValueError, match=f"'heldout' is held out but shares 1 object\\(s\\) .*: {shared}$"):
        run_evaluate(cfg)
    assert not (tmp_path / "out").exists()


def test_checkpoint_env_options_come_from_its_training(tmp_path):
    checkpoint = write_checkpoint(tmp_path / "ckpt", list(splits.load_split("train10").objects))
    cfg = build_config(EvaluateConfig, policy=f"checkpoint:{checkpoint}", sets=("seen",), out=tmp_path / "out",
                       env=EnvConfig(tactile="E", taxel_count=5))
    with pytest.raises(ValueError, match="--taxel-count is not allowed with a checkpoint policy"):
        run_evaluate(cfg)


@pytest.mark.parametrize("options, message", [
    (dict(policy="greedy"), "unknown policy 'greedy'"),
    (dict(policy="scripted:wide"), "policy 'scripted:wide' is not allowed"),
    (dict(policy="scripted:inf"), "policy 'scripted:inf' is not allowed"),
    (dict(policy="scripted:nan"), "policy 'scripted:nan' is not allowed"),
    (dict(policy="random:1"), "'random' takes no argument"),
    (dict(policy="checkpoint:{tmp}"), "policy.json' does not exist"),
    (dict(sets=("no_such_split",)), "unknown split or object 'no_such_split'"),
    (dict(sets=("seen",)), "set 'seen' .* needs a checkpoint:DIR policy"),
    (dict(sets=()), "sets=\\(\\) is not allowed"),
    (dict(episodes_per_object=0), "--episodes-per-object=0 is not allowed"),
    (dict(workers=0), "--workers=0 is not allowed"),
    (dict(seeds=(1000,)), "seed 1000 is not allowed"),
    (dict(protocol="nonesuch"), "--protocol='nonesuch' is not a protocol file; protocols: baselines, "),
    (dict(env=EnvConfig(objects=("train100",))), "--objects=\\['train100'\\] is not allowed for evaluate"),
])
def test_bad_input_is_one_line_and_writes_nothing(options, message, tmp_path):
    options = {k: v.format(tmp=tmp_path) if isinstance(v, str) else v for k, v in options.items()}
    with pytest.raises(ValueError, match=message) as info:
        run_evaluate(build_config(EvaluateConfig, **{"sets": BOXES, "out": tmp_path / "out", **options}))
    assert "\n" not in str(info.value)
    assert not (tmp_path / "out").exists()


FULL_RECORD = dict(agent={}, obs_dim=10, action_low=[-1.0] * 8, action_high=[1.0] * 8)


@pytest.mark.parametrize("change, weights, message", [
    (dict(), False, "has no agent.pt \\(its weights\\) beside its policy.json"),
    (dict(FULL_RECORD, algorithm="ppo"), True, "algorithm 'ppo' is not one of sac, mpo"),
    (dict(), True, "its policy.json lacks the key 'agent'"),
    (dict(FULL_RECORD, encoder="/moved/encoder"), True,
     "the encoder '/moved/encoder', which holds no encoder checkpoint of its weights"),
])
@pytest.mark.parametrize("stage", ["evaluate", "collect"])
def test_a_broken_trained_policy_folder_is_refused_before_anything_is_written(stage, change, weights, message,
                                                                            tmp_path):
    """Once found only in a worker, after a collection had replaced its dataset (--overwrite)."""
    checkpoint = write_checkpoint(tmp_path / "ckpt", list(BOXES))
    record = json.loads((checkpoint / "policy.json").read_text()) | change
    (checkpoint / "policy.json").write_text(json.dumps(record))
    if weights:
        (checkpoint / "agent.pt").write_bytes(b"weights")
    with pytest.raises(ValueError, match=message) as info:
        if stage == "evaluate":
            run_evaluate(build_config(EvaluateConfig, out=tmp_path / "out", policy=f"checkpoint:{checkpoint}", sets=BOXES))
        else:
            run_collect(build_config(CollectConfig, policy=f"checkpoint:{checkpoint}", out=tmp_path / "out",
                                      env=EnvConfig.from_dict(record["env"])))
    assert "\n" not in str(info.value) and not (tmp_path / "out").exists()


def test_out_holding_another_evaluation_is_refused(baselines, two_sets):
    root, _ = baselines
    with pytest.raises(ValueError, match=r"holds an evaluation made with other options \(first difference: 'policy', "):
        run_evaluate(build_config(EvaluateConfig, out=root / "scripted", policy="scripted:0.02", sets=two_sets,
                                  env=EnvConfig(episode_steps=40)))


def test_a_protocol_sets_the_sets_episodes_and_seeds():
    from maniskill_tactile.evaluation.run import apply_protocol

    cfg = apply_protocol(build_config(EvaluateConfig, protocol="generalization"))
    assert (cfg.sets, cfg.episodes_per_object, cfg.seeds) == (("seen", "heldout"), 5, (0, 1, 2))


def test_a_value_given_beside_a_protocol_wins_as_a_presets_does():
    from maniskill_tactile.evaluation.run import apply_protocol

    cfg = apply_protocol(build_config(EvaluateConfig, protocol="baselines", seeds=(1, 2)))
    assert (cfg.sets, cfg.episodes_per_object, cfg.seeds) == (("train10", "train100", "heldout"), 3, (1, 2))
