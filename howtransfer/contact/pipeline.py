"""One function per contact stage, composing the method modules (pure: arrays in, dataclasses out).

The stages' pure ``run`` functions (``howtransfer/contact/stages/``) compose these.
All images here are at the proposal scale ``ObjectProposalsConfig.scale``; pixel inputs and
outputs that say "full-res" are in raw full-resolution pixels.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from howtransfer.contact import geometry as geo
from howtransfer.contact.binding import Binding, PairScore, bind, triangulate_mask_series
from howtransfer.contact.carry import WristPose, continue_carries
from howtransfer.contact.config import (
    ContactsConfig,
    EvidenceConfig,
    ObjectCapsuleConfig,
    ObjectProposalsConfig,
    SceneGeometryConfig,
)
from howtransfer.contact.cues import FINGERTIPS, HandCues, fill_nan, logistic, smooth
from howtransfer.contact.decode import Decoded, decode_contacts, frames, intervals_to_mask
from howtransfer.contact.evidence import Evidence, compute_evidence, fuse_chi, motion_view, proximity_view
from howtransfer.contact.interactions import Interaction, bind_interactions, displaced_score, object_seen_at
from howtransfer.contact.proposals import (
    Proposal,
    ViewModel,
    background_indices,
    background_model,
    build_view_model,
    hand_box,
    hand_hull_mask,
    pixel_rays,
    plane_warp_maps,
    propose_view,
    seed_frames,
    work_area,
)
from howtransfer.contact.threshold import threshold_contacts
from howtransfer.contact.tracking import LOST, ViewTrack, track_view
from howtransfer.errors import ContactError
from howtransfer.geometry.camera import CameraModel

DEFAULT_RADIUS_M = 0.03  # design: object radius [m] when the capsule never measured one (a hand-sized object)


def per_view(fn: Callable[[str], object], views: Sequence[str]) -> dict:
    """{view: fn(view)}, the views in parallel threads (OpenCV and NumPy release the GIL
    in their loops; the views are independent, so the result does not depend on the
    schedule). One thread per view, at most the CPU count."""
    views = list(views)
    n = min(len(views), os.cpu_count() or 1)
    if n <= 1:
        return {v: fn(v) for v in views}
    with ThreadPoolExecutor(max_workers=n) as ex:
        return dict(zip(views, ex.map(fn, views)))


def project_joints(cam: CameraModel, joints_world: np.ndarray) -> np.ndarray:
    """(T, 21, 3) world [m] (NaN invalid) -> (T, 21, 2) raw full-res pixels (NaN invalid)."""
    T = len(joints_world)
    flat = joints_world.reshape(-1, 3)
    ok = np.isfinite(flat).all(axis=1)
    out = np.full((len(flat), 2), np.nan)
    if ok.any():
        out[ok] = cam.project(flat[ok])
    return out.reshape(T, 21, 2)


def actor_masks(keypoints_px: np.ndarray, shape: tuple[int, int], cfg: ObjectProposalsConfig) -> list[np.ndarray]:
    """Per-frame dilated hand + forearm hull masks at proposal scale."""
    return [hand_hull_mask(k, shape, cfg.scale, cfg) for k in keypoints_px]


@dataclass(frozen=True)
class SceneModels:
    """Per view: the projected joints (T, 21, 2) [raw full-res px], the actor masks (T masks at
    the proposal scale) and the background / table model."""

    keypoints_px: dict[str, np.ndarray]
    actors: dict[str, list[np.ndarray]]
    view_models: dict[str, ViewModel]


def scene_models(frames_small: dict[str, Sequence[np.ndarray]], cams: dict[str, CameraModel], joints_world: np.ndarray,
                 table_normal, table_height: float, cfg: ObjectProposalsConfig,
                 known_view_models: dict[str, ViewModel] | None = None) -> SceneModels:
    """The per-view models object_proposals and object_capsule both build from the frames at the
    proposal scale and the hand (joints_world (T, 21, 3) [m]; its wrists bound the work area).
    known_view_models: the :func:`view_models` of exactly these inputs when already built (the
    background models are most of the cost; the actor masks are cheap and rebuilt)."""
    shape = next(iter(frames_small.values()))[0].shape[:2]
    kp = {v: project_joints(cams[v], joints_world) for v in cams}
    actors = {v: actor_masks(kp[v], shape, cfg) for v in cams}
    vms = known_view_models if known_view_models is not None else view_models(
        frames_small, actors, cams, table_normal, table_height, cfg, wrist_world=joints_world[:, 0])
    return SceneModels(kp, actors, vms)


def view_models(
    frames_small: dict[str, Sequence[np.ndarray]],
    actors: dict[str, Sequence[np.ndarray]],
    cams: dict[str, CameraModel],
    table_normal,
    table_height: float,
    cfg: ObjectProposalsConfig,
    depth_support: dict[str, np.ndarray] | None = None,
    wrist_world: np.ndarray | None = None,
) -> dict[str, ViewModel]:
    """Background models, table colour models and off-plane maps of every view
    (wrist_world (T, 3) [m]: restricts the table colour model to the work area)."""
    views = sorted(frames_small)

    def bg(v):
        idx = background_indices(len(frames_small[v]), cfg.background_frames)
        return background_model([frames_small[v][i] for i in idx], [actors[v][i] for i in idx])

    bgs = per_view(bg, views)

    def model(v):
        others = [o for o in views if o != v]
        shape = bgs[v].shape[:2]
        rays = pixel_rays(cams[v], shape, cfg.scale)
        if others:
            o = others[0]
            warp = plane_warp_maps(cams[v], cams[o], shape, cfg.scale, table_normal, table_height, rays)
            other_bg = bgs[o]
        else:
            warp, other_bg = None, None
        work = None if wrist_world is None else work_area(cams[v], shape, cfg.scale, table_normal, table_height, wrist_world, cfg.table_reach_m, rays)
        return build_view_model(bgs[v], other_bg, warp, cfg, cfg.scale, None if depth_support is None else depth_support.get(v), work)

    return per_view(model, views)


def object_proposals(
    frames_small: dict[str, Sequence[np.ndarray]],
    actors: dict[str, Sequence[np.ndarray]],
    keypoints_px: dict[str, np.ndarray],
    vms: dict[str, ViewModel],
    active_ranges,
    cfg: ObjectProposalsConfig,
) -> dict[str, list[Proposal]]:
    """Class-agnostic proposals of every view, seeded inside the hand-active ranges."""
    def propose(v):
        fr = frames_small[v]
        seeds = [(f, fr[f], actors[v][f], hand_box(keypoints_px[v][f], cfg.scale)) for f in seed_frames(active_ranges, len(fr), cfg.seed_frames)]
        return propose_view(v, vms[v], seeds, cfg)

    return per_view(propose, list(frames_small))


@dataclass(frozen=True)
class Capsule:
    """The late-bound object capsule O over T frames.

    tracks: per view; centroid_world (T, 3) [m] triangulated from the mask centroids
    (NaN where a view has no mask); ray_gap (T,) [m]; radius (T,) [m];
    ref_area_px: per view reference mask area [full-res px²]; seed_frame; binding.
    """

    binding: Binding
    tracks: dict[str, ViewTrack]
    centroid_world: np.ndarray
    ray_gap: np.ndarray
    radius: np.ndarray
    ref_area_px: dict[str, float]
    seed_frame: int
    scale: float
    interactions: tuple[Interaction, ...] = ()


def triangulate_tracks(tracks: dict[str, ViewTrack], cams: dict[str, CameraModel], scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: centroid (T, 3) [m], ray gap (T,) [m], radius (T,) [m] from the two views' masks."""
    views = sorted(tracks)[:2]
    masks = [[None if s == LOST else m for m, s in zip(tracks[v].masks, tracks[v].state)] for v in views]
    T = len(masks[0])
    lost = [any(masks[k][t] is None for k in range(len(views))) for t in range(T)]
    masks = [[None if lost[t] else ms[t] for t in range(T)] for ms in masks]  # a frame counts only when no view is lost
    return triangulate_mask_series([cams[v] for v in views], masks, scale)


def object_capsule(
    *,
    frames_small: dict[str, Sequence[np.ndarray]],
    actors: dict[str, Sequence[np.ndarray]],
    vms: dict[str, ViewModel],
    proposals: dict[str, list[Proposal]],
    cams: dict[str, CameraModel],
    joints_world: np.ndarray,
    active_ranges,
    table_normal,
    table_height: float,
    pcfg: ObjectProposalsConfig,
    cfg: ObjectCapsuleConfig,
    kappa: np.ndarray | None,
    fps: float,
    wrist_speed: np.ndarray | None,
    keypoints_px: dict[str, np.ndarray] | None,
    wrist_pose: WristPose | None,
) -> Capsule:
    """Bind every grasp candidate's object (interactions.py, with κ (T,) and the wrist
    speed (T,) [m/s]; keypoints_px: the projected joints per view when already computed;
    with ``wrist_pose`` and ``carry_through``, carries cut off mid-air continue: carry.py),
    bind the best
    cross-view proposal pair and track it over the whole demo in both views.

    The tracked pair is Φ_bind's argmax; when no proposal pair is feasible, an interaction
    with reference masks in both views (displaced first, then bound) seeds the track instead
    (late binding per interaction). ContactError("contact.no_object") when neither exists."""
    T = len(joints_world)
    inter: tuple[Interaction, ...] = ()
    if kappa is not None:
        kp = keypoints_px if keypoints_px is not None else {v: project_joints(cams[v], joints_world) for v in cams}
        inter = tuple(bind_interactions(frames_small, actors, vms, cams, joints_world, kp, kappa, fps, table_normal, table_height, pcfg, cfg, wrist_speed))
        if wrist_pose is not None and cfg.carry_through:
            known = np.isfinite(joints_world).all(axis=(1, 2))

            def seen_at(X, r, after, before):
                return object_seen_at(frames_small, actors, vms, cams, known, X, r, after, before, pcfg)

            inter = tuple(continue_carries(inter, wrist_pose, fps, cfg, seen_at))
    flow_frames = intervals_to_mask(active_ranges, T)
    try:
        b = bind(proposals, cams, joints_world, active_ranges, table_normal, table_height, cfg)
        p = {b.views[0]: proposals[b.views[0]][b.chosen.i], b.views[1]: proposals[b.views[1]][b.chosen.j]}
        seed = p[b.views[0]].frame if p[b.views[0]].kind == "dynamic" else _static_seed(joints_world, np.array(b.chosen.centroid_world))
        seeds = {v: (seed, p[v].mask()) for v in b.views}
        ref_area = {v: p[v].area_px for v in b.views}
    except ContactError:
        views = tuple(sorted(frames_small))[:2]
        cand = [it for it in inter if all(v in it.masks for v in views)]
        if not cand:
            raise
        it = max(cand, key=lambda c: (displaced_score(c, cfg) >= cfg.displaced_min, c.bound))
        seed = min(it.ref_frame[v] for v in views)
        pair = PairScore(-1, -1, True, "interaction", 0.0, 0, 0, 0, 0, 0, tuple(map(float, it.centroid_world)), float(it.radius))
        b = Binding(views=views, chosen=pair, pairs=[])
        seeds = {v: (it.ref_frame[v], it.masks[v]) for v in views}
        ref_area = {v: float(it.masks[v].sum()) / pcfg.scale**2 for v in views}
    tracks = per_view(lambda v: track_view(v, frames_small[v], actors[v], seeds[v][0], seeds[v][1], vms[v], flow_frames, pcfg, cfg), b.views)
    X, gap, rad = triangulate_tracks(tracks, cams, pcfg.scale)
    return Capsule(b, tracks, X, gap, rad, ref_area, int(seed), pcfg.scale, inter)


def _static_seed(joints_world: np.ndarray, centroid: np.ndarray) -> int:
    """Seed frame of a static proposal: the frame where the hand is farthest from it
    (the object is then surely unoccluded and at rest)."""
    d = np.linalg.norm(joints_world[:, list(FINGERTIPS)] - centroid, axis=-1)
    with np.errstate(all="ignore"):
        dmin = np.nanmin(np.where(np.isfinite(d), d, -np.inf), axis=1)
    return int(np.argmax(np.where(np.isfinite(dmin), dmin, -np.inf)))


def interaction_support(interactions: Sequence[Interaction], T: int, cfg: ObjectCapsuleConfig) -> tuple[np.ndarray, np.ndarray]:
    """(δ_int (T,) in [0, 1], coupled (T,) bool) from the grasp candidates: in a candidate
    whose rest place was vacated (displaced_score ≥ displaced_min) and whose grasp was at
    the table (not airborne), the object moves with
    the hand from the grasp frame to the candidate's end: coupled, with δ_int = the score
    (rigid wrist coupling, B.6); elsewhere 0 / False."""
    delta = np.zeros(T)
    coupled = np.zeros(T, bool)
    for it in interactions:
        sc = displaced_score(it, cfg)
        if sc >= cfg.displaced_min and not it.airborne:
            a, e = it.grasp_frame, it.span[1]
            delta[a : e + 1] = np.maximum(delta[a : e + 1], sc)
            coupled[a : e + 1] = True
    return delta, coupled


def scene_geometry(
    centroid_world: np.ndarray,
    ray_gap: np.ndarray,
    radius: np.ndarray,
    wrist_pos: np.ndarray,
    fps: float,
    table_normal,
    table_height: float,
    cfg: SceneGeometryConfig,
    measured: dict | None = None,
    interaction_delta: np.ndarray | None = None,
) -> geo.ObjectGeometry:
    """δ_t and point clouds. measured (depth / da3 backends): {"centroid": (T, 3),
    "confidence": (T,), "rest_points": (N, 3) or None, "keyframes": [...], "backend": name};
    frames without a measurement fall back to the triangulated capsule.
    interaction_delta (T,): δ_int of :func:`interaction_support`, fused by max."""
    backend = "capsule"
    z_depth = geo.capsule_confidence(ray_gap, radius, cfg)
    o = centroid_world.copy()
    rest_points = None
    keyframes: list[int] = []
    if measured is not None:
        backend = measured["backend"]
        mc = measured["centroid"]
        have = np.isfinite(mc).all(axis=1)
        o[have] = mc[have]
        z_depth = np.where(have, measured["confidence"], z_depth)
        rest_points = measured.get("rest_points")
        keyframes = list(measured.get("keyframes", []))
    st = geo.object_state(o, radius, z_depth, wrist_pos, fps, table_normal, table_height, cfg)
    if interaction_delta is not None:  # object displacement = the vacated rest place of a grasp candidate; the
        d_int = np.nan_to_num(interaction_delta)  # track's Φ_geo is trusted inside such candidates only (a track
        st["delta"] = np.maximum(st["delta"] * (d_int > 0), d_int)  # that follows a hovering hand is "displaced" too)
    rf = geo.rest_frame(o, st["z_motion"])
    r_rest = float(np.nanmedian(radius)) if np.isfinite(radius).any() else 0.03
    c_rest = st["centroid"][rf] if np.isfinite(st["centroid"][rf]).all() else np.zeros(3)
    obj, clear = geo.clouds(c_rest, r_rest, rest_points, table_normal, table_height, cfg)
    return geo.ObjectGeometry(backend, st["centroid"], radius, st["z_depth"], st["z_compact"], st["z_motion"], st["z_reg"], st["delta"], obj, clear, rf, keyframes)


def final_evidence(
    *,
    cues: HandCues,
    tracks: dict[str, ViewTrack],
    ref_area_px: dict[str, float],
    mask_scale: float,
    cams: dict[str, CameraModel],
    joints_world: np.ndarray,
    centroid_world: np.ndarray,
    radius: np.ndarray,
    ray_gap: np.ndarray,
    delta: np.ndarray,
    object_motion: np.ndarray,
    fps: float,
    cfg: EvidenceConfig,
    coupled: np.ndarray | None,
) -> Evidence:
    """Final temporal pass: α, μ, ξ, branches and χ from cues, capsule and geometry.
    coupled (T,) bool (:func:`interaction_support`): the object moves with the hand there,
    so the fingers are on it (α = 1) whatever the mask track shows."""
    views = sorted(tracks)
    alpha = per_view(lambda v: proximity_view(cams[v], joints_world, tracks[v].masks, mask_scale, ref_area_px[v], cfg), views)
    alpha_v = [alpha[v] for v in views]
    mu_v = [motion_view(np.nan_to_num(tracks[v].hand_flow), np.nan_to_num(tracks[v].obj_flow), tracks[v].obj_support, cfg) for v in views]
    act_v = [np.where([s != LOST for s in tracks[v].state], tracks[v].actor_overlap, np.nan) for v in views]
    grow_v = [np.array([np.nan if m is None else m.sum() / mask_scale**2 for m in tracks[v].masks]) / max(ref_area_px[v], 1.0) for v in views]
    tips = joints_world[:, list(FINGERTIPS)]
    o = np.stack([fill_nan(centroid_world[:, k]) for k in range(3)], axis=1)
    d = np.linalg.norm(tips - o[:, None, :], axis=-1)
    with np.errstate(all="ignore"):
        dmin = np.nanmin(np.where(np.isfinite(d), d, np.inf), axis=1) - fill_nan(radius)
    dmin = np.where(np.isfinite(dmin), dmin, np.nan)
    sep = np.gradient(smooth(dmin, frames(cfg.motion_window_s, fps))) * fps if np.isfinite(fill_nan(dmin)).all() and len(dmin) > 1 else np.zeros(len(dmin))
    with np.errstate(all="ignore"):
        gap_rel = ray_gap / radius
    # 3D proximity: fingertips to the object surface (capsule centroid, median radius)
    r_ref = float(np.nanmedian(radius)) if np.isfinite(radius).any() else DEFAULT_RADIUS_M
    d3 = dmin + fill_nan(radius) - r_ref
    alpha_3d = np.clip((cfg.proximity_far_m - d3) / (cfg.proximity_far_m - cfg.proximity_near_m), 0.0, 1.0)
    alpha_v.append(np.where(np.isfinite(alpha_3d), alpha_3d, np.nan))
    return compute_evidence(
        coupled=coupled,
        kappa=cues.closure,
        nu=cues.visibility,
        wrist_speed=cues.wrist_speed,
        alpha_views=alpha_v,
        mu_views=mu_v,
        actor_views=act_v,
        area_rel_views=grow_v,
        delta=delta,
        object_motion=object_motion,
        separation_speed=sep,
        ray_gap_rel=gap_rel,
        fps=fps,
        cfg=cfg,
    )


def decoded_chi(ev: Evidence, fps: float, cfg: EvidenceConfig) -> tuple[np.ndarray, np.ndarray]:
    """(F_hand (T,), χ (T,)) that the contacts stage decodes: the branches fused with the
    ablation switches ``use_geometry`` / ``use_motion``, and with geometry χ kept only within
    ``engaged_reach_s`` of a frame where the hand displaced an object (δ > 0)."""
    f_hand = ev.f_hand
    if not cfg.use_geometry:  # the geometric coupling may not raise α either
        f_hand = np.minimum(np.minimum(logistic(ev.kappa, cfg.closure_mid, cfg.closure_width), ev.nu), ev.alpha_track)
    chi = fuse_chi(f_hand, ev.f_motion, ev.f_geo, ev.beta, fps, cfg, cfg.use_motion, cfg.use_geometry)
    if cfg.use_geometry:  # contacts live where an object was displaced by the hand (δ > 0), ± the snapping reach
        engaged = np.convolve((ev.delta > 0).astype(float), np.ones(2 * frames(cfg.engaged_reach_s, fps) + 1), mode="same") > 0
        chi = chi * engaged
    return f_hand, chi


def contacts(ev: Evidence, fps: float, cfg: ContactsConfig, *, use_geometry: bool, use_motion: bool,
             wrist_speed: np.ndarray | None, wrist_height: np.ndarray | None, placed: np.ndarray | None) -> Decoded:
    """Decode contacts from the stored evidence (its χ already fused: :func:`decoded_chi`;
    ``use_geometry`` / ``use_motion``: the switches it was fused with, which also pick the
    segment gate's object-side support). wrist_speed (T,) [m/s] (hand_cues) enables the
    release snapping to the hand's rest; wrist_height (T,) [m] above the table restricts it
    to rests with the object on the table; placed (T,) bool
    (:func:`howtransfer.contact.carry.carried_object`): the carried object arrives on the
    table there; the release follows it."""
    support = np.maximum(ev.mu, ev.delta)
    # object-side support of the segment gate: geometric displacement δ when geometry is used
    # (the mask-track flow μ follows a hovering hand too), else the flow coupling μ
    obj_support = ev.delta if use_geometry else (ev.mu if use_motion else None)
    return decode_contacts(ev.chi, ev.xi, ev.alpha, support, fps, cfg, ev.kappa, wrist_speed, obj_support, wrist_height,
                           placed if cfg.place_release else None)


def threshold_baseline(joints_world: np.ndarray, fps: float, cfg: ContactsConfig) -> tuple[Decoded, np.ndarray]:
    """Threshold baseline as a Decoded result (no phases beyond in/out of contact)."""
    spans, score = threshold_contacts(joints_world, fps, cfg)
    T = len(joints_world)
    m = intervals_to_mask(spans, T)
    phases, t = [], 0
    while t < T:
        e = t
        while e + 1 < T and m[e + 1] == m[t]:
            e += 1
        phases.append((t, e, "hold" if m[t] else "idle"))
        t = e + 1
    return Decoded(contacts=spans, verifier=spans, backbone=spans, phases=phases), score


def require_object_evidence(capsule: Capsule, coupled: np.ndarray, table_normal, table_height: float, cfg: ObjectCapsuleConfig) -> None:
    """contact.no_object unless some grasp candidate bound an object or moved one (``coupled``
    (T,) from :func:`interaction_support`), or the whole-demo track shows one resting on the
    table (:func:`require_object`)."""
    if not (np.asarray(coupled).any() or any(it.bound for it in capsule.interactions)):
        require_object(capsule, table_normal, table_height, cfg)


def require_object(capsule: Capsule, table_normal=None, table_height: float = 0.0, cfg: ObjectCapsuleConfig | None = None) -> None:
    """contact.no_object when the track never observed the object in some view, or (with a
    table plane and cfg) when the bound support never rests on the table: a manipulated
    object lies on a support before or after it is handled, while a blob that follows the
    arm (shadow, sleeve, forearm outside the actor hull) stays in the air."""
    for v, tr in capsule.tracks.items():
        if all(s == LOST for s in tr.state):
            raise ContactError("contact.no_object", f"the bound object was never observed in view {v!r}")
    if table_normal is None or cfg is None:
        return
    n = np.asarray(table_normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    ok = np.isfinite(capsule.centroid_world).all(axis=1) & np.isfinite(capsule.radius)
    if not ok.any():
        raise ContactError("contact.no_object", "the bound object was never triangulated")
    clearance = capsule.centroid_world[ok] @ n - table_height - capsule.radius[ok]
    if float(np.min(clearance)) > cfg.rest_margin_m:
        raise ContactError("contact.no_object", f"the bound support never rests on the table (lowest clearance {float(np.min(clearance)):.3f} m)")
