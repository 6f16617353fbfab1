"""Artifact schemas of the trajectories and episodes stages (docs/CONTRACTS.md).

Poses are T_world_tcp: the parallel-jaw TCP (DESIGN §6: +z approach, +y closing) in the world
frame, ``position`` [m] and ``quat_xyzw``.
"""

from __future__ import annotations

import pyarrow as pa

from schemas.arrow import artifact_schema

# one row per (contact segment, grasp mode, variant, frame of the segment); variant 0 = base
# (propagated), 1 = refined (contact-aware LTE), 2… = augmented; frame = the video frame
TRAJECTORIES_SCHEMA = artifact_schema("trajectories", 1, [
    pa.field("segment", pa.int32(), nullable=False),
    pa.field("mode", pa.int32(), nullable=False),
    pa.field("variant", pa.int32(), nullable=False),
    pa.field("kind", pa.string(), nullable=False),  # base | refined | augmented
    pa.field("frame", pa.int32(), nullable=False),
    pa.field("position", pa.list_(pa.float64(), 3), nullable=False),
    pa.field("quat_xyzw", pa.list_(pa.float64(), 4), nullable=False),
    pa.field("object_width_m", pa.float64(), nullable=True),  # object extent on the closing axis at the onset; null = unknown
])

# one row per (episode, step) at the control rate; segment / mode / variant = -1 outside segments
EPISODES_SCHEMA = artifact_schema("episodes", 1, [
    pa.field("episode", pa.int32(), nullable=False),
    pa.field("step", pa.int32(), nullable=False),
    pa.field("time_s", pa.float64(), nullable=False),
    pa.field("phase", pa.string(), nullable=False),  # transit | pregrasp | approach | close | contact | open | retreat
    pa.field("segment", pa.int32(), nullable=False),
    pa.field("mode", pa.int32(), nullable=False),
    pa.field("variant", pa.int32(), nullable=False),
    pa.field("position", pa.list_(pa.float64(), 3), nullable=False),
    pa.field("quat_xyzw", pa.list_(pa.float64(), 4), nullable=False),
    pa.field("gripper", pa.float64(), nullable=False),  # commanded opening width [m]
])
