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
from howtransfer.hands import roi as roi_mod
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


def _to_detections(result, frame: int, width: int, height: int, scale: float, mirror: bool,
                   offset: tuple[float, float] = (0.0, 0.0), source: str = "full") -> list[HandDetection]:
    out = []
    world = list(result.hand_world_landmarks or [])
    for i, (lms, cls) in enumerate(zip(result.hand_landmarks, result.handedness, strict=True)):
        xy = np.array([[lm.x, lm.y] for lm in lms], dtype=np.float64)
        uv = (xy * np.array([width, height]) - 0.5) / scale + np.asarray(offset, dtype=np.float64)
        label = cls[0].category_name.lower()
        if mirror:
            label = _SWAP.get(label, label)
        k3 = None
        if i < len(world) and len(world[i]) == len(lms):
            k3 = np.array([[w.x, w.y, w.z] for w in world[i]], dtype=np.float64)
            k3 = k3 if np.isfinite(k3).all() else None
        out.append(HandDetection(frame=frame, score=float(cls[0].score), handedness=label,
                                 keypoints_2d=uv, bbox=bbox_of(uv), keypoints_3d_hand=k3, source=source))
    return out


def _crop(rgb: np.ndarray, box: np.ndarray, input_px: int):
    """(crop scaled so its longer side is ``input_px``, its integer (x0, y0), its (w, h) in frame
    pixels) of ``box`` (x0, y0, x1, y1) [px], or None when the box is degenerate."""
    import cv2

    H, W = rgb.shape[:2]
    x0, y0 = int(max(0, np.floor(box[0]))), int(max(0, np.floor(box[1])))
    x1, y1 = int(min(W, np.ceil(box[2]) + 1)), int(min(H, np.ceil(box[3]) + 1))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    crop = rgb[y0:y1, x0:x1]
    s = input_px / max(x1 - x0, y1 - y0)
    if abs(s - 1.0) > 1e-3:
        crop = cv2.resize(crop, (max(1, round((x1 - x0) * s)), max(1, round((y1 - y0) * s))),
                          interpolation=cv2.INTER_LINEAR if s > 1 else cv2.INTER_AREA)
    return np.ascontiguousarray(crop, dtype=np.uint8), (x0, y0), (x1 - x0, y1 - y0)


def _same_hand(a: HandDetection, b: HandDetection) -> bool:
    """b's wrist lies inside a's box (grown by a quarter of its size)."""
    return _wrist_in(a.bbox, np.asarray(b.keypoints_2d)[0])


def _wrist_in(box: np.ndarray, uv: np.ndarray) -> bool:
    x0, y0, x1, y1 = box
    m = 0.25 * max(x1 - x0, y1 - y0)
    return bool(x0 - m <= uv[0] <= x1 + m and y0 - m <= uv[1] <= y1 + m)


def _same_hand(dets: list[HandDetection], last_box: np.ndarray) -> list[HandDetection]:
    """The detections of a region searched around ``last_box`` that are the hand seen there (the
    box holds the last wrist, or the last box holds this wrist)."""
    centre = np.array([(last_box[0] + last_box[2]) / 2, (last_box[1] + last_box[3]) / 2])
    return [d for d in dets if _wrist_in(d.bbox, centre) or _wrist_in(last_box, d.keypoints_2d[0])]


class _RegionTracker:
    """A VIDEO-mode landmarker on a region that stays put while the hand stays in its middle
    half (so MediaPipe's frame-to-frame landmark tracking works in the region, as in a full
    frame), re-centred around the hand otherwise; IMAGE mode for one-off region searches."""

    def __init__(self, config: Hands2DConfig, path, buffer):
        self.config, self.path, self.buffer = config, path, buffer
        self.video = self.image = None
        self.window: np.ndarray | None = None
        self.last_ts = -1

    def close(self) -> None:
        for lm in (self.video, self.image):
            if lm is not None:
                lm.close()

    def _detect(self, mp, lm, rgb, box, frame, ts):
        c = _crop(rgb, box, self.config.roi_input_px)
        if c is None:
            return []
        img, off, (w, h) = c
        image = mp.Image(image_format=mp.ImageFormat.SRGB, data=img)
        res = lm.detect(image) if ts is None else lm.detect_for_video(image, ts)
        # normalised x spans the region's width: u = x w - 0.5 + x0 (pixel centres, as for a full frame)
        return _to_detections(res, frame, w, h, 1.0, self.config.mirror_handedness, offset=off, source="roi")

    def track(self, mp, rgb, last_box, frame, ts, expected_px: float | None = None) -> list[HandDetection]:
        """Detections in the tracking window around ``last_box`` (moved only when needed)."""
        cfg = self.config
        H, W = rgb.shape[:2]
        want = roi_mod.around(last_box, cfg.region_scale(last_box, (W, H), expected_px), cfg.roi_min_px, (W, H))
        if self.window is not None:
            cx, cy = (last_box[0] + last_box[2]) / 2, (last_box[1] + last_box[3]) / 2
            x0, y0, x1, y1 = self.window
            side, new_side = x1 - x0, want[2] - want[0]
            inside = abs(cx - (x0 + x1) / 2) < side / 4 and abs(cy - (y0 + y1) / 2) < side / 4
            if inside and 0.75 < new_side / side < 1.33:
                want = self.window
        if self.window is None or not np.array_equal(want, self.window):
            if self.video is not None:  # a moved window: the old landmarks mean nothing in it
                self.video.close()
            self.video = _landmarker(cfg, self.path, self.buffer, "VIDEO")
            self.last_ts = -1
        self.window = want
        ts = max(ts, self.last_ts + 1)
        self.last_ts = ts
        return self._detect(mp, self.video, rgb, want, frame, ts)

    def search(self, mp, rgb, box, frame) -> list[HandDetection]:
        if self.image is None:
            self.image = _landmarker(self.config, self.path, self.buffer, "IMAGE")
        return self._detect(mp, self.image, rgb, box, frame, None)


def detect_hands_mediapipe(
    frames: Iterable[tuple[int, np.ndarray]],
    fps: float,
    config: Hands2DConfig,
    *,
    model_asset_path: str | None = None,
    model_asset_buffer: bytes | None = None,
    image_scale: float = 1.0,
    work_area: tuple[np.ndarray, float] | None = None,
) -> Iterator[HandDetection]:
    """Detect hands in a video: (frame_index, RGB uint8 (H, W, 3)) pairs in increasing order.

    Yields every detected hand (up to ``config.num_hands`` per frame) as a HandDetection in raw
    full-resolution pixels. Raises BackendUnavailableError ``backend.model_missing`` without a model.

    With ``config.roi`` ("auto"), a frame in which the full frame (VIDEO mode, tracking) finds no
    hand of the wanted label (``config.hand``; any for "auto") is searched in regions of interest
    (roi.py), scaled to ``roi_input_px``: around the last hand box while it is at most
    ``roi_memory`` frames old (a VIDEO-mode landmarker on a window that moves only when the hand
    leaves its middle, so landmark tracking carries a hand the palm detector misses, e.g. a fist
    around an object; any label there: the same hand; for a small hand, where that window finds
    nothing, an IMAGE-mode region of ``roi_retry_scale`` box sides too), else in tiles of ``work_area`` ((box (4,) [px], expected hand size
    [px]) from :func:`howtransfer.hands.roi.work_area`; every ``roi_search_every`` frames). When
    the last hand came from a region, that region is tried first and the full frame only when it
    finds nothing (a small hand costs one crop, not a failed full-frame search as well).
    Detections from a region have ``source="roi"``; one that is the same hand as a full-frame
    detection (its wrist in that box) replaces it. Regions are used only for small hands: the
    last hand box's larger side (else the work area's expected hand size) below
    ``roi_small_frac`` of the frame's larger side, or a hand found in a region last.
    """
    import mediapipe as mp

    def mine(ds: list[HandDetection]) -> list[HandDetection]:
        return [d for d in ds if config.hand == "auto" or d.handedness == config.hand]

    last_ts = -1
    last_box, last_frame, last_roi = None, -10**9, False
    expected = None if work_area is None else float(work_area[1])  # the view's expected hand size [px]
    regions = _RegionTracker(config, model_asset_path, model_asset_buffer)
    try:
        with _landmarker(config, model_asset_path, model_asset_buffer, "VIDEO") as lm:
            for index, rgb in frames:
                index = int(index)
                H, W = rgb.shape[:2]
                ts = max(int(round(index * 1000.0 / fps)), last_ts + 1)
                last_ts = ts
                recent = last_box is not None and index - last_frame <= config.roi_memory
                # only small hands: one that the full frame's palm detector (192 px input) sees large
                # enough is left to it (and its VIDEO-mode tracking, which skipped frames would break)
                size = (max(last_box[2] - last_box[0], last_box[3] - last_box[1]) if recent
                        else None if work_area is None else work_area[1])
                small = size is not None and size < config.roi_small_frac * max(W, H)
                # (or the hand came from a region: the full frame has shown it cannot see it)
                use_roi = config.roi == "auto" and image_scale == 1.0 and (small or (recent and last_roi))

                def full(rgb=rgb, index=index, ts=ts, W=W, H=H):
                    image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb, dtype=np.uint8))
                    return _to_detections(lm.detect_for_video(image, ts), index, W, H, image_scale,
                                          config.mirror_handedness)

                dets: list[HandDetection] = []
                ran_full = not (use_roi and recent and last_roi)
                if ran_full:
                    dets = full()
                if use_roi and not mine(dets):
                    found: list[HandDetection] = []
                    if recent:  # the hand seen lately: track it in its region; any label there (flips)
                        found = _same_hand(regions.track(mp, rgb, last_box, index, ts, expected), last_box)
                        for s in config.region_scales(last_box, (W, H), expected)[1:]:  # small: the retry region
                            if found:
                                break
                            region = roi_mod.around(last_box, s, config.roi_min_px, (W, H))
                            found = _same_hand(regions.search(mp, rgb, region, index), last_box)
                    elif work_area is not None and index % config.roi_search_every == 0:
                        for box in roi_mod.tiles(work_area[0], config.roi_tile_hands * work_area[1]):
                            found = mine(regions.search(mp, rgb, box, index))
                            if found:
                                break
                    if not mine(found) and not ran_full:  # the region lost it (or saw only the other label)
                        dets = full()
                    if found:
                        dets = [d for d in dets if not any(_same_hand(f, d) or _same_hand(d, f) for f in found)]
                        dets += found
                pick = mine(dets) or [d for d in dets if d.source == "roi"]
                if pick:
                    best = max(pick, key=lambda d: d.score)
                    last_box, last_frame, last_roi = best.bbox, index, best.source == "roi"
                yield from dets
    finally:
        regions.close()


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


class RegionDetector:
    """IMAGE-mode detection in a region around a box, for the second pass on missed frames
    (:func:`howtransfer.hands.gapfill.fill_gaps`): the region is ``gap_scale`` (else
    :meth:`~howtransfer.hands.config.Hands2DConfig.region_scales`: ``roi_scale`` for a small hand,
    then ``roi_retry_scale`` where that finds nothing; ``roi_scale_large`` for a large one) times the box
    (at least ``roi_min_px``), scaled to ``roi_input_px``. Variants in order: 0 the configured
    landmarker; then, when configured, the region's lightness contrast-stretched (CLAHE,
    ``gap_clahe``) and a lower palm-detection confidence (``gap_min_confidence``). Detections
    have ``source="gap"``. Close it (or use it as a context manager)."""

    def __init__(self, config: Hands2DConfig, *, model_asset_path: str | None = None,
                 model_asset_buffer: bytes | None = None):
        self.config, self.path, self.buffer = config, model_asset_path, model_asset_buffer
        self.variants: list[tuple[bool, float]] = [(False, config.min_detection_confidence)]
        if config.gap_clahe:
            self.variants.append((True, config.min_detection_confidence))
        if config.gap_min_confidence is not None and config.gap_min_confidence < config.min_detection_confidence:
            self.variants.append((config.gap_clahe, config.gap_min_confidence))
        self._lm: dict[float, object] = {}
        self._clahe = None
        self.calls = 0

    def __enter__(self) -> RegionDetector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for lm in self._lm.values():
            lm.close()
        self._lm = {}

    def _landmarker(self, conf: float):
        if conf not in self._lm:
            cfg = self.config.model_copy(update={"min_detection_confidence": conf,
                                                 "min_presence_confidence": min(conf, self.config.min_presence_confidence)})
            self._lm[conf] = _landmarker(cfg, self.path, self.buffer, "IMAGE")
        return self._lm[conf]

    def view(self, expected_px: float | None):
        """This detector for a view whose expected hand size is ``expected_px`` [px] (the work
        area's; None: unknown), which decides whether its small hands get wide regions
        (:meth:`~howtransfer.hands.config.Hands2DConfig.region_scale`)."""
        return lambda rgb, box, frame, variant: self(rgb, box, frame, variant, expected_px=expected_px)

    def __call__(self, rgb: np.ndarray, box: np.ndarray, frame: int, variant: int, *,
                 expected_px: float | None = None) -> list[HandDetection]:
        if not 0 <= variant < len(self.variants):
            return []
        cfg = self.config
        H, W = rgb.shape[:2]
        box = np.asarray(box, dtype=np.float64)
        for scale in (cfg.region_scales(box, (W, H), expected_px) if cfg.gap_scale is None else (cfg.gap_scale,)):
            found = self._detect(rgb, roi_mod.around(box, scale, cfg.roi_min_px, (W, H)), frame, variant)
            if found:
                return found
        return []

    def _detect(self, rgb: np.ndarray, region: np.ndarray, frame: int, variant: int) -> list[HandDetection]:
        import cv2
        import mediapipe as mp

        cfg = self.config
        c = _crop(rgb, region, cfg.roi_input_px)
        if c is None:
            return []
        img, off, (w, h) = c
        clahe, conf = self.variants[variant]
        if clahe:
            if self._clahe is None:
                self._clahe = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(4, 4))
            lab = cv2.cvtColor(img, cv2.COLOR_RGB2LAB)
            lab[..., 0] = self._clahe.apply(lab[..., 0])
            img = np.ascontiguousarray(cv2.cvtColor(lab, cv2.COLOR_LAB2RGB))
        self.calls += 1
        res = self._landmarker(conf).detect(mp.Image(image_format=mp.ImageFormat.SRGB, data=img))
        return _to_detections(res, frame, w, h, 1.0, cfg.mirror_handedness, offset=off, source="gap")
