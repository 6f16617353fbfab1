"""Input loaders every stage area shares: one upstream artifact in, typed arrays out.

Each function reads a declared input of the stage through its :class:`StageContext` (which
validates the artifact against its schema) and returns arrays whose frames and units are in
the name. Tasks load their inputs here once, call one pure ``run`` and convert the result.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import pyarrow.compute as pc

from howtransfer.contact import rle
from howtransfer.contact.cues import JOINT_GAP_S, HandCues, complete_joints
from howtransfer.contact.decode import mask_to_intervals
from howtransfer.contact.evidence import Evidence
from howtransfer.contact.hull import ObjectMasks
from howtransfer.contact.interactions import Interaction
from howtransfer.contact.pipeline import per_view
from howtransfer.contact.proposals import Proposal, ViewModel
from howtransfer.contact.scene_geometry import BoundCandidate
from howtransfer.contact.stages.object_capsule import ObjectTrack
from howtransfer.contact.tracking import ViewTrack
from howtransfer.geometry import se3
from howtransfer.geometry.so3 import quat_to_matrix
from howtransfer.replay.config import ReplayConfig
from howtransfer.replay.scene import BoundCloud, HullBox, cloud_problem, object_model
from howtransfer.traj.episodes import Episode
from howtransfer.traj.trajectories import Candidate, GraspTrack, ObjectCloud, ObjectShape
from schemas.contact import EVIDENCE_FIELDS, OBJECT_INTERACTIONS_SCHEMA, OBJECT_REFERENCE_MASKS_SCHEMA
from tasks.base import StageContext


@dataclass(frozen=True)
class CapsuleTrack:
    """The object capsule's per-frame object track, frames 0 … T−1: triangulated centroid
    (T, 3) world [m], ray gap (T,) [m], mask-area radius (T,) [m] (NaN unknown) and the grasp
    candidates' δ_int (T,)."""

    centroid_world_m: np.ndarray
    ray_gap_m: np.ndarray
    radius_m: np.ndarray
    interaction_delta: np.ndarray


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


def table_plane_calibrated(ctx: StageContext) -> tuple[np.ndarray, float]:
    """(table normal (3,) world exactly as calibrated (not renormalised; +z when unknown), table
    height [m]): the plane n·x = h the contact stages' image geometry uses."""
    info = ctx.demo_info()
    return np.asarray(info["table_normal"] or [0.0, 0.0, 1.0], float), float(info["table_height"] or 0.0)


def frames_small(ctx: StageContext, scale: float, indices=None) -> dict[str, list[np.ndarray | None]]:
    """Every view's RGB frames (H·scale, W·scale, 3) uint8 at ``scale``, the views decoded in
    parallel (ingest). With ``indices``: still a list of all T frames (ingest checked that
    every view has T), but only those frames are converted; the others are None (a video is
    decoded up to the last of them, the costly colour conversion and scaling is skipped)."""
    if indices is None:
        return per_view(lambda v: [rgb for _, rgb in ctx.frames(v, scale=scale)], ctx.demo_info()["views"])
    n = int(ctx.demo_info()["n_frames"])
    want = sorted({int(i) for i in indices if 0 <= int(i) < n})

    def view(v: str) -> list[np.ndarray | None]:
        out: list[np.ndarray | None] = [None] * n
        for i, rgb in ctx.frames(v, scale=scale, indices=want):
            out[i] = rgb
        return out

    return per_view(view, ctx.demo_info()["views"])


VIEW_MODELS_KEPT = 4  # demos whose view models stay in memory (~2.5 MB each at the default scale)
_view_models: OrderedDict[tuple, dict[str, ViewModel]] = OrderedDict()
_view_models_lock = threading.Lock()


def _view_models_key(ctx: StageContext, pcfg) -> tuple | None:
    """What object_proposals' and object_capsule's view models depend on: the frames (ingest),
    the cameras and table (calibration), the hand (wrist_track) and the proposal config."""
    try:
        keys = tuple(ctx.upstream[s][0] for s in ("ingest", "calibration", "wrist_track"))
    except KeyError:
        return None
    return (str(ctx.demo_dir), ctx.demo_id, keys, json.dumps(pcfg.model_dump(mode="json"), sort_keys=True))


def known_view_models(ctx: StageContext, pcfg) -> dict[str, ViewModel] | None:
    """The view models (howtransfer.contact.pipeline.view_models) of this demo's inputs at
    ``pcfg`` when a stage of this process built them already (object_proposals, then
    object_capsule of the same demo: the same background models, built once), else None."""
    key = _view_models_key(ctx, pcfg)
    with _view_models_lock:
        vms = _view_models.get(key) if key is not None else None
        if vms is not None:
            _view_models.move_to_end(key)
        return vms


def keep_view_models(ctx: StageContext, pcfg, vms: dict[str, ViewModel] | None) -> None:
    """Remember ``vms`` for :func:`known_view_models` (the last VIEW_MODELS_KEPT demos; their
    arrays made read-only, so a stage that wrote into them would fail, not differ silently)."""
    key = _view_models_key(ctx, pcfg)
    if key is None or not vms:
        return
    for vm in vms.values():
        for a in (vm.background, vm.background_lab, vm.table_bins, vm.off_plane):
            if isinstance(a, np.ndarray):
                a.flags.writeable = False
    with _view_models_lock:
        _view_models[key] = vms
        _view_models.move_to_end(key)
        while len(_view_models) > VIEW_MODELS_KEPT:
            _view_models.popitem(last=False)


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


def hand_stream(ctx: StageContext) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(valid (T,), joints_world (T, 21, 3) [m], articulation (T, D), wrist position (T, 3) [m])
    of wrist_track, the contact stages' view of the hand: keypoints missing for ≤ JOINT_GAP_S
    interpolated, valid only where every joint is known (NaN elsewhere)."""
    t = ctx.table("wrist_track").sort_by("frame").to_pydict()
    T = len(t["frame"])
    valid = np.array(t["valid"], bool)
    joints = np.array([np.full(63, np.nan) if j is None else j for j in t["joints_3d"]], float).reshape(T, 21, 3)
    D = max((len(a) for a in t["articulation"] if a is not None), default=15)
    art = np.array([np.full(D, np.nan) if a is None else a for a in t["articulation"]], float)
    joints = complete_joints(joints, fps(ctx), JOINT_GAP_S)
    valid &= np.isfinite(joints).all(axis=(1, 2))
    return valid, joints, art, wrist_pose(ctx)[0]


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


def object_clouds(ctx: StageContext, model: str = "auto") -> tuple[ObjectCloud, ...]:
    """Every object cloud of scene_geometry, world [m]: one per bound grasp candidate (its
    grasp frame, centre at rest, and the solid the replay simulates for it with ``model`` as its
    ``replay.object_model``: howtransfer/replay/scene.py), then the whole-demo track's (grasp frame −1)."""
    normal, height = table_plane(ctx)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    rcfg = ReplayConfig(object_model=model)
    out = []
    for c in bound_object_clouds(ctx):
        shape = None
        if not cloud_problem(c, n, height, rcfg):
            m = object_model(c, "obj", n, height, rcfg)
            shape = ObjectShape(m.kind, m.size_m, np.asarray(m.rest_position_m, float), quat_to_matrix(m.rest_quat_xyzw))
        out.append(ObjectCloud(c.grasp_frame, np.asarray(c.centroid_m, float), c.points_m, shape))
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


def bound_object_clouds(ctx: StageContext) -> tuple[BoundCloud, ...]:
    """scene_geometry's bound object clouds, one per bound grasp candidate in grasp-frame order:
    the object's centroid at rest, its radius [m], the sphere cloud, world [m], and its
    object model (the visual-hull box; None where scene_geometry fitted none)."""
    g = ctx.table("scene_geometry")
    mt = g.filter(pc.equal(g.column("kind"), "object_model"))
    boxes = {int(f): HullBox(np.asarray(c, float), np.asarray(q, float), np.asarray(h, float))
             for f, c, q, h in zip(mt.column("frame").to_pylist(), mt.column("centroid_world").to_pylist(),
                                   mt.column("quat_xyzw").to_pylist(), mt.column("half_extents_m").to_pylist())}
    b = g.filter(pc.equal(g.column("kind"), "bound_object_cloud"))
    frame = np.asarray(b.column("frame").to_numpy(zero_copy_only=False), int)
    pts, cen = rows(b, "point", 3), rows(b, "centroid_world", 3)
    rad = np.array([np.nan if r is None else r for r in b.column("radius_m").to_pylist()], float)
    out = []
    for f in sorted(set(frame.tolist())):
        sel = np.flatnonzero(frame == f)
        out.append(BoundCloud(f, cen[sel[0]], float(rad[sel[0]]), pts[sel], boxes.get(f)))
    return tuple(out)


def episodes(ctx: StageContext) -> tuple[Episode, ...]:
    """Every episode of the episodes artifact in index order: per control step the phase,
    segment / mode / variant, T_world_tcp [m, xyzw] and gripper command [m], its rate [Hz] and
    choice from the artifact's metadata."""
    t = ctx.table("episodes").sort_by([("episode", "ascending"), ("step", "ascending")])
    meta = json.loads((t.schema.metadata or {}).get(b"episodes", b"{}"))
    info = {int(e["episode"]): e for e in meta.get("episodes", [])}
    idx = np.asarray(t.column("episode").to_numpy(), int)
    phase = t.column("phase").to_pylist()
    seg, mode, var = (np.asarray(t.column(c).to_numpy(), np.int32) for c in ("segment", "mode", "variant"))
    time_s = np.asarray(t.column("time_s").to_numpy(), float)
    pos, quat = rows(t, "position", 3), rows(t, "quat_xyzw", 4)
    grip = np.asarray(t.column("gripper").to_numpy(), float)
    out = []
    for k in sorted(set(idx.tolist())):
        sel = np.flatnonzero(idx == k)
        e = info.get(k, {})
        dt = np.diff(time_s[sel])
        rate = float(e.get("rate_hz") or (1.0 / np.median(dt) if len(dt) else 1.0))
        choice = tuple((int(c["segment"]), int(c["mode"]), int(c["variant"]), str(c["kind"])) for c in e.get("choice", []))
        out.append(Episode(k, rate, tuple(phase[i] for i in sel), seg[sel], mode[sel], var[sel], pos[sel], quat[sel],
                           grip[sel], choice, int(e.get("clamped_steps", 0))))
    return tuple(out)


def _floats(values) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in values], float)


def hand_cues(ctx: StageContext) -> HandCues:
    """The per-frame hand cues (T,) of hand_cues; the active ranges are the runs of its
    ``active`` column (hand_cues merges adjacent ranges, so runs and ranges are the same)."""
    t = ctx.table("hand_cues").sort_by("frame").to_pydict()
    enabled = t["closure_enabled"]
    return HandCues(np.array(t["closure"]), _floats(t["closure_raw"]), np.array(t["visibility"]), np.array(t["valid"], bool),
                    np.array(t["wrist_speed"]), np.array(t["activity"]), mask_to_intervals(np.array(t["active"], bool)),
                    bool(enabled[0]) if enabled else False)


def object_proposals(ctx: StageContext) -> dict[str, list[Proposal]]:
    """Per view (every view of the demo, possibly empty) its object proposals in index order."""
    out: dict[str, list[Proposal]] = {}
    for r in ctx.table("object_proposals").to_pylist():
        out.setdefault(r["view"], []).append(Proposal(
            r["view"], r["index"], r["kind"], r["frame"], r["mask_rle"], (r["mask_h"], r["mask_w"]), tuple(r["box"]),
            tuple(r["centroid_px"]), r["area_px"], r["solidity"], r["actor_overlap"], r["change"]))
    for v in ctx.demo_info()["views"]:
        out.setdefault(v, [])
    return out


def object_track(ctx: StageContext) -> ObjectTrack | None:
    """The whole-demo object track of object_capsule: per view its masks (decoded, at
    ``mask_scale``), states and flows, and the per-frame world quantities; None when no object
    is bound (the artifact has zero rows and the note contact.no_object)."""
    tab = ctx.table("object_capsule")
    if tab.num_rows == 0:
        return None
    d = tab.to_pydict()
    tracks, ref_area = {}, {}
    for v in sorted(set(d["view"])):
        idx = sorted((i for i, x in enumerate(d["view"]) if x == v), key=lambda i: d["frame"][i])
        masks = [rle.decode(d["mask_rle"][i], (d["mask_h"][i], d["mask_w"][i])) for i in idx]
        tracks[v] = ViewTrack(v, masks, [d["state"][i] for i in idx], np.array([d["hand_flow"][i] for i in idx]),
                              np.array([d["obj_flow"][i] for i in idx]), np.array([d["obj_support"][i] for i in idx]),
                              np.array([d["obj_visible"][i] for i in idx]), np.array([d["actor_overlap"][i] for i in idx]))
        ref_area[v] = float(d["ref_area_px"][idx[0]])
    idx = sorted((i for i, x in enumerate(d["view"]) if x == min(tracks)), key=lambda i: d["frame"][i])  # per-frame columns: one view's rows

    def col(name: str, dtype=float) -> np.ndarray:
        return np.array([d[name][i] for i in idx], dtype)

    return ObjectTrack(tracks, float(d["mask_scale"][0]), ref_area, col("centroid_world"), col("ray_gap"), col("radius_m"),
                       col("interaction_delta"), col("coupled", bool), col("carried_rise"), col("placed", bool))


def object_interactions(ctx: StageContext) -> tuple[Interaction, ...]:
    """object_capsule's grasp candidates in grasp-frame order, each with its reference frames and
    masks per view (decoded, at the proposal scale) and its object at rest, world [m] (NaN
    unknown); also when no object was bound (the candidates say why)."""
    rows_ = ctx.extra("object_capsule", "interactions", OBJECT_INTERACTIONS_SCHEMA).sort_by("candidate").to_pylist()
    refs: dict[int, dict[str, int]] = {}
    masks: dict[int, dict[str, np.ndarray]] = {}
    for r in ctx.extra("object_capsule", "reference_masks", OBJECT_REFERENCE_MASKS_SCHEMA).to_pylist():
        refs.setdefault(r["candidate"], {})[r["view"]] = r["ref_frame"]
        if r["mask_rle"] is not None:
            masks.setdefault(r["candidate"], {})[r["view"]] = rle.decode(r["mask_rle"], (r["mask_h"], r["mask_w"]))
    return tuple(Interaction((r["span_start"], r["span_end"]), r["grasp_frame"], refs.get(r["candidate"], {}),
                             masks.get(r["candidate"], {}), np.array(r["centroid_world"], float), r["radius_m"], r["ray_gap_m"],
                             r["proximity_m"], np.array(r["displaced"], float), r["reason"], r["airborne"], r["clearance_m"]) for r in rows_)


def object_placed(ctx: StageContext) -> np.ndarray:
    """(T,) bool: the capsule's carried object arrives on the table (object_capsule)."""
    tab = ctx.table("object_capsule").select(["view", "frame", "placed"]).to_pydict()
    if not tab["view"]:
        return np.zeros(0, bool)
    first = min(tab["view"])  # a per-frame column: one view's rows
    return np.array([r for _, r in sorted((f, r) for v, f, r in zip(tab["view"], tab["frame"], tab["placed"]) if v == first)], bool)


def evidence(ctx: StageContext) -> Evidence | None:
    """The per-frame evidence (T,) of the evidence stage, χ as decoded; None when it is empty
    (no object bound upstream)."""
    t = ctx.table("evidence")
    if t.num_rows == 0:
        return None
    e = t.sort_by("frame").to_pydict()
    return Evidence(**{k: np.array(e[k], float) for k in EVIDENCE_FIELDS})


def capsule_track(ctx: StageContext) -> CapsuleTrack | None:
    """The object capsule's per-frame track (from :func:`object_track`), or None for the empty
    capsule (no object bound)."""
    tr = object_track(ctx)
    if tr is None:
        return None
    return CapsuleTrack(np.asarray(tr.centroid_world_m, float), np.asarray(tr.ray_gap_m, float),
                        np.asarray(tr.radius_m, float), np.asarray(tr.interaction_delta, float))


def bound_candidates(ctx: StageContext) -> tuple[BoundCandidate, ...]:
    """The object capsule's grasp candidates (:func:`object_interactions`), in grasp-frame
    order: grasp frame, the object bound at rest (centroid world [m], NaN unknown; radius [m])
    and the reason it bound none ("" when bound)."""
    return tuple(BoundCandidate(int(it.grasp_frame), np.asarray(it.centroid_world, float),
                                float("nan") if it.radius is None else float(it.radius), str(it.reason or ""))
                 for it in object_interactions(ctx))


def load_object_masks(ctx: StageContext) -> tuple[ObjectMasks, ...]:
    """Every grasp candidate's object masks at rest (object_capsule's reference masks): per view
    the mask at the candidate's reference frame, at the capsule's mask scale of the full image;
    candidates without masks, and every candidate of an empty capsule, are left out."""
    tab = ctx.table("object_capsule")
    if tab.num_rows == 0:
        return ()
    scale = float(tab.column("mask_scale")[0].as_py())
    return tuple(ObjectMasks(int(it.grasp_frame), dict(it.masks), {v: int(it.ref_frame.get(v, it.grasp_frame)) for v in it.masks},
                             scale) for it in object_interactions(ctx) if it.masks)
