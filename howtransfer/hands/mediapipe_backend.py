"""MediaPipe Tasks ``HandLandmarker`` backend (offline default, CPU), VIDEO running mode.

The model is the ``hand_landmarker.task`` bundle assembled by ``scripts/fetch_hand_model.py``
(`make models`) from the mediapipe 0.10.21 wheel; the caller passes its path or bytes in.

Conventions:

- Keypoints: MediaPipe's normalised landmarks (x in [0, 1] across the image width, continuous
  coordinates with 0 at the left *edge*) become raw pixels ``u = x W - 0.5``, ``v = y H - 0.5``
  (pixel (0, 0) is the centre of the top-left pixel, CORPUS_FORMAT.md). When the frames were
  scaled by ``image_scale`` before detection, pixels are divided by it.
- Handedness: with mediapipe >= 0.10.15 the Tasks API labels the *person's* hand on an
  unmirrored image (the legacy ``solutions.hands`` assumed a mirrored selfie image). Verified on
  the three real photos in ``data/real/hand_photos/``: all show a left hand, palm to the camera
  (thumb on the image left with fingers up, or on top with fingers pointing right; one is a
  screenshot whose window title reads normally, so it is not mirrored), and all are labelled
  "Left"; and on the real two-view recording, labelled "right", the triangulated fingers curl
  toward the palm side of the right-hand palm frame. ``Hands2DConfig.mirror_handedness`` swaps
  the labels for mirrored (selfie) input.
- World landmarks: MediaPipe's ``hand_world_landmarks`` (metric, origin at the hand's approximate
  geometric centre) become ``keypoints_3d_hand`` [m]; a PnP solve against the 2D keypoints
  gives the metric hand pose in the camera (howtransfer/hands/mono.py).
- Score: the handedness classification score (the Tasks API reports no separate presence score).
- VIDEO mode needs strictly increasing timestamps: ``round(index * 1000 / fps)`` ms, bumped by
  1 ms where two frames would collide.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from howtransfer.errors import BackendUnavailableError
from howtransfer.hands.config import Hands2DConfig
from howtransfer.hands.types import HandDetection, bbox_of

_SWAP = {"right": "left", "left": "right"}


def _landmarker(config: Hands2DConfig, model_asset_path: str | None, model_asset_buffer: bytes | None,
                running_mode: str):
    if model_asset_buffer is None and (model_asset_path is None or not Path(model_asset_path).is_file()):
        where = f" (looked for {model_asset_path})" if model_asset_path else ""
        raise BackendUnavailableError(
            "backend.model_missing",
            f"the MediaPipe hand landmarker model hand_landmarker.task is missing{where}; run `make models` "
            "(scripts/fetch_hand_model.py) or set hands_2d.model_path",
        )
    try:
        from mediapipe.tasks.python import BaseOptions, vision
    except ImportError as exc:
        raise BackendUnavailableError(
            "backend.unavailable", f"the mediapipe backend needs the `mediapipe` package ({exc}); pip install mediapipe"
        ) from exc
    base = (BaseOptions(model_asset_buffer=model_asset_buffer) if model_asset_buffer is not None
            else BaseOptions(model_asset_path=str(model_asset_path)))
    opts = vision.HandLandmarkerOptions(
        base_options=base,
        running_mode=getattr(vision.RunningMode, running_mode),
        num_hands=config.num_hands,
        min_hand_detection_confidence=config.min_detection_confidence,
        min_hand_presence_confidence=config.min_presence_confidence,
        min_tracking_confidence=config.min_tracking_confidence,
    )
    return vision.HandLandmarker.create_from_options(opts)


def _to_detections(result, frame: int, width: int, height: int, scale: float, mirror: bool) -> list[HandDetection]:
    out = []
    world = list(result.hand_world_landmarks or [])
    for i, (lms, cls) in enumerate(zip(result.hand_landmarks, result.handedness, strict=True)):
        xy = np.array([[lm.x, lm.y] for lm in lms], dtype=np.float64)
        uv = (xy * np.array([width, height]) - 0.5) / scale
        label = cls[0].category_name.lower()
        if mirror:
            label = _SWAP.get(label, label)
        k3 = None
        if i < len(world) and len(world[i]) == len(lms):
            k3 = np.array([[w.x, w.y, w.z] for w in world[i]], dtype=np.float64)
            k3 = k3 if np.isfinite(k3).all() else None
        out.append(HandDetection(frame=frame, score=float(cls[0].score), handedness=label,
                                 keypoints_2d=uv, bbox=bbox_of(uv), keypoints_3d_hand=k3))
    return out


def detect_hands_mediapipe(
    frames: Iterable[tuple[int, np.ndarray]],
    fps: float,
    config: Hands2DConfig,
    *,
    model_asset_path: str | None = None,
    model_asset_buffer: bytes | None = None,
    image_scale: float = 1.0,
) -> Iterator[HandDetection]:
    """Detect hands in a video: (frame_index, RGB uint8 (H, W, 3)) pairs in increasing order.

    Yields every detected hand (up to ``config.num_hands`` per frame) as a HandDetection in raw
    full-resolution pixels. Raises BackendUnavailableError ``backend.model_missing`` without a model.
    """
    import mediapipe as mp

    last_ts = -1
    with _landmarker(config, model_asset_path, model_asset_buffer, "VIDEO") as lm:
        for index, rgb in frames:
            ts = max(int(round(index * 1000.0 / fps)), last_ts + 1)
            last_ts = ts
            image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb, dtype=np.uint8))
            result = lm.detect_for_video(image, ts)
            yield from _to_detections(result, int(index), rgb.shape[1], rgb.shape[0], image_scale,
                                      config.mirror_handedness)


def detect_hands_image(
    rgb: np.ndarray,
    config: Hands2DConfig,
    *,
    model_asset_path: str | None = None,
    model_asset_buffer: bytes | None = None,
) -> list[HandDetection]:
    """Single-image (IMAGE mode) detection of an RGB uint8 (H, W, 3) picture; frame index 0."""
    import mediapipe as mp

    with _landmarker(config, model_asset_path, model_asset_buffer, "IMAGE") as lm:
        image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb, dtype=np.uint8))
        return _to_detections(lm.detect(image), 0, rgb.shape[1], rgb.shape[0], 1.0, config.mirror_handedness)
