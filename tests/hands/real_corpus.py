"""The real two-view recording ``../shared/data/real/handpose3d_two_view`` as cameras / a corpus demo.

Source layout (TemugeB/handpose3d): ``camera_parameters/c{0,1}.dat`` hold ``intrinsic:`` (3x3)
and ``distortion:`` (5 OpenCV coefficients); ``rot_trans_c{0,1}.dat`` hold ``R:`` (3x3) and
``T:`` (3) mapping world to camera, in centimetres (``rot_trans_c1.dat`` continues with the
cam0 -> cam1 transform, ignored); videos ``media/cam{0,1}_test.mp4`` (720x720, 30 fps).
So ``T_world_camera = [R | T]^-1`` with T converted from cm to m.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from howtransfer.geometry import se3
from howtransfer.geometry.camera import CameraModel

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared"
HANDPOSE3D = SHARED / "data" / "real" / "handpose3d_two_view"
HAND_PHOTOS = SHARED / "data" / "real" / "hand_photos"
VIEWS = ("cam0", "cam1")


def _blocks(path: Path) -> dict[str, list[list[float]]]:
    """``name:`` headers followed by rows of numbers; only the first block of each name is kept."""
    out: dict[str, list[list[float]]] = {}
    current = None
    for line in path.read_text().splitlines():
        s = line.strip()
        if s.startswith("#"):
            break  # rot_trans_c1.dat: what follows is the cam0 -> cam1 transform
        if not s:
            continue
        if s.endswith(":"):
            current = s[:-1] if s[:-1] not in out else None
            if current:
                out[current] = []
        elif current:
            out[current].append([float(x) for x in s.split()])
    return out


def calibration(src: Path = HANDPOSE3D) -> dict[str, dict]:
    """{view: {"K", "dist", "R_camera_world", "t_camera_world_cm"}} as read from the .dat files."""
    out = {}
    for i, view in enumerate(VIEWS):
        intr = _blocks(src / "camera_parameters" / f"c{i}.dat")
        ext = _blocks(src / "camera_parameters" / f"rot_trans_c{i}.dat")
        out[view] = {
            "K": np.array(intr["intrinsic"]),
            "dist": np.array(intr["distortion"]).reshape(-1),
            "R_camera_world": np.array(ext["R"]),
            "t_camera_world_cm": np.array(ext["T"]).reshape(3),
        }
    return out


def cameras(src: Path = HANDPOSE3D, image_size: tuple[int, int] = (720, 720)) -> dict[str, CameraModel]:
    """{view: CameraModel} in metres."""
    cams = {}
    for view, c in calibration(src).items():
        T_cw = se3.make(c["R_camera_world"], c["t_camera_world_cm"] / 100.0)
        cams[view] = CameraModel(view, c["K"], c["dist"], se3.inverse(T_cw), image_size)
    return cams


def write_demo(corpus: Path, demo_id: str = "handpose3d", src: Path = HANDPOSE3D) -> Path:
    """Write a CORPUS_FORMAT demo folder (videos copied, units "cm") under ``corpus``; returns it."""
    demo = Path(corpus) / demo_id
    demo.mkdir(parents=True, exist_ok=True)
    views = {}
    for i, (view, c) in enumerate(calibration(src).items()):
        T_cw = se3.make(c["R_camera_world"], c["t_camera_world_cm"])  # cm, as the source
        shutil.copyfile(src / "media" / f"cam{i}_test.mp4", demo / f"{view}.mp4")
        views[view] = {
            "video": f"{view}.mp4", "image_size": [720, 720], "K": c["K"].tolist(), "dist": c["dist"].tolist(),
            "T_world_camera": se3.inverse(T_cw).tolist(),
        }
    meta = {"fps": 30, "task": "move the hand in front of two calibrated cameras", "views": views, "units": "cm"}
    (demo / "demo.json").write_text(json.dumps(meta, indent=2))
    return demo


def read_video_rgb(path: Path, max_frames: int | None = None):
    """Yield (index, RGB uint8) frames of a video file (OpenCV)."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        i = 0
        while max_frames is None or i < max_frames:
            ok, bgr = cap.read()
            if not ok:
                break
            yield i, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            i += 1
    finally:
        cap.release()


# -- caliscope_board_two_view: a corpus of one demo (CORPUS_FORMAT), ground truth = the board's pose --
CALISCOPE = SHARED / "data" / "real" / "caliscope_board_two_view"
CALISCOPE_DEMO = "caliscope_board"


def board_poses(corpus: Path = CALISCOPE) -> np.ndarray:
    """(T, 4, 4) T_world_board per frame from annotations.json ``objects.charuco_board``."""
    from scipy.spatial.transform import Rotation

    ann = json.loads((corpus / CALISCOPE_DEMO / "annotations.json").read_text())
    p = np.asarray(ann["objects"]["charuco_board"], dtype=np.float64)
    T = np.tile(np.eye(4), (len(p), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(p[:, 3:]).as_matrix()
    T[:, :3, 3] = p[:, :3]
    return T


def wrist_in_board(wrist_pos_world: np.ndarray, T_world_board: np.ndarray) -> np.ndarray:
    """(T, 3) the wrist position in the board's frame [m] (T_board_wrist's translation)."""
    R, t = T_world_board[:, :3, :3], T_world_board[:, :3, 3]
    return np.einsum("tji,tj->ti", R, np.asarray(wrist_pos_world, dtype=np.float64) - t)
