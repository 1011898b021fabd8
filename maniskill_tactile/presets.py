"""Presets: JSON files of a stage's options (the stage folders' `presets/`), applied under the
command line: a preset's value replaces an option still at its default, so what the command line
says wins. Nested configs (such as `env`) are nested objects in the file."""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from pathlib import Path


def load_preset(path: Path, folder: Path | None = None) -> dict:
    """A preset file's options; `path` may also name a file of `folder` without its .json."""
    candidates = [Path(path)] + ([folder / f"{path}.json"] if folder is not None else [])
    for candidate in candidates:
        if candidate.is_file():
            return json.loads(candidate.read_text())
    known = sorted(p.stem for p in folder.glob("*.json")) if folder is not None and folder.is_dir() else []
    raise ValueError(f"--preset={str(path)!r} is not a preset file" + (f"; presets: {', '.join(known)}" if known else ""))


def with_preset(config, folder: Path | None = None):
    """`config` with the values of the preset file its `preset` option names (if any)."""
    if config.preset is None:
        return config
    return apply_preset(config, load_preset(Path(config.preset), folder), f"preset {str(config.preset)!r}")


def apply_preset(config, preset: dict, where: str = "preset"):
    """`config` with the preset's values for the options still at their defaults."""
    fields = {f.name: f for f in dataclasses.fields(config)}
    hints = typing.get_type_hints(type(config))
    changes = {}
    for key, value in preset.items():
        if key not in fields or key == "preset":
            raise ValueError(f"{where} has option {key!r}; allowed: {', '.join(n for n in fields if n != 'preset')}")
        current = getattr(config, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            changes[key] = apply_preset(current, value, f"{where}.{key}")
        elif current == _default(fields[key]):
            changes[key] = _convert(value, hints[key])
    return dataclasses.replace(config, **changes)


def _default(field: dataclasses.Field):
    if field.default is not dataclasses.MISSING:
        return field.default
    return field.default_factory() if field.default_factory is not dataclasses.MISSING else dataclasses.MISSING


def _convert(value, kind):
    """A JSON value as the option's type: lists become tuples, strings paths, where it says so."""
    if value is None:
        return None
    if typing.get_origin(kind) in (typing.Union, types.UnionType):  # X | None: the X
        kind = next(k for k in typing.get_args(kind) if k is not type(None))
    if typing.get_origin(kind) is tuple:
        item = (typing.get_args(kind) or (object,))[0]
        return tuple(_convert(v, item) for v in value)
    if kind is Path:
        return Path(value)
    return value
