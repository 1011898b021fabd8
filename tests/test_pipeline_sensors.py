"""`mstactile experiment4` with a sensor axis and a state input: the plan's cells (sensor x tactile
mode x object set x seed, E once), the zoo preset, refusals in one line, and a tiny state-input
pipeline of two sensors run to its report."""

import json
import re
from pathlib import Path

import pytest

from maniskill_tactile.cli.main import main
from maniskill_tactile.pipeline import Experiment4Config, run_experiment4
from maniskill_tactile.pipeline.plan import NO_TACTILE, PAPER_SENSOR, build_plan, find_preset, load_preset
from maniskill_tactile.sensors.zoo import sensor_names
from maniskill_tactile.train.stage import PRESETS as TRAIN_PRESETS

OBJECTS = ["box:0.04x0.04x0.05", "cylinder:0.022x0.09"]
TRAIN_STEPS = 12
PRESET = {
    "description": "a state-input pipeline of seconds per step, for tests",
    "env": {"episode_steps": 10,
            "stability_check": {"settle_steps": 1, "lift_steps": 2, "hold_steps": 1, "pushes": 1, "push_steps": 1}},
    "train": {"algorithm": "sac", "input": "state", "tactile": ["E", "V"], "sensors": ["paper", "uskin"],
              "object_sets": {"two": OBJECTS}, "seeds": [0], "steps": TRAIN_STEPS,
              "options": {"num_envs": 1, "demo_episodes": 1, "replay_capacity": 1000,
                          "loop": {"learning_starts": 4, "batch_size": 8, "checkpoint_every": 12, "log_every": 12},
                          "sac": {"hidden": [16, 16], "bc_pretrain_steps": 2}}},
    "evaluate": {"baseline": "scripted", "episodes_per_object": 1, "seeds": [0], "workers": 1, "videos": 0},
}
RUNS = ["E_two_s0", "V_two_s0", "uskin_V_two_s0"]


def write_preset(folder: Path, **changes) -> Path:
    path = folder / "preset.json"
    path.write_text(json.dumps(PRESET | changes))
    return path


def train_section(**changes) -> dict:
    """The test preset's train section with these changes (None: the key left out)."""
    return {k: v for k, v in (PRESET["train"] | changes).items() if v is not None}


def plan_of(tmp_path: Path, **train_changes):
    preset = write_preset(tmp_path, train=train_section(**train_changes))
    return build_plan(load_preset(preset), tmp_path / "run", "cpu", progress=False)


@pytest.mark.parametrize("sensors, modes", [
    (["paper"], ["E", "V"]),
    (["paper", "minsight", "uskin"], ["E", "V", "B"]),
    (["icub", "biotac"], ["MK", "E", "BK"]),
])
def test_the_cells_are_the_sensors_times_the_modes_with_e_once(sensors, modes, tmp_path):
    plan = plan_of(tmp_path, sensors=sensors, tactile=modes, seeds=[0, 1])
    expected = {(None, NO_TACTILE)} | {(s, m) for s in sensors for m in modes if m != NO_TACTILE}
    assert sorted({(r.sensor, r.tactile) for r in plan.runs}, key=str) == sorted(expected, key=str)
    assert len(plan.runs) == len(expected) * 2 and len({r.name for r in plan.runs}) == len(plan.runs)
    for run in plan.runs:
        assert run.train.env.tactile_sensor == (run.sensor or PAPER_SENSOR)
        assert run.train.env.tactile == run.tactile
        assert (run.sensor is None) == (run.tactile == NO_TACTILE)
        assert run.train.run.out.name == run.name and run.evaluate.run.out.name == run.name
        assert run.sensor in (None, PAPER_SENSOR) or run.name.startswith(f"{run.sensor}_")


def test_each_sensor_may_list_its_own_modes(tmp_path):
    plan = plan_of(tmp_path, sensors=None, tactile={"paper": ["E", "V"], "icub": ["E", "MK"], "uskin": ["VK+V"]})
    assert [(r.name, r.sensor, r.tactile) for r in plan.runs] == [
        ("E_two_s0", None, "E"), ("V_two_s0", "paper", "V"), ("icub_MK_two_s0", "icub", "MK"),
        ("uskin_VK-V_two_s0", "uskin", "VK+V")]


def test_a_state_input_runs_no_collection_nor_pretraining_and_evaluates_on_the_seen_objects(tmp_path):
    plan = plan_of(tmp_path)
    assert plan.collections == {} and plan.pretrain is None
    assert [r.name for r in plan.runs] == RUNS
    for run in plan.runs:
        assert run.train.encoder is None
        assert run.evaluate.sets == ("seen",) and run.evaluate_fit.sets == ("seen",)
    assert plan.baseline.policy == "scripted" and plan.baseline.sets == tuple(OBJECTS)
    assert plan.baseline.seeds == plan.runs[0].evaluate.seeds
    no_baseline = dict(PRESET, evaluate={k: v for k, v in PRESET["evaluate"].items() if k != "baseline"})
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "preset.json").write_text(json.dumps(no_baseline))
    assert build_plan(load_preset(tmp_path / "other" / "preset.json"), tmp_path / "run2", "cpu", False).baseline is None


def test_the_zoo_preset_compares_every_sensor_on_the_state3_objects(tmp_path):
    preset = load_preset(find_preset("zoo"))
    plan = build_plan(preset, tmp_path / "zoo", "cpu", progress=False)
    assert plan.collections == {} and plan.pretrain is None
    assert [r for r in plan.runs if r.tactile == NO_TACTILE] == [plan.runs[0]] and plan.runs[0].sensor is None
    assert {r.sensor for r in plan.runs[1:]} == set(sensor_names())
    state3 = json.loads((TRAIN_PRESETS / "state3.json").read_text())
    for run in plan.runs:
        assert run.train.env.object_ids == tuple(state3["env"]["objects"])
        assert run.train.env.tactile_sensor == (run.sensor or PAPER_SENSOR)
        assert run.train.demo_policy == "reactive" and run.evaluate_fit is not None
        assert run.evaluate.sets == ("seen",) and run.evaluate.seeds == (0, 1)


@pytest.mark.parametrize("train_changes, message", [
    (dict(sensors=["paper", "gelsight"]), "preset section 'train': sensor 'gelsight', tactile 'V': unknown tactile "
                                          "sensor 'gelsight'; allowed: paper, minsight, uskin, icub, biotac"),
    (dict(sensors=["icub"]), "preset section 'train': sensor 'icub', tactile 'V': tactile mode 'V' needs a 3-axis "
                             "sensor; sensor 'icub' reports normal only; allowed for it: E, B, BK, MK"),
    (dict(tactile={"paper": ["E", "V"], "biotac": ["M"]}, sensors=None),
     "sensor 'biotac', tactile 'M': tactile mode 'M' needs a 3-axis sensor"),
    (dict(tactile={"paper": ["V"]}), "give sensors [names] with tactile [modes], or tactile {sensor: [modes]} alone"),
    (dict(sensors=[]), "sensors [] is not allowed; it must be a non-empty list of names"),
    (dict(input="video"), "preset section 'train': input 'video' is not allowed; allowed: image, state"),
])
def test_a_sensor_or_mode_the_plan_cannot_run_is_one_line_and_nothing_is_written(train_changes, message, tmp_path,
                                                                                 capsys):
    preset = write_preset(tmp_path, train=train_section(**train_changes))
    with pytest.raises(ValueError) as error:
        run_experiment4(Experiment4Config(preset=str(preset), out=tmp_path / "run", dispatch="inline"))
    assert message in str(error.value) and "\n" not in str(error.value)
    assert main(["experiment4", "--preset", str(preset), "--out", str(tmp_path / "run"), "--dispatch", "inline"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("changes, message", [
    (dict(pretrain={"steps": 10}), "has the section 'pretrain', which a state input does not run"),
    (dict(env={"tactile_sensor": "uskin"}), "preset section 'env' sets 'tactile_sensor', which the pipeline sets"),
    (dict(train=train_section(options=PRESET["train"]["options"] | {"env": {"tactile_sensor": "uskin"}})),
     "preset section 'train.options.env' sets 'tactile_sensor', which the pipeline sets"),
    (dict(evaluate=PRESET["evaluate"] | {"baseline": "teleoperator"}), "unknown policy 'teleoperator'"),
])
def test_a_state_preset_that_sets_what_the_pipeline_sets_is_refused(changes, message, tmp_path):
    with pytest.raises(ValueError, match=re.escape(message)):
        build_plan(load_preset(write_preset(tmp_path, **changes)), tmp_path / "run", "cpu", progress=False)


def test_a_state_pipeline_of_two_sensors_runs_to_a_report_with_a_sensor_column(tmp_path):
    out = tmp_path / "run"
    assert run_experiment4(Experiment4Config(preset=str(write_preset(tmp_path)), out=out, dispatch="inline")) == 0
    steps = [json.loads(line)["step"] for line in (out / "steps.jsonl").read_text().splitlines()]
    assert not [s for s in steps if s.startswith("data/") or s == "encoder"]
    assert steps[0] == "eval/baseline" and {f"train/{r}" for r in RUNS} <= set(steps)
    summary = json.loads((out / "report" / "summary.json").read_text())
    assert [(r["name"], r["sensor"]) for r in summary["runs"]] == list(zip(RUNS, [None, "paper", "uskin"]))
    assert summary["comparison_role"] == "seen"
    assert {(c["sensor"], c["tactile"], c["role"]) for c in summary["cells"]} == \
        {(None, "E", "seen"), ("paper", "V", "seen"), ("uskin", "V", "seen")}
    assert [(row["sensor"], row["tactile"]) for row in summary["against_no_tactile"]] == [("paper", "V"), ("uskin", "V")]
    assert summary["baseline"]["success"]["episodes"] == len(OBJECTS)
    assert all(r["fit"]["episodes"] == len(OBJECTS) for r in summary["runs"])
    report = (out / "report" / "report.md").read_text()
    assert "| sensor | tactile | training objects | seen | held-out | training runs |" in report
    assert "| - | E | two |" in report and "| uskin | V | two |" in report and "| paper | V | two |" in report
    assert "measures none of the cells of the paper's Experiment 4 claims" in report
    assert "against E (seen objects)" in report
