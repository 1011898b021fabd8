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
