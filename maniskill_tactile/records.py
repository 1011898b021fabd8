"""Comparing a run's recorded options with the options of a rerun (resume, or a pipeline step
whose output exists): every stage refuses to continue work made with other options."""

import hashlib
import json
from pathlib import Path


def as_record(value):
    """`value` as it reads back from JSON (tuples as lists, paths as strings)."""
    return json.loads(json.dumps(value, default=str))


def first_difference(recorded, requested, prefix: str = "") -> str | None:
    """The dotted name of the first option (in sorted order, nested dicts walked) whose value
    differs between two records; None when they agree."""
    if isinstance(recorded, dict) and isinstance(requested, dict):
        for key in sorted(set(recorded) | set(requested)):
            found = first_difference(recorded.get(key), requested.get(key), f"{prefix}{key}.")
            if found:
                return found
        return None
    return prefix.rstrip(".") if as_record(recorded) != as_record(requested) else None


def with_defaults(recorded: dict, defaults: dict) -> dict:
    """`recorded` with the options it lacks (added to the toolkit after it was written) at their
    defaults, nested dicts walked: an old run is compared as what it was, a run of those defaults."""
    merged = dict(defaults)
    for key, value in recorded.items():
        merged[key] = with_defaults(value, defaults[key]) if isinstance(value, dict) and isinstance(
            defaults.get(key), dict) else value
    return merged


def file_fingerprint(path: Path) -> str | None:
    """The SHA-256 of a file's bytes (None where there is no such file): what names its content
    wherever it lies."""
    path = Path(path)
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def fingerprint_key(key: str) -> str:
    """Where a record keeps, beside the path option `key`, the fingerprint of what it named."""
    return f"{key}_fingerprint"


def with_fingerprint(record: dict, key: str, fingerprint: str | None) -> dict:
    """`record` as written, with the fingerprint of what its path option `key` names beside it
    (none to add: `record` as it is); `compared_by_content` reads it back."""
    return record | {fingerprint_key(key): fingerprint} if fingerprint else record


def compared_by_content(requested: dict, recorded: dict, key: str, fingerprint: str | None) -> tuple[dict, dict]:
    """(requested, recorded) as a rerun compares them, where `recorded` may hold, beside the path
    option `key`, the fingerprint of what it named. What `requested[key]` names now (`fingerprint`)
    is the same option when it holds the same content under another path (a run folder moved or
    copied names its own files), and another option when its content changed under the same path
    (a policy trained further, an encoder pretrained again): then the fingerprints are what differs.
    A record written before the fingerprints is compared by its path alone."""
    recorded = dict(recorded)
    held = recorded.pop(fingerprint_key(key), None)
    if held is None:
        return requested, recorded
    if held == fingerprint:
        return requested | {key: recorded[key]}, recorded
    return requested | {fingerprint_key(key): fingerprint}, recorded | {fingerprint_key(key): held}
