"""scene_geometry stage (DESIGN §2, paper App. B.6): loads the object capsule, the wrist and
the table plane once, calls :func:`howtransfer.contact.scene_geometry.run` and writes one
table: per-frame rows (kind "frame": centroid, radius, Φ_geo terms, δ), the whole-demo
track's object and clearance clouds, one cloud per bound grasp candidate
(``bound_object_cloud``, frame = its grasp frame) and its object model (``object_model``, one
row: frame = the grasp frame, centroid_world = the box centre, half_extents_m, quat_xyzw,
volume_m3 = the carved hull's volume; howtransfer/contact/hull.py).

An empty object capsule (no object bound) gives an empty artifact carrying its root note.
"""

from __future__ import annotations

import json

import pyarrow as pa

from howtransfer.contact import scene_geometry as SG
from schemas.contact import SCENE_GEOMETRY_SCHEMA
from tasks import inputs as I
from tasks.base import Stage, StageContext, with_note

NO_OBJECT = ("contact.no_object", "the object capsule is empty")  # root note when upstream gives none


def _meta(table: pa.Table, payload: dict) -> pa.Table:
    return table.replace_schema_metadata({**(table.schema.metadata or {}), b"contact": json.dumps(payload).encode()})


def _empty(ctx: StageContext, backend: str) -> pa.Table:
    """The zero-row artifact downstream of an empty capsule, with its root note."""
    note = ctx.upstream_note() or dict(zip(("code", "message"), NO_OBJECT))
    return with_note(_meta(SCENE_GEOMETRY_SCHEMA.empty_table(), {"backend": backend, "bound": False}),
                     note["code"], note["message"])


def load_inputs(ctx: StageContext) -> SG.SceneGeometryInputs | None:
    """The stage's inputs, or None for an empty capsule."""
    track = I.capsule_track(ctx)
    if track is None:
        return None
    normal, height = I.table_plane(ctx)
    return SG.SceneGeometryInputs(track.centroid_world_m, track.ray_gap_m, track.radius_m, track.interaction_delta,
                                  I.wrist_pose(ctx)[0], I.fps(ctx), normal, height, I.bound_candidates(ctx),
                                  I.load_object_masks(ctx), ctx.cameras())


def to_table(res: SG.SceneGeometryResult) -> pa.Table:
    g, bound, models = res.geometry, res.bound, res.models
    T = len(g.centroid_world)
    n_obj, n_clr = len(g.object_cloud), len(g.clearance_cloud)
    n_b, n_m = sum(len(b.points_m) for b in bound), len(models)
    none = [None] * (n_obj + n_clr)
    tail = [None] * (n_b + n_m)
    tab = pa.table({
        "kind": ["frame"] * T + ["object_cloud"] * n_obj + ["clearance_cloud"] * n_clr + ["bound_object_cloud"] * n_b
                + ["object_model"] * n_m,
        "frame": pa.array(list(range(T)) + none + [b.grasp_frame for b in bound for _ in b.points_m]
                          + [m.grasp_frame for m in models], pa.int32()),
        "centroid_world": pa.array([c.tolist() for c in g.centroid_world] + none
                                   + [b.centroid_m.tolist() for b in bound for _ in b.points_m]
                                   + [m.centre_world_m.tolist() for m in models], pa.list_(pa.float64(), 3)),
        "radius_m": pa.array(g.radius_m.tolist() + none + [b.radius_m for b in bound for _ in b.points_m] + [None] * n_m,
                             pa.float64()),
        **{k: pa.array(getattr(g, k).tolist() + none + tail, pa.float64()) for k in ("z_depth", "z_compact", "z_motion", "z_reg", "delta")},
        "point": pa.array([None] * T + [p.tolist() for p in g.object_cloud] + [p.tolist() for p in g.clearance_cloud]
                          + [p.tolist() for b in bound for p in b.points_m] + [None] * n_m, pa.list_(pa.float64(), 3)),
        "half_extents_m": pa.array([None] * (T + n_obj + n_clr + n_b) + [m.half_extents_m.tolist() for m in models],
                                   pa.list_(pa.float64(), 3)),
        "quat_xyzw": pa.array([None] * (T + n_obj + n_clr + n_b) + [m.quat_xyzw.tolist() for m in models],
                              pa.list_(pa.float64(), 4)),
        "volume_m3": pa.array([None] * (T + n_obj + n_clr + n_b) + [m.hull_volume_m3 for m in models], pa.float64()),
    }, schema=SCENE_GEOMETRY_SCHEMA)
    return _meta(tab, {"backend": g.backend, "rest_frame": g.rest_frame, "keyframes": g.keyframes})


def compute_scene_geometry(ctx: StageContext) -> pa.Table:
    cfg = ctx.config
    if cfg.backend == "da3":
        from howtransfer.contact.da3_backend import check_available

        check_available(cfg)
    inputs = load_inputs(ctx)
    if inputs is None:
        return _empty(ctx, cfg.backend)
    return to_table(SG.run(inputs, cfg))


def _geo_backend(section) -> tuple[str, str]:
    return section.backend, str(section.da3_checkpoint or "")


SCENE_GEOMETRY = Stage("scene_geometry", "5", ("ingest", "calibration", "wrist_track", "object_capsule"),
                       SCENE_GEOMETRY_SCHEMA, compute_scene_geometry, config_section="scene_geometry", backend=_geo_backend)
