"""Contact stages (DESIGN §2): hand_cues, object_proposals, object_capsule, evidence, contacts
(scene_geometry: tasks/scene_geometry.py). Each compute function loads its inputs, calls one function of
``howtransfer.contact.pipeline`` and returns a table; the method lives there.

No object bound is an outcome, not a failure: object_capsule then publishes an empty capsule
(zero rows, metadata "bound": false) noted ``contact.no_object``; scene_geometry, evidence and
contacts publish empty artifacts carrying that root note. Contacts with zero contact segments
for any other reason are noted ``contacts.none``.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from howtransfer.contact import pipeline as P
from howtransfer.contact import rle
from howtransfer.contact.binding import Binding, PairScore
from howtransfer.contact.carry import WristPose, carried_object
from howtransfer.contact.config import ObjectProposalsConfig
from howtransfer.contact.cues import (
    HandCues,
    articulation_for_closure,
    compute_hand_cues,
)
from howtransfer.contact.decode import intervals_to_mask, mask_to_intervals
from howtransfer.contact.evidence import Evidence
from howtransfer.contact.proposals import Proposal
from howtransfer.contact.tracking import ViewTrack
from howtransfer.errors import ContactError
from schemas.contact import (
    CONTACTS_SCHEMA,
    EVIDENCE_FIELDS,
    EVIDENCE_SCHEMA,
    HAND_CUES_SCHEMA,
    OBJECT_CAPSULE_SCHEMA,
    OBJECT_PROPOSALS_SCHEMA,
)
from tasks import inputs as I
from tasks.base import Stage, StageContext, with_note
from tasks.scene_geometry import SCENE_GEOMETRY

NO_OBJECT = "contact.no_object"  # no grasp candidate or proposal bound an object (note, not failure)
NO_SEGMENT = ("contacts.none", "no contact segment found")  # the contacts stage found none (note)


# ---- loading helpers -------------------------------------------------------------------
def _wrist(ctx: StageContext) -> np.ndarray:
    """(T, 3) smoothed wrist position [m] from wrist_track (NaN where unknown)."""
    return I.wrist_pose(ctx)[0]


def _table_plane(ctx: StageContext) -> tuple[list[float], float]:
    info = ctx.demo_info()
    return (info["table_normal"] or [0.0, 0.0, 1.0]), float(info["table_height"] or 0.0)


def _cues(ctx: StageContext) -> HandCues:
    t = ctx.table("hand_cues").sort_by("frame").to_pydict()
    meta = json.loads((ctx.table("hand_cues").schema.metadata or {}).get(b"contact", b"{}"))
    raw = np.array([np.nan if x is None else x for x in t["closure_raw"]], float)
    return HandCues(np.array(t["closure"]), raw, np.array(t["visibility"]), np.array(t["valid"], bool),
                    np.array(t["wrist_speed"]), np.array(t["activity"]),
                    [tuple(r) for r in meta.get("active_ranges", mask_to_intervals(np.array(t["active"], bool)))],
                    bool(meta.get("closure_enabled", True)))


def _frames_small(ctx: StageContext, scale: float) -> dict[str, list[np.ndarray]]:
    """Every view's RGB frames at ``scale``, the views decoded in parallel."""
    return P.per_view(lambda v: [rgb for _, rgb in ctx.frames(v, scale=scale)], ctx.demo_info()["views"])


def _proposal_config(ctx: StageContext) -> ObjectProposalsConfig:
    meta = json.loads((ctx.table("object_proposals").schema.metadata or {}).get(b"contact", b"{}"))
    return ObjectProposalsConfig(**meta.get("config", {}))


def _models(ctx, cams, joints, pcfg):
    frames = _frames_small(ctx, pcfg.scale)
    shape = next(iter(frames.values()))[0].shape[:2]
    kp = {v: P.project_joints(cams[v], joints) for v in cams}
    actors = {v: P.actor_masks(kp[v], shape, pcfg) for v in cams}
    normal, height = _table_plane(ctx)
    return frames, kp, actors, P.view_models(frames, actors, cams, normal, height, pcfg, wrist_world=joints[:, 0])


def _meta(table: pa.Table, payload: dict) -> pa.Table:
    return table.replace_schema_metadata({**(table.schema.metadata or {}), b"contact": json.dumps(payload).encode()})


def _root_note(ctx: StageContext) -> dict[str, str]:
    """The note an empty upstream artifact carries (the root cause, e.g. contact.no_object)."""
    return ctx.upstream_note() or {"code": NO_OBJECT, "message": "the object capsule is empty"}


def _empty(ctx: StageContext, schema: pa.Schema, payload: dict | None = None) -> pa.Table:
    """A zero-row artifact of ``schema`` downstream of an empty capsule, with its root note."""
    tab = schema.empty_table()
    if payload is not None:
        tab = _meta(tab, payload)
    note = _root_note(ctx)
    return with_note(tab, note["code"], note["message"])


# ---- stages ------------------------------------------------------------------------------
def compute_hand_cues_stage(ctx: StageContext) -> pa.Table:
    valid, joints, art, wrist = I.hand_stream(ctx)
    fps = ctx.demo_info()["fps"]
    c = compute_hand_cues(valid, articulation_for_closure(art, joints, valid, fps, ctx.config), wrist, fps, ctx.config)
    T = len(valid)
    tab = pa.table({
        "frame": pa.array(np.arange(T), pa.int32()), "closure": c.closure,
        "closure_raw": pa.array([None if not np.isfinite(x) else float(x) for x in c.closure_raw], pa.float64()),
        "visibility": c.visibility, "valid": c.valid, "wrist_speed": c.wrist_speed, "activity": c.activity,
        "active": intervals_to_mask(c.active_ranges, T)})
    return _meta(tab, {"active_ranges": c.active_ranges, "closure_enabled": c.closure_enabled})


def compute_object_proposals(ctx: StageContext) -> pa.Table:
    cfg: ObjectProposalsConfig = ctx.config
    if cfg.backend == "sam":
        from howtransfer.contact.sam_backend import check_available

        check_available(cfg)
    cams = ctx.cameras()
    _, joints, _, _ = I.hand_stream(ctx)
    frames, kp, actors, vms = _models(ctx, cams, joints, cfg)
    props = P.object_proposals(frames, actors, kp, vms, _cues(ctx).active_ranges, cfg)
    rows = [p for v in sorted(props) for p in props[v]]
    tab = pa.table({
        "view": [p.view for p in rows], "index": pa.array([p.index for p in rows], pa.int32()),
        "kind": [p.kind for p in rows], "frame": pa.array([p.frame for p in rows], pa.int32()),
        "mask_rle": pa.array([p.mask_rle for p in rows], pa.list_(pa.int32())),
        "mask_h": pa.array([p.mask_shape[0] for p in rows], pa.int32()),
        "mask_w": pa.array([p.mask_shape[1] for p in rows], pa.int32()),
        "box": pa.array([list(p.box) for p in rows], pa.list_(pa.float64(), 4)),
        "centroid_px": pa.array([list(p.centroid_px) for p in rows], pa.list_(pa.float64(), 2)),
        "area_px": [p.area_px for p in rows], "solidity": [p.solidity for p in rows],
        "actor_overlap": [p.actor_overlap for p in rows], "change": [p.change for p in rows]},
        schema=OBJECT_PROPOSALS_SCHEMA)
    return _meta(tab, {"config": cfg.model_dump(mode="json"), "counts": {v: len(p) for v, p in props.items()}})


def _load_proposals(ctx: StageContext) -> dict[str, list[Proposal]]:
    out: dict[str, list[Proposal]] = {}
    for r in ctx.table("object_proposals").to_pylist():
        out.setdefault(r["view"], []).append(Proposal(
            r["view"], r["index"], r["kind"], r["frame"], r["mask_rle"], (r["mask_h"], r["mask_w"]), tuple(r["box"]),
            tuple(r["centroid_px"]), r["area_px"], r["solidity"], r["actor_overlap"], r["change"]))
    for v in ctx.demo_info()["views"]:
        out.setdefault(v, [])
    return out


def compute_object_capsule(ctx: StageContext) -> pa.Table:
    pcfg = _proposal_config(ctx)
    cams = ctx.cameras()
    _, joints, _, _ = I.hand_stream(ctx)
    frames, kp, actors, vms = _models(ctx, cams, joints, pcfg)
    normal, height = _table_plane(ctx)
    cues = _cues(ctx)
    fps = ctx.demo_info()["fps"]
    wp = WristPose(*I.wrist_pose(ctx), normal)
    cap = None
    try:
        cap = P.object_capsule(frames, actors, vms, _load_proposals(ctx), cams, joints, cues.active_ranges,
                               normal, height, pcfg, ctx.config, cues.closure, fps, cues.wrist_speed, kp, wp)
        d_int, coupled = P.interaction_support(cap.interactions, len(joints), ctx.config)
        P.require_object_evidence(cap, coupled, normal, height, ctx.config)
    except ContactError as exc:
        if exc.code != NO_OBJECT:
            raise
        # nothing to bind (a hand that waves, hovers, closes in the air): an empty capsule, noted;
        # the grasp candidates that bound nothing stay in the metadata for diagnosis
        inter = cap.interactions if cap is not None else ()
        tab = _meta(OBJECT_CAPSULE_SCHEMA.empty_table(),
                    {"bound": False, "views": [], "scale": pcfg.scale,
                     "interactions": [_interaction_meta(it, ctx.config) for it in inter]})
        return with_note(tab, NO_OBJECT, exc.reason)
    rise, placed = carried_object(cap.interactions, wp, fps, ctx.config)
    cols: dict[str, list] = {k: [] for k in OBJECT_CAPSULE_SCHEMA.names}
    for v in sorted(cap.tracks):
        tr = cap.tracks[v]
        for t, m in enumerate(tr.masks):
            ys, xs = np.nonzero(m)
            cols["view"].append(v)
            cols["frame"].append(t)
            cols["state"].append(tr.state[t])
            cols["mask_rle"].append(rle.encode(m))
            cols["mask_h"].append(m.shape[0])
            cols["mask_w"].append(m.shape[1])
            s = 1.0 / cap.scale
            cols["box"].append([xs.min() * s, ys.min() * s, (xs.max() + 1) * s, (ys.max() + 1) * s] if len(xs) else None)
            cols["area_px"].append(len(xs) * s * s)
            cols["hand_flow"].append(tr.hand_flow[t].tolist())
            cols["obj_flow"].append(tr.obj_flow[t].tolist())
            cols["obj_support"].append(float(tr.obj_support[t]))
            cols["obj_visible"].append(float(tr.obj_visible[t]))
            cols["actor_overlap"].append(float(tr.actor_overlap[t]))
            cols["centroid_world"].append(cap.centroid_world[t].tolist())
            cols["ray_gap"].append(float(cap.ray_gap[t]))
            cols["radius_m"].append(float(cap.radius[t]))
            cols["interaction_delta"].append(float(d_int[t]))
            cols["coupled"].append(bool(coupled[t]))
            cols["carried_rise"].append(float(rise[t]))
            cols["placed"].append(bool(placed[t]))
    tab = pa.table(cols, schema=OBJECT_CAPSULE_SCHEMA)
    c = cap.binding.chosen
    return _meta(tab, {"bound": True, "views": list(cap.binding.views), "seed_frame": cap.seed_frame, "scale": cap.scale,
                       "ref_area_px": cap.ref_area_px,
                       "chosen": {k: getattr(c, k) for k in ("i", "j", "score", "G", "A", "U", "Q", "R", "centroid_world", "radius_m")},
                       "pairs": len(cap.binding.pairs),
                       "interactions": [_interaction_meta(it, ctx.config) for it in cap.interactions]})


def _num(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _interaction_meta(it, cfg) -> dict:
    """JSON of one grasp candidate: span, grasp / reference frames, bound object at rest
    (world [m]), D_k, V_t (null where unobservable) and the reference masks (RLE)."""
    return {"span": list(it.span), "grasp_frame": it.grasp_frame, "ref_frame": it.ref_frame, "reason": it.reason,
            "airborne": it.airborne,
            "centroid_world": [_num(x) for x in it.centroid_world], "radius_m": _num(it.radius),
            "ray_gap_m": _num(it.ray_gap), "proximity_m": _num(it.proximity_m),
            "displaced_score": P.displaced_score(it, cfg), "displaced": [_num(x) for x in it.displaced],
            "masks": {v: {"rle": rle.encode(m), "shape": list(m.shape)} for v, m in it.masks.items()}}


def _capsule(ctx: StageContext) -> tuple[dict[str, ViewTrack], dict, np.ndarray, np.ndarray, np.ndarray] | None:
    """(tracks per view, metadata with the per-frame interaction_delta and coupled, centroid
    (T, 3), ray gap (T,), radius (T,)), or None for the empty capsule (no object bound: zero
    rows, metadata "bound": false, noted contact.no_object)."""
    tab = ctx.table("object_capsule")
    meta = json.loads(tab.schema.metadata[b"contact"])
    if not meta["bound"] or tab.num_rows == 0:
        return None
    d = tab.to_pydict()
    views = meta["views"]
    tracks = {}
    cent = gap = rad = None
    for v in views:
        idx = [i for i, x in enumerate(d["view"]) if x == v]
        idx.sort(key=lambda i: d["frame"][i])
        masks = [rle.decode(d["mask_rle"][i], (d["mask_h"][i], d["mask_w"][i])) for i in idx]
        tracks[v] = ViewTrack(v, masks, [d["state"][i] for i in idx], np.array([d["hand_flow"][i] for i in idx]),
                              np.array([d["obj_flow"][i] for i in idx]), np.array([d["obj_support"][i] for i in idx]),
                              np.array([d["obj_visible"][i] for i in idx]), np.array([d["actor_overlap"][i] for i in idx]))
        cent = np.array([d["centroid_world"][i] for i in idx], float)
        gap = np.array([d["ray_gap"][i] for i in idx], float)
        rad = np.array([d["radius_m"][i] for i in idx], float)
        meta["interaction_delta"] = np.array([d["interaction_delta"][i] for i in idx], float)
        meta["coupled"] = np.array([d["coupled"][i] for i in idx], bool)
    return tracks, meta, cent, gap, rad


def compute_evidence_stage(ctx: StageContext) -> pa.Table:
    capsule = _capsule(ctx)
    if capsule is None:
        return _empty(ctx, EVIDENCE_SCHEMA)
    cams = ctx.cameras()
    _, joints, _, _ = I.hand_stream(ctx)
    tracks, meta, cent, gap, rad = capsule
    g = ctx.table("scene_geometry")
    geo = g.filter(pc.equal(g.column("kind"), "frame")).sort_by("frame").to_pydict()
    ev = P.final_evidence(_cues(ctx), tracks, meta["ref_area_px"], meta["scale"], cams, joints, cent, rad, gap,
                          np.array(geo["delta"], float), np.array(geo["z_motion"], float), ctx.demo_info()["fps"], ctx.config,
                          meta["coupled"])
    T = len(ev.chi)
    return pa.table({"frame": pa.array(np.arange(T), pa.int32()), **{k: np.asarray(getattr(ev, k), float) for k in EVIDENCE_FIELDS}},
                    schema=EVIDENCE_SCHEMA)


def _placed(ctx: StageContext) -> np.ndarray:
    """(T,) bool: the capsule's carried object arrives on the table (one view's rows; the
    column is per frame)."""
    tab = ctx.table("object_capsule").select(["view", "frame", "placed"]).to_pydict()
    first = min(tab["view"])
    rows = sorted((f, r) for v, f, r in zip(tab["view"], tab["frame"], tab["placed"]) if v == first)
    return np.array([r for _, r in rows], bool)


def compute_contacts_stage(ctx: StageContext) -> pa.Table:
    cfg = ctx.config
    fps = ctx.demo_info()["fps"]
    if cfg.method == "threshold":
        _, joints, _, _ = I.hand_stream(ctx)
        dec, _ = P.threshold_baseline(joints, fps, cfg)
    elif ctx.table("evidence").num_rows == 0:  # no object bound upstream: no segment, the root note says why
        return _empty(ctx, CONTACTS_SCHEMA)
    else:
        from howtransfer.contact.config import EvidenceConfig

        e = ctx.table("evidence").sort_by("frame").to_pydict()
        ev = Evidence(**{k: np.array(e[k], float) for k in EVIDENCE_FIELDS})
        speed = np.array(ctx.table("hand_cues").sort_by("frame").column("wrist_speed").to_pylist(), float)
        wrist = _wrist(ctx)
        normal, height = _table_plane(ctx)
        n = np.asarray(normal, float) / np.linalg.norm(normal)
        ecfg = ctx.upstream_config("evidence", EvidenceConfig)  # the χ parameters the evidence was made with
        dec, _ = P.contacts(ev, fps, ecfg, cfg, speed, wrist @ n - height, _placed(ctx))
    rows = ([("contact", s, e, None) for s, e in dec.contacts] + [("verifier", s, e, None) for s, e in dec.verifier]
            + [("backbone", s, e, None) for s, e in dec.backbone] + [("phase", s, e, lab) for s, e, lab in dec.phases])
    tab = pa.table({"kind": [r[0] for r in rows], "start": pa.array([r[1] for r in rows], pa.int32()),
                    "end": pa.array([r[2] for r in rows], pa.int32()), "label": pa.array([r[3] for r in rows], pa.string())},
                   schema=CONTACTS_SCHEMA)
    if not dec.contacts:  # zero segments is a result; say so (an upstream note, if any, is the root cause)
        note = ctx.upstream_note()
        return with_note(tab, *((note["code"], note["message"]) if note else NO_SEGMENT))
    return tab


def _sam_backend(section) -> tuple[str, str]:
    if section.backend == "sam":
        return "sam", str(section.sam_checkpoint)
    return "classical", ""


HAND_CUES = Stage("hand_cues", "5", ("calibration", "wrist_track"), HAND_CUES_SCHEMA, compute_hand_cues_stage,
                  config_section="hand_cues")
OBJECT_PROPOSALS = Stage("object_proposals", "2", ("ingest", "calibration", "wrist_track", "hand_cues"),
                         OBJECT_PROPOSALS_SCHEMA, compute_object_proposals, config_section="object_proposals",
                         backend=_sam_backend)
OBJECT_CAPSULE = Stage("object_capsule", "9", ("ingest", "calibration", "wrist_track", "hand_cues", "object_proposals"),
                       OBJECT_CAPSULE_SCHEMA, compute_object_capsule, config_section="object_capsule")
EVIDENCE = Stage("evidence", "3", ("calibration", "wrist_track", "hand_cues", "object_capsule", "scene_geometry"),
                 EVIDENCE_SCHEMA, compute_evidence_stage, config_section="evidence")
def _contacts_reads(section) -> tuple[str, ...]:
    """The threshold baseline reads only the hand: a demo whose object stages failed or are
    empty (contact.no_object) still gets its baseline segments."""
    if section is not None and section.method == "threshold":
        return ("calibration", "wrist_track")
    return CONTACTS.inputs


CONTACTS = Stage("contacts", "7", ("calibration", "wrist_track", "hand_cues", "object_capsule", "evidence"), CONTACTS_SCHEMA, compute_contacts_stage,
                 config_section="contacts", reads=_contacts_reads)

CONTACT_STAGES = (HAND_CUES, OBJECT_PROPOSALS, OBJECT_CAPSULE, SCENE_GEOMETRY, EVIDENCE, CONTACTS)

__all__ = ["CONTACT_STAGES", "Binding", "PairScore", "ContactError"]
