"""Artifact schema of the grasp stage (docs/CONTRACTS.md)."""

from __future__ import annotations

import pyarrow as pa

from schemas.arrow import artifact_schema

# one row per (contact segment, grasp mode, frame of the segment): the parallel-jaw gripper
# pose world ← gripper propagated with the wrist; frame = the video frame (0-based)
GRASPS_SCHEMA = artifact_schema("grasps", 1, [
    pa.field("segment", pa.int32(), nullable=False),
    pa.field("mode", pa.int32(), nullable=False),
    pa.field("frame", pa.int32(), nullable=False),
    pa.field("position", pa.list_(pa.float64(), 3), nullable=False),
    pa.field("quat_xyzw", pa.list_(pa.float64(), 4), nullable=False),
    pa.field("support", pa.int32(), nullable=False),
])
