"""Peak finger forces of a dataset (for `mstactile inspect`): how often the simulation's contact
forces leave the tactile sensor's range, read from the recorded full taxel field."""

import numpy as np

from maniskill_tactile.data.schema import TACTILE_FIELD_KEY, TACTILE_FIELD_SHAPE
from maniskill_tactile.tactile import DEFAULT_RANGE, TactileRange

PERCENTILES = (50, 90, 99, 100)


def peak_force_summary(dataset, sensor_range: TactileRange = DEFAULT_RANGE) -> dict:
    """The peak-force distribution of a LeRobot dataset written by `mstactile collect`."""
    table = dataset.hf_dataset.with_format("numpy")
    field = np.stack(table[TACTILE_FIELD_KEY]).reshape(-1, *TACTILE_FIELD_SHAPE)
    return peak_forces(field, np.asarray(table["episode_index"]), sensor_range)


def peak_forces(field: np.ndarray, episode_index: np.ndarray, sensor_range: TactileRange = DEFAULT_RANGE) -> dict:
    """field: (F, 2, 50, 3) raw per-taxel forces (N) of F frames; episode_index: (F,).

    Returns per-frame pad force (|sum over a finger's taxels|, the larger finger) and taxel force
    percentiles, each episode's peak pad force with its percentiles, and the share of frames and
    episodes over the sensor's range (what the tactile modes clip)."""
    if field.ndim != 4 or field.shape[1:] != TACTILE_FIELD_SHAPE or len(field) != len(episode_index):
        raise ValueError(f"field of shape {field.shape} with {len(episode_index)} episode indices is not allowed; "
                         f"expected (F, {', '.join(map(str, TACTILE_FIELD_SHAPE))}) and F indices")
    pad = np.linalg.norm(field.sum(axis=2), axis=-1).max(axis=1)  # (F,)
    taxel = np.linalg.norm(field, axis=-1).max(axis=(1, 2))  # (F,)
    episodes, inverse = np.unique(episode_index, return_inverse=True)
    peaks = np.zeros(len(episodes))
    np.maximum.at(peaks, inverse, pad)
    worst = np.argsort(peaks)[::-1][:5]

    def percentiles(values: np.ndarray) -> dict:
        return {f"p{p}": float(np.percentile(values, p)) for p in PERCENTILES} if len(values) else {}

    return dict(
        frames=int(len(field)), episodes=int(len(episodes)),
        sensor_range=dict(pad=sensor_range.pad, taxel=sensor_range.taxel),
        pad_force=percentiles(pad), taxel_force=percentiles(taxel), episode_peak_pad_force=percentiles(peaks),
        frames_over_pad_range=float((pad > sensor_range.pad).mean()) if len(pad) else 0.0,
        frames_over_taxel_range=float((taxel > sensor_range.taxel).mean()) if len(taxel) else 0.0,
        episodes_over_pad_range=int((peaks > sensor_range.pad).sum()),
        worst_episodes=[dict(episode=int(episodes[i]), peak_pad_force=float(peaks[i])) for i in worst],
    )
