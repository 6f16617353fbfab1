"""Artifacts of the hand stages: ``hands_2d`` (per view) and ``wrist_track``.

Keypoints use the 21-joint order of CORPUS_FORMAT.md; quaternions are ``quat_xyzw``; world
coordinates in metres; pixels of the raw (not undistorted) image, (0, 0) = centre of the
top-left pixel.
"""

from __future__ import annotations

import pyarrow as pa

from schemas.arrow import artifact_schema

F32 = pa.float32()

# One row per (view, frame) of the demo: the active hand of that view (detected=False: none).
# Table metadata: "active_hand", "backend", "roi_frames" (JSON {view: frames with a detection
# found in a region of interest, mediapipe_backend.py}), "gap_frames" (JSON {view: frames with a
# detection found by the second pass on missed frames, gapfill.py}).
HANDS_2D_SCHEMA = artifact_schema(
    "hands_2d",
    2,
    [
        pa.field("view", pa.string(), nullable=False),
        pa.field("frame", pa.int32(), nullable=False),
        pa.field("detected", pa.bool_(), nullable=False),
        pa.field("score", F32, nullable=True),  # detector confidence in [0, 1]
        pa.field("handedness", pa.string(), nullable=True),  # "right" / "left", the person's hand
        pa.field("keypoints_2d", pa.list_(F32, 42), nullable=True),  # 21 x (u, v) [px]
        pa.field("bbox", pa.list_(F32, 4), nullable=True),  # x0, y0, x1, y1 [px]
        pa.field("mano_pose", pa.list_(F32, 48), nullable=True),  # MANO theta in that camera, axis-angle
        pa.field("mano_betas", pa.list_(F32, 10), nullable=True),
        pa.field("wrist_quat_xyzw_camera", pa.list_(F32, 4), nullable=True),  # R_camera_wrist
        # 21 x (x, y, z) metric hand-centred keypoints [m] (MediaPipe world landmarks), for the
        # single-view (PnP) estimate of wrist_track; null where the backend gives none
        pa.field("keypoints_3d_hand", pa.list_(F32, 63), nullable=True),
    ],
)

# One row per frame. Table metadata: "views" (JSON list, the order of the per-view lists),
# "handedness", "articulation_kind" ("mano" | "flexion"), "orientation_source" ("palm" | "mano"),
# "motion_model", "mono_scale" (JSON {view: the clip's median scale of its PnP hand}), "mono_metric"
# ("palm_template" | "detector_hand" | "": what made the single-view frames metric).
WRIST_TRACK_SCHEMA = artifact_schema(
    "wrist_track",
    2,
    [
        pa.field("frame", pa.int32(), nullable=False),
        pa.field("valid", pa.bool_(), nullable=False),  # inside [first, last measured]
        pa.field("interpolated", pa.bool_(), nullable=False),  # valid, filled by lerp/slerp
        pa.field("wrist_pos_raw", pa.list_(pa.float64(), 3), nullable=True),  # world [m], before smoothing
        pa.field("wrist_quat_xyzw_raw", pa.list_(pa.float64(), 4), nullable=True),
        pa.field("wrist_pos", pa.list_(pa.float64(), 3), nullable=True),  # IEKF-RTS smoothed [m]
        pa.field("wrist_quat_xyzw", pa.list_(pa.float64(), 4), nullable=True),
        pa.field("joints_3d", pa.list_(F32, 63), nullable=True),  # 21 x (x, y, z) world [m], NaN = missing
        pa.field("articulation", pa.list_(F32), nullable=True),  # closure-cue vector theta_t (D = 45 or 15)
        pa.field("reproj_err_px", pa.list_(F32), nullable=False),  # per view (metadata "views"), NaN = unused
        pa.field("view_used", pa.list_(pa.bool_()), nullable=False),  # per view
        # what measured the frame: "stereo" (DLT), "mono:<view>" (that view's metric hand),
        # "interpolated" (lerp/slerp); null outside the valid range
        pa.field("source", pa.string(), nullable=True),
        pa.field("mono_reproj_err_px", F32, nullable=True),  # PnP reprojection error of a mono frame [px]
    ],
)
