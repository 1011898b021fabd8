"""The run-time replacements of LeRobot code give LeRobot's results, bit for bit."""

import numpy as np
import pytest

from maniskill_tactile.data.lerobot_patches import VectorizedQuantileStats

LeRobotStats = VectorizedQuantileStats.__bases__[0]  # the original, even once prepare_lerobot_writing ran


def stats_of(cls, batches: list[np.ndarray]) -> dict[str, np.ndarray]:
    tracker = cls()
    for batch in batches:
        tracker.update(batch)
    return tracker.get_statistics()


def assert_same(batches: list[np.ndarray]):
    expected, got = stats_of(LeRobotStats, batches), stats_of(VectorizedQuantileStats, batches)
    assert expected.keys() == got.keys()
    for key in expected:
        assert got[key].dtype == expected[key].dtype, key
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)
        assert got[key].tobytes() == expected[key].tobytes(), key  # bit for bit, signs of zeros included


def episode_like(rng: np.random.Generator, frames: int = 100) -> np.ndarray:
    """Columns like a collection's: smooth, heavy-tailed, constant, zero most of the time, and a
    tiny range around a large value (float32 rounding makes many histogram edges equal)."""
    return np.concatenate([
        rng.normal(size=(frames, 20)),
        rng.standard_cauchy(size=(frames, 5)),
        np.zeros((frames, 3)), np.full((frames, 1), -0.0), np.ones((frames, 2)), np.full((frames, 1), 1000.0),
        np.where(rng.random((frames, 10)) < 0.9, 0.0, rng.normal(scale=5.0, size=(frames, 10))),
        100.0 + 1e-5 * rng.random((frames, 2)),
        (rng.random((frames, 2)) < 0.3),
    ], axis=1).astype(np.float32)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("frames", [100, 77])  # 77: q * count falls between two counts
def test_episode_stats_match_lerobot(seed, frames):
    assert_same([episode_like(np.random.default_rng(seed), frames)])


def test_values_just_below_a_guessed_edge_match_lerobot():
    """Heavy tails make the arithmetic bin guess land one bin too high now and then."""
    assert_same([np.random.default_rng(0).standard_cauchy(size=(100, 300)).astype(np.float32)])


def test_video_frame_stats_match_lerobot():
    """The encoder threads' path: uint8 pixels frame by frame, the range growing now and then."""
    rng = np.random.default_rng(0)
    frames = [rng.integers(100 - 3 * t, 110 + 4 * t, size=(1024, 3), dtype=np.uint8) for t in range(25)]
    assert_same(frames)


def test_growing_float_range_matches_lerobot():
    rng = np.random.default_rng(1)
    assert_same([episode_like(rng, 20) * scale for scale in (1.0, 3.0, 0.5, 10.0)])


def test_every_replaced_name_exists_in_the_installed_lerobot():
    """Fails when LeRobot renames or drops a name the patches replace (and the patches refuse it)."""
    from maniskill_tactile.data.lerobot_patches import check_lerobot, replaced_names

    check_lerobot()
    for module, name in replaced_names():
        assert hasattr(module, name), f"{module.__name__}.{name}"


def test_a_missing_name_is_refused_with_a_clear_message(monkeypatch):
    from lerobot.datasets import lerobot_dataset

    from maniskill_tactile.data import lerobot_patches

    monkeypatch.delattr(lerobot_dataset, "embed_images")
    with pytest.raises(RuntimeError, match="has no lerobot.datasets.lerobot_dataset.embed_images"):
        lerobot_patches.prepare_lerobot_writing()


def test_the_replacements_are_the_ones_called_while_writing(tmp_path, monkeypatch):
    """Write a real shard (video + float features) after prepare_lerobot_writing: LeRobot calls our
    batched embedding and our statistics class, for the episode and for the video frames."""
    from lerobot.datasets import compute_stats, lerobot_dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from maniskill_tactile.data import lerobot_patches
    from maniskill_tactile.data.shards import Episode, ShardWriter

    monkeypatch.setattr(lerobot_dataset, "embed_images", lerobot_dataset.embed_images)  # restored after the test
    monkeypatch.setattr(compute_stats, "RunningQuantileStats", compute_stats.RunningQuantileStats)
    calls = {"embed": 0, "stats": 0}
    embed, update = lerobot_patches._embed_images_batched, VectorizedQuantileStats.update

    def counting_embed(dataset):
        calls["embed"] += 1
        return embed(dataset)

    def counting_update(self, batch):
        calls["stats"] += 1
        return update(self, batch)

    monkeypatch.setattr(lerobot_patches, "_embed_images_batched", counting_embed)
    monkeypatch.setattr(VectorizedQuantileStats, "update", counting_update)
    lerobot_patches.prepare_lerobot_writing()
    features = {"observation.images.wrist": dict(dtype="video", shape=(16, 16, 3), names=["height", "width", "channels"]),
                "observation.state": dict(dtype="float32", shape=(3,), names=["a", "b", "c"])}
    rng = np.random.default_rng(0)
    arrays = {"observation.images.wrist": rng.integers(0, 255, (8, 16, 16, 3), dtype=np.uint8),
              "observation.state": rng.normal(size=(8, 3)).astype(np.float32)}
    (tmp_path / "shards").mkdir()
    writer = ShardWriter(tmp_path, 0, features, "h264")
    writer.add(Episode(arrays, "task", dict(episode_index=0, frames=8)))
    writer.commit()
    assert calls["embed"] == 1
    assert calls["stats"] >= 1 + 8  # the episode's float features, then each video frame
    shard = LeRobotDataset("mstactile/shard", root=tmp_path / "shards" / "episodes_000000-000000")
    assert shard.num_frames == 8
