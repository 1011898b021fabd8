"""The record of a trained policy's folder (DIR/policy.json, written by `mstactile train`): read by
the policy specs to check `checkpoint:DIR` before any env or agent exists, and by the trained
policy that acts from it."""

import json
from pathlib import Path

from maniskill_tactile.records import file_fingerprint

POLICY_FILE, WEIGHTS_FILE = "policy.json", "agent.pt"


def checkpoint_record(folder: str | None) -> dict:
    """The checked DIR/policy.json of a trained policy."""
    path = Path(folder or "") / POLICY_FILE
    if not folder or not path.is_file():
        raise ValueError(f"policy 'checkpoint:{folder or ''}' is not allowed; {str(path)!r} does not exist")
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{str(path)!r} is not valid JSON: {exc}") from None
    missing = [key for key in ("algorithm", "env", "train_objects") if key not in record]
    if missing:
        raise ValueError(f"{str(path)!r} lacks the key {missing[0]!r}; a trained policy's {POLICY_FILE} "
                         "has algorithm, env, encoder and train_objects")
    return record


def policy_fingerprint(spec: str) -> str | None:
    """What names a trained policy (`checkpoint:DIR`) wherever its folder lies: its weights file's
    fingerprint; None for the other policy kinds, and where DIR holds no weights."""
    prefix, _, folder = spec.partition(":")
    return file_fingerprint(Path(folder) / WEIGHTS_FILE) if prefix == "checkpoint" and folder else None
