"""The torch device an option names (`--device`), refused at once where it cannot run here."""

import torch

DEVICES = "cpu, cuda, cuda:N or auto"


def resolve_device(name: str) -> torch.device:
    """`auto`: a GPU where there is one, else the CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        device = None
    if device is None or device.type not in ("cpu", "cuda"):
        raise ValueError(f"--device={name!r} is not allowed; use {DEVICES}")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device={name!r}: no CUDA device is available here")
    return device
