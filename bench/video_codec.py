"""Is a collection's wrist video a function of its episodes? The main job's encoder data (its
`tiny` preset's collection, 2 workers), collected twice with each video codec: whether the two
videos hold the same bytes, and each collection's wall time and video size."""

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from machine import cpu_steal, stolen_share

CODECS = ("libsvtav1", "h264")
REPEATS = 2


def main_job_collection(out: Path):
    """The CollectConfig the main job (`experiment4 --preset tiny`) runs for its encoder's data."""
    from maniskill_tactile.pipeline.plan import build_plan, find_preset, load_preset

    cfg = build_plan(load_preset(find_preset("tiny")), out, "cpu", progress=False).collections["train"]
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, out=out))


def collect(codec: str) -> tuple[str, float, float, float]:
    """(sha256 of the video, wall seconds, video MB, CPU share stolen meanwhile) of one collection."""
    from maniskill_tactile.data.collect import run_collect

    root = Path(tempfile.mkdtemp(prefix="mstactile-bench-"))
    cfg = dataclasses.replace(main_job_collection(root / "ds"), video_codec=codec)
    start, steal = time.perf_counter(), cpu_steal()
    run_collect(cfg)
    elapsed, stolen = time.perf_counter() - start, stolen_share(steal)
    video = next((root / "ds" / "videos").rglob("*.mp4")).read_bytes()
    shutil.rmtree(root)
    return hashlib.sha256(video).hexdigest(), elapsed, len(video) / 1e6, stolen


def main():
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    runs = {codec: [collect(codec) for _ in range(REPEATS)] for codec in CODECS}
    for codec, results in runs.items():
        same = len({digest for digest, *_ in results}) == 1
        print(f"{codec}: {REPEATS} collections, video bytes the same: {'yes' if same else 'no'}; "
              f"wall {', '.join(f'{s:.1f}' for _, s, _, _ in results)} s; "
              f"video {results[0][2]:.2f} MB; steal {', '.join(f'{x:.0%}' for *_, x in results)}")
    first, second = (sum(s for _, s, _, _ in runs[c]) / REPEATS for c in CODECS)
    print(f"wall time {CODECS[0]} / {CODECS[1]}: {first / second:.2f}")
    out = Path(__file__).parent / "results" / "video_codec.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({codec: [dict(sha256=d, wall_s=s, video_mb=m, steal=x) for d, s, m, x in results]
                               for codec, results in runs.items()}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
