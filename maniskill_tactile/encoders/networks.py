"""Image encoders (wrist RGB -> embedding) and the decoder of the reconstruction objective.

Every encoder takes float images (N, 3, S, S) already normalized by `Normalize` and returns
(N, D) through a linear layer and a LayerNorm, as the SAC-AE / DrQ encoders do.
"""

from pathlib import Path

import torch
from torch import nn

ARCHITECTURES = ("conv", "resnet18")
IMAGENET_MEAN, IMAGENET_STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)


class Normalize(nn.Module):
    """uint8-range images (N, 3, H, W) -> (x / 255 - mean) / std; mean and std travel with the weights."""

    def __init__(self, mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25)):
        super().__init__()
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return (images / 255.0 - self.mean) / self.std


class ConvEncoder(nn.Module):
    """SAC-AE / DrQ style: 3x3 convs with 32 channels (the first two with stride 2, one more
    stride-2 layer per doubling of the size beyond 64 px), then linear + LayerNorm."""

    def __init__(self, image_size: int, embedding_dim: int, channels: int = 32):
        super().__init__()
        if image_size < 32 or image_size & (image_size - 1):
            raise ValueError(f"image size {image_size} is not allowed for the conv encoder; "
                             "it must be a power of two >= 32 (64 and 128 are the designed sizes)")
        strided = 2 + max(0, (image_size // 64).bit_length() - 1)  # 64 px: 2, 128 px: 3
        layers, in_channels = [], 3
        for stride in [2] * strided + [1, 1]:
            layers += [nn.Conv2d(in_channels, channels, 3, stride=stride), nn.ReLU()]
            in_channels = channels
        self.convs = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            flat = self.convs(torch.zeros(1, 3, image_size, image_size)).shape[1]
        self.head = nn.Sequential(nn.Linear(flat, embedding_dim), nn.LayerNorm(embedding_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.convs(x))


class ResNet18Encoder(nn.Module):
    """torchvision's ResNet-18 (random init, or weights from a local torchvision state-dict
    file) with its classifier replaced by linear + LayerNorm."""

    def __init__(self, embedding_dim: int, weights: Path | None = None):
        super().__init__()
        from torchvision.models import resnet18

        backbone = resnet18(weights=None)
        if weights is not None:
            state = torch.load(weights, map_location="cpu", weights_only=True)
            state = {k: v for k, v in state.items() if not k.startswith("fc.")}
            missing = [k for k in backbone.load_state_dict(state, strict=False).missing_keys if not k.startswith("fc.")]
            if missing:
                raise ValueError(f"--resnet-weights={str(weights)!r} is not a torchvision ResNet-18 state dict "
                                 f"(missing {missing[0]} and {len(missing) - 1} more)")
        backbone.fc = nn.Identity()
        self.backbone = backbone
        self.head = nn.Sequential(nn.Linear(512, embedding_dim), nn.LayerNorm(embedding_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.backbone(x))


def build_encoder(architecture: str, image_size: int, embedding_dim: int, resnet_weights: Path | None = None) -> nn.Module:
    if architecture == "conv":
        return ConvEncoder(image_size, embedding_dim)
    if architecture == "resnet18":
        return ResNet18Encoder(embedding_dim, resnet_weights)
    raise ValueError(f"--architecture={architecture!r} is not allowed; allowed: {', '.join(ARCHITECTURES)}")


class Decoder(nn.Module):
    """Embedding -> image (N, 3, S, S) in normalized units: linear to (32, S/8, S/8), then three
    stride-2 transposed convs halving the channels (the full-size layers cost the most); used by
    the reconstruction objective only."""

    def __init__(self, image_size: int, embedding_dim: int, channels: int = 32):
        super().__init__()
        self.start = image_size // 8
        self.channels = channels
        self.linear = nn.Linear(embedding_dim, channels * self.start ** 2)
        up, width = [], channels
        for _ in range(3):
            up += [nn.ReLU(), nn.ConvTranspose2d(width, width // 2, 4, stride=2, padding=1)]
            width //= 2
        self.up = nn.Sequential(*up, nn.ReLU(), nn.Conv2d(width, 3, 3, padding=1))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        x = self.linear(z).view(len(z), self.channels, self.start, self.start)
        return self.up(x)


class ImageEncoder(nn.Module):
    """Normalization + encoder network: float images (N, 3, S, S) in 0..255 -> (N, D).
    `spec` is what rebuilds it from a checkpoint (the weights, normalization included, come
    from the state dict)."""

    def __init__(self, architecture: str, image_size: int, embedding_dim: int,
                 mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25), resnet_weights: Path | None = None):
        super().__init__()
        if embedding_dim < 1:
            raise ValueError(f"--embedding-dim={embedding_dim} is not allowed; it must be >= 1")
        self.spec = dict(architecture=architecture, image_size=image_size, embedding_dim=embedding_dim)
        self.normalize = Normalize(mean, std)
        self.network = build_encoder(architecture, image_size, embedding_dim, resnet_weights)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.network(self.normalize(images))
