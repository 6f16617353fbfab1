"""Input loaders every stage area shares: one upstream artifact in, typed arrays out.

Each function reads a declared input of the stage through its :class:`StageContext` (which
validates the artifact against its schema) and returns arrays whose frames and units are in
the name. Tasks load their inputs here once, call one pure ``run`` and convert the result.
"""

from __future__ import annotations

import numpy as np
import pyarrow.compute as pc

from howtransfer.contact.cues import JOINT_GAP_S, complete_joints
from howtransfer.geometry import se3
from howtransfer.traj.trajectories import Candidate, GraspTrack, ObjectCloud
from tasks.base import StageContext


def rows(table, column: str, dim: int) -> np.ndarray:
    """(T, dim) float array of a fixed-size list column (NaN rows where null)."""
    return np.array([np.full(dim, np.nan) if w is None else w for w in table.column(column).to_pylist()], float).reshape(-1, dim)


def fps(ctx: StageContext) -> float:
    """The demo's frame rate [Hz] (calibration)."""
    return float(ctx.demo_info()["fps"])


def table_plane(ctx: StageContext) -> tuple[np.ndarray, float]:
    """(unit normal (3,), height [m]): the table plane n·x = height in the world (calibration)."""
    info = ctx.demo_info()
    n = np.asarray(info["table_normal"] or [0.0, 0.0, 1.0], float)
    return n / np.linalg.norm(n), float(info["table_height"] or 0.0)


def wrist_pose(ctx: StageContext) -> tuple[np.ndarray, np.ndarray]:
    """((T, 3) position [m], (T, 4) quat_xyzw): the smoothed T_world_wrist of wrist_track
    (NaN where unknown)."""
    t = ctx.table("wrist_track").sort_by("frame")
    return rows(t, "wrist_pos", 3), rows(t, "wrist_quat_xyzw", 4)


def T_world_wrist_seq(ctx: StageContext) -> np.ndarray:
    """(T, 4, 4) smoothed T_world_wrist [m] (NaN where unknown)."""
    pos, quat = wrist_pose(ctx)
    return se3.from_pos_quat(pos, quat)


def joints_world(ctx: StageContext) -> np.ndarray:
    """(T, 21, 3) triangulated hand joints, world [m], keypoints missing for ≤ JOINT_GAP_S
    interpolated (NaN where still unknown)."""
    t = ctx.table("wrist_track").sort_by("frame")
    J = rows(t, "joints_3d", 63).reshape(-1, 21, 3)
    return complete_joints(J, fps(ctx), JOINT_GAP_S)


def contact_segments(ctx: StageContext) -> tuple[tuple[int, int], ...]:
    """Contact segments (onset, release) [frames, inclusive], sorted (contacts)."""
    c = ctx.table("contacts").to_pydict()
    return tuple(sorted((int(s), int(e)) for kind, s, e in zip(c["kind"], c["start"], c["end"]) if kind == "contact"))


def grasp_tracks(ctx: StageContext) -> dict[int, list[GraspTrack]]:
    """Per segment index, its grasp modes as propagated T_world_grasp tracks (grasps)."""
    t = ctx.table("grasps").sort_by([("segment", "ascending"), ("mode", "ascending"), ("frame", "ascending")])
    out: dict[int, list[GraspTrack]] = {}
    seg, mode, frame, sup = (np.asarray(t.column(c).to_numpy(), int) for c in ("segment", "mode", "frame", "support"))
    pos, quat = rows(t, "position", 3), rows(t, "quat_xyzw", 4)
    for k, m in sorted(set(zip(seg.tolist(), mode.tolist()))):
        sel = (seg == k) & (mode == m)
        out.setdefault(k, []).append(GraspTrack(m, int(sup[sel][0]), frame[sel], pos[sel], quat[sel]))
    return out


def point_clouds(ctx: StageContext) -> tuple[np.ndarray, np.ndarray]:
    """(object cloud (N, 3), clearance cloud (M, 3)) world [m] of the whole-demo object track
    (scene_geometry)."""
    g = ctx.table("scene_geometry")
    out = []
    for kind in ("object_cloud", "clearance_cloud"):
        sel = g.filter(pc.equal(g.column("kind"), kind))
        out.append(rows(sel, "point", 3))
    return out[0], out[1]


def object_clouds(ctx: StageContext) -> tuple[ObjectCloud, ...]:
    """Every object cloud of scene_geometry, world [m]: one per bound grasp candidate (its
    grasp frame, centre at rest), then the whole-demo track's (grasp frame −1)."""
    g = ctx.table("scene_geometry")
    b = g.filter(pc.equal(g.column("kind"), "bound_object_cloud"))
    frame = np.asarray(b.column("frame").to_numpy(zero_copy_only=False), int)
    pts, cen = rows(b, "point", 3), rows(b, "centroid_world", 3)
    out = []
    for f in sorted(set(frame.tolist())):
        sel = frame == f
        out.append(ObjectCloud(f, cen[sel][0], pts[sel]))
    whole, _ = point_clouds(ctx)
    if len(whole):
        out.append(ObjectCloud(-1, whole.mean(axis=0), whole))
    return tuple(out)


def trajectory_candidates(ctx: StageContext) -> tuple[Candidate, ...]:
    """Every trajectory candidate of the trajectories artifact, in (segment, mode, variant) order."""
    t = ctx.table("trajectories").sort_by([("segment", "ascending"), ("mode", "ascending"), ("variant", "ascending"),
                                           ("frame", "ascending")])
    seg, mode, var, frame = (np.asarray(t.column(c).to_numpy(), int) for c in ("segment", "mode", "variant", "frame"))
    kind = t.column("kind").to_pylist()
    width = np.array([np.nan if w is None else w for w in t.column("object_width_m").to_pylist()], float)
    pos, quat = rows(t, "position", 3), rows(t, "quat_xyzw", 4)
    out = []
    for k, m, v in sorted(set(zip(seg.tolist(), mode.tolist(), var.tolist()))):
        sel = np.flatnonzero((seg == k) & (mode == m) & (var == v))
        out.append(Candidate(k, m, v, kind[sel[0]], frame[sel], pos[sel], quat[sel], float(width[sel[0]])))
    return tuple(out)
