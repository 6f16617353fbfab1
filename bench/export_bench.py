"""Export speed and size: LeRobot v3.0 video encoding per camera stream, DP3 point-cloud sampling.

    .venv/bin/python bench/export_bench.py [--frames 450] [--episodes 3] [--size 256x192] [--fps 30]
                                           [--configs svtav1-stream,h264-stream,...] [--verbose]

Writes --episodes episodes of --frames frames (15 s at 30 fps by default: lerobot#1434 measured
30-40 s to encode one such episode) with two camera views through ``storage.lerobot_writer``
(lerobot's add_frame / save_episode / finalize, then our checks and publish), for each encoding
configuration: SVT-AV1 or libx264 (lerobot's ``vcodec`` libsvtav1 / h264), frames streamed to
encoder threads or written as PNG files and encoded at save_episode (``streaming_encoding``),
lerobot's image statistics on every pixel (``-full``) or subsampled by 2 (the writer's default).
The images are structured, not noise: colour gradients, moving discs and a little sensor noise.

Prints per configuration: frames per second per camera stream (frames of one stream / wall
time, both streams encoding at once; goal >= 100), the process CPU seconds per frame and stream,
the dataset size per episode minute (videos, parquet, total), the cost of loading one training
item (both views decoded) with LeRobotDataset's defaults, and the PSNR of the decoded frames. Then the raw PyAV encoder speed of one
stream with lerobot's options (the ceiling: what lerobot adds is its per-frame image statistics),
and the DP3 point-cloud cost per frame (two 84x84 depth views -> 1024 points). Wall times on a
shared machine vary with its load; CPU seconds per frame vary less.
"""

from __future__ import annotations

import argparse
import io
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from storage.lerobot_writer import EpisodeFrames, LeRobotExport, VideoEncoding  # noqa: E402

CONFIGS = {
    "h264-stream": VideoEncoding(vcodec="h264", streaming=True),  # the writer's default
    "h264-stream-full": VideoEncoding(vcodec="h264", streaming=True, subsample_stats=False),
    "h264-png": VideoEncoding(vcodec="h264", streaming=False),
    "svtav1-stream": VideoEncoding(vcodec="libsvtav1", streaming=True),
    "svtav1-stream-full": VideoEncoding(vcodec="libsvtav1", streaming=True, subsample_stats=False),
    "svtav1-png": VideoEncoding(vcodec="libsvtav1", streaming=False),
}
VIEWS = ["left", "right"]


def camera_frames(n: int, w: int, h: int, seed: int) -> np.ndarray:
    """(n, h, w, 3) uint8: gradients, two moving discs, mild noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    base = np.stack([xx / w * 180 + 40, yy / h * 160 + 50, np.full_like(xx, 90 + 10 * seed)], -1)
    out = np.empty((n, h, w, 3), np.uint8)
    for t in range(n):
        img = base.copy()
        for k, colour in enumerate(([230, 60, 40], [40, 200, 90])):
            cx = w * (0.5 + 0.35 * np.sin(0.05 * t + 2 * k + seed))
            cy = h * (0.5 + 0.3 * np.cos(0.04 * t + k))
            img[(xx - cx) ** 2 + (yy - cy) ** 2 < (0.08 * w) ** 2] = colour
        img += rng.normal(0, 2.0, img.shape).astype(np.float32)
        out[t] = np.clip(img, 0, 255).astype(np.uint8)
    return out


def cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)  # lerobot's PNG path encodes in worker processes
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def folder_mb(path: Path, pattern: str) -> float:
    return sum(p.stat().st_size for p in path.rglob(pattern)) / 1e6


def bench_config(name: str, enc: VideoEncoding, episodes: list[EpisodeFrames], w: int, h: int, fps: int,
                 tmp: Path) -> None:
    out = tmp / name
    t0, c0 = time.perf_counter(), cpu_s()
    with LeRobotExport(out, "bench/export", fps, [f"s{i}" for i in range(8)], [f"a{i}" for i in range(7)],
                       VIEWS, (w, h), content_key=name, encoding=enc) as ex:
        for ep in episodes:
            ex.add_episode(ep)
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    frames = sum(ep.num_frames for ep in episodes)
    minutes = frames / fps / 60
    video, data, total = folder_mb(out, "*.mp4"), folder_mb(out / "data", "*.parquet"), folder_mb(out, "*")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("bench/export", root=out)  # lerobot's default decoder (torchcodec)
    picks = np.random.default_rng(0).choice(len(ds), 41, replace=False)
    ds[int(picks[0])]  # opens the decoders
    t0 = time.perf_counter()
    psnr = []
    for i in picks[1:]:
        item = ds[int(i)]
        ep, f = divmod(int(i), episodes[0].num_frames)
        decoded = item[f"observation.images.{VIEWS[0]}"].numpy().transpose(1, 2, 0) * 255.0
        mse = np.mean((decoded - episodes[ep].images[VIEWS[0]][f]) ** 2)
        psnr.append(10 * np.log10(255.0**2 / max(mse, 1e-10)))
    decode_ms = (time.perf_counter() - t0) / (len(picks) - 1) * 1e3
    print(f"{name:18s} {frames / wall:5.0f} fps/stream  {cpu / (frames * len(VIEWS)) * 1e3:5.1f} CPU ms/frame  "
          f"{wall / len(episodes):5.1f} s/episode  {video / minutes:5.2f} MB video + {data / minutes:4.2f} MB "
          f"parquet = {total / minutes:5.2f} MB per episode minute  | load {decode_ms:4.0f} ms/item "
          f"({ds.video_backend}, {len(VIEWS)} views), PSNR {np.mean(psnr):4.1f} dB", flush=True)


def bench_raw_encoder(frames: np.ndarray, fps: int) -> None:
    import av
    from lerobot.datasets.video_utils import _get_codec_options

    for vcodec in ("libsvtav1", "h264"):
        buf = io.BytesIO()
        t0 = time.perf_counter()
        with av.open(buf, "w", format="mp4") as c:
            s = c.add_stream(vcodec, fps, options=_get_codec_options(vcodec))
            s.width, s.height, s.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
            for f in frames:
                for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                    c.mux(p)
            for p in s.encode():
                c.mux(p)
        print(f"raw PyAV {vcodec:9s} (lerobot's g=2 crf=30 options): {len(frames) / (time.perf_counter() - t0):6.0f} "
              "fps, one stream")
    from lerobot.datasets.compute_stats import RunningQuantileStats

    stats = RunningQuantileStats()
    t0 = time.perf_counter()
    for f in frames[:50]:
        stats.update(f.reshape(-1, 3))
    print(f"lerobot's streaming image stats (RunningQuantileStats.update): {(time.perf_counter() - t0) / 50 * 1e3:.1f} "
          "ms per frame and stream")


def bench_pointcloud() -> None:
    from howtransfer.export import DepthView, dp3_point_cloud

    rng = np.random.default_rng(0)
    K = np.array([[80.0, 0, 41.5], [0, 80.0, 41.5], [0, 0, 1]])
    views = []
    for k in range(2):
        T = np.eye(4)
        T[:3, 3] = [0.3 * k, 0, 0]
        views.append(DepthView(rng.uniform(0.5, 1.0, (84, 84)), rng.integers(0, 256, (84, 84, 3), dtype=np.uint8),
                               K, T))
    t0 = time.perf_counter()
    for _ in range(20):
        dp3_point_cloud(views, [-1, -1, 0], [1, 1, 2], n_points=1024)
    print(f"DP3 point cloud (2 views 84x84 -> fuse, crop, FPS 1024): {(time.perf_counter() - t0) / 20 * 1e3:.0f} ms "
          "per frame")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=450)
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--size", default="256x192")
    ap.add_argument("--fps", type=int, default=30)
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--verbose", action="store_true", help="keep FFmpeg's and SVT-AV1's log lines on stderr")
    a = ap.parse_args()
    if not a.verbose:  # lerobot restores FFmpeg's own logger, which prints every encoder's settings
        os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
    w, h = (int(x) for x in a.size.split("x"))
    import lerobot.datasets.lerobot_dataset  # noqa: F401  (import once, outside the timings: ~10 s)

    rng = np.random.default_rng(1)
    episodes = [EpisodeFrames(state=rng.normal(size=(a.frames, 8)), action=rng.normal(size=(a.frames, 7)),
                              images={v: camera_frames(a.frames, w, h, 2 * e + k) for k, v in enumerate(VIEWS)},
                              task="pick up the cube") for e in range(a.episodes)]
    print(f"{a.episodes} episodes x {a.frames} frames x {len(VIEWS)} views at {w}x{h}, {a.fps} fps")
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.configs.split(","):
            bench_config(name, CONFIGS[name], episodes, w, h, a.fps, Path(tmp))
    bench_raw_encoder(episodes[0].images["left"], a.fps)
    bench_pointcloud()


if __name__ == "__main__":
    main()
