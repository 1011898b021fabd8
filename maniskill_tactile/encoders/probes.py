"""Linear probes: does a frozen representation carry what grasping needs?

A ridge regression is fitted on the training episodes' features to the object position in the
TCP frame (scored by R^2 and mean error in mm) and to each finger's contact (a ridge classifier,
scored by accuracy), then scored on other episodes. The ridge strength is picked per probe from
a grid on a by-episode split of the fitting set, so that features of different sizes (a 64-d
embedding, 768 raw pixels) each get their best linear fit.
"""

from __future__ import annotations

import numpy as np
import torch

from maniskill_tactile.encoders.data import Frames

RIDGE_GRID = tuple(10.0 ** np.arange(-4, 4))
PIXEL_PROBE_SIZE = 16
"""raw-pixel baseline: images average-pooled to 16 x 16 x 3 = 768 features"""


class Ridge:
    """Ridge regression on standardized features, with the strength chosen on held-out episodes."""

    def __init__(self, x: np.ndarray, y: np.ndarray, episode: np.ndarray, seed: int = 0):
        self.mean, self.scale = x.mean(0), x.std(0) + 1e-6
        fit, check = _episode_halves(episode, seed)
        errors = [np.mean((self._solve(x[fit], y[fit], lam)(x[check]) - y[check]) ** 2) for lam in RIDGE_GRID]
        self.strength = RIDGE_GRID[int(np.argmin(errors))]
        self.predict = self._solve(x, y, self.strength)

    def _solve(self, x: np.ndarray, y: np.ndarray, strength: float):
        xs = (x - self.mean) / self.scale
        x_mean, y_mean = xs.mean(0), y.mean(0)
        xc = xs - x_mean
        gram = xc.T @ xc / len(xc) + strength * np.eye(xc.shape[1])
        weights = np.linalg.solve(gram, xc.T @ (y - y_mean) / len(xc))
        return lambda new: ((new - self.mean) / self.scale - x_mean) @ weights + y_mean


def _episode_halves(episode: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Masks of ~80% / ~20% of the episodes (by frame); with one episode, its first / last frames."""
    episodes = np.unique(episode)
    if len(episodes) < 2:
        cut = np.arange(len(episode)) < 0.8 * len(episode)
        return cut, ~cut
    check = np.random.default_rng(seed).permutation(episodes)[:max(1, len(episodes) // 5)]
    in_check = np.isin(episode, check)
    return ~in_check, in_check


def r2_per_column(prediction: np.ndarray, target: np.ndarray) -> np.ndarray:
    """1 - SSE / SST of each output column, SST about the target's own mean."""
    sse = ((prediction - target) ** 2).sum(0)
    sst = ((target - target.mean(0)) ** 2).sum(0) + 1e-12
    return 1 - sse / sst


def r2_score(prediction: np.ndarray, target: np.ndarray) -> float:
    """Mean over output columns of their R^2 (sklearn's uniform average)."""
    return float(np.mean(r2_per_column(prediction, target)))


def probe_scores(train_x: np.ndarray, train: Frames, tests: dict[str, tuple[np.ndarray, Frames]]) -> dict:
    """{test name: {position_r2, position_error_mm, contact_accuracy}} of probes fitted on
    `train_x`; the position probe on the frames whose object is in range, both when fitting and scoring."""
    fit = train.in_range
    position = Ridge(train_x[fit], train.object_position[fit], train.episode[fit])
    contact = Ridge(train_x, train.contact, train.episode)
    scores = {}
    for name, (x, frames) in tests.items():
        near = frames.in_range
        predicted, target = position.predict(x[near]), frames.object_position[near]
        scores[name] = dict(
            position_r2=r2_score(predicted, target),
            position_error_mm=float(1000 * np.linalg.norm(predicted - target, axis=1).mean()),
            contact_accuracy=float(((contact.predict(x) > 0.5) == (frames.contact > 0.5)).mean()))
    return scores


def majority_contact_accuracy(train: Frames, test: Frames) -> float:
    """Accuracy of always answering each finger's most frequent training label: the floor to beat."""
    majority = train.contact.mean(0) > 0.5
    return float(((test.contact > 0.5) == majority).mean())


@torch.no_grad()
def embed_frames(encoder: torch.nn.Module, frames: Frames, device: str | torch.device, batch: int = 512) -> np.ndarray:
    """(N, D) float32 embeddings of all frames through `encoder` (float images 0..255 in)."""
    encoder.eval()
    out = [encoder(frames.images[i:i + batch].to(device).permute(0, 3, 1, 2).float()).cpu()
           for i in range(0, len(frames), batch)]
    return torch.cat(out).numpy()


def raw_pixels(frames: Frames, size: int = PIXEL_PROBE_SIZE) -> np.ndarray:
    images = frames.images.permute(0, 3, 1, 2).float() / 255
    return torch.nn.functional.adaptive_avg_pool2d(images, size).flatten(1).numpy()
