"""`mstactile collect` / `inspect` as users run them, read back with LeRobot's own reader."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from maniskill_tactile.cpu_env import make_cpu_env
from maniskill_tactile.data.collect import split_into_runs
from maniskill_tactile.data.schema import OBJECT_POSE_KEY, STATE_NAMES, TASK
from maniskill_tactile.episodes import episode_plan, run_episode
from maniskill_tactile.policies.planners import ScriptedPolicy

MSTACTILE = str(Path(sys.executable).with_name("mstactile"))
OBJECTS = ["box:0.04x0.04x0.05", "cylinder:0.022x0.09"]
COMMON = ["--objects", *OBJECTS, "--episode-steps", "60", "--seed", "5"]
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


def mstactile(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([MSTACTILE, *args], capture_output=True, text=True, timeout=timeout, env=ENV)


def episode_rows(dataset: LeRobotDataset, episode: int, key: str) -> np.ndarray:
    """One feature of one episode, through LeRobot's episode index and item access."""
    meta = dataset.meta.episodes[episode]
    rows = [dataset[i] for i in range(meta["dataset_from_index"], meta["dataset_to_index"])]
    assert all(int(r["episode_index"]) == episode for r in rows)
    return torch.stack([r[key] for r in rows]).numpy()


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    out = tmp_path_factory.mktemp("collect") / "ds"
    result = mstactile("collect", *COMMON, "--episodes", "2", "--workers", "2", "--out", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    return out, result


def reference_episode(index: int, key: str = "image"):
    """Episode `index` of the collection rolled out here, in this process, without writing:
    (actions, taxel fields, `key`: wrist images or joint positions)."""
    env = make_cpu_env(objects=OBJECTS, obs_mode="rgb", tactile="E", episode_steps=60)
    observe = lambda base, obs: dict(field=base.tactile_field().flatten(1).clone(),  # noqa: E731
                                     image=obs["sensor_data"]["hand_camera"]["rgb"].clone(),
                                     state=base.agent.robot.get_qpos().clone())
    record = run_episode(env, ScriptedPolicy(env.unwrapped), *episode_plan(5, index, len(OBJECTS)), observe)
    env.close()
    return tuple(record.steps[k][:, 0].numpy() for k in ("action", "field", key))


def test_two_workers_write_one_lerobot_dataset(collected):
    out, result = collected
    assert "success" in result.stderr  # the progress bar reports the success rate so far
    dataset = LeRobotDataset("mstactile/test", root=out)
    assert dataset.meta.info["codebase_version"] == "v3.0"
    assert dataset.num_episodes == 2 and dataset.num_frames == 120
    episode_index = np.array(dataset.hf_dataset["episode_index"])
    frame_index = np.array(dataset.hf_dataset["frame_index"])
    assert (episode_index == np.repeat([0, 1], 60)).all()
    assert (frame_index == np.tile(np.arange(60), 2)).all()
    frame = dataset[70]
    assert frame["observation.images.wrist"].shape == (3, 64, 64)
    assert frame["observation.tactile"].shape == (300,)
    assert frame["observation.tactile_VK"].shape == (72,) and frame["observation.tactile_V"].shape == (6,)
    assert frame["task"] == TASK  # one task; the object is in the episode metadata
    episodes = [json.loads(line) for line in open(out / "meta" / "mstactile_episodes.jsonl")]
    assert [e["object"] for e in episodes] == OBJECTS and [e["seed"] for e in episodes] == [5, 6]
    assert all("texture" in e and "lighting" in e for e in episodes)
    assert json.loads((out / "meta" / "mstactile_collection.json").read_text())["env"]["episode_steps"] == 60
    assert not (out / "shards").exists()


def assert_statistics_follow_the_rows(out: Path) -> list[dict]:
    """The statistics of `episode_index` and `index`, per episode and in meta/stats.json, are
    those of the merged rows (each shard numbered its own from 0); -> the per-episode records."""
    dataset = LeRobotDataset("mstactile/test", root=out)
    rows = dataset.hf_dataset.with_format("numpy")
    episodes = pq.read_table(next((out / "meta" / "episodes").rglob("*.parquet"))).to_pylist()
    for column in ("episode_index", "index"):
        values = np.asarray(rows[column])
        stats = dataset.meta.stats[column]
        assert (stats["min"], stats["max"]) == ([values.min()], [values.max()])
        assert np.allclose([stats["mean"], stats["std"]], [[values.mean()], [values.std()]])
        for meta in episodes:  # LeRobot's reader leaves the per-episode statistics out
            own = values[meta["dataset_from_index"]:meta["dataset_to_index"]]
            assert (meta[f"stats/{column}/min"], meta[f"stats/{column}/max"]) == ([own.min()], [own.max()])
    keys = list(json.loads((out / "meta" / "stats.json").read_text()))
    assert keys == sorted(keys)  # the file's bytes do not depend on the process's set order
    return episodes


def test_the_merged_statistics_number_the_rows_as_the_merged_data_does(collected):
    out, _ = collected
    episodes = assert_statistics_follow_the_rows(out)
    assert [meta["stats/index/min"] for meta in episodes] == [[0], [60]]  # two shards, renumbered


def test_actions_tactile_and_images_round_trip(collected):
    out, _ = collected
    dataset = LeRobotDataset("mstactile/test", root=out)
    actions, tactile, images = reference_episode(1)
    assert np.array_equal(episode_rows(dataset, 1, "action"), actions)  # same seed, same actions
    assert np.array_equal(episode_rows(dataset, 1, "observation.tactile"), tactile)
    assert np.abs(tactile).max() > 1.0  # the grasp is in the data
    assert dataset.meta.info["features"]["observation.images.wrist"]["info"]["video.codec"] == "av1"
    decoded = episode_rows(dataset, 1, "observation.images.wrist").transpose(0, 2, 3, 1) * 255
    psnr = 10 * np.log10(255**2 / np.mean((decoded - images) ** 2))
    assert psnr > 25  # lossy video (AV1 at crf 30: ~29.5 dB), the same frames


def test_no_ground_truth_among_observations_and_every_vector_is_named(collected):
    out, _ = collected
    dataset = LeRobotDataset("mstactile/test", root=out)
    feats = dataset.meta.features
    assert OBJECT_POSE_KEY in feats and "observation.environment_state" not in feats  # image-based: no pose
    for name, feature in feats.items():
        if name.startswith("observation.") and feature["dtype"] not in ("video", "image"):
            assert "object" not in " ".join(feature["names"]), name  # the true pose is privileged.*
        if feature["dtype"] in ("float32", "bool") and name not in ("timestamp",):
            assert feature["names"] and len(feature["names"]) == feature["shape"][0], name
    assert feats["observation.state"]["names"] == list(STATE_NAMES)
    _, _, qpos = reference_episode(1, key="state")
    assert np.array_equal(episode_rows(dataset, 1, "observation.state")[:, :7], qpos[:, :7])  # joint positions


def test_state_tactile_folds_a_mode_into_the_state(tmp_path):
    out = tmp_path / "ds"
    result = mstactile("collect", *COMMON, "--episodes", "1", "--state-tactile", "V", "--noisy-pose-observation",
                       "--out", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    dataset = LeRobotDataset("mstactile/test", root=out)
    names = dataset.meta.features["observation.state"]["names"]
    assert names[len(STATE_NAMES):] == [f"tactile_{f}_f{a}" for f in ("left", "right") for a in "xyz"]
    state = episode_rows(dataset, 0, "observation.state")
    assert np.array_equal(state[:, len(STATE_NAMES):], episode_rows(dataset, 0, "observation.tactile_V"))
    assert np.abs(state[:, len(STATE_NAMES):]).max() > 1.0  # the grasp's forces are in the state
    assert dataset.meta.features["observation.environment_state"]["names"][0] == "noisy_object_x"


def test_resume_names_a_schema_mismatch(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "mstactile_collection.json").write_text(json.dumps(dict(objects=OBJECTS, tactile=["V"])))  # schema 1
    result = mstactile("collect", *COMMON, "--episodes", "1", "--out", str(out), "--resume")
    assert result.returncode == 2 and "collected with dataset schema 1" in result.stderr, result.stderr


def test_inspect_prints_summary_and_writes_png(collected):
    out, _ = collected
    result = mstactile("inspect", str(out), "--out", str(out.parent / "frames.png"))
    assert result.returncode == 0, result.stderr
    assert "episodes 2, frames 120" in result.stdout and "observation.tactile: float32 (300,)" in result.stdout
    assert (out.parent / "frames.png").stat().st_size > 20_000


def wait_for(paths: list[Path], process: subprocess.Popen, timeout: float = 300):
    deadline = time.time() + timeout
    while not all(p.exists() for p in paths) and process.poll() is None and time.time() < deadline:
        time.sleep(0.1)
    assert all(p.exists() for p in paths), f"{paths} did not appear"


def test_kill_9_keeps_finished_episodes_and_resume_completes(tmp_path):
    out = tmp_path / "ds"
    args = ["collect", *COMMON, "--episodes", "4", "--workers", "1", "--shard-episodes", "2", "--out", str(out)]
    process = subprocess.Popen([MSTACTILE, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV,
                               start_new_session=True)
    first, journaled = out / "shards" / "episodes_000000-000001", out / "journal" / "episode_000002.npz"
    wait_for([first, journaled], process)  # episodes 0-1 are a finalized shard, 2 is in the next one
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert first.exists() and journaled.exists()
    in_journal = len(list((out / "journal").glob("episode_*.npz")))  # 1, or 2 with episode 3 (the writer is niced)
    shard = LeRobotDataset("mstactile/shard", root=first)  # a finalized shard loads as it is
    assert shard.num_episodes == 2 and shard.num_frames == 120
    kept_actions = np.array(shard.hf_dataset["action"])[:60]
    journal_actions = np.load(journaled)["action"]

    refused = mstactile(*args)
    assert refused.returncode == 2 and "--resume" in refused.stderr and len(refused.stderr.splitlines()) == 1

    resumed = mstactile(*args, "--resume")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"2 already done, {in_journal} to write from the journal" in resumed.stdout
    dataset = LeRobotDataset("mstactile/test", root=out)
    assert dataset.num_episodes == 4
    assert np.unique(np.array(dataset.hf_dataset["episode_index"])).tolist() == [0, 1, 2, 3]
    assert np.array_equal(episode_rows(dataset, 0, "action"), kept_actions)  # no episode collected twice
    assert np.array_equal(episode_rows(dataset, 2, "action"), journal_actions)
    episodes = [json.loads(line)["episode_index"] for line in open(out / "meta" / "mstactile_episodes.jsonl")]
    assert episodes == [0, 1, 2, 3] and not (out / "journal").exists()
    assert_statistics_follow_the_rows(out)  # shards of a killed run and of its resume, merged


def collect_then_ctrl_c(out: Path, sigint: signal.Handlers) -> subprocess.Popen:
    """`mstactile collect` of 3 episodes started with SIGINT at `sigint` (SIG_DFL as from a
    terminal; SIG_IGN as in a script's background job, whatever runs this test), sent a
    Ctrl-C to its process group once the first episode is in the journal."""
    args = [MSTACTILE, "collect", *COMMON, "--episodes", "3", "--out", str(out)]
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                               start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, sigint))
    wait_for([out / "journal" / "episode_000000.npz"], process)
    os.killpg(process.pid, signal.SIGINT)  # what a terminal's Ctrl-C sends
    return process


def test_ctrl_c_finalizes_the_shard_in_progress(tmp_path):
    out = tmp_path / "ds"
    process = collect_then_ctrl_c(out, signal.SIG_DFL)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130
    assert "1 finished episodes kept" in stderr and "--resume" in stderr and "Traceback" not in stderr
    # the episode in flight is dropped, the finished one is a finalized shard, the journal is empty
    assert LeRobotDataset("mstactile/shard", root=out / "shards" / "episodes_000000-000000").num_frames == 60
    assert not list((out / "journal").iterdir())


def test_a_collection_started_ignoring_ctrl_c_runs_to_its_end(tmp_path):
    """No process of it stops on the signal (one stopping alone left the main process waiting)."""
    out = tmp_path / "ds"
    process = collect_then_ctrl_c(out, signal.SIG_IGN)
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr[-2000:]
    assert LeRobotDataset("mstactile/ignored", root=out).meta.total_episodes == 3


def test_png_images_round_trip_exactly(tmp_path):
    out = tmp_path / "ds"
    result = mstactile("collect", *COMMON, "--episodes", "2", "--images", "--out", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    dataset = LeRobotDataset("mstactile/test", root=out)
    assert dataset.meta.features["observation.images.wrist"]["dtype"] == "image"
    _, _, images = reference_episode(1)
    decoded = episode_rows(dataset, 1, "observation.images.wrist").transpose(0, 2, 3, 1) * 255
    assert np.array_equal(np.round(decoded).astype(np.uint8), images)


# 12 episodes of the main job's encoder data (train100, scripted:0.043, 40 steps, a 50 degree wrist
# camera; its episodes 25-36): h264 through PyAV wrote their frames to other bytes in most of
# three writes in one process, so this scene makes the test below fail for it
REPEAT_OBJECTS = ["random:257", "random:707", "random:055", "random:238", "random:797", "random:280",
                  "random:715", "random:879", "random:176", "random:631", "random:499", "random:910"]


def test_the_same_frames_become_the_same_video_bytes(tmp_path):
    """The collection's video is a function of its frames, so an encoder trained on it is one of
    the episodes: the default codec writes the same frames to the same bytes every time."""
    from maniskill_tactile.data.collect_config import CollectConfig
    from maniskill_tactile.data.lerobot_patches import prepare_lerobot_writing
    from maniskill_tactile.data.shards import Episode, ShardWriter

    source = tmp_path / "png"
    result = mstactile("collect", "--objects", *REPEAT_OBJECTS, "--seed", "25", "--episodes", "12", "--episode-steps", "40",
                       "--wrist-camera-fov", "50", "--policy", "scripted:0.043", "--images", "--workers", "2",
                       "--out", str(source))
    assert result.returncode == 0, result.stderr[-2000:]
    dataset = LeRobotDataset("mstactile/png", root=source)
    key = "observation.images.wrist"
    frames = (np.stack(dataset.hf_dataset.with_format("numpy")[key]) * 255).round().astype(np.uint8)
    episodes = frames.transpose(0, 2, 3, 1).reshape(12, 40, 64, 64, 3)
    prepare_lerobot_writing()
    features = {key: dataset.meta.features[key] | dict(dtype="video")}
    videos = []
    for write in range(3):
        out = tmp_path / f"write{write}"
        (out / "shards").mkdir(parents=True)
        writer = ShardWriter(out, 0, features, CollectConfig.video_codec)
        for index, images in enumerate(episodes):
            writer.add(Episode({key: images}, "task", dict(episode_index=index, frames=40)))
        writer.commit()
        videos.append(next(out.glob(f"shards/*/videos/{key}/*/*.mp4")).read_bytes())
    assert len(videos[0]) > 0 and videos[1] == videos[0] and videos[2] == videos[0]


@pytest.mark.parametrize("args,message", [
    (["--episodes", "0"], "--episodes=0 is not allowed"),
    (["--workers", "0"], "--workers=0 is not allowed"),
    (["--shard-episodes", "0"], "--shard-episodes=0 is not allowed"),
    (["--policy", "magic"], "unknown policy 'magic'"),
    (["--video-codec", "vp9"], "--video-codec='vp9' is not allowed"),
    (["--tactile", "VX"], "unknown tactile mode 'VX'"),
    (["--record-tactile", "V", "VX"], "unknown tactile mode 'VX'"),
    (["--state-tactile", "B+B"], "tactile mode 'B+B' repeats a mode"),
    (["--policy", "scripted:-0.01"], "policy 'scripted:-0.01' is not allowed"),
    (["--policy", "checkpoint:/no/policy"], "'/no/policy/policy.json' does not exist"),
    (["--objects", "train7"], "unknown split or object 'train7'"),
    (["--objects", "random:1234"], "unknown object id 'random:1234'"),
    (["--resume"], "holds no collection to resume"),
    (["--seed", "-1"], "--seed=-1 is not allowed"),
    (["--texture-folder", ""], "texture folder '' does not exist"),
])
def test_bad_arguments_exit_2_with_one_line(args, message, tmp_path):
    result = mstactile("collect", "--out", str(tmp_path / "ds"), *args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "ds").exists()


@pytest.mark.parametrize("todo, workers, longest, lengths", [
    (range(100), 2, 20, [17, 17, 17, 17, 17, 15]),  # 3 runs each, not 3 and 2 of 20
    (range(100), 1, 20, [20] * 5),
    (range(3), 2, 20, [2, 1]),  # every worker gets one
    ([0, 1, 2, 5, 6, 7, 8, 9], 2, 20, [3, 4, 1]),  # resuming: a run never spans a gap
])
def test_runs_share_the_episodes_evenly(todo, workers, longest, lengths):
    runs = split_into_runs(list(todo), workers, longest)
    assert [len(r) for r in runs] == lengths
    assert [i for r in runs for i in r] == list(todo)
    assert all(r == list(range(r[0], r[0] + len(r))) for r in runs)


def test_inspect_refuses_a_folder_that_is_no_dataset(tmp_path):
    result = mstactile("inspect", str(tmp_path))
    assert result.returncode == 2 and "is not a LeRobot dataset" in result.stderr


@pytest.mark.parametrize("info, data, message", [
    ("{}", True, "is not a readable LeRobot dataset"),
    ('{"codebase_version": "v3.0"}', True, "is not a readable LeRobot dataset"),
    ("not json", True, "is not a readable LeRobot dataset"),
    ('{"features": 3}', True, "is not a readable LeRobot dataset"),
    ("{}", False, "has LeRobot metadata but no data files"),  # LeRobot would look for them on the Hub
])
def test_inspect_refuses_a_dataset_lerobot_cannot_read(tmp_path, info, data, message):
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(info)
    if data:
        (tmp_path / "data" / "chunk-000").mkdir(parents=True)
        (tmp_path / "data" / "chunk-000" / "file-000.parquet").write_bytes(b"")
    result = mstactile("inspect", str(tmp_path))
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
