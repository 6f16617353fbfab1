"""Artifacts of the contact stages (DESIGN §2, paper App. B): hand_cues, object_proposals,
object_capsule, scene_geometry, evidence, contacts.

Masks are COCO RLE (``howtransfer.contact.rle``) at the proposal scale, shape (mask_h, mask_w);
boxes and centroids in full-resolution raw pixels; world quantities in metres.
"""

from __future__ import annotations

import pyarrow as pa

from schemas.arrow import artifact_schema

F32, F64 = pa.float32(), pa.float64()

HAND_CUES_SCHEMA = artifact_schema("hand_cues", 2, [
    pa.field("frame", pa.int32(), nullable=False),
    pa.field("closure", F64, nullable=False),  # κ in [0, 1]
    pa.field("closure_raw", F64, nullable=True),  # closure measure before S and R: −tip-to-wrist / palm length ("tips") or ‖θ‖/√D [rad] ("flexion"); null when invalid
    pa.field("visibility", F64, nullable=False),  # ν in [0, 1]
    pa.field("valid", pa.bool_(), nullable=False),  # ν̄
    pa.field("wrist_speed", F64, nullable=False),  # [m/s], smoothed
    pa.field("activity", F64, nullable=False),  # initial-pass score
    pa.field("active", pa.bool_(), nullable=False),  # inside a hand-active range (ranges are never adjacent: the runs are the ranges)
    pa.field("closure_enabled", pa.bool_(), nullable=False),  # the demo's κ is computed (enough valid frames); same in every row
])

OBJECT_PROPOSALS_SCHEMA = artifact_schema("object_proposals", 1, [
    pa.field("view", pa.string(), nullable=False),
    pa.field("index", pa.int32(), nullable=False),
    pa.field("kind", pa.string(), nullable=False),  # "static" | "dynamic"
    pa.field("frame", pa.int32(), nullable=False),  # seed frame, -1 for static
    pa.field("mask_rle", pa.list_(pa.int32()), nullable=False),
    pa.field("mask_h", pa.int32(), nullable=False),
    pa.field("mask_w", pa.int32(), nullable=False),
    pa.field("box", pa.list_(F64, 4), nullable=False),  # x0, y0, x1, y1 [px]
    pa.field("centroid_px", pa.list_(F64, 2), nullable=False),
    pa.field("area_px", F64, nullable=False),
    pa.field("solidity", F64, nullable=False),
    pa.field("actor_overlap", F64, nullable=False),
    pa.field("change", F64, nullable=False),
])

# One row per (view, frame) of the whole-demo object track; zero rows when no object is bound.
OBJECT_CAPSULE_SCHEMA = artifact_schema("object_capsule", 4, [
    pa.field("view", pa.string(), nullable=False),
    pa.field("frame", pa.int32(), nullable=False),
    pa.field("state", pa.string(), nullable=False),  # observed | propagated | lost
    pa.field("mask_rle", pa.list_(pa.int32()), nullable=False),
    pa.field("mask_h", pa.int32(), nullable=False),
    pa.field("mask_w", pa.int32(), nullable=False),
    pa.field("box", pa.list_(F64, 4), nullable=True),  # [px], null when the mask is empty
    pa.field("area_px", F64, nullable=False),
    pa.field("hand_flow", pa.list_(F64, 2), nullable=False),  # [px/frame], NaN when not computed
    pa.field("obj_flow", pa.list_(F64, 2), nullable=False),
    pa.field("obj_support", F64, nullable=False),
    pa.field("obj_visible", F64, nullable=False),
    pa.field("actor_overlap", F64, nullable=False),
    pa.field("centroid_world", pa.list_(F64, 3), nullable=False),  # triangulated o_t [m], NaN unknown
    pa.field("ray_gap", F64, nullable=False),  # [m], NaN unknown
    pa.field("radius_m", F64, nullable=False),  # [m], NaN unknown
    pa.field("interaction_delta", F64, nullable=False),  # δ_int in [0, 1]: a grasp candidate vacated the object's rest place
    pa.field("coupled", pa.bool_(), nullable=False),  # the object moves with the hand (grasp frame .. candidate end)
    pa.field("carried_rise", F64, nullable=False),  # [m] carried object's centroid over its rest height (wrist-coupled), NaN when not carried
    pa.field("placed", pa.bool_(), nullable=False),  # the carried object arrives back on the table at this frame (carry.place_arrival)
    pa.field("mask_scale", F64, nullable=False),  # proposal scale of mask_rle (mask px = scale × full-res px)
    pa.field("ref_area_px", F64, nullable=False),  # the view's reference object area [full-res px²]; same in every row of a view
])

# object_capsule's extra table "interactions": one row per grasp candidate (a κ closure episode)
# and its bound object at rest, world [m], NaN where unknown (paper App. B.6).
OBJECT_INTERACTIONS_SCHEMA = artifact_schema("object_capsule.interactions", 2, [
    pa.field("candidate", pa.int32(), nullable=False),  # index in grasp-frame order
    pa.field("span_start", pa.int32(), nullable=False),  # closure episode, inclusive frames
    pa.field("span_end", pa.int32(), nullable=False),
    pa.field("grasp_frame", pa.int32(), nullable=False),  # t_g
    pa.field("reason", pa.string(), nullable=False),  # "" when bound, else why not (interactions.Interaction)
    pa.field("airborne", pa.bool_(), nullable=False),  # the grasp was in the air: no coupling
    pa.field("centroid_world", pa.list_(F64, 3), nullable=False),  # object at rest [m], NaN unbound
    pa.field("radius_m", F64, nullable=False),
    pa.field("ray_gap_m", F64, nullable=False),
    pa.field("clearance_m", F64, nullable=False),  # the object's lowest point over the table [m] (the rest test), NaN without two masks
    pa.field("proximity_m", F64, nullable=False),  # nearest fingertip to the object surface around t_g (inf: no hand)
    pa.field("displaced_score", F64, nullable=False),  # D_k: how surely the rest place was vacated
    pa.field("displaced", pa.list_(F64), nullable=False),  # V_t (T,), NaN outside the candidate / unobservable
])

# object_capsule's extra table "reference_masks": one row per (grasp candidate, view) with a
# reference frame; the reference mask (COCO RLE at mask_scale) or null when the view had none.
OBJECT_REFERENCE_MASKS_SCHEMA = artifact_schema("object_capsule.reference_masks", 1, [
    pa.field("candidate", pa.int32(), nullable=False),
    pa.field("view", pa.string(), nullable=False),
    pa.field("ref_frame", pa.int32(), nullable=False),
    pa.field("mask_rle", pa.list_(pa.int32()), nullable=True),
    pa.field("mask_h", pa.int32(), nullable=True),
    pa.field("mask_w", pa.int32(), nullable=True),
])

# kind "frame": one row per frame with the Φ_geo terms; kind "object_cloud" / "clearance_cloud":
# one row per point (world [m]).
# kind: "frame" | "object_cloud" | "clearance_cloud" | "bound_object_cloud" | "object_model" (a box:
# centroid_world = its centre, half_extents_m, quat_xyzw box → world, volume_m3 of the carved hull)
SCENE_GEOMETRY_SCHEMA = artifact_schema("scene_geometry", 2, [
    pa.field("kind", pa.string(), nullable=False),
    pa.field("frame", pa.int32(), nullable=True),
    pa.field("centroid_world", pa.list_(F64, 3), nullable=True),
    pa.field("radius_m", F64, nullable=True),
    pa.field("z_depth", F64, nullable=True),
    pa.field("z_compact", F64, nullable=True),
    pa.field("z_motion", F64, nullable=True),
    pa.field("z_reg", F64, nullable=True),
    pa.field("delta", F64, nullable=True),
    pa.field("point", pa.list_(F64, 3), nullable=True),
    pa.field("half_extents_m", pa.list_(F64, 3), nullable=True),
    pa.field("quat_xyzw", pa.list_(F64, 4), nullable=True),
    pa.field("volume_m3", F64, nullable=True),
])

EVIDENCE_FIELDS = ("kappa", "nu", "alpha", "alpha_track", "mu", "delta", "xi", "z_release", "z_decouple", "z_actor", "z_incons",
                   "f_hand", "f_motion", "f_geo", "beta", "chi")
# chi: the χ the contacts stage decodes (ablation switches and the engaged gating applied).
EVIDENCE_SCHEMA = artifact_schema("evidence", 3, [pa.field("frame", pa.int32(), nullable=False)]
                                  + [pa.field(k, F64, nullable=False) for k in EVIDENCE_FIELDS])

# kind: "contact" (C) | "verifier" (V) | "backbone" (C̃) | "phase" (Q, with label); inclusive frames.
CONTACTS_SCHEMA = artifact_schema("contacts", 1, [
    pa.field("kind", pa.string(), nullable=False),
    pa.field("start", pa.int32(), nullable=False),
    pa.field("end", pa.int32(), nullable=False),
    pa.field("label", pa.string(), nullable=True),
])
