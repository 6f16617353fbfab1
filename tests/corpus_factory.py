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


def orbit_camera(name: str, azimuth_deg: float, elevation_deg: float, distance: float = 0.8,
                 target=(0.0, 0.0, 0.05)):
    """A 640x480 pinhole view (f 615 px, no distortion) of ``target`` [m] from (azimuth,
    elevation) [deg] at ``distance`` [m], OpenCV axes."""
    from howtransfer.geometry.camera import CameraModel

    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    t = np.asarray(target, float)
    eye = t + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    K = np.array([[615.0, 0, 319.5], [0, 615.0, 239.5], [0, 0, 1]])
    return CameraModel(name, K, np.zeros(5), look_at(eye, t), (640, 480))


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


def write_video(path: Path, frames: list[np.ndarray], fps: int = 30, faststart: bool = False) -> None:
    opts = {"movflags": "faststart"} if faststart else {}
    with av.open(str(path), "w", options=opts) as c:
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
              seed: int = 0, faststart: bool = False) -> Path:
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
            write_video(d / f"{name}.mp4", frames, faststart=faststart)
            video = f"{name}.mp4"
        eye = (0.4 * (1 if j else -1), -0.6, 0.5)
        views[name] = {"video": video, "image_size": list(size),
                       "K": [[50.0, 0, size[0] / 2], [0, 50.0, size[1] / 2], [0, 0, 1]],
                       "dist": [0, 0, 0, 0, 0], "T_world_camera": look_at(eye, (0, 0, 0)).tolist()}
    (d / "demo.json").write_text(json.dumps({"fps": 30, "task": "test", "views": views, "units": "m"}))
    return d


def _edit_json(d: Path, fn) -> None:
    meta = json.loads((d / "demo.json").read_text())
    fn(meta)
    (d / "demo.json").write_text(json.dumps(meta))


def make_bad_corpus(corpus: Path, *, n_frames: int = 6, size=(64, 48)) -> dict[str, str]:
    """One good demo and one demo per bad input of CORPUS_FORMAT.md; returns {demo: expected code}."""
    make_demo(corpus, "good", n_frames=n_frames, size=size, kind="mp4")
    expected = {}

    (corpus / "bad id!").mkdir(parents=True)
    expected["bad id!"] = "demo.bad_id"

    d = make_demo(corpus, "missing_json", n_frames=n_frames, size=size)
    (d / "demo.json").unlink()
    expected["missing_json"] = "demo.missing_json"

    d = make_demo(corpus, "malformed_json", n_frames=n_frames, size=size)
    (d / "demo.json").write_text('{"fps": 30, "views": {')
    expected["malformed_json"] = "demo.malformed_json"

    d = make_demo(corpus, "invalid_json", n_frames=n_frames, size=size)
    _edit_json(d, lambda m: m.update(fps=-1))
    expected["invalid_json"] = "demo.invalid_json"

    d = make_demo(corpus, "missing_view", n_frames=n_frames, size=size)
    for f in (d / "right").iterdir():
        f.unlink()
    (d / "right").rmdir()
    expected["missing_view"] = "video.missing"

    d = make_demo(corpus, "unreadable_video", n_frames=n_frames, size=size, kind="mp4")
    (d / "left.mp4").write_bytes(b"this is not a video" * 50)
    expected["unreadable_video"] = "video.unreadable"

    d = make_demo(corpus, "truncated_video", n_frames=60, size=size, kind="mp4", faststart=True)
    data = (d / "left.mp4").read_bytes()
    (d / "left.mp4").write_bytes(data[: len(data) // 2])
    expected["truncated_video"] = "video.truncated"

    d = make_demo(corpus, "frame_count_mismatch", n_frames=n_frames, size=size)
    sorted((d / "right").iterdir())[-1].unlink()
    expected["frame_count_mismatch"] = "video.frame_count_mismatch"

    d = make_demo(corpus, "bad_focal", n_frames=n_frames, size=size)
    _edit_json(d, lambda m: m["views"]["left"]["K"][0].__setitem__(0, 0.0))
    expected["bad_focal"] = "calibration.bad_intrinsics"

    d = make_demo(corpus, "not_rigid", n_frames=n_frames, size=size)
    _edit_json(d, lambda m: m["views"]["right"]["T_world_camera"][0].__setitem__(0, 1.5))
    expected["not_rigid"] = "calibration.not_rigid"

    d = make_demo(corpus, "symlink_escape", n_frames=n_frames, size=size, kind="mp4")
    outside = corpus.parent / "outside.mp4"
    (d / "left.mp4").rename(outside)
    (d / "left.mp4").symlink_to(outside)
    expected["symlink_escape"] = "demo.symlink_escape"
    return expected


def two_demo_corpus(root: Path) -> Path:
    """A valid two-demo corpus at root: d0 with mp4 videos, d1 with PNG frame folders."""
    make_demo(root, "d0", kind="mp4", seed=1)
    make_demo(root, "d1", kind="png", seed=2)
    return root
