"""The checkpoint folder of a pretraining run and the frozen encoder loaded from it.

    encoder.pt        {"spec": architecture / image_size / embedding_dim / camera_fov, "state_dict": weights
                       with the input normalization}: all `load_encoder` needs
    train_state.pt    step, encoder + objective heads + optimizer + RNG states (resume)
    config.json       the full PretrainConfig
    datasets.json     fingerprints of the training and held-out datasets
    metrics.json      validation losses per objective and the probe table
    report.md, reconstructions.png, tensorboard/
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from maniskill_tactile.atomic import torch_save
from maniskill_tactile.encoders.networks import ImageEncoder
from maniskill_tactile.paths import load_torch_file
from maniskill_tactile.records import file_fingerprint

ENCODER_FILE, TRAIN_STATE_FILE = "encoder.pt", "train_state.pt"


def save_encoder(encoder: ImageEncoder, folder: Path):
    state = {k: v.detach().cpu() for k, v in encoder.state_dict().items()}
    torch_save(dict(spec=encoder.spec, state_dict=state), folder / ENCODER_FILE)


def save_train_state(folder: Path, **state):
    torch_save(state, folder / TRAIN_STATE_FILE)


def load_train_state(folder: Path) -> dict:
    return torch.load(folder / TRAIN_STATE_FILE, map_location="cpu", weights_only=False)


class FrozenEncoder(nn.Module):
    """A pretrained image encoder that cannot be trained: eval mode for good, no parameter
    requires grad. `embed` takes uint8 images (N, S, S, 3), numpy or torch on any device, as
    ManiSkill gives them, and returns (N, D) float32 on the encoder's device."""

    def __init__(self, encoder: ImageEncoder):
        super().__init__()
        self.encoder = encoder.requires_grad_(False)
        self.image_size: int = encoder.spec["image_size"]
        self.embedding_dim: int = encoder.spec["embedding_dim"]
        self.camera_fov: float = encoder.spec["camera_fov"]
        super().train(False)

    def check_camera(self, image_size: int, camera_fov: float, source: str = "the encoder",
                     names: tuple[str, str] = ("the env's wrist_camera_size", "the env's wrist_camera_fov")) -> None:
        """Raises a one-line ValueError, naming both values, where a wrist camera of `image_size` px
        and `camera_fov` degrees is not the one this encoder was trained on. `source` and `names`
        say how the caller's user names the encoder and the two options."""
        if image_size != self.image_size:
            raise ValueError(f"{source} takes {self.image_size}x{self.image_size} images; {names[0]} is {image_size}")
        if camera_fov != self.camera_fov:
            raise ValueError(f"{source} was trained on a {self.camera_fov:g} degree wrist camera; "
                             f"{names[1]} is {camera_fov:g}")

    def train(self, mode: bool = True) -> FrozenEncoder:
        """Stays in eval mode whatever `mode` says (a policy's `.train()` must not switch
        LayerNorm/BatchNorm statistics of the frozen encoder)."""
        return super().train(False)

    @torch.no_grad()  # not inference_mode: its tensors could not enter a policy's autograd graph
    def embed(self, images) -> torch.Tensor:
        images = torch.as_tensor(images)
        if images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f"images of shape {tuple(images.shape)} are not allowed; expected (N, H, W, 3) uint8")
        if tuple(images.shape[1:3]) != (self.image_size, self.image_size):
            raise ValueError(f"images of {images.shape[1]}x{images.shape[2]} px given to an encoder trained on "
                             f"{self.image_size}x{self.image_size} px")
        device = self.encoder.normalize.mean.device
        x = images.to(device, non_blocking=True).permute(0, 3, 1, 2).float()
        return self.encoder(x)

    def forward(self, images) -> torch.Tensor:
        return self.embed(images)


def is_checkpoint(folder: Path) -> bool:
    return (Path(folder) / ENCODER_FILE).is_file()


def encoder_fingerprint(folder: Path) -> str | None:
    """What names an encoder wherever its folder lies: its weights file's fingerprint (None without one)."""
    return file_fingerprint(Path(folder) / ENCODER_FILE)


def load_encoder(path: str | Path, device: str | torch.device = "cpu") -> FrozenEncoder:
    """The frozen encoder of a checkpoint folder written by `mstactile pretrain`."""
    folder = Path(path)
    if not is_checkpoint(folder) and (folder / TRAIN_STATE_FILE).is_file():
        raise ValueError(f"{str(folder)!r} holds an unfinished pretraining run (no {ENCODER_FILE} yet); "
                         "finish it with `mstactile pretrain --resume` and the same options")
    if not is_checkpoint(folder):
        raise ValueError(f"{str(folder)!r} is not an encoder checkpoint (no {ENCODER_FILE} in it)")
    saved = load_torch_file(folder / ENCODER_FILE, "the encoder checkpoint")
    if not isinstance(saved, dict) or not {"spec", "state_dict"} <= saved.keys():
        raise ValueError(f"{str(folder / ENCODER_FILE)!r} is not an encoder of `mstactile pretrain` "
                         "(no spec and state_dict in it)")
    encoder = ImageEncoder(**saved["spec"])
    encoder.load_state_dict(saved["state_dict"])
    return FrozenEncoder(encoder.to(device))
