"""Tiny hand-made corpora for pipeline tests (no rendering): a textured frame per view."""

from __future__ import annotations

import json
from pathlib import Path

import av
import cv2
import numpy as np


def look_at(eye, target, up=(0, 0, 1)) -> np.ndarray:
    """T_world_camera of a camera at ``eye`` looking at ``target`` (OpenCV: +z forward, +y down)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def _frames(n: int, size: tuple[int, int], seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    w, h = size
    base = rng.integers(0, 255, (h // 8 + 1, w // 8 + 1, 3), dtype=np.uint8)
    base = cv2.resize(base, (w, h), interpolation=cv2.INTER_NEAREST)
    out = []
    for i in range(n):
        f = base.copy()
        cv2.circle(f, (10 + 3 * i, h // 2), 6, (255, 255, 255), -1)
        out.append(f)
    return out


def write_video(path: Path, frames: list[np.ndarray], fps: int = 30) -> None:
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=fps)
        s.width, s.height = frames[0].shape[1], frames[0].shape[0]
        s.pix_fmt = "yuv420p"
        s.options = {"preset": "ultrafast"}
        for f in frames:
            for pkt in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)


def make_demo(corpus: Path, demo_id: str, *, n_frames: int = 6, size=(64, 48), kind: str = "png",
              seed: int = 0) -> Path:
    """A two-view demo in CORPUS_FORMAT form; views are a frame folder ("png") or mp4 ("mp4")."""
    d = corpus / demo_id
    d.mkdir(parents=True)
    views = {}
    for j, name in enumerate(("left", "right")):
        frames = _frames(n_frames, size, seed + j)
        if kind == "png":
            (d / name).mkdir()
            for i, f in enumerate(frames):
                cv2.imwrite(str(d / name / f"{i:06d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
            video = f"{name}/"
        else:
            write_video(d / f"{name}.mp4", frames)
            video = f"{name}.mp4"
        eye = (0.4 * (1 if j else -1), -0.6, 0.5)
        views[name] = {"video": video, "image_size": list(size),
                       "K": [[50.0, 0, size[0] / 2], [0, 50.0, size[1] / 2], [0, 0, 1]],
                       "dist": [0, 0, 0, 0, 0], "T_world_camera": look_at(eye, (0, 0, 0)).tolist()}
    (d / "demo.json").write_text(json.dumps({"fps": 30, "task": "test", "views": views, "units": "m"}))
    return d
