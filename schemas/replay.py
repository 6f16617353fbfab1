"""Artifact schema of the replay stage (docs/CONTRACTS.md): the simulated state of every episode
at its control rate, enough to re-render it (the export stage renders camera images from it).

One row per (episode, step), the steps of the episodes artifact. Poses are world frame,
``position`` [m] + ``quat_xyzw``: the simulated T_world_tcp (DESIGN §6 TCP: +z approach, +y
closing) and each object's body frame (an upright cylinder's centre, z along the table
normal). Objects: the episode's object models are listed, in order, in the metadata
(``objects`` of each episode: name, type, size [m], mass [kg], rest pose); the list column
``objects`` holds all of their poses flattened, 7 numbers per object in that order
(x, y, z, qx, qy, qz, qw), and ``object_position`` / ``object_quat_xyzw`` repeat the pose of
the row's own segment's object (``object`` = its index; −1 and null outside segments or when
the segment has no object model). After an unstable step the simulated values are NaN.
``joints`` holds the Panda's joint positions joint1…joint7 [rad] from IK along the commanded
TCP targets when ``replay.embodiment=panda`` (null rows for the floating gripper).

Metadata ``replay`` (JSON): ``episodes``: per episode ``verdict`` (verified | failed),
``reason`` (the first failing check's code, "" when verified), ``step`` / ``time_s`` of that
failure, ``message``, ``failures`` (every failed check in time order), ``metrics`` (episode)
and ``segments`` (per segment), ``objects``; plus ``table`` (normal, height [m]) and
``gripper`` (model file, TCP offset, timestep, grip force, MuJoCo version).
"""

from __future__ import annotations

import pyarrow as pa

from schemas.arrow import artifact_schema

REPLAY_META_KEY = b"replay"
OBJECT_POSE_WIDTH = 7  # x, y, z [m], qx, qy, qz, qw per object in the ``objects`` column

REPLAY_SCHEMA = artifact_schema("replay", 2, [
    pa.field("episode", pa.int32(), nullable=False),
    pa.field("step", pa.int32(), nullable=False),
    pa.field("time_s", pa.float64(), nullable=False),
    pa.field("phase", pa.string(), nullable=False),  # the episode's: transit | pregrasp | approach | close | contact | open | retreat
    pa.field("segment", pa.int32(), nullable=False),  # -1 outside segments
    pa.field("position", pa.list_(pa.float64(), 3), nullable=False),  # simulated TCP [m]
    pa.field("quat_xyzw", pa.list_(pa.float64(), 4), nullable=False),
    pa.field("gripper", pa.float64(), nullable=False),  # simulated opening between the pads [m]
    pa.field("object", pa.int32(), nullable=False),  # the segment's object (index into the episode's objects), -1 none
    pa.field("object_position", pa.list_(pa.float64(), 3), nullable=True),
    pa.field("object_quat_xyzw", pa.list_(pa.float64(), 4), nullable=True),
    pa.field("objects", pa.list_(pa.float64()), nullable=False),  # every object's pose, 7 per object
    pa.field("pads_on_object", pa.bool_(), nullable=False),  # both fingers touch the segment's object
    pa.field("gripper_on_table", pa.bool_(), nullable=False),  # a gripper collision geom touches the table
    pa.field("joints", pa.list_(pa.float64(), 7), nullable=True),  # replay.embodiment=panda: IK joint positions [rad]; null otherwise
])
