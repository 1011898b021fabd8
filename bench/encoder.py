"""Encoder speed at 64 x 64 for each architecture: training images/s (the default objectives,
augmentation on, batch 128) and embedding frames/s through the frozen encoder, batched and one
frame at a time (the per-env-step path of policy training). Targets for the default (conv):
>= 1000 frames/s batched and >= 300 frames/s one at a time. `--quick`: a few iterations only."""

import json
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from maniskill_tactile.encoders import PretrainConfig, load_encoder
from maniskill_tactile.encoders.augment import Augmentation
from maniskill_tactile.encoders.checkpoint import save_encoder
from maniskill_tactile.encoders.data import Frames
from maniskill_tactile.encoders.networks import ARCHITECTURES, ImageEncoder
from maniskill_tactile.encoders.objectives import build_objectives
from maniskill_tactile.encoders.pretrain import make_batch, make_optimizer, train_step

SIZE, BATCH, EMBED_BATCH = 64, 128, 256


def synthetic_frames(n: int, rng: np.random.Generator) -> Frames:
    """Random images and targets: speed does not depend on the content."""
    return Frames(torch.from_numpy(rng.integers(0, 256, (n, SIZE, SIZE, 3), dtype=np.uint8)),
                  np.repeat(np.arange(n // 100 + 1), 100)[:n], rng.normal(size=(n, 3)).astype(np.float32),
                  rng.normal(size=(n, 6)).astype(np.float32), (rng.random((n, 2)) > 0.5).astype(np.float32))


def per_second(count: int, run, repeats: int) -> float:
    run()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        run()
    return count * repeats / (time.perf_counter() - start)


@contextmanager
def single_thread():
    """One intra-op thread: a single frame is too small to split, and on a busy 2-core machine the
    threads' synchronization costs more than the convolutions."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def measure(architecture: str, frames: Frames, rng: np.random.Generator, quick: bool) -> dict:
    device, weights = torch.device("cpu"), PretrainConfig().objective_weights()
    encoder = ImageEncoder(architecture, SIZE, 64)
    objectives = build_objectives(weights, encoder, torch.zeros(9), torch.ones(9))
    optimizer = make_optimizer(encoder, objectives, 1e-3)
    generator = torch.Generator().manual_seed(0)

    def step():
        batch = make_batch(frames, rng.integers(0, len(frames), BATCH), None, Augmentation(), generator, device)
        train_step(encoder, objectives, weights, optimizer, batch)

    train = per_second(BATCH, step, 2 if quick else 20)
    with tempfile.TemporaryDirectory() as folder:
        save_encoder(encoder, Path(folder))
        frozen = load_encoder(folder)
    images, singles = frames.images.numpy(), 20 if quick else 300

    def one_at_a_time():
        for i in range(singles):
            frozen.embed(images[i:i + 1])

    batched = per_second(EMBED_BATCH, lambda: frozen.embed(images[:EMBED_BATCH]), 2 if quick else 20)
    one = per_second(singles, one_at_a_time, 1)
    with single_thread():
        one_single_thread = per_second(singles, one_at_a_time, 1)
    print(f"{architecture:9s} train {train:7.0f} images/s | embed batched {batched:7.0f} frames/s | "
          f"one at a time {one:6.0f} frames/s ({torch.get_num_threads()} torch threads), "
          f"{one_single_thread:6.0f} frames/s (1 thread)")
    return dict(train_images_per_s=train, embed_batched_frames_per_s=batched, embed_one_frame_per_s=one,
                embed_one_frame_1_thread_per_s=one_single_thread)


def main(quick: bool):
    rng = np.random.default_rng(0)
    frames = synthetic_frames(2000, rng)
    results = {architecture: measure(architecture, frames, rng, quick) for architecture in ARCHITECTURES}
    conv = results["conv"]
    one = max(conv["embed_one_frame_per_s"], conv["embed_one_frame_1_thread_per_s"])
    print(f"default (conv): batched {conv['embed_batched_frames_per_s']:.0f} frames/s (target >= 1000: "
          f"{'met' if conv['embed_batched_frames_per_s'] >= 1000 else 'NOT met'}), one at a time "
          f"{one:.0f} frames/s at the better thread count (target >= 300: {'met' if one >= 300 else 'NOT met'})")
    if not quick:
        out = Path(__file__).parent / "results" / "encoder.json"
        out.parent.mkdir(exist_ok=True)
        out.write_text(json.dumps(dict(date=time.strftime("%Y-%m-%d"), results=results), indent=1) + "\n")
        print(f"wrote {out}")


if __name__ == "__main__":
    main(quick="--quick" in sys.argv[1:])
