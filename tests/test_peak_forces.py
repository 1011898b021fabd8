"""The peak-force summary `mstactile inspect` reports, on fields with known peaks."""

import numpy as np
import pytest

from maniskill_tactile.data.peak_forces import peak_forces
from maniskill_tactile.tactile import TactileRange


@pytest.mark.parametrize("seed", range(5))
def test_peaks_are_found_per_episode_and_counted_against_the_range(seed):
    rng = np.random.default_rng(seed)
    episodes = rng.integers(3, 12)
    lengths = rng.integers(5, 40, episodes)
    index = np.repeat(np.arange(episodes), lengths)
    field = rng.normal(size=(len(index), 2, 50, 3)) * 0.05  # ~0.6 N per pad: quiet
    peaks = rng.uniform(5, 4000, episodes)
    for e, peak in enumerate(peaks):  # one frame per episode: one finger, one taxel, this force
        frame = rng.choice(np.flatnonzero(index == e))
        field[frame, rng.integers(2), rng.integers(50)] = peak * np.array([0.0, 0.6, 0.8])
    summary = peak_forces(field, index, TactileRange(pad=100.0, taxel=25.0))
    found = {w["episode"]: w["peak_pad_force"] for w in summary["worst_episodes"]}
    for e in np.argsort(peaks)[::-1][:5]:
        assert found[e] == pytest.approx(peaks[e], abs=2.0)
    assert summary["episodes"] == episodes and summary["frames"] == len(index)
    assert summary["episodes_over_pad_range"] == int((peaks > 100).sum())
    assert summary["episode_peak_pad_force"]["p100"] == pytest.approx(peaks.max(), abs=2.0)
    assert summary["frames_over_pad_range"] == pytest.approx((peaks > 100).sum() / len(index))


def test_bad_field_shape_is_named():
    with pytest.raises(ValueError, match=r"field of shape \(4, 2, 49, 3\)"):
        peak_forces(np.zeros((4, 2, 49, 3)), np.zeros(4))
