"""Per-episode table texture and lighting, drawn from the episode's seeded numpy generator."""

from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

TEXTURE_FAMILIES = ("checker", "stripes", "noise", "wood", "dots", "plain")
TEXTURE_SIZE = 256
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def _colours(rng: np.random.RandomState, n: int) -> np.ndarray:
    return rng.uniform(0.05, 0.95, size=(n, 3))


def _blend(mask: np.ndarray, c0: np.ndarray, c1: np.ndarray) -> np.ndarray:
    return mask[..., None] * c1 + (1 - mask[..., None]) * c0


def procedural_texture(family: str, rng: np.random.RandomState) -> np.ndarray:
    """A (256, 256, 3) uint8 texture of one procedural family."""
    s = TEXTURE_SIZE
    y, x = np.mgrid[0:s, 0:s] / s
    c0, c1 = _colours(rng, 2)
    if family == "checker":
        n = rng.randint(2, 12)
        mask = ((np.floor(x * n) + np.floor(y * n)) % 2).astype(float)
    elif family == "stripes":
        angle, n = rng.uniform(0, np.pi), rng.randint(3, 20)
        mask = (np.sin(2 * np.pi * n * (x * np.cos(angle) + y * np.sin(angle))) > 0).astype(float)
    elif family == "noise":
        cells = int(rng.randint(4, 32))
        coarse = rng.uniform(0, 1, size=(cells, cells)).astype(np.float32)
        mask = cv2.resize(coarse, (s, s), interpolation=cv2.INTER_CUBIC).clip(0, 1)
    elif family == "wood":
        cx, cy, n = rng.uniform(-0.5, 1.5), rng.uniform(-0.5, 1.5), rng.uniform(10, 40)
        r = np.hypot(x - cx, (y - cy) * 0.3)
        mask = 0.5 + 0.5 * np.sin(2 * np.pi * n * r + 3 * np.sin(8 * x))
    elif family == "dots":
        n = rng.randint(4, 16)
        fx, fy = (x * n) % 1 - 0.5, (y * n) % 1 - 0.5
        mask = (np.hypot(fx, fy) < rng.uniform(0.15, 0.45)).astype(float)
    elif family == "plain":
        mask = np.zeros((s, s))
    else:
        raise ValueError(f"unknown texture family {family!r}; allowed: {', '.join(TEXTURE_FAMILIES)}")
    return (255 * _blend(mask, c0, c1)).astype(np.uint8)


def texture_images(folder: str | Path) -> list[Path]:
    """Image files under a texture folder (e.g. the DTD's images/<class>/*.jpg), sorted."""
    root = Path(folder).expanduser()
    if not str(folder).strip() or not root.is_dir():  # '' would be the working directory
        raise ValueError(f"texture folder {str(folder)!r} does not exist; give a folder of .jpg/.png images")
    images = sorted(p for p in root.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise ValueError(f"texture folder {str(root)!r} holds no .jpg/.png images")
    return images


def load_texture_image(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"texture image {str(path)!r} cannot be read")
    image = cv2.resize(image, (TEXTURE_SIZE, TEXTURE_SIZE), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


@dataclass(frozen=True)
class Lighting:
    ambient: tuple[float, float, float]
    directions: tuple[tuple[float, float, float], ...]  # unit vectors the light travels along
    colours: tuple[tuple[float, float, float], ...]  # colour x intensity

    def to_dict(self) -> dict:
        return asdict(self)


DEFAULT_LIGHTING = Lighting(
    ambient=(0.3, 0.3, 0.3),
    directions=((0.577, 0.577, -0.577), (0.0, 0.0, -1.0)),
    colours=((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)),
)


def random_lighting(rng: np.random.RandomState, n_lights: int = 2) -> Lighting:
    """Ambient level, and per light a direction from above, a tint and an intensity."""
    ambient = tuple(float(v) for v in np.full(3, rng.uniform(0.1, 0.5)) * rng.uniform(0.85, 1.0, 3))
    directions, colours = [], []
    for _ in range(n_lights):
        azimuth, elevation = rng.uniform(0, 2 * np.pi), rng.uniform(np.pi / 6, np.pi / 2)
        d = -np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        tint = rng.uniform(0.7, 1.0, 3)
        directions.append(tuple(float(v) for v in d))
        colours.append(tuple(float(v) for v in tint * rng.uniform(0.3, 1.5)))
    return Lighting(ambient, tuple(directions), tuple(colours))
