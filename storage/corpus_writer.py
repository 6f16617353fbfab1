"""Writes one ``SyntheticDemo`` into a corpus folder in CORPUS_FORMAT.md form.

Layout written (paths relative to the corpus)::

    <demo_id>/
      demo.json              fps, task, views (K, dist, T_world_camera, image_size), units, table
      left.mp4  right.mp4    H.264 (libx264, yuv420p), one frame per demo frame
      depth_left/ ...        optional: 000000.png ... uint16 millimetres, 0 = no reading
      hands_left.parquet     simulated detections, CORPUS_FORMAT columns (+ optional keypoints_3d_hand)
      hands_right.parquet
      annotations.json       ground truth (contacts, wrist, keypoints_3d, objects, manipulated, ...)

The demo is written into a hidden temporary folder beside the target and renamed into place
only when complete (a killed run never leaves a half demo that passes for a whole one).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from howtransfer.synth.demo import SyntheticDemo
from schemas.ingest import PRECOMPUTED_HANDS_OPTIONAL, PRECOMPUTED_HANDS_REQUIRED

HANDS_FILE = "hands_{view}.parquet"
VIDEO_FILE = "{view}.mp4"
DEPTH_DIR = "depth_{view}"
DEPTH_FILE = "{index:06d}.png"
HANDS_SCHEMA = pa.schema([*PRECOMPUTED_HANDS_REQUIRED.items(), ("bbox", PRECOMPUTED_HANDS_OPTIONAL["bbox"])])
HANDS_SCHEMA_3D = HANDS_SCHEMA.append(pa.field("keypoints_3d_hand", PRECOMPUTED_HANDS_OPTIONAL["keypoints_3d_hand"]))
VIDEO_OPTIONS = {"preset": "ultrafast", "crf": "16"}  # near-lossless, fast (DESIGN §10: ~170 fps)


class _VideoWriter:
    """One H.264 stream; ``finalize`` flushes and closes (idempotent)."""

    def __init__(self, path: Path, fps: float, size: tuple[int, int]):
        self._c = av.open(str(path), mode="w")
        self._s = self._c.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
        self._s.width, self._s.height = size
        self._s.pix_fmt = "yuv420p"
        self._s.options = dict(VIDEO_OPTIONS)
        self._s.codec_context.thread_count = 1  # workers run in parallel already
        self._open = True

    def write(self, rgb) -> None:
        for packet in self._s.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
            self._c.mux(packet)

    def finalize(self) -> None:
        if self._open:
            self._open = False
            try:
                for packet in self._s.encode():
                    self._c.mux(packet)
            finally:
                self._c.close()


def hands_table(demo: SyntheticDemo, view: str) -> pa.Table:
    """The hands_<view>.parquet table of one view (HANDS_SCHEMA, or HANDS_SCHEMA_3D when the
    simulated detector gives metric 3D hand keypoints)."""
    d = demo.detections[view]
    n = len(d.frame)
    cols = {
        "frame": pa.array(d.frame, pa.int32()),
        "score": pa.array(d.score, pa.float32()),
        "handedness": pa.array([d.handedness] * n, pa.string()),
        "keypoints_2d": pa.FixedSizeListArray.from_arrays(pa.array(d.keypoints_2d.reshape(-1), pa.float32()), 42),
        "bbox": pa.FixedSizeListArray.from_arrays(pa.array(d.bbox.reshape(-1), pa.float32()), 4),
    }
    if d.keypoints_3d_hand is None:
        return pa.table(cols, schema=HANDS_SCHEMA)
    cols["keypoints_3d_hand"] = pa.FixedSizeListArray.from_arrays(
        pa.array(np.asarray(d.keypoints_3d_hand, np.float32).reshape(-1), pa.float32()), 63)
    return pa.table(cols, schema=HANDS_SCHEMA_3D)


def _write_json(path: Path, obj: dict) -> None:
    with open(path, "w") as f:
        json.dump(obj, f, separators=(",", ":"))


def write_demo(demo: SyntheticDemo, corpus_dir: Path, *, render: bool = True) -> Path:
    """Write ``demo`` to ``corpus_dir/<demo_id>/`` atomically; returns that folder.

    render=False writes everything but the videos and depth (a corpus that ingest rejects;
    for quick looks at ground truth only). An existing demo folder of the same id is replaced.
    """
    corpus_dir = Path(corpus_dir)
    corpus_dir.mkdir(parents=True, exist_ok=True)
    final = corpus_dir / demo.demo_id
    tmp = corpus_dir / f".tmp-{demo.demo_id}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        _write_json(tmp / "demo.json", demo.demo_json())
        _write_json(tmp / "annotations.json", demo.annotations())
        for v in demo.cameras:
            pq.write_table(hands_table(demo, v), tmp / HANDS_FILE.format(view=v))
        if render:
            _write_media(demo, tmp)
        if final.exists():
            old = corpus_dir / f".old-{demo.demo_id}-{uuid.uuid4().hex[:8]}"
            os.replace(final, old)
            shutil.rmtree(old, ignore_errors=True)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def clean_stale_temp(corpus_dir: Path) -> list[str]:
    """Remove temporary folders left by writer processes that no longer run; returns their names."""
    removed = []
    for p in Path(corpus_dir).glob(".tmp-*"):
        try:
            pid = int(p.name.rsplit("-", 2)[-2])
            os.kill(pid, 0)
            continue  # its writer is alive
        except ProcessLookupError:
            pass
        except (ValueError, IndexError, PermissionError):
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p.name)
    return removed


def _write_media(demo: SyntheticDemo, folder: Path) -> None:
    size = next(iter(demo.cameras.values())).image_size
    writers = {v: _VideoWriter(folder / VIDEO_FILE.format(view=v), demo.fps, size) for v in demo.cameras}
    try:
        if demo.config.depth:
            for v in demo.cameras:
                (folder / DEPTH_DIR.format(view=v)).mkdir()
        for i, rgb, depth in demo.frames():
            for v, w in writers.items():
                w.write(rgb[v])
                if depth[v] is not None:
                    cv2.imwrite(str(folder / DEPTH_DIR.format(view=v) / DEPTH_FILE.format(index=i)), depth[v])
    finally:
        for w in writers.values():
            w.finalize()
