"""The contact stages (DESIGN §2): hand_cues, object_proposals, object_capsule, scene_geometry,
evidence, contacts. Each stage but scene_geometry has its own task module (tasks/<stage>.py:
load the inputs once, call the pure ``run`` of howtransfer/contact/stages/<stage>.py, convert);
scene_geometry is still here.

No object bound is an outcome, not a failure: object_capsule then publishes an empty capsule
(zero rows) noted ``contact.no_object``; scene_geometry, evidence and contacts publish empty
artifacts carrying that root note. Contacts with zero contact segments for any other reason
are noted ``contacts.none``.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa

from howtransfer.contact import geometry as geo
from howtransfer.contact import pipeline as P
from howtransfer.contact.stages.object_capsule import NO_OBJECT
from howtransfer.contact.tracking import ViewTrack
from schemas.contact import SCENE_GEOMETRY_SCHEMA
from tasks import inputs as I
from tasks.base import Stage, StageContext, with_note
from tasks.contacts import CONTACTS
from tasks.evidence import EVIDENCE
from tasks.hand_cues import HAND_CUES
from tasks.object_capsule import OBJECT_CAPSULE
from tasks.object_proposals import OBJECT_PROPOSALS


# ---- loading helpers (scene_geometry) ------------------------------------------------------
def _wrist(ctx: StageContext) -> np.ndarray:
    """(T, 3) smoothed wrist position [m] from wrist_track (NaN where unknown)."""
    return I.wrist_pose(ctx)[0]


def _table_plane(ctx: StageContext) -> tuple[list[float], float]:
    info = ctx.demo_info()
    return (info["table_normal"] or [0.0, 0.0, 1.0]), float(info["table_height"] or 0.0)


def _meta(table: pa.Table, payload: dict) -> pa.Table:
    return table.replace_schema_metadata({**(table.schema.metadata or {}), b"contact": json.dumps(payload).encode()})


def _empty(ctx: StageContext, schema: pa.Schema, payload: dict | None = None) -> pa.Table:
    """A zero-row artifact of ``schema`` downstream of an empty capsule, with its root note."""
    tab = schema.empty_table()
    if payload is not None:
        tab = _meta(tab, payload)
    note = ctx.upstream_note() or {"code": NO_OBJECT, "message": "the object capsule is empty"}
    return with_note(tab, note["code"], note["message"])


def _num(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _capsule(ctx: StageContext) -> tuple[dict[str, ViewTrack], dict, np.ndarray, np.ndarray, np.ndarray] | None:
    """(tracks per view, {"interaction_delta", "coupled", "interactions" (the grasp candidates
    as scene_geometry's bound_object_clouds reads them: grasp_frame, reason, centroid_world
    [m], radius_m, null where unknown)}, centroid (T, 3), ray gap (T,), radius (T,)), or None
    for the empty capsule (no object bound). Read through tasks/inputs.py."""
    track = I.object_track(ctx)
    if track is None:
        return None
    inter = [{"span": list(it.span), "grasp_frame": it.grasp_frame, "reason": it.reason, "airborne": it.airborne,
              "centroid_world": [_num(x) for x in it.centroid_world], "radius_m": _num(it.radius)}
             for it in I.object_interactions(ctx)]
    meta = {"interaction_delta": track.interaction_delta, "coupled": track.coupled, "interactions": inter}
    return track.tracks, meta, track.centroid_world_m, track.ray_gap_m, track.radius_m


def compute_scene_geometry(ctx: StageContext) -> pa.Table:
    cfg = ctx.config
    if cfg.backend == "da3":
        from howtransfer.contact.da3_backend import check_available

        check_available(cfg)
    capsule = _capsule(ctx)
    if capsule is None:
        return _empty(ctx, SCENE_GEOMETRY_SCHEMA, {"backend": cfg.backend, "bound": False})
    wrist = _wrist(ctx)
    _, meta, cent, gap, rad = capsule
    normal, height = _table_plane(ctx)
    g = P.scene_geometry(cent, gap, rad, wrist, ctx.demo_info()["fps"], normal, height, cfg,
                         interaction_delta=meta["interaction_delta"])
    T = len(cent)
    bound = geo.bound_object_clouds(meta["interactions"], cfg)
    n_obj, n_clr = len(g.object_cloud), len(g.clearance_cloud)
    n_b = sum(len(b.points_m) for b in bound)
    none = [None] * (n_obj + n_clr)
    tab = pa.table({
        "kind": ["frame"] * T + ["object_cloud"] * n_obj + ["clearance_cloud"] * n_clr + ["bound_object_cloud"] * n_b,
        "frame": pa.array(list(range(T)) + none + [b.grasp_frame for b in bound for _ in b.points_m], pa.int32()),
        "centroid_world": pa.array([c.tolist() for c in g.centroid_world] + none
                                   + [b.centroid_m.tolist() for b in bound for _ in b.points_m], pa.list_(pa.float64(), 3)),
        "radius_m": pa.array(g.radius_m.tolist() + none + [b.radius_m for b in bound for _ in b.points_m], pa.float64()),
        **{k: pa.array(getattr(g, k).tolist() + none + [None] * n_b, pa.float64()) for k in ("z_depth", "z_compact", "z_motion", "z_reg", "delta")},
        "point": pa.array([None] * T + [p.tolist() for p in g.object_cloud] + [p.tolist() for p in g.clearance_cloud]
                          + [p.tolist() for b in bound for p in b.points_m], pa.list_(pa.float64(), 3)),
    }, schema=SCENE_GEOMETRY_SCHEMA)
    return _meta(tab, {"backend": g.backend, "rest_frame": g.rest_frame, "keyframes": g.keyframes})


def _geo_backend(section) -> tuple[str, str]:
    return section.backend, str(section.da3_checkpoint or "")


SCENE_GEOMETRY = Stage("scene_geometry", "4", ("ingest", "calibration", "wrist_track", "object_capsule"),
                       SCENE_GEOMETRY_SCHEMA, compute_scene_geometry, config_section="scene_geometry", backend=_geo_backend)
CONTACT_STAGES = (HAND_CUES, OBJECT_PROPOSALS, OBJECT_CAPSULE, SCENE_GEOMETRY, EVIDENCE, CONTACTS)

__all__ = ["CONTACT_STAGES", "CONTACTS", "EVIDENCE", "HAND_CUES", "OBJECT_CAPSULE", "OBJECT_PROPOSALS", "SCENE_GEOMETRY"]
