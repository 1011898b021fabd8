"""Where a collection's episodes live on disk until the final merge.

OUT/journal/episode_000042.npz   a finished episode's arrays, written atomically right after it
                                 is simulated: what survives a kill -9 of a shard in progress
OUT/shards/episodes_000040-000059/
                                 a finalized LeRobot dataset of consecutive episodes, moved into
                                 place atomically; its episodes then leave the journal

A shard holds several episodes because LeRobot's fixed cost per dataset (creating, finalizing,
and above all loading it again in `aggregate_datasets`) is as large as writing an
episode. At the end the shards, in episode order, are merged with LeRobot's `aggregate_datasets`.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from maniskill_tactile.atomic import atomic_path, write_text
from maniskill_tactile.constants import CONTROL_HZ

EPISODES_FILE = "mstactile_episodes.jsonl"  # our per-episode metadata, in each shard and in OUT/meta
CONFIG_FILE = "mstactile_collection.json"  # the collection's options: in OUT, then in OUT/meta
SENSOR_FILE = "tactile_sensor.json"  # the tactile sensor's spec (schema.sensor_record): in OUT, then in OUT/meta
# video codec -> the encoder's constant rate factor: h264 at 23 and AV1 at LeRobot's 30 gave the
# same picture quality on wrist frames (29.5 dB PSNR at 64 x 64)
VIDEO_CRF = {"h264": 23, "libsvtav1": 30}


@dataclass
class Episode:
    """One collected episode: every LeRobot feature stacked over its frames, plus metadata."""

    arrays: dict[str, np.ndarray]
    task: str
    meta: dict

    @property
    def index(self) -> int:
        return self.meta["episode_index"]

    def frames(self):
        """The LeRobot frames (`add_frame` takes one dict per step)."""
        for t in range(self.meta["frames"]):
            yield {**{key: value[t] for key, value in self.arrays.items()}, "task": self.task}


# ---------------------------------------------------------------- journal
def journal_path(out: Path, index: int) -> Path:
    return out / "journal" / f"episode_{index:06d}.npz"


def save_to_journal(out: Path, episode: Episode):
    path = journal_path(out, episode.index)
    with atomic_path(path) as temporary:
        np.savez(temporary, **episode.arrays, _task=np.array(episode.task), _meta=np.array(json.dumps(episode.meta)))


def load_from_journal(out: Path, index: int) -> Episode:
    with np.load(journal_path(out, index)) as data:
        arrays = {key: data[key] for key in data.files if not key.startswith("_")}
        return Episode(arrays, str(data["_task"]), json.loads(str(data["_meta"])))


def journaled(out: Path) -> list[int]:
    return sorted(int(p.stem.split("_")[1]) for p in (out / "journal").glob("episode_*.npz"))


# ---------------------------------------------------------------- shards
def finished_shards(out: Path) -> dict[Path, range]:
    """Finalized shards in episode order, each with the episode indices it holds."""
    shards = {}
    for path in (out / "shards").glob("episodes_*"):
        first, last = (int(i) for i in path.name.split("_")[1].split("-"))
        shards[path] = range(first, last + 1)
    return dict(sorted(shards.items(), key=lambda item: item[1].start))


class ShardWriter:
    """Consecutive episodes into one LeRobot dataset: `add` one or more, then `commit` once."""

    def __init__(self, out: Path, first: int, features: dict, video_codec: str | None):
        """`video_codec`: a key of VIDEO_CRF, or None where the frames are stored as images."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        from maniskill_tactile.data.lerobot_patches import set_streaming_crf

        self.out, self.episodes = out, []
        self.tmp = out / "shards" / f".tmp-{first:06d}"
        shutil.rmtree(self.tmp, ignore_errors=True)
        # streaming encoding: frames go to the video encoder (a thread) as they are added, instead
        # of to temporary PNGs read back for encoding and stats. Its queue is unbounded because
        # LeRobot drops a frame (logging a warning) when the encoder is 0.1 s behind a full
        # queue; it holds at most one episode's frames, which are in memory anyway.
        use_videos = video_codec is not None
        self.dataset = LeRobotDataset.create(repo_id=f"mstactile/shard_{first:06d}", fps=CONTROL_HZ, root=self.tmp,
                                             robot_type="panda_tactile", features=features, use_videos=use_videos,
                                             vcodec=video_codec or "libsvtav1", streaming_encoding=use_videos,
                                             encoder_queue_maxsize=0)
        if use_videos:
            set_streaming_crf(self.dataset, VIDEO_CRF[video_codec])

    def add(self, episode: Episode):
        for frame in episode.frames():
            self.dataset.add_frame(frame)
        self.dataset.save_episode()
        self.episodes.append(episode.meta)

    def commit(self):
        """Finalize, move into shards/ under the name of its episode range, drop those episodes
        from the journal."""
        self.dataset.finalize()
        write_text(self.tmp / EPISODES_FILE, "".join(json.dumps(e) + "\n" for e in self.episodes))
        first, last = self.episodes[0]["episode_index"], self.episodes[-1]["episode_index"]
        self.tmp.rename(self.out / "shards" / f"episodes_{first:06d}-{last:06d}")
        for meta in self.episodes:
            journal_path(self.out, meta["episode_index"]).unlink(missing_ok=True)


def merge_shards(out: Path) -> int:
    """Merge the finished shards into one LeRobot dataset at `out`; returns the episode count."""
    from lerobot.datasets.aggregate import aggregate_datasets

    shards = list(finished_shards(out))
    merging = out / "merging"
    shutil.rmtree(merging, ignore_errors=True)
    aggregate_datasets(repo_ids=[f"mstactile/{p.name}" for p in shards], aggr_repo_id="mstactile/collection",
                       roots=shards, aggr_root=merging)
    renumber_statistics(merging)
    lines = "".join((p / EPISODES_FILE).read_text() for p in shards)
    write_text(merging / "meta" / EPISODES_FILE, lines)
    for record in (CONFIG_FILE, SENSOR_FILE):
        shutil.move(str(out / record), merging / "meta" / record)
    for part in merging.iterdir():
        part.rename(out / part.name)
    merging.rmdir()
    shutil.rmtree(out / "shards")
    shutil.rmtree(out / "journal", ignore_errors=True)
    return lines.count("\n")


# LeRobot 0.4.4's aggregate_datasets renumbers these columns in the merged rows, but keeps each
# shard's own numbers in their statistics (huggingface/lerobot#3508, fixed after 0.4.4)
RENUMBERED = {"episode_index": "episode_index", "index": "dataset_from_index"}  # column -> its first value in an episode
UNSHIFTED = ("std", "count")  # the statistics a renumbering leaves as they are


def renumber_statistics(root: Path):
    """Shift the merged dataset's per-episode statistics of the renumbered columns to its own
    numbering, and rebuild their dataset-wide ones from those as LeRobot builds them
    (`aggregate_stats`). `meta/stats.json` is written with sorted keys: LeRobot's merge orders
    them by a set's iteration, which changes from process to process."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import aggregate_stats

    per_episode = []
    for path in sorted((root / "meta" / "episodes").rglob("*.parquet")):
        table = pq.read_table(path)
        stats = [{} for _ in range(table.num_rows)]
        for column, first in RENUMBERED.items():
            shift = table[first].to_numpy() - np.array([m[0] for m in table[f"stats/{column}/min"].to_pylist()])
            for name in [n for n in table.column_names if n.startswith(f"stats/{column}/")]:
                field, stat = table.schema.field(name), name.rsplit("/", 1)[1]
                rows = table[name].to_pylist()
                if stat not in UNSHIFTED:
                    rows = [[value + int(by) for value in row] for row, by in zip(rows, shift)]
                    table = table.set_column(table.schema.get_field_index(name), field, pa.array(rows, field.type))
                for episode, row in zip(stats, rows):
                    episode.setdefault(column, {})[stat] = np.array(row)
        per_episode += stats
        with atomic_path(path) as temporary:
            pq.write_table(table, temporary)
    path = root / "meta" / "stats.json"
    dataset_stats = json.loads(path.read_text())
    for column, merged in aggregate_stats(per_episode).items():
        dataset_stats[column] = {stat: value.tolist() for stat, value in merged.items()}
    write_text(path, json.dumps(dataset_stats, indent=4, sort_keys=True))
