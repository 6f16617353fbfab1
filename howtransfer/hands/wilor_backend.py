"""WiLoR adapter (paper App. B: frozen hand detector + WiLoR reconstruction), local weights only.

WiLoR (https://github.com/rolpotamias/WiLoR, CC-BY-NC-ND weights) is not a PyPI dependency of
this project. Install it into the environment from the official repository
(``pip install -e <WiLoR checkout>`` plus its requirements, incl. ``ultralytics``), and give in
the config (the backend loads these local files itself; nothing is ever downloaded):

- ``hands_2d.wilor_checkpoint``: ``wilor_final.ckpt``; ``hands_2d.wilor_config``:
  ``model_config.yaml`` (default: beside the checkpoint);
- ``hands_2d.wilor_detector``: the YOLO hand detector ``detector.pt`` (default: beside the checkpoint);
- ``hands_2d.mano_dir``: a folder with ``MANO_RIGHT.pkl`` (from https://mano.is.tue.mpg.de, MANO
  licence) and WiLoR's ``mano_mean_params.npz``.

Output mapping (tested with a stand-in predictor, :func:`wilor_to_detection`): WiLoR runs every
hand as a right hand, flipping the crop of a left hand, so for a left hand the 3D joints are
mirrored back (x -> -x) and every rotation R -> M R M with M = diag(-1, 1, 1) (axis-angle
(x, y, z) -> (x, -y, -z)). The 21 joints come in the OpenPose order of CORPUS_FORMAT.md. 2D
keypoints are the 3D joints plus WiLoR's full-image camera translation, projected with WiLoR's
virtual pinhole (its scaled focal length, principal point at the image centre), minus 0.5 px
for the pixel-centre convention. ``mano_pose`` = [global orient, 15 joints] as axis-angle in that
camera; ``wrist_quat_xyzw_camera`` = the CORPUS_FORMAT palm frame of the camera-frame joints;
``keypoints_3d_hand`` = the un-mirrored root-relative joints (the single-view PnP input).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from howtransfer.errors import BackendUnavailableError
from howtransfer.geometry import so3
from howtransfer.hands.config import Hands2DConfig
from howtransfer.hands.types import HandDetection
from howtransfer.hands.wrist import palm_frame

_MIRROR = np.diag([-1.0, 1.0, 1.0])


@dataclass(frozen=True)
class WilorRawHand:
    """What WiLoR gives for one hand crop (as the network returns it, before un-mirroring).

    bbox: (4,) x0, y0, x1, y1 [px]; is_right: detector class; score: detector confidence;
    global_orient: (3, 3); hand_pose: (15, 3, 3); betas: (10,); keypoints_3d: (21, 3) [m]
    root-relative MANO joints (right-hand frame); cam_t_full: (3,) [m] full-image camera
    translation; focal_length_px: WiLoR's scaled focal length; image_size: (W, H) [px].
    """

    bbox: np.ndarray
    is_right: bool
    score: float
    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    keypoints_3d: np.ndarray
    cam_t_full: np.ndarray
    focal_length_px: float
    image_size: tuple[int, int]


WilorPredictor = Callable[[np.ndarray], list[WilorRawHand]]


def wilor_to_detection(raw: WilorRawHand, frame: int) -> HandDetection:
    """Map one WiLoR output to a HandDetection (see module docstring)."""
    joints = np.asarray(raw.keypoints_3d, dtype=np.float64).reshape(21, 3).copy()
    rots = np.concatenate([np.asarray(raw.global_orient, dtype=np.float64).reshape(1, 3, 3),
                           np.asarray(raw.hand_pose, dtype=np.float64).reshape(15, 3, 3)])
    handedness = "right" if raw.is_right else "left"
    if not raw.is_right:
        joints[:, 0] *= -1.0
        rots = _MIRROR @ rots @ _MIRROR
    cam = joints + np.asarray(raw.cam_t_full, dtype=np.float64).reshape(3)
    W, H = raw.image_size
    f = float(raw.focal_length_px)
    with np.errstate(invalid="ignore", divide="ignore"):
        uv = f * cam[:, :2] / cam[:, 2:3] + np.array([W / 2.0, H / 2.0]) - 0.5
    pose = so3.quat_to_rotvec(so3.quat_from_matrix(rots)).reshape(48)
    R_cam_wrist, ok = palm_frame(cam, handedness)
    quat = so3.quat_from_matrix(R_cam_wrist) if ok else None
    return HandDetection(
        frame=int(frame), score=float(raw.score), handedness=handedness, keypoints_2d=uv,
        bbox=np.asarray(raw.bbox, dtype=np.float64).reshape(4), mano_pose=pose,
        mano_betas=np.asarray(raw.betas, dtype=np.float64).reshape(10), wrist_quat_xyzw_camera=quat,
        keypoints_3d_hand=joints,  # root-relative, camera axes [m]: the single-view PnP re-solves the pose
    )


def _require(path: str | None, what: str, key: str) -> Path:
    if not path:
        raise BackendUnavailableError("backend.unavailable", f"WiLoR needs {what}: set hands_2d.{key}")
    p = Path(path)
    if not p.exists():
        raise BackendUnavailableError("backend.unavailable", f"WiLoR {what} not found at {p} (hands_2d.{key})")
    return p


def load_wilor_predictor(config: Hands2DConfig) -> WilorPredictor:
    """The real predictor: WiLoR's YOLO detector + WiLoR, from the local files in ``config``.

    Raises BackendUnavailableError ``backend.unavailable`` naming the missing package or file.
    """
    ckpt = _require(config.wilor_checkpoint, "its checkpoint wilor_final.ckpt", "wilor_checkpoint")
    cfg_path = _require(config.wilor_config or str(ckpt.with_name("model_config.yaml")),
                        "model_config.yaml", "wilor_config")
    det_path = _require(config.wilor_detector or str(ckpt.with_name("detector.pt")),
                        "the hand detector detector.pt", "wilor_detector")
    mano = _require(config.mano_dir, "the MANO folder (MANO_RIGHT.pkl, mano_mean_params.npz)", "mano_dir")
    if not (mano / "MANO_RIGHT.pkl").is_file():
        raise BackendUnavailableError("backend.unavailable",
                                      f"{mano} has no MANO_RIGHT.pkl (download it from https://mano.is.tue.mpg.de)")
    missing = [m for m in ("wilor", "ultralytics") if importlib.util.find_spec(m) is None]
    if missing:  # checked before importing torch, so the error comes fast
        raise BackendUnavailableError(
            "backend.unavailable",
            f"the WiLoR backend needs the `wilor` package and `ultralytics` (missing: {', '.join(missing)}); "
            "install WiLoR from https://github.com/rolpotamias/WiLoR (pip install -e <checkout>) into this environment",
        )
    try:
        import torch
        from ultralytics import YOLO
        from wilor.configs import get_config
        from wilor.datasets.vitdet_dataset import ViTDetDataset
        from wilor.models import WiLoR
        from wilor.utils import recursive_to
        from wilor.utils.renderer import cam_crop_to_full
    except ImportError as exc:
        raise BackendUnavailableError(
            "backend.unavailable",
            f"the WiLoR backend needs the `wilor` package and `ultralytics` ({exc}); install WiLoR from "
            "https://github.com/rolpotamias/WiLoR (pip install -e <checkout>) into this environment",
        ) from exc

    model_cfg = get_config(str(cfg_path), update_cachedir=True)
    model_cfg.defrost()
    if "vit" in model_cfg.MODEL.BACKBONE.TYPE and "BBOX_SHAPE" not in model_cfg.MODEL:
        model_cfg.MODEL.BBOX_SHAPE = [192, 256]
    model_cfg.MODEL.BACKBONE.pop("PRETRAINED_WEIGHTS", None)
    model_cfg.MANO.DATA_DIR = str(mano)
    model_cfg.MANO.MODEL_PATH = str(mano)
    model_cfg.MANO.MEAN_PARAMS = str(mano / "mano_mean_params.npz")
    model_cfg.freeze()
    device = torch.device(config.wilor_device)
    model = WiLoR.load_from_checkpoint(str(ckpt), strict=False, cfg=model_cfg).to(device).eval()
    detector = YOLO(str(det_path))

    def predict(rgb: np.ndarray) -> list[WilorRawHand]:
        bgr = np.ascontiguousarray(rgb[:, :, ::-1])
        dets = detector(bgr, conf=config.min_detection_confidence, verbose=False)[0]
        if len(dets) == 0:
            return []
        boxes = np.stack([d.boxes.data.cpu().numpy().reshape(-1)[:4] for d in dets])
        scores = np.array([float(d.boxes.conf.cpu().numpy().reshape(-1)[0]) for d in dets])
        right = np.array([float(d.boxes.cls.cpu().numpy().reshape(-1)[0]) for d in dets])
        data = ViTDetDataset(model_cfg, bgr, boxes, right, rescale_factor=2.0)
        out_hands: list[WilorRawHand] = []
        loader = torch.utils.data.DataLoader(data, batch_size=16, shuffle=False, num_workers=0)
        i = 0
        for batch in loader:
            batch = recursive_to(batch, device)
            with torch.no_grad():
                out = model(batch)
            cam = out["pred_cam"].clone()
            cam[:, 1] = (2 * batch["right"] - 1) * cam[:, 1]
            img_size = batch["img_size"].float()
            focal = model_cfg.EXTRA.FOCAL_LENGTH / model_cfg.MODEL.IMAGE_SIZE * img_size.max()
            cam_t = cam_crop_to_full(cam, batch["box_center"].float(), batch["box_size"].float(), img_size, focal)
            mp = out["pred_mano_params"]
            for n in range(batch["img"].shape[0]):
                out_hands.append(WilorRawHand(
                    bbox=boxes[i], is_right=bool(right[i] > 0.5), score=float(scores[i]),
                    global_orient=mp["global_orient"][n].cpu().numpy().reshape(3, 3),
                    hand_pose=mp["hand_pose"][n].cpu().numpy().reshape(15, 3, 3),
                    betas=mp["betas"][n].cpu().numpy().reshape(10),
                    keypoints_3d=out["pred_keypoints_3d"][n].cpu().numpy().reshape(21, 3),
                    cam_t_full=cam_t[n].detach().cpu().numpy().reshape(3), focal_length_px=float(focal),
                    image_size=(rgb.shape[1], rgb.shape[0]),
                ))
                i += 1
        return out_hands

    return predict


def detect_hands_wilor(
    frames: Iterable[tuple[int, np.ndarray]], config: Hands2DConfig, predictor: WilorPredictor | None = None
) -> Iterator[HandDetection]:
    """Run WiLoR on (frame_index, RGB uint8 (H, W, 3)) pairs; yields every hand of every frame.

    ``predictor`` replaces the network (tests); by default it is loaded from the config paths.
    """
    predict = predictor if predictor is not None else load_wilor_predictor(config)
    for index, rgb in frames:
        for raw in predict(rgb):
            yield wilor_to_detection(raw, index)
