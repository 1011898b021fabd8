"""Object splits: versioned JSON files shipped with the package (maniskill_tactile/objects/splits/,
package data, so an installed wheel has them too; $MSTACTILE_SPLITS_DIR points elsewhere).

A split lists object ids. Built-in family (pybullet random objects): `train10` within
`train100`, and a disjoint `heldout`; YCB: `ycb_train10` and `ycb_heldout`. Splits are drawn
from the graspable objects of a source with a fixed seed; the graspability measurements they
were drawn from are stored beside them (`<source>_graspability.json`), so a split can be
rebuilt and checked without recomputing every object.
"""

import json
import os
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np

from maniskill_tactile.objects.sources import RANDOM_COUNT, _ycb_info, ycb_root

SPLIT_VERSION = 1


def splits_dir() -> Path:
    """The folder of the split files: $MSTACTILE_SPLITS_DIR, else the package's own."""
    return Path(os.environ.get("MSTACTILE_SPLITS_DIR") or str(files("maniskill_tactile.objects") / "splits"))


@dataclass(frozen=True)
class Split:
    name: str
    source: str
    seed: int
    objects: tuple[str, ...]
    disjoint_from: tuple[str, ...]
    contained_in: str | None = None

    def to_json(self) -> str:
        return json.dumps(dict(name=self.name, version=SPLIT_VERSION, source=self.source, seed=self.seed,
                               disjoint_from=list(self.disjoint_from), contained_in=self.contained_in,
                               count=len(self.objects), objects=list(self.objects)), indent=1) + "\n"


def split_names() -> list[str]:
    return sorted(p.stem for p in splits_dir().glob("*.json") if not p.stem.endswith("_graspability"))


def load_split(name: str) -> Split:
    path = splits_dir() / f"{name}.json"
    if name.endswith("_graspability") or not path.is_file():
        raise ValueError(f"unknown split {name!r}; splits in {str(splits_dir())!r}: {', '.join(split_names())}")
    data = json.loads(path.read_text())
    return Split(data["name"], data["source"], data["seed"], tuple(data["objects"]),
                 tuple(data["disjoint_from"]), data.get("contained_in"))


def expand_objects(entries) -> list[str]:
    """Object ids from a mix of ids and split names (a single string may be either)."""
    entries = [entries] if isinstance(entries, str) else list(entries)
    names = set(split_names())
    ids: list[str] = []
    for entry in entries:
        ids += list(load_split(entry).objects) if entry in names else [entry]
    return ids


def source_candidates(source: str) -> list[str]:
    if source == "random":
        return [f"random:{i:03d}" for i in range(RANDOM_COUNT)]
    if source == "ycb":
        return [f"ycb:{model}" for model in sorted(_ycb_info(ycb_root()))]
    raise ValueError(f"unknown split source {source!r}; allowed: random, ycb")


def draw_splits(source: str, graspable: list[str], seed: int) -> list[Split]:
    """The splits of a source, drawn from its sorted graspable ids with `seed`."""
    order = list(np.random.RandomState(seed).permutation(sorted(graspable)))
    if source == "random":
        if len(order) < 163:
            raise ValueError(f"only {len(order)} graspable random objects; splits need 100 train + 63 held out")
        train100 = tuple(order[:100])
        return [Split("train100", source, seed, train100, ("heldout",)),
                Split("train10", source, seed, train100[:10], ("heldout",), contained_in="train100"),
                Split("heldout", source, seed, tuple(order[100:200]), ("train100", "train10"))]
    if len(order) < 11:
        raise ValueError(f"only {len(order)} graspable YCB objects; the splits need at least 11")
    return [Split("ycb_train10", source, seed, tuple(order[:10]), ("ycb_heldout",)),
            Split("ycb_heldout", source, seed, tuple(order[10:]), ("ycb_train10",))]


def check_split(split: Split) -> list[str]:
    """Problems of a split's listing (duplicates, overlaps, containment); empty when valid."""
    problems = []
    if len(set(split.objects)) != len(split.objects):
        problems.append(f"{split.name}: lists an object twice")
    for other in split.disjoint_from:
        overlap = sorted(set(split.objects) & set(load_split(other).objects))
        if overlap:
            problems.append(f"{split.name} overlaps {other}: {', '.join(overlap[:5])}")
    if split.contained_in and not set(split.objects) <= set(load_split(split.contained_in).objects):
        problems.append(f"{split.name}: not contained in {split.contained_in}")
    return problems
