"""Opening a dataset folder with LeRobot's own reader, with a one-line refusal of one it cannot read."""

from __future__ import annotations

from pathlib import Path


def open_lerobot(root: Path, repo_id: str, hint: str = "", **options):
    """LeRobotDataset of `root`; ValueError naming the folder where it is no LeRobot dataset
    (`hint`, if any, follows the missing-metadata message) or LeRobot cannot read its metadata."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if not (root / "meta" / "info.json").is_file():
        raise ValueError(f"{str(root)!r} is not a LeRobot dataset (no meta/info.json){hint}")
    if not any((root / "data").glob("**/*.parquet")):  # LeRobot would try to download them from the Hub
        raise ValueError(f"{str(root)!r} has LeRobot metadata but no data files (data/**/*.parquet)")
    try:
        return LeRobotDataset(repo_id, root=root, **options)
    except (KeyError, TypeError, AttributeError, IndexError, ValueError, FileNotFoundError) as error:
        # A truncated or hand-edited meta/ folder: LeRobot reads it field by field.
        raise ValueError(f"{str(root)!r} is not a readable LeRobot dataset: {type(error).__name__}: {error}") from None
