"""The quality report of a pretraining run: the probe table (pretrained encoder beside a
random-init one of the same architecture and raw pixels), the PNG and the Markdown report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from maniskill_tactile.atomic import save_figure, write_text
from maniskill_tactile.encoders.data import OBJECT_RANGE_M, Frames
from maniskill_tactile.encoders.probes import embed_frames, majority_contact_accuracy, probe_scores, raw_pixels

PROBE_FIT_FRAMES = 20000
"""probes are fitted on at most this many training frames (evenly spread)"""
TEST_NAMES = dict(validation="training objects, validation episodes", heldout="held-out objects")


def probe_table(encoder, random_encoder, train: Frames, tests: dict[str, Frames | None], device) -> dict:
    """{features: {test: scores}} for features pretrained / random_init / raw_pixels, and the
    majority-label contact accuracy per test."""
    spread = np.zeros(len(train), bool)
    spread[np.linspace(0, len(train) - 1, min(len(train), PROBE_FIT_FRAMES)).astype(int)] = True
    fit = train.select(spread)
    tests = {name: frames for name, frames in tests.items() if frames is not None and len(frames)}
    extractors = dict(pretrained=lambda f: embed_frames(encoder, f, device),
                      random_init=lambda f: embed_frames(random_encoder, f, device),
                      raw_pixels=raw_pixels)
    table = {features: probe_scores(extract(fit), fit, {name: (extract(f), f) for name, f in tests.items()})
             for features, extract in extractors.items()}
    table["majority_contact_accuracy"] = {name: majority_contact_accuracy(fit, f) for name, f in tests.items()}
    encoder.train()
    return table


def probe_markdown(probes: dict) -> str:
    tests = list(probes["majority_contact_accuracy"])
    header = "| features | " + " | ".join(f"{TEST_NAMES[t]}: position R^2 | mm | contact acc." for t in tests) + " |"
    lines = [header, "| --- |" + " --- | --- | --- |" * len(tests)]
    for features in ("pretrained", "random_init", "raw_pixels"):
        cells = [f"{s['position_r2']:.3f} | {s['position_error_mm']:.1f} | {s['contact_accuracy']:.3f}"
                 for s in (probes[features][t] for t in tests)]
        lines.append(f"| {features.replace('_', ' ')} | " + " | ".join(cells) + " |")
    majority = [f"- | - | {probes['majority_contact_accuracy'][t]:.3f}" for t in tests]
    lines.append("| majority label | " + " | ".join(majority) + " |")
    return "\n".join(lines)


def write_report(path: Path, cfg, metrics: dict, train_prints: list[dict], heldout_prints: list[dict]):
    weights = {n: w for n, w in cfg.objective_weights().items() if w > 0}

    def describe(prints):
        return "\n".join(f"- `{p['path']}`: {p['episodes']} episodes, {p['frames']} frames, {p['wrist_size']} px"
                          + collection_summary(p["collection"]) for p in prints) or "- none"
    losses = "\n".join(f"| {name} | {value:.4f} |" for name, value in metrics["validation_losses"].items())
    write_text(path, f"""# Encoder pretraining report

{cfg.architecture} encoder, embedding {cfg.embedding_dim}, {metrics['step']} steps of batch {cfg.batch_size};
objectives {', '.join(f'{n} x{w:g}' for n, w in weights.items())}; augmentation: shift {cfg.shift}, jitter {cfg.jitter};
seed {cfg.seed}. Frames: {metrics['train_frames']} training, {metrics['validation_frames']} validation,
{metrics['heldout_frames']} held-out objects. Finished on {metrics['computed_on']['device']} with
{metrics['computed_on']['torch_threads']} torch thread(s), CPU capability {metrics['computed_on']['cpu_capability']},
torch {metrics['computed_on']['torch']}: the same seed and data give the same weights only with the same.

## Datasets

Training:
{describe(train_prints)}

Held-out objects:
{describe(heldout_prints)}

## Validation loss per objective

| objective | loss |
| --- | --- |
{losses}

## Linear probes (fitted on training episodes, frozen features)

Object position relative to the TCP (TCP frame) by ridge regression, on the frames with the
object within {OBJECT_RANGE_M} m of the TCP ({metrics['out_of_range_frames']} frames farther: dropped objects);
contact per finger (|pad force| > 0.05 N) by a ridge classifier, accuracy over both fingers.

{probe_markdown(metrics['probes'])}
""")


def collection_summary(collection: dict | None) -> str:
    """Objects and policy of a collection record (the schema before issue 17 kept the objects
    at the top level, the one after under "env")."""
    if not collection:
        return ""
    objects = collection.get("object_ids") or collection.get("env", {}).get("objects", [])
    return f", objects {', '.join(objects)}, policy {collection.get('policy')}"


def write_images(encoder, reconstruction, frames: Frames, path: Path, device, count: int = 8):
    """Validation frames, their reconstructions (when that objective is trained) and a saliency
    map (|d |z|^2 / d pixel|: where the embedding looks)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    index = torch.as_tensor(np.linspace(0, len(frames) - 1, min(count, len(frames))).astype(int))
    images = frames.images[index].to(device).permute(0, 3, 1, 2).float().requires_grad_(True)
    encoder.eval()
    z = encoder(images)
    (z ** 2).sum().backward()
    saliency = images.grad.abs().sum(1).cpu().numpy()
    rows = [("input", (images.detach() / 255).permute(0, 2, 3, 1).cpu().numpy())]
    if reconstruction is not None:
        with torch.no_grad():
            rows.append(("reconstruction", reconstruction.reconstruct(z.detach()).permute(0, 2, 3, 1).cpu().numpy()))
    rows.append(("saliency", saliency / (saliency.max(axis=(1, 2), keepdims=True) + 1e-12)))
    encoder.train()
    fig, axes = plt.subplots(len(rows), len(index), figsize=(1.6 * len(index), 1.7 * len(rows)), squeeze=False)
    for (title, pictures), row in zip(rows, axes):
        for picture, ax in zip(pictures, row):
            ax.imshow(picture, cmap="magma" if picture.ndim == 2 else None)
            ax.axis("off")
        row[0].set_title(title, fontsize=8, loc="left")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)
