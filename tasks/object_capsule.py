"""object_capsule stage (paper App. B.5–B.6): load frames, cameras, hand, cues and proposals
once, call howtransfer.contact.stages.object_capsule.run, convert the result to three
tables: the whole-demo track (main), the grasp candidates (extra ``interactions``) and their
reference masks (extra ``reference_masks``). No object bound publishes an empty track noted
``contact.no_object``; the candidates are kept for diagnosis."""

from __future__ import annotations

import cv2
import numpy as np
import pyarrow as pa

from howtransfer.contact import rle
from howtransfer.contact.config import ObjectCapsuleConfig, ObjectProposalsConfig
from howtransfer.contact.interactions import Interaction, displaced_score
from howtransfer.contact.stages.object_capsule import NO_OBJECT, ObjectCapsuleInputs, ObjectCapsuleResult, run
from schemas.contact import OBJECT_CAPSULE_SCHEMA, OBJECT_INTERACTIONS_SCHEMA, OBJECT_REFERENCE_MASKS_SCHEMA
from tasks import inputs as I
from tasks.base import Stage, StageContext, StageOutput, with_note


def load_inputs(ctx: StageContext) -> ObjectCapsuleInputs:
    pcfg = ctx.upstream_config("object_proposals", ObjectProposalsConfig)  # the scale the proposals' masks are at
    normal, height = I.table_plane_calibrated(ctx)
    cues = I.hand_cues(ctx)
    pos, quat = I.wrist_pose(ctx)
    return ObjectCapsuleInputs(I.fps(ctx), ctx.cameras(), I.joints_world(ctx), I.frames_small(ctx, pcfg.scale), normal, height,
                               cues.closure, cues.wrist_speed, tuple(cues.active_ranges), pos, quat, I.object_proposals(ctx), pcfg,
                               I.known_view_models(ctx, pcfg))


def track_table(res: ObjectCapsuleResult) -> pa.Table:
    cols: dict[str, list] = {k: [] for k in OBJECT_CAPSULE_SCHEMA.names}
    cap = res.capsule
    if cap is None:
        return OBJECT_CAPSULE_SCHEMA.empty_table()
    s = 1.0 / cap.scale
    for v in sorted(cap.tracks):
        tr = cap.tracks[v]
        for t, m in enumerate(tr.masks):
            m8 = np.ascontiguousarray(m).view(np.uint8)
            n_px = cv2.countNonZero(m8)  # the bounding box and area as np.nonzero gives them, faster
            x0, y0, bw, bh = cv2.boundingRect(m8) if n_px else (0, 0, 0, 0)
            cols["view"].append(v)
            cols["frame"].append(t)
            cols["state"].append(tr.state[t])
            cols["mask_rle"].append(rle.encode(m))
            cols["mask_h"].append(m.shape[0])
            cols["mask_w"].append(m.shape[1])
            cols["box"].append([x0 * s, y0 * s, (x0 + bw) * s, (y0 + bh) * s] if n_px else None)
            cols["area_px"].append(n_px * s * s)
            cols["hand_flow"].append(tr.hand_flow[t].tolist())
            cols["obj_flow"].append(tr.obj_flow[t].tolist())
            cols["obj_support"].append(float(tr.obj_support[t]))
            cols["obj_visible"].append(float(tr.obj_visible[t]))
            cols["actor_overlap"].append(float(tr.actor_overlap[t]))
            cols["centroid_world"].append(cap.centroid_world[t].tolist())
            cols["ray_gap"].append(float(cap.ray_gap[t]))
            cols["radius_m"].append(float(cap.radius[t]))
            cols["interaction_delta"].append(float(res.interaction_delta[t]))
            cols["coupled"].append(bool(res.coupled[t]))
            cols["carried_rise"].append(float(res.carried_rise_m[t]))
            cols["placed"].append(bool(res.placed[t]))
            cols["mask_scale"].append(float(cap.scale))
            cols["ref_area_px"].append(float(cap.ref_area_px[v]))
    return pa.table(cols, schema=OBJECT_CAPSULE_SCHEMA)


def interactions_table(interactions: tuple[Interaction, ...], cfg: ObjectCapsuleConfig) -> pa.Table:
    its = list(interactions)
    return pa.table({
        "candidate": pa.array(range(len(its)), pa.int32()),
        "span_start": pa.array([it.span[0] for it in its], pa.int32()),
        "span_end": pa.array([it.span[1] for it in its], pa.int32()),
        "grasp_frame": pa.array([it.grasp_frame for it in its], pa.int32()),
        "reason": pa.array([it.reason for it in its], pa.string()),
        "airborne": pa.array([bool(it.airborne) for it in its], pa.bool_()),
        "centroid_world": pa.array([np.asarray(it.centroid_world, float).tolist() for it in its], pa.list_(pa.float64(), 3)),
        "radius_m": pa.array([float(it.radius) for it in its], pa.float64()),
        "ray_gap_m": pa.array([float(it.ray_gap) for it in its], pa.float64()),
        "clearance_m": pa.array([float(it.clearance_m) for it in its], pa.float64()),
        "proximity_m": pa.array([float(it.proximity_m) for it in its], pa.float64()),
        "displaced_score": pa.array([float(displaced_score(it, cfg)) for it in its], pa.float64()),
        "displaced": pa.array([np.asarray(it.displaced, float).tolist() for it in its], pa.list_(pa.float64())),
    }, schema=OBJECT_INTERACTIONS_SCHEMA)


def reference_masks_table(interactions: tuple[Interaction, ...]) -> pa.Table:
    rows = [(k, v, f, it.masks.get(v)) for k, it in enumerate(interactions) for v, f in sorted(it.ref_frame.items())]
    return pa.table({
        "candidate": pa.array([r[0] for r in rows], pa.int32()),
        "view": pa.array([r[1] for r in rows], pa.string()),
        "ref_frame": pa.array([int(r[2]) for r in rows], pa.int32()),
        "mask_rle": pa.array([None if r[3] is None else rle.encode(r[3]) for r in rows], pa.list_(pa.int32())),
        "mask_h": pa.array([None if r[3] is None else r[3].shape[0] for r in rows], pa.int32()),
        "mask_w": pa.array([None if r[3] is None else r[3].shape[1] for r in rows], pa.int32()),
    }, schema=OBJECT_REFERENCE_MASKS_SCHEMA)


def to_output(res: ObjectCapsuleResult, cfg: ObjectCapsuleConfig) -> StageOutput:
    track = track_table(res)
    if not res.bound:
        track = with_note(track, NO_OBJECT, res.no_object_reason)
    return StageOutput(track, {"interactions": interactions_table(res.interactions, cfg),
                               "reference_masks": reference_masks_table(res.interactions)})


def compute(ctx: StageContext) -> StageOutput:
    cfg: ObjectCapsuleConfig = ctx.config
    return to_output(run(load_inputs(ctx), cfg), cfg)


# object_capsule 12: V_t is not read where the table around the rest place changed too (place_ring)
OBJECT_CAPSULE = Stage("object_capsule", "12", ("ingest", "calibration", "wrist_track", "hand_cues", "object_proposals"),
                       OBJECT_CAPSULE_SCHEMA, compute, config_section="object_capsule",
                       extras=(("interactions", OBJECT_INTERACTIONS_SCHEMA), ("reference_masks", OBJECT_REFERENCE_MASKS_SCHEMA)))
