"""`mstactile pretrain`: learn a wrist-image encoder from collected datasets, then freeze it.

One file for the whole run, CleanRL style: config, data, the training loop, the final report.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import torch

from maniskill_tactile.atomic import write_json
from maniskill_tactile.config import check_all, check_seed
from maniskill_tactile.devices import resolve_device
from maniskill_tactile.encoders import checkpoint as ckpt
from maniskill_tactile.encoders.augment import Augmentation
from maniskill_tactile.encoders.config import OBJECTIVES, PretrainConfig, PretrainRunOptions
from maniskill_tactile.encoders.data import Frames, load_frames
from maniskill_tactile.encoders.networks import ARCHITECTURES, IMAGENET_MEAN, IMAGENET_STD, ImageEncoder
from maniskill_tactile.encoders.objectives import build_objectives
from maniskill_tactile.encoders.report import probe_table, write_images, write_report
from maniskill_tactile.objects.splits import expand_objects
from maniskill_tactile.paths import package_data
from maniskill_tactile.presets import with_preset
from maniskill_tactile.progress import progress
from maniskill_tactile.records import with_defaults
from maniskill_tactile.run_folder import DONE, FRESH, RESUMABLE, RunFolder, Status, content

VALIDATION_FRAMES = 4096
"""validation losses are computed on at most this many validation frames (the first ones)"""
PRESETS = package_data("maniskill_tactile.encoders", "presets")
CONFIG_FILE, REPORT_FILE = "config.json", "report.md"


def validate(cfg: PretrainConfig):
    check_seed(cfg.seed)
    if cfg.architecture not in ARCHITECTURES:
        raise ValueError(f"--architecture={cfg.architecture!r} is not allowed; allowed: {', '.join(ARCHITECTURES)}")
    check_all(cfg)  # the run options' checks, and every number's bounds
    for name in ("embedding_dim", "batch_size", "eval_every", "save_every", "contrastive_offset"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')}={getattr(cfg, name)} is not allowed; it must be >= 1")
    weights = cfg.objective_weights()
    for name, weight in weights.items():
        if weight < 0:
            raise ValueError(f"--{name}-weight={weight} is not allowed; it must be >= 0")
    if not any(weights.values()):
        raise ValueError("every objective weight is 0; give at least one of "
                         + ", ".join(f"--{n}-weight" for n in OBJECTIVES) + " > 0")
    if not 0 <= cfg.validation_fraction < 1:
        raise ValueError(f"--validation-fraction={cfg.validation_fraction} is not allowed; it must be in [0, 1)")
    if cfg.learning_rate <= 0:
        raise ValueError(f"--learning-rate={cfg.learning_rate} is not allowed; it must be > 0")
    if cfg.resnet_weights is not None and (cfg.architecture != "resnet18" or not cfg.resnet_weights.is_file()):
        raise ValueError(f"--resnet-weights={str(cfg.resnet_weights)!r} needs --architecture resnet18 and an existing file")
    trained_on = {Path(d).resolve() for d in cfg.data}
    for path in cfg.heldout_data:
        if Path(path).resolve() in trained_on:
            raise ValueError(f"--heldout-data {str(path)!r} is also in --data; held-out datasets must be ones "
                             f"the encoder does not train on")


def check_heldout(frames: Frames, train_prints: list[dict], heldout: Frames, heldout_prints: list[dict]) -> None:
    """Held-out datasets must show the training's camera and none of its objects (by their
    collection records; a dataset without one is not checked for objects)."""
    if heldout.image_size != frames.image_size:
        raise ValueError(f"--heldout-data wrist images are {heldout.image_size} px, --data's {frames.image_size} px")
    if heldout.camera_fov != frames.camera_fov:
        raise ValueError(f"--heldout-data wrist camera field of view is {heldout.camera_fov} degrees, "
                         f"--data's {frames.camera_fov}")
    trained = set(recorded_objects(train_prints))
    shared = sorted({o for o in recorded_objects(heldout_prints) if o in trained})
    if shared:
        raise ValueError(f"--heldout-data shares {len(shared)} object(s) with --data: {', '.join(shared[:5])}; "
                         f"held-out datasets must be of other objects")


def recorded_objects(prints: list[dict]) -> list[str]:
    """The object ids the datasets' `mstactile collect` records name (split names expanded)."""
    records = [p["collection"] for p in prints if p["collection"]]
    return expand_objects([o for record in records for o in record.get("env", {}).get("objects", [])])


def run_folder(out: Path) -> RunFolder:
    return RunFolder(out, "an encoder pretraining", (CONFIG_FILE,))


def _files_status(out: Path) -> Status:
    if (out / REPORT_FILE).is_file() and (out / ckpt.ENCODER_FILE).is_file():  # the report is written last
        return DONE
    return RESUMABLE if (out / ckpt.TRAIN_STATE_FILE).is_file() else FRESH


RUN_OPTIONS = tuple(f.name for f in dataclasses.fields(PretrainRunOptions))


def _recorded(out: Path) -> dict:
    """OUT's record (its config.json holds the whole config, the run options at its top as the
    command line names them), options added since at their defaults."""
    saved = run_folder(out).recorded()
    return with_defaults({k: v for k, v in saved.items() if k not in RUN_OPTIONS}, PretrainConfig().record())


def _written(cfg: PretrainConfig) -> dict:
    """What config.json holds: the record and the run options, side by side, as every encoder's has."""
    return cfg.record() | content(cfg.run)


def status(cfg: PretrainConfig) -> Status:
    """The status of `cfg`'s pretraining in its OUT; a finished encoder of other options or of
    another step count is refused (OtherOptions)."""
    state = _files_status(cfg.run.out)
    if state == DONE:
        # Where the datasets are is not what they hold: a pipeline folder moved or copied elsewhere
        # names the same data under other paths (its own collect step checks their content).
        where = ("data", "heldout_data")
        requested = {k: v for k, v in cfg.record().items() if k not in where} | dict(steps=cfg.run.steps)
        recorded = {k: v for k, v in _recorded(cfg.run.out).items() if k not in where}
        steps = run_folder(cfg.run.out).recorded()["steps"]
        run_folder(cfg.run.out).refuse_other_options(requested, recorded | dict(steps=steps))
    return state


def prepare_out(cfg: PretrainConfig) -> PretrainConfig:
    """The output folder made ready; the config to run (a `--resume` of a run killed before its
    first checkpoint starts it over)."""
    run = cfg.run
    started_from = run_folder(run.out).open(cfg.record(), lambda: _files_status(run.out), run.resume, run.overwrite,
                                            lambda: _recorded(run.out), written=_written(cfg))
    return dataclasses.replace(cfg, run=dataclasses.replace(run, resume=False)) if started_from == FRESH else cfg


# ---------------------------------------------------------------- batches
def to_float_images(images: torch.Tensor, device: torch.device) -> torch.Tensor:
    """uint8 (N, S, S, 3) -> float (N, 3, S, S) in 0..255 on `device`."""
    return images.to(device, non_blocking=True).permute(0, 3, 1, 2).float()


def make_batch(frames: Frames, index: np.ndarray, positives: np.ndarray | None, augment, generator,
               device: torch.device) -> dict:
    """What the objectives read: augmented images (and augmented positives), targets."""
    def view(i):
        images = to_float_images(frames.images[torch.as_tensor(i)], device)
        return augment(images, generator) if augment else images

    batch = dict(images=view(index),
                 position=torch.as_tensor(frames.object_position[index], device=device),
                 rotation=torch.as_tensor(frames.object_rotation[index], device=device),
                 contact=torch.as_tensor(frames.contact[index], device=device),
                 in_range=torch.as_tensor(frames.in_range[index], dtype=torch.float32, device=device))
    if positives is not None:
        batch["positives"] = view(positives)
    return batch


def make_optimizer(encoder, objectives, learning_rate: float) -> torch.optim.Optimizer:
    """Adam over the encoder and the objectives' heads (the momentum encoder is not trained)."""
    parameters = [p for module in (encoder, objectives) for p in module.parameters() if p.requires_grad]
    return torch.optim.Adam(parameters, lr=learning_rate)


def train_step(encoder, objectives, weights: dict[str, float], optimizer, batch: dict) -> tuple[torch.Tensor, dict]:
    """One gradient step on the weighted sum of the objectives; (total loss, loss per objective)."""
    z = encoder(batch["images"])
    losses = {name: objective(z, batch) for name, objective in objectives.items()}
    loss = sum(weights[name] * value for name, value in losses.items())
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    if "contrastive" in objectives:
        objectives["contrastive"].update_target(encoder)
    return loss, losses


@torch.no_grad()
def validation_losses(encoder, objectives, frames: Frames, cfg: PretrainConfig, device) -> dict[str, float]:
    """Mean loss per objective over the first VALIDATION_FRAMES frames, no augmentation."""
    encoder.eval()
    objectives.eval()
    n = min(len(frames), VALIDATION_FRAMES)
    index = np.arange(n)
    positives = frames.nearby(index, cfg.contrastive_offset, np.random.default_rng(0))
    totals = {name: 0.0 for name in objectives}
    for start in range(0, n, cfg.batch_size):
        part = slice(start, start + cfg.batch_size)
        batch = make_batch(frames, index[part], positives[part], None, None, device)
        z = encoder(batch["images"])
        for name, objective in objectives.items():
            totals[name] += objective(z, batch).item() * len(z)
    encoder.train()
    objectives.train()
    return {name: total / n for name, total in totals.items()}


def image_statistics(frames: Frames) -> tuple[list[float], list[float]]:
    """Per-channel mean and std of (up to 2000 evenly spread) training images, 0..1."""
    sample = frames.images[torch.as_tensor(np.linspace(0, len(frames) - 1, min(len(frames), 2000)).astype(int))]
    pixels = sample.reshape(-1, 3).float() / 255
    return pixels.mean(0).tolist(), pixels.std(0).clamp_min(1e-3).tolist()


def state_standardization(frames: Frames) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and scale of the state targets: position per axis (scale >= 1 cm); the rotation
    entries are left as they are (already in [-1, 1], and some are near constant: upright objects)."""
    position = torch.as_tensor(frames.object_position[frames.in_range])
    mean = torch.cat([position.mean(0), torch.zeros(6)])
    scale = torch.cat([position.std(0).clamp_min(0.01), torch.ones(6)])
    return mean, scale


# ---------------------------------------------------------------- the run

def computed_on(device: str) -> dict:
    """Beside the seed and the data, what the weights depend on (recorded, not fixed): on the CPU,
    torch's intra-op thread count changes the order of its float sums, so 1 and 2 threads give
    other weights from the same command; so may another CPU's instruction set or torch version."""
    return dict(device=str(device), torch_threads=torch.get_num_threads(),
                cpu_capability=torch.backends.cpu.get_cpu_capability(), torch=torch.__version__)


def run_pretrain(cfg: PretrainConfig) -> int:
    cfg = with_preset(cfg, PRESETS)
    validate(cfg)
    device = resolve_device(cfg.run.device)
    frames, train_prints = load_frames(list(cfg.data))
    heldout, heldout_prints = load_frames(list(cfg.heldout_data)) if cfg.heldout_data else (None, [])
    if heldout is not None:
        check_heldout(frames, train_prints, heldout, heldout_prints)
    train, val = frames.split_by_episode(cfg.validation_fraction, cfg.seed)
    cfg = prepare_out(cfg)
    out = cfg.run.out

    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    generator = torch.Generator(device).manual_seed(cfg.seed)
    if cfg.resnet_weights is not None:
        mean, std = IMAGENET_MEAN, IMAGENET_STD  # the statistics the weights were trained with
    else:
        mean, std = image_statistics(train)
    encoder = ImageEncoder(cfg.architecture, frames.image_size, cfg.embedding_dim, mean, std,
                           cfg.resnet_weights, frames.camera_fov).to(device)
    state_mean, state_scale = state_standardization(train)
    objectives = build_objectives(cfg.objective_weights(), encoder, state_mean, state_scale).to(device)
    optimizer = make_optimizer(encoder, objectives, cfg.learning_rate)
    augment = Augmentation(shift=cfg.shift, jitter=cfg.jitter) if cfg.shift or cfg.jitter else None

    step = 0
    if cfg.run.resume:
        state = ckpt.load_train_state(out)
        encoder.load_state_dict(state["encoder"])
        objectives.load_state_dict(state["objectives"])
        optimizer.load_state_dict(state["optimizer"])
        rng.bit_generator.state = state["numpy_rng"]
        generator.set_state(state["torch_generator"])
        torch.set_rng_state(state["torch_rng"])
        step = state["step"]
    write_json(out / "datasets.json", dict(train=train_prints, heldout=heldout_prints))

    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out / "tensorboard"), purge_step=step + 1 if cfg.run.resume else None)
    weights = cfg.objective_weights()
    contrastive = "contrastive" in objectives
    print(f"pretraining a {cfg.architecture} encoder ({frames.image_size} px -> {cfg.embedding_dim}) on "
          f"{len(train)} frames ({len(np.unique(train.episode))} episodes), validating on {len(val)}; "
          f"objectives: {', '.join(f'{n} x{weights[n]:g}' for n in objectives)}; device {device}")
    started, start_step = time.perf_counter(), step
    with progress(total=cfg.run.steps, initial=step, unit="step") as bar:
        while step < cfg.run.steps:
            index = rng.integers(0, len(train), cfg.batch_size)
            positives = train.nearby(index, cfg.contrastive_offset, rng) if contrastive else None
            batch = make_batch(train, index, positives, augment, generator, device)
            loss, losses = train_step(encoder, objectives, weights, optimizer, batch)
            step += 1
            images_per_s = (step - start_step) * cfg.batch_size / (time.perf_counter() - started)
            bar.update()
            bar.set_postfix_str(f"{images_per_s:.0f} images/s, loss {loss.item():.4f}")
            if step % 10 == 0:
                writer.add_scalar("train/loss", loss.item(), step)
                writer.add_scalar("train/images_per_s", images_per_s, step)
                for name, value in losses.items():
                    writer.add_scalar(f"train/{name}", value.item(), step)
            if step % cfg.eval_every == 0 and len(val):
                for name, value in validation_losses(encoder, objectives, val, cfg, device).items():
                    writer.add_scalar(f"validation/{name}", value, step)
            if step % cfg.save_every == 0 or step == cfg.run.steps:
                ckpt.save_train_state(out, step=step, encoder=encoder.state_dict(), objectives=objectives.state_dict(),
                                      optimizer=optimizer.state_dict(), numpy_rng=rng.bit_generator.state,
                                      torch_generator=generator.get_state(), torch_rng=torch.get_rng_state())
    ckpt.save_encoder(encoder, out)  # only now: a folder with encoder.pt holds a finished encoder

    val_losses = validation_losses(encoder, objectives, val, cfg, device) if len(val) else {}
    torch.manual_seed(cfg.seed + 1)  # the baseline's weights do not depend on how the run went (resumed or not)
    random_encoder = ImageEncoder(cfg.architecture, frames.image_size, cfg.embedding_dim, mean, std).to(device)
    probes = probe_table(encoder, random_encoder, train, dict(validation=val, heldout=heldout), device)
    metrics = dict(step=step, validation_losses=val_losses, probes=probes,
                   train_frames=len(train), validation_frames=len(val),
                   heldout_frames=len(heldout) if heldout is not None else 0,
                   out_of_range_frames=int(sum((~f.in_range).sum() for f in (train, val, heldout) if f is not None)),
                   computed_on=computed_on(device))
    write_json(out / "metrics.json", metrics)
    reconstruction = objectives["reconstruction"] if "reconstruction" in objectives else None
    write_images(encoder, reconstruction, val if len(val) else train, out / "reconstructions.png", device)
    write_report(out / REPORT_FILE, cfg, metrics, train_prints, heldout_prints)
    writer.close()
    print((out / REPORT_FILE).read_text())
    print(f"wrote {out.resolve()}")
    return 0

