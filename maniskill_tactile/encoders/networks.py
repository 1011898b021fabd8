"""Image encoders (wrist RGB -> embedding) and the decoder of the reconstruction objective.

Every encoder takes float images (N, 3, S, S) already normalized by `Normalize` and returns
(N, D) through a linear layer and a LayerNorm, as the SAC-AE / DrQ encoders do.
"""

from pathlib import Path

import torch
from torch import nn

from maniskill_tactile.config import DEFAULT_WRIST_CAMERA_FOV
from maniskill_tactile.paths import load_torch_file

ARCHITECTURES = ("conv", "keypoints", "resnet18")
IMAGENET_MEAN, IMAGENET_STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)


class Normalize(nn.Module):
    """uint8-range images (N, 3, H, W) -> (x / 255 - mean) / std; mean and std travel with the weights."""

    def __init__(self, mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25)):
        super().__init__()
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return (images / 255.0 - self.mean) / self.std


def conv_layers(strides: list[int], channels: int) -> list[nn.Module]:
    """3x3 convs with `channels` channels and ReLUs, one per stride (a flat list: the saved
    checkpoints' parameter names count the layers of one Sequential)."""
    layers, in_channels = [], 3
    for stride in strides:
        layers += [nn.Conv2d(in_channels, channels, 3, stride=stride), nn.ReLU()]
        in_channels = channels
    return layers


def check_conv_size(architecture: str, image_size: int) -> int:
    """-> the stride-2 layers that bring `image_size` to 64 px's scale (64 px: 0, 128 px: 1)."""
    if image_size < 32 or image_size & (image_size - 1):
        raise ValueError(f"image size {image_size} is not allowed for the {architecture} encoder; "
                         "it must be a power of two >= 32 (64 and 128 are the designed sizes)")
    return max(0, (image_size // 64).bit_length() - 1)


class ConvEncoder(nn.Module):
    """SAC-AE / DrQ style: 3x3 convs with 32 channels (the first two with stride 2, one more
    stride-2 layer per doubling of the size beyond 64 px), then linear + LayerNorm."""

    def __init__(self, image_size: int, embedding_dim: int, channels: int = 32):
        super().__init__()
        strided = 2 + check_conv_size("conv", image_size)
        self.convs = nn.Sequential(*conv_layers([2] * strided + [1, 1], channels), nn.Flatten())
        with torch.no_grad():
            flat = self.convs(torch.zeros(1, 3, image_size, image_size)).shape[1]
        self.head = nn.Sequential(nn.Linear(flat, embedding_dim), nn.LayerNorm(embedding_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.convs(x))


class SpatialSoftmax(nn.Module):
    """Feature maps (N, C, H, W) -> (N, 2C): each channel's expected image position (x, y in
    -1..1) under a softmax over its pixels, with a learned temperature (Levine et al. 2016)."""

    def __init__(self, height: int, width: int):
        super().__init__()
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("grid", torch.stack([xs.flatten(), ys.flatten()], 1))  # (H W, 2)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        attention = torch.softmax(x.flatten(2) / self.log_temperature.exp(), dim=-1)  # (N, C, H W)
        return (attention @ self.grid).flatten(1)


class KeypointEncoder(nn.Module):
    """Convs that keep the resolution (one stride-2 layer at 64 px), a 1x1 conv to `keypoints`
    maps, their spatial softmax, then linear + LayerNorm: the embedding is built from where
    things are in the image, which a small object among table textures needs (robomimic's
    visual encoders end the same way)."""

    def __init__(self, image_size: int, embedding_dim: int, channels: int = 32, keypoints: int = 32):
        super().__init__()
        strides = [2] * (1 + check_conv_size("keypoints", image_size)) + [1, 1, 1]
        self.convs = nn.Sequential(*conv_layers(strides, channels), nn.Conv2d(channels, keypoints, 1))
        with torch.no_grad():
            _, _, height, width = self.convs(torch.zeros(1, 3, image_size, image_size)).shape
        self.keypoints = SpatialSoftmax(height, width)
        self.head = nn.Sequential(nn.Linear(2 * keypoints, embedding_dim), nn.LayerNorm(embedding_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.keypoints(self.convs(x)))


class ResNet18Encoder(nn.Module):
    """torchvision's ResNet-18 (random init, or weights from a local torchvision state-dict
    file) with its classifier replaced by linear + LayerNorm."""

    def __init__(self, embedding_dim: int, weights: Path | None = None):
        super().__init__()
        from torchvision.models import resnet18

        backbone = resnet18(weights=None)
        if weights is not None:
            state = load_torch_file(weights, "--resnet-weights")
            if not isinstance(state, dict):
                raise ValueError(f"--resnet-weights={str(weights)!r} holds a {type(state).__name__}, not a state dict")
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
    if architecture == "keypoints":
        return KeypointEncoder(image_size, embedding_dim)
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
    from the state dict), with the wrist camera's field of view its images were taken with."""

    def __init__(self, architecture: str, image_size: int, embedding_dim: int,
                 mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25), resnet_weights: Path | None = None,
                 camera_fov: float = DEFAULT_WRIST_CAMERA_FOV):
        super().__init__()
        if embedding_dim < 1:
            raise ValueError(f"--embedding-dim={embedding_dim} is not allowed; it must be >= 1")
        self.spec = dict(architecture=architecture, image_size=image_size, embedding_dim=embedding_dim,
                         camera_fov=camera_fov)
        self.normalize = Normalize(mean, std)
        self.network = build_encoder(architecture, image_size, embedding_dim, resnet_weights)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.network(self.normalize(images))
