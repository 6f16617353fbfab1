"""The one video-reading utility every stage shares.

A view's frames are either a video file (decoded with PyAV) or a folder of ``000000.png`` ...
(read with OpenCV). Frames come out as RGB uint8 arrays (H, W, 3), optionally scaled.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import av
import cv2
import numpy as np

from howtransfer.errors import VideoError

FRAME_FILE_RE = re.compile(r"(\d{6})\.png")


def list_frame_files(folder: Path) -> list[Path]:
    """Frame files of a frame folder in order; raises when the numbering has gaps."""
    files = sorted(p for p in folder.iterdir() if FRAME_FILE_RE.fullmatch(p.name))
    for i, p in enumerate(files):
        if int(p.stem) != i:
            raise VideoError("video.frame_sequence_gap", f"frame {i:06d}.png is missing (found {p.name})",
                             file=str(folder.name) + "/")
    return files


def probe_video(path: Path) -> tuple[int, tuple[int, int]]:
    """Decode a video file fully: returns (frame count, (width, height)).

    Raises ``video.unreadable`` when nothing decodes and ``video.truncated`` when decoding
    stops early (a decode error, or fewer frames than the container declares).
    """
    try:
        container = av.open(str(path))
    except Exception as exc:  # av raises many error types
        raise VideoError("video.unreadable", f"cannot open video: {exc}", file=path.name) from exc
    with container:
        if not container.streams.video:
            raise VideoError("video.unreadable", "file has no video stream", file=path.name)
        stream = container.streams.video[0]
        declared = int(stream.frames or 0)
        size = (int(stream.codec_context.width), int(stream.codec_context.height))
        n = 0
        try:
            for _ in container.decode(stream):
                n += 1
        except Exception as exc:
            if n == 0:
                raise VideoError("video.unreadable", f"no frame decodes: {exc}", file=path.name) from exc
            raise VideoError("video.truncated", f"decoding stops after {n} frames: {exc}", file=path.name) from exc
    if n == 0:
        raise VideoError("video.unreadable", "video has no frames", file=path.name)
    if declared and n < declared:
        raise VideoError("video.truncated", f"container declares {declared} frames, {n} decode", file=path.name)
    return n, size


def _scaled(rgb: np.ndarray, scale: float) -> np.ndarray:
    if scale == 1.0:
        return rgb
    h, w = rgb.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)


def iter_frames(source: Path, *, scale: float = 1.0, indices: Iterable[int] | None = None
                ) -> Iterator[tuple[int, np.ndarray]]:
    """Stream (frame index, RGB uint8 (H, W, 3)) from a video file or frame folder.

    ``indices`` restricts to those frames (sorted ascending; a video is still decoded in
    order up to the last one). ``scale`` resizes each frame (0.5 halves both sides).
    """
    wanted = None if indices is None else sorted(set(int(i) for i in indices))
    if wanted is not None and not wanted:
        return
    if source.is_dir():
        files = list_frame_files(source)
        for i in (range(len(files)) if wanted is None else wanted):
            bgr = cv2.imread(str(files[i]), cv2.IMREAD_COLOR)
            if bgr is None:
                raise VideoError("video.unreadable", f"cannot read {files[i].name}", file=f"{source.name}/")
            yield i, _scaled(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), scale)
        return
    want = None if wanted is None else set(wanted)
    last = None if wanted is None else wanted[-1]
    with av.open(str(source)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for i, frame in enumerate(container.decode(stream)):
            if want is None or i in want:
                if scale != 1.0:
                    w = max(1, round(frame.width * scale))
                    h = max(1, round(frame.height * scale))
                    yield i, frame.to_ndarray(format="rgb24", width=w, height=h)
                else:
                    yield i, frame.to_ndarray(format="rgb24")
            if last is not None and i >= last:
                break


def read_depth(path: Path) -> np.ndarray:
    """A depth PNG -> uint16 (H, W) [mm], 0 = no reading."""
    d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if d is None or d.dtype != np.uint16 or d.ndim != 2:
        raise VideoError("depth.unreadable", "depth frame is not a single-channel uint16 PNG", file=path.name)
    return d
