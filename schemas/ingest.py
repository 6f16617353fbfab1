"""Artifacts of the ingest and calibration stages, and the corpus file models."""

from __future__ import annotations

import pyarrow as pa

from schemas.arrow import artifact_schema

# One row per (view, frame): where the frame lives, relative to the demo folder.
FRAMES_SCHEMA = artifact_schema(
    "frames",
    1,
    [
        pa.field("view", pa.string(), nullable=False),
        pa.field("frame", pa.int32(), nullable=False),  # 0-based index
        pa.field("time_s", pa.float64(), nullable=False),  # frame / fps [s]
        pa.field("source", pa.string(), nullable=False),  # "left.mp4" or "left/000012.png"
        pa.field("depth_source", pa.string(), nullable=True),  # "depth_left/000012.png" or null
    ],
)

# One row per view; translations already converted to metres.
CALIBRATION_SCHEMA = artifact_schema(
    "calibration",
    1,
    [
        pa.field("view", pa.string(), nullable=False),
        pa.field("K", pa.list_(pa.float64(), 9), nullable=False),  # row-major 3x3 [px]
        pa.field("dist", pa.list_(pa.float64()), nullable=False),  # OpenCV coefficients
        pa.field("T_world_camera", pa.list_(pa.float64(), 16), nullable=False),  # row-major 4x4 [m]
        pa.field("width", pa.int32(), nullable=False),
        pa.field("height", pa.int32(), nullable=False),
        pa.field("fps", pa.float64(), nullable=False),
        pa.field("n_frames", pa.int32(), nullable=False),
        pa.field("task", pa.string(), nullable=False),
        pa.field("table_normal", pa.list_(pa.float64(), 3), nullable=True),  # world, unit
        pa.field("table_height", pa.float64(), nullable=True),  # [m] along the normal
        pa.field("has_depth", pa.bool_(), nullable=False),
        pa.field("has_precomputed_hands", pa.bool_(), nullable=False),
    ],
)

# hands_<view>.parquet as written by outside tools (CORPUS_FORMAT.md); optional columns may be absent.
PRECOMPUTED_HANDS_REQUIRED = {
    "frame": pa.int32(),
    "score": pa.float32(),
    "handedness": pa.string(),
    "keypoints_2d": pa.list_(pa.float32(), 42),
}
PRECOMPUTED_HANDS_OPTIONAL = {
    "bbox": pa.list_(pa.float32(), 4),
    "mano_pose": pa.list_(pa.float32(), 48),
    "mano_betas": pa.list_(pa.float32(), 10),
    "keypoints_3d_hand": pa.list_(pa.float32(), 63),  # 21 x (x, y, z) metric, hand-centred [m] (issue 14)
}
