"""Config models of the hand stages (``hands_2d``, ``wrist_track``); paper defaults (App. A)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator


class Hands2DConfig(BaseModel):
    """Per-view 2D hand detection (stage ``hands_2d``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    backend: Literal["mediapipe", "precomputed", "wilor"] = "mediapipe"  # DESIGN §2 offline default
    hand: Literal["right", "left", "auto"] = "right"  # the one active hand (paper App. B: one active hand)
    # MediaPipe hand landmarker (.task bundle); None -> <repo>/.cache/models/hand_landmarker.task (`make models`)
    model_path: str | None = None
    # design (issue 14, speed): 1 = MediaPipe tracks one hand and runs its palm detector only when
    # it loses it; with 2 the detector runs every frame while the second hand is missing: 2.3-2.4x
    # the CPU (bench/hands_speed_bench.py: 31-34 -> 14 ms per 640x480 view-frame; handpose3d 27 ->
    # 11 ms at 720x720) for the same detections on handpose3d (95.2 / 100 %) and the synthetic
    # corpus, 41 vs 42 of 48 frames per view on caliscope. Set 2 when both hands are in the scene
    # and the tracker could hold the other one.
    num_hands: int = Field(1, ge=1, le=4)
    min_detection_confidence: float = Field(0.5, ge=0.0, le=1.0)  # MediaPipe default
    min_presence_confidence: float = Field(0.5, ge=0.0, le=1.0)  # MediaPipe default
    min_tracking_confidence: float = Field(0.5, ge=0.0, le=1.0)  # MediaPipe default
    # MediaPipe Tasks (>= 0.10.15) labels the person's hand on unmirrored images; True swaps labels
    mirror_handedness: bool = False
    # small hands (design, issue 14; mediapipe_backend.py, roi.py): where the full frame finds no
    # hand, look in regions of interest scaled up to roi_input_px: around the last hand box
    # (roi_scale x its size, >= roi_min_px) for roi_memory frames, else in work-area tiles
    # (roi_tile_hands expected hand sizes wide) every roi_search_every frames; "off": full frame only
    roi: Literal["auto", "off"] = "auto"
    roi_input_px: int = Field(256, ge=64)
    # design (issue 14, session 12): a small hand's region is 6 box sides, so the palm detector
    # (192 px input) sees the hand about 32 px wide, as it sees a 640x480 frame's hand (where the
    # full frame works), from a downscaled region; at 3 sides (the region upscaled to roi_input_px,
    # the hand ~64 px) it missed curled, side-on and fist capsule hands it finds at 6:
    # bench/hands_small_bench.py --demos 4, left / right with the second pass 0.87 / 0.88 -> 0.99 / 0.98
    # (every region at 4 sides 0.92 / 0.96, at 8 sides 0.98 / 0.97; docs/RESULTS.md issue 14 session 12)
    roi_scale: float = Field(6.0, ge=1.0)
    # ... and a large hand's (box >= roi_small_frac; second pass, or first pass after a region
    # found it): 3 sides, as before session 12 (caliscope frame 7, a 150 px hand, is found so)
    roi_scale_large: float = Field(3.0, ge=1.0)
    # ... and where a small hand's region at roi_scale finds nothing, one at this many sides is
    # searched as well (IMAGE mode; None: no retry). Design: a real photo's 34 px hand pasted on a
    # flat 1280x720 canvas (tests/hands/test_roi.py) is found at 3-5 sides, not at 6 or 8
    roi_retry_scale: float | None = Field(3.0, ge=1.0)
    # ... both only in a view whose expected hand (the work area's: a 0.18 m hand at the table's
    # depth, roi.py) is under this x the small-hand size (None, or no work area: any view). Design:
    # the small-hands bench's 1280x720 views expect 97-110 px (~1x 102 px); the 640x480 make-demo
    # views 87-134 px (1.7-2.6x 51 px), where a box under 51 px is a fist or a partial hand that the
    # full frame lost for a frame: there the wide region found it but the full frame's tracking,
    # re-acquired after it, was worse (regrasp's right view 3.7 -> 8.7 px over 57 frames; make-demo
    # contact F1 0.962 -> 0.948 with MediaPipe; docs/RESULTS.md issue 14 session 12)
    roi_wide_expected: float | None = Field(1.5, gt=0.0)
    roi_min_px: float = Field(96.0, gt=0.0)
    roi_memory: int = Field(15, ge=0)
    roi_tile_hands: float = Field(4.0, gt=0.0)
    roi_search_every: int = Field(5, ge=1)
    # ... only for a hand smaller than this fraction of the frame's larger side (last box, else the
    # work area's expected size): larger hands are left to the full frame (its palm detector sees
    # 192 px: 0.08 x 1280 px -> 15 px). 640x480 synthetic hands (keypoint box 60-130 px) stay full-frame
    roi_small_frac: float = Field(0.08, gt=0.0, le=1.0)
    # second pass on the frames that miss (design, issue 14; howtransfer/hands/gapfill.py): a
    # view's missed frame within gap_memory frames of one of its detections is searched in a
    # region around that detection's box (roi_scale x, scaled to roi_input_px; IMAGE mode),
    # forwards from the last detection and backwards from the next (chained through frames
    # found so), and around the boxes the other view's hand in that frame predicts (its metric
    # hand, PnP, at gap_depth_factors of its depth, projected); a hand found is kept when it
    # triangulates with the other view's hand of that frame, or unchecked where that view has
    # none. Regions only: frames with a detection cost nothing. "off": one pass
    gap_fill: Literal["auto", "off"] = "auto"
    # the region's side in box sides for every second-pass search (None: region_scale, i.e.
    # roi_scale for a small hand, roi_scale_large for a large one); smaller: the hand larger in the detector's input
    gap_scale: float | None = Field(None, ge=1.0)
    gap_memory: int = Field(15, ge=1)
    # ... giving up after this many frames searched in vain in a row, forwards and backwards (a
    # hand gone from the view: bench/hands_speed_bench.py, 640x480, 0.16 of the frames miss);
    # small hands (roi_small_frac) are searched in every missed frame within gap_memory
    gap_patience: int = Field(3, ge=1)
    # ... and leaving alone gaps between two large hands (roi_small_frac and above) of at most
    # this long [s] (the wrist track interpolates them; at 30 fps: up to 3 frames, where 4 of 5
    # searches failed on the 640x480 corpus; at 6 fps, caliscope, every gap is searched)
    gap_min_s: float = Field(0.1, ge=0.0)

    @field_validator("roi", "gap_fill", mode="before")
    @classmethod
    def _off_is_not_false(cls, v):
        """``--set hands_2d.roi=off`` and a YAML ``roi: off`` arrive as False (YAML 1.1 booleans)."""
        return {False: "off", True: "auto"}.get(v, v) if isinstance(v, bool) else v

    gap_depth_factors: tuple[float, ...] = (0.7, 1.0, 1.4)
    # ... and then (off by default: measured in docs/RESULTS.md, issue 14 session 9) a CLAHE of the
    # region's lightness and a lower palm-detection confidence, both only where the other view's
    # hand can check what is found
    gap_clahe: bool = False
    gap_min_confidence: float | None = Field(None, ge=0.0, le=1.0)
    # WiLoR (paper App. B: frozen detector + WiLoR): local files, never downloaded
    wilor_checkpoint: str | None = None
    wilor_config: str | None = None
    wilor_detector: str | None = None  # YOLO hand detector weights shipped with WiLoR
    mano_dir: str | None = None  # folder with MANO_RIGHT.pkl (and MANO_LEFT.pkl)
    wilor_device: str = "cpu"
    # active-hand tracking: a detection farther than this from the previous choice starts a new track
    track_gate_px: float = Field(150.0, gt=0.0)
    # design (issue 14): labels made consistent along each view's tracks before choosing the hand
    # (MediaPipe flips the label of a hand seen edge-on for a few frames); False: per detection
    relabel_tracks: bool = True
    # design (issue 14): ... and across the views: tracks of two views that triangulate as one
    # hand pool their votes (MediaPipe mislabels a small hand in one view; active_hand.py)
    relabel_views: bool = True

    def gap_skip_frames(self, fps: float) -> int:
        """Missed runs of at most this many frames between two large hands are not searched again."""
        return int(np.floor(self.gap_min_s * float(fps) + 1e-9))

    def small_hand_px(self, image_size: tuple[int, int]) -> float:
        """A hand box's larger side below which a hand counts as small (roi_small_frac) [px]."""
        return self.roi_small_frac * max(image_size)

    def region_scale(self, box, image_size: tuple[int, int], expected_px: float | None = None) -> float:
        """A region's side in sides of the hand box (x0, y0, x1, y1) it is searched around:
        ``roi_scale`` for a small hand (:meth:`small_hand_px`) in a view whose expected hand size
        ``expected_px`` (None: unknown) is under ``roi_wide_expected`` x that, else ``roi_scale_large``."""
        side = max(float(box[2]) - float(box[0]), float(box[3]) - float(box[1]))
        small_px = self.small_hand_px(image_size)
        wide_view = expected_px is None or self.roi_wide_expected is None or expected_px < self.roi_wide_expected * small_px
        return self.roi_scale if side < small_px and wide_view else self.roi_scale_large

    def region_scales(self, box, image_size: tuple[int, int], expected_px: float | None = None) -> tuple[float, ...]:
        """The sides (in box sides) of the regions tried in turn around ``box``: :meth:`region_scale`,
        then, for a small hand given ``roi_scale``, ``roi_retry_scale`` (when set and different)."""
        first = self.region_scale(box, image_size, expected_px)
        retry = self.roi_retry_scale
        small = first == self.roi_scale and self.roi_scale != self.roi_scale_large
        return (first, retry) if small and retry is not None and retry != first else (first,)


class WristTrackConfig(BaseModel):
    """Stereo fusion, completion and IEKF-RTS smoothing (stage ``wrist_track``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    process_noise: float = Field(1e-5, gt=0.0)  # paper App. A: Q = 1e-5 I6 (per frame, twist increment)
    measurement_noise: float = Field(1e-2, gt=0.0)  # paper App. A: R = 1e-2 I6 (per frame)
    # optional separate R for the translational block [m^2] (None: measurement_noise, the paper's I6)
    measurement_noise_translation: float | None = Field(None, gt=0.0)
    noise_per: Literal["frame", "second"] = "frame"  # "second": twist per second, dt = 1/fps
    # design: white noise on the 5th pose derivative (constant snap): with the paper's q/r = 1e-3
    # per frame the RTS corner is 0.50 rad/frame (2.4 Hz at 30 fps) instead of 1.5 Hz for constant
    # acceleration, which lags fast reaches by ~9 mm; see howtransfer/geometry/iekf_rts.py
    motion_model: Literal[
        "constant_velocity", "constant_acceleration", "constant_jerk", "constant_snap"
    ] = "constant_snap"
    init_twist_var: float = Field(1e-2, gt=0.0)  # prior variance of the initial twist [per frame]
    # optional robust gate: skip a measurement whose squared Mahalanobis innovation (6 dof) exceeds
    # this (never two frames in a row). Off by default: measured on the default synthetic corpus it
    # also skips genuine fast motion (position RMSE 4.66 -> 5.85 mm at 50)
    innovation_gate: float | None = Field(None, gt=0.0)
    iekf_iterations: int = Field(3, ge=1, le=20)
    # a view whose median keypoint reprojection error exceeds this for a frame counts as missing
    gross_reproj_px: float = Field(20.0, gt=0.0)
    # a single keypoint whose reprojection error exceeds this in any view is dropped in that frame
    gross_keypoint_px: float = Field(10.0, gt=0.0)
    # ... or this fraction of the hand's size in that view [px], when larger (design, issue 14:
    # MediaPipe's keypoint error grows with the hand's size: on the 1280x720 caliscope recording,
    # hands 110-270 px wide, the middle knuckle misses 10 px in half the frames and the palm
    # never triangulates; synthetic 640x480 hands stay under 125 px, so 10 px rules there)
    gross_keypoint_frac: float = Field(0.08, ge=0.0)
    min_keypoints: int = Field(8, ge=3, le=21)  # triangulated keypoints needed for a valid frame
    # robust temporal gate on the raw wrist position: a frame deviating from the running median of
    # its neighbours by more than this [m] (and by more than gate_mads MADs) counts as missing
    # (at 30 fps; scaled by 30 / fps below 30 fps: the caliscope recording's 6 fps hand moves 3 cm a frame)
    outlier_gate_m: float = Field(0.03, gt=0.0)
    outlier_window: int = Field(7, ge=3)
    # wrist pose per frame: "root_joint" = triangulated keypoint 0 + 3-point palm frame (paper);
    # "palm_fit" = rigid fit of the demo's median palm shape (wrist + 4 MCPs) to each frame.
    # design: palm_fit estimates the same root joint and palm frame by least squares over the five
    # rigid palm joints; it lowers the raw position error ~17 % and the raw rotation error ~14 %
    # on the synthetic corpus (bench/hands_accuracy_bench.py)
    wrist_estimate: Literal["root_joint", "palm_fit"] = "palm_fit"
    # palm_fit: a frame whose wrist and this many of the five palm joints triangulate is measured
    # (fitted on those); 5 = all, as before. Design (issue 14): on the caliscope recording the
    # index knuckle at the board's edge disagrees between the views in 10 frames
    min_palm_joints: int = Field(4, ge=3, le=5)
    # single-view frames (design, issue 14): where exactly one view sees the hand, that view's
    # metric hand (PnP of the detector's 3D hand keypoints, howtransfer/hands/mono.py) measures
    # the frame ("mono:<view>"); False: such frames are interpolated as in the paper
    single_view: bool = True
    # R of a single-view frame, same units as measurement_noise: along the camera ray (depth
    # from the hand's apparent size, ~10 % of the distance on real MediaPipe, far noisier than
    # stereo) and across it (None: the stereo translational R); rotation: measurement_noise
    mono_noise_depth: float = Field(1.0, gt=0.0)
    mono_noise_lateral: float | None = Field(None, gt=0.0)
    # "palm": the single-view pose is refined by PnP of the demo's rigid palm (wrist + 4 knuckles)
    # measured in stereo frames, the detector's hand placed on it (handpose3d with 1 s single-view
    # gaps: smoothed wrist 5.3 / 6.0 vs 11.3 / 13.1 for "hand", in its calibration units; the
    # detector's hand size drifts with the fingers' pose, the palm does not); "hand": the
    # detector's hand model alone, rescaled as below. Without 5 stereo frames "palm" is "hand".
    mono_pose: Literal["palm", "hand"] = "palm"
    # the temporal gate (outlier_gate_m) for single-view frames, whose depth is noisier [m]
    mono_outlier_gate_m: float = Field(0.06, gt=0.0)
    # ... and on the wrist orientation: a PnP of a near-planar palm can flip it [rad]
    mono_outlier_gate_rad: float = Field(0.6, gt=0.0)
    # ... and on its depth: within [min / f, max x f] of the view's stereo wrist depths (MediaPipe
    # collapsing its keypoints on a hidden hand put the rigid palm 0.7 m away, make-demo pour)
    mono_depth_range: float = Field(1.5, gt=1.0)
    # the detector's PnP hand is rescaled per view to the stereo frames (running median over +-window
    # frames, relaxed to the clip's median with tau frames away from stereo frames); False: 1
    mono_scale_from_stereo: bool = True
    mono_scale_window: int = Field(15, ge=0)
    mono_scale_tau: float = Field(30.0, gt=0.0)
    # design: single-view runs shorter than this between two stereo frames stay interpolated
    # (a few frames of lerp/slerp beat one view's size-based depth: on the simulated detector's
    # one-frame dropouts the metric frames made the carried grasp drift 4 cm, test_grasp_stage)
    mono_min_gap_s: float = Field(0.3, ge=0.0)
    # design (issue 14): the view's 2D keypoints are smoothed in time before its single-view PnP,
    # a local quadratic over +-this many seconds within a run of detected frames (0: off; below
    # 1.5 frames a side it is off). Five nearly coplanar palm points make the solve non-linear in
    # the pixels (2.5 px of noise: per-frame depth sd 20-88 mm), so noise lowered before it does
    # more than the IEKF averaging its results: simulated detector, single-view wrist median
    # 18.4 -> 12.5 mm (stress seed 9300); MediaPipe make-demo wrist RMSE 24.5 -> 24.8 mm
    mono_keypoint_smooth_s: float = Field(0.1, ge=0.0)
    orientation: Literal["auto", "palm", "mano"] = "auto"  # auto: MANO fusion when given, else palm frame
    articulation: Literal["auto", "mano", "flexion"] = "auto"  # closure-cue vector (paper App. B.3)
