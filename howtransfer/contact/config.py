"""Parameters of open-world contact localisation (paper App. B), one model per stage.

Every value is fixed across demos and is never read from annotations. Windows and
durations are in seconds and converted with the demo's fps; distances in metres unless
the name says ``_px`` (pixels of the full-resolution image) or ``_rel`` (relative to a
stated size). Where the paper gives no value, the comment says ``# design:`` and why.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

from howtransfer.contact.hull import HullParams


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class HandCuesConfig(_Section):
    """Hand-centric cues κ, ν and the initial temporal pass (B.3, B.8)."""

    closure_window_s: float = 0.2  # paper App. B.3: short SG window for closure (high-frequency cue)
    visibility_window_s: float = 0.2  # paper App. B.3: ν = S(ν̄)
    speed_window_s: float = 0.4  # paper App. B.2: longer window for slow motion cues (wrist speed)
    joint_smooth_s: float = 0.5  # design: 3D joints SG-smoothed over this before flexion angles (triangulation noise ≈ bone length / 3; 0.3 s → 0.5 s: κ-vs-true-closure correlation 0.68 → 0.73 at 2x noise, dev seed 777)
    savgol_order: int = 2  # design: quadratic SG keeps peaks of closure ramps
    p_lo: float = 10.0  # paper App. B.2: robust normalisation lower percentile
    p_hi: float = 90.0  # paper App. B.2: robust normalisation upper percentile
    eps: float = 1e-6  # paper App. B.2: ε in R(x)
    closure_measure: Literal["flexion", "tips", "both"] = "both"  # design (keypoint hands; a MANO θ is used as given, paper App. B.3 ‖θ‖/√D): "flexion" = ‖θ‖/√D of 15 flexion angles; "tips" = −mean fingertip-to-wrist distance / palm length of the smoothed joints; "both" = mean of the two normalised. Dev F1 (3 seeds, default / 2x): flexion 0.929 / 0.907, tips 0.953 / 0.927, both 0.956 / 0.924; make demo (MediaPipe) 0.902 / 0.859 / 0.907
    closure_min_range_tips: float = 0.15  # design: P90-P10 floor of the "tips" measure [palm lengths]
    closure_min_range_rad: float = 0.35  # design: floor of P90-P10 so an always-open hand is not stretched to κ=1
    speed_min_range_mps: float = 0.15  # design: same floor for wrist speed
    min_valid_fraction: float = 0.2  # paper App. B.3: closure branch disabled without enough valid frames
    active_on: float = 0.5  # design: initial-pass entry level of the activity score
    active_off: float = 0.25  # design: initial-pass exit level
    active_gap_s: float = 0.5  # design: initial-pass release gap
    active_pad_s: float = 0.7  # design: ranges padded so approach and retreat are searched too


class ObjectProposalsConfig(_Section):
    """Class-agnostic object proposals per view (B.4)."""

    backend: Literal["classical", "sam"] = "classical"  # DESIGN §2: offline default
    scale: float = 0.5  # design: proposals run at half resolution
    background_frames: int = 24  # design: frames sampled for the median background model
    table_reach_m: float = 0.3  # design: the table colour model is learnt within this of the wrist path's foot points (proposals.work_area)
    table_bin_min_rel: float = 0.01  # design: a colour bin is table when it holds this fraction of the agreeing pixels (a flat object lies on the plane and agrees too, but covers < 1 % of the work area)
    table_blur_rel: float = 0.12  # design: table appearance = median blur of the background, kernel × image width
    color_threshold: float = 18.0  # design: Lab distance [units] that separates object from table/background
    change_threshold: float = 22.0  # design: Lab distance for scene change against the background model
    depth_min_height_m: float = 0.01  # design: depth points above the table by this much are object support
    hand_dilate_rel: float = 0.25  # design: hand hull dilated by this × hand size (actor-negative region)
    forearm_length_rel: float = 1.6  # design: forearm drawn from the wrist, × palm length (wrist→middle MCP)
    shadow_ratio: tuple[float, float] = (0.35, 0.92)  # design: a cast shadow darkens the background by this lightness ratio (interactions.cast_shadow) ...
    shadow_chroma: float = 6.0  # design: ... keeping its chromaticity (Lab a, b distance, OpenCV 8-bit units)
    min_area_px: float = 150.0  # design: smallest proposal (full-res px²)
    max_area_rel: float = 0.15  # design: largest proposal, × image area (rejects table edges, walls)
    seed_frames: int = 6  # design: seed frames per hand-active range (approach, closure peak, lift)
    approach_roi_rel: float = 2.5  # design: proposals kept within this × hand size of the hand box
    sam_checkpoint: str | None = None  # DESIGN §5: local SAM 2/3 checkpoint, never downloaded
    sam_config: str | None = None  # DESIGN §5: SAM 2 model config name or path
    sam_device: str = "cpu"  # DESIGN §5


class ObjectCapsuleConfig(_Section):
    """Cross-view late binding Φ_bind and mask tracking (B.4, B.5)."""

    # hard constraints (feasible set F)
    min_support_frames: int = 2  # paper App. B.5: minimum mask support
    max_ray_distance_rel: float = 1.5  # paper App. B.5: centroid-ray gap ≤ this × object radius
    max_ray_distance_m: float = 0.08  # design: absolute cap of the centroid-ray gap
    max_actor_overlap: float = 0.5  # paper App. B.5: actor-overlap threshold
    table_margin_m: float = 0.05  # design: triangulated centroid may lie at most this below the table
    max_object_radius_m: float = 0.07  # design: size plausibility: one-hand objects have an equivalent-disc radius ≤ 7 cm (larger proposals were arm / background blobs)
    rest_margin_m: float = 0.04  # design: a manipulated object rests on the table before it is grasped: the lower of its lowest point on the vertical through its centroid (binding.vertical_extent) and its centroid height − radius (a candidate's binding, interactions.bind_masks) / the track's centroid height − radius (require_object) ≤ this over the table
    hidden_centroid: bool = True  # design: where the hand hides the object's lower part in one view, the centroid from the other view's mask at the object's mid-height (interactions.bind_masks)
    rest_quantile: float = 2.0  # design: a view's object floor is this percentile of its mask pixels' heights on the vertical through the centroid (a few stray pixels do not lower it)
    max_radius_ratio: float = 2.0  # paper App. B.5 (cross-view inconsistency); design value: the two views' radii at the triangulated point agree within this factor
    # additive score weights (gated additive Φ_bind)
    w_geometry: float = 1.0  # paper App. B.5: G_ij
    w_approach: float = 2.0  # paper App. B.5: A_ij^app (interaction evidence dominates)
    w_motion: float = 1.0  # paper App. B.5: U_ij^mot
    w_quality: float = 0.5  # paper App. B.5: Q_ij
    w_actor: float = 1.0  # paper App. B.5: penalty R_ij^act
    approach_scale_m: float = 0.06  # design: A = exp(-(d/scale)²), d = closest 3D fingertip-to-centroid approach
    approach_top_k: int = 5  # paper App. B.3: Agg_τ = mean of the k strongest approach responses
    # tracking
    roi_pad_rel: float = 1.0  # design: flow ROI = object box padded by this × its size (covers the grasping fingers)
    flow_max_side_px: int = 96  # design: the ROI is downsampled to this side for DIS (speed: faster than real time)
    reassoc_min_overlap: float = 0.3  # design: a foreground component re-associates above this overlap
    max_area_growth: float = 2.0  # design: re-associated mask may not grow beyond this × reference area
    flow_min_px: float = 0.5  # design: flow below this [px/frame] counts as static
    still_level: int = 12  # design: a gray level [0-255] change above this counts as image change (tracking.still_roi); 0 disables the still test
    still_max_rel: float = 0.01  # design: an ROI with at most this × mask area (≥ 3 px) changed pixels since the last tracked frame is still: the mask is kept
    occlusion_model: Literal["rigid", "none"] = "rigid"  # design: hidden object parts follow the visible part (tracking.py)
    hidden_motion: Literal["still", "hand"] = "hand"  # design: a wholly hidden object moves with the hand ("still" avoids a hovering hand dragging the track; dev corpus: mixed, F1 0.43 vs 0.46)
    full_visible_rel: float = 0.8  # design: a mask this × reference area is "fully visible" and becomes the rigid template
    # per-interaction binding (interactions.py)
    candidate_on: float = 0.5  # design: grasp candidates = hysteresis of κ entering here (B.3 closure cue) ...
    candidate_off: float = 0.3  # design: ... and leaving here
    candidate_gap_s: float = 0.4  # design: release gap of the candidate hysteresis: closure dips inside one grasp do not split it (as contacts.merge_gap_s)
    candidate_split_s: float = 0.6  # design: a re-grasp inside one episode (interactions._split_regrasps) comes at least this long after the previous grasp
    candidate_min_s: float = 0.25  # design: shorter closure episodes are not grasp candidates (as contacts.min_segment_s)
    candidate_lookback_s: float = 1.0  # design: the closure base level is searched this far before a candidate
    grasp_rise: float = 0.8  # design: t_g = κ has covered this fraction of its rise (fingers meet the object late in the closure)
    place_radius_rel: float = 0.35  # design: the object's rest place = disc of this × hand size around the projected grasp point
    reference_stable_s: float = 0.3  # design: the reference mask keeps only foreground also present at a free-place frame this much earlier (hand parts move)
    search_radius_rel: float = 0.8  # design: the reference mask is searched within this × hand size of the grasp point
    displacement_pad_s: float = 1.0  # design: V_t is evaluated until this long after a candidate ends (a wiped object's place is seen once the hand has left)
    min_visible_rel: float = 0.25  # design: V_t needs this fraction of the rest place outside the actor region
    # design (issue 14): V_t is not read where more than this fraction of the table around the place
    # changed as well (something in front of the place, not a vacated place; 1.0: off)
    ring_max_changed: float = 0.5
    grasp_rest_speed_mps: float = 0.05  # design: the wrist dwells at the grasp pose below this speed (as contacts.rest_speed_mps) ...
    grasp_rest_min_s: float = 0.15  # design: ... for at least this long: such rests are grasp hypotheses besides the κ rise
    reclose_min_s: float = 0.15  # design: a re-closure inside an episode (κ back above candidate_on after this long below) is a grasp hypothesis
    rest_candidates: bool = True  # design: wrist rests at the table outside closure episodes are grasp candidates too (interactions._add_rest_candidates)
    rest_move_min_m: float = 0.05  # design: ... ending where the hand slows down again this far from the grasp pose (the place)
    carry_through: bool = True  # design: a carry cut off mid-air by the closure episode continues into the next one (carry.continue_carries)
    carry_lift_m: float = 0.03  # design: a carried object rose this far over its rest height (carry.place_arrival) ...
    place_rise_m: float = 0.02  # design: ... and is back on the table within this of its rest height (or lower: laid down) ...
    place_settle_m: float = 0.01  # design: ... at the bottom of its descent: within this of its minimum ...
    place_settle_s: float = 0.5  # design: ... over the next this long ...
    place_hold_s: float = 0.25  # design: ... and stays there this long (the hand dwells before letting go; a tool's dip bounces back)
    max_hypotheses: int = 6  # design: grasp hypotheses tried per closure episode (first displaced one wins)
    max_grasp_height_m: float = 0.2  # design: one-hand objects are < 20 cm tall: fingertips closing higher above the table at t_g grasp nothing resting there
    airborne_margin_m: float = 0.1  # design: a bound object whose surface floats this far above the table is not a resting object (rest_margin_m is the stricter binding check)
    displaced_quantile: float = 75.0  # design: D_k = this percentile of V_t (robust to a few frames of wrong hand hull)
    displaced_min_frames: int = 3  # design: D_k needs the rest place observed on this many frames
    displaced_min: float = 0.25  # design: a candidate moved its object when D_k ≥ this (dev seed 777: negatives 0.0, grasps ≥ 0.29)


class SceneGeometryConfig(_Section):
    """Sparse geometry and δ_t (B.6)."""

    backend: Literal["auto", "depth", "stereo", "capsule", "da3"] = "auto"  # DESIGN §2
    da3_checkpoint: str | None = None  # DESIGN §5: local Depth Anything 3 weights
    da3_device: str = "cpu"  # DESIGN §5
    depth_max_m: float = 3.0  # design: depth readings beyond this are ignored
    keyframe_stride_s: float = 0.5  # paper App. B.6: sparse keyframes (plus event neighbourhoods)
    cloud_points: int = 512  # design: points kept per object cloud
    clearance_points: int = 1024  # design: points kept in the clearance cloud
    clearance_extent_m: float = 0.3  # design: table patch around the object included in the clearance cloud
    displacement_window_s: float = 0.3  # design: window of object-side displacement (Z_motion)
    move_mid_m: float = 0.015  # design: logistic midpoint of object displacement over the window
    lift_mid_m: float = 0.02  # design: logistic midpoint of height gained over the rest height
    logistic_scale_rel: float = 0.3  # design: logistic width, × its midpoint
    coupling_sigma_m: float = 0.02  # design: Z_reg = exp(-(Δ offset / σ)²), wrist-to-object offset drift
    compact_sigma: float = 0.35  # design: Z_compact = exp(-(log extent ratio / σ)²)
    ray_sigma_rel: float = 0.6  # design: Z_depth for triangulated capsules, ray gap / radius scale
    # object models: the two-view visual hull and its box (howtransfer/contact/hull.py)
    hull_voxel_m: float = 0.003  # design: carving grid pitch (a 3 mm error on 2-8 cm objects)
    hull_extent_m: float = 0.15  # design: grid half-width in the table plane around the centroid (the longest tool is 16 cm)
    hull_height_m: float = 0.3  # design: grid height above the table (the tallest object is 17 cm; the cones' wedges go higher)
    hull_fill_holes: bool = True  # design: a silhouette has no holes; the classical masks of textured objects do
    hull_close_px: int = 0  # design: masks closed by this many pixels (at the capsule scale) before carving (0: off)
    hull_erode_px: int = 0  # design: masks eroded by this many pixels after filling (0: off; 1 px loses 80 % of a 2 cm object's hull on the benchmark)
    hull_top_area_frac: float = 0.5  # design: the box top where a hull layer's area falls under this × the median of the layers below

    def hull_params(self) -> HullParams:
        """The visual-hull parameters (howtransfer.contact.hull.HullParams)."""
        return HullParams(self.hull_voxel_m, self.hull_extent_m, self.hull_height_m, self.hull_erode_px,
                          self.hull_close_px, self.hull_fill_holes, self.hull_top_area_frac)


class EvidenceConfig(_Section):
    """Frame-wise evidence α, μ, ξ, branches and χ (B.3, B.7, B.8)."""

    proximity_near_rel: float = 0.15  # design: α=1 when fingertips are within this × object size of the mask
    proximity_far_rel: float = 0.9  # design: α=0 beyond this × object size
    proximity_near_m: float = 0.015  # design: 3D α=1 when a fingertip is within this of the object surface
    proximity_far_m: float = 0.06  # design: 3D α=0 beyond this
    single_view_discount: float = 0.85  # paper App. B.2: Fuse_n discount when only one view is valid
    proximity_window_s: float = 0.2  # paper App. B.2: short window for proximity
    motion_window_s: float = 0.3  # paper App. B.2: longer window for motion cues
    motion_mid_px: float = 1.0  # design: logistic midpoint of object-side flow magnitude [px/frame, full res]
    closure_mid: float = 0.45  # design: κ gate midpoint in F_hand
    closure_width: float = 0.15  # design: κ gate width in F_hand
    release_speed_mps: float = 0.12  # design: midpoint of hand-object separation speed in Z_release
    decouple_speed_mps: float = 0.15  # design: midpoint of wrist speed in Z_decouple
    actor_overlap_mid: float = 0.97  # design: Z_actor fires only when the mask lies wholly in the hand hull in every view (the track has become the actor; a grasped object is normally partly covered)
    actor_growth_mid: float = 1.9  # design: ... and its area reaches the growth cap (≈ max_area_growth × reference area): it is absorbing the arm
    incons_mid_rel: float = 4.0  # design: midpoint of centroid-ray gap / radius in Z_incons
    breaker_lo: float = 0.7  # design: B(ξ)=0 below (smoothstep), so weak breakers never touch χ
    breaker_hi: float = 0.95  # design: B(ξ)=1 above
    chi_window_s: float = 0.1  # paper App. B.2: χ smoothed by a rolling window before decoding
    use_geometry: bool = True  # paper Table 1: "w/o DA3" ablation drops F_geo (χ is fused here, so the contacts stage decodes this χ)
    use_motion: bool = True  # design: "w/o motion" ablation drops F_motion
    engaged_reach_s: float = 0.4  # design: with geometry, χ lives within this of a frame where an object was displaced (δ > 0); = contacts.hand_snap_s, the farthest a snapped boundary moves


class ContactsConfig(_Section):
    """Decoding: hysteresis verifier, boundary refinement, Ψ_seg, phases Q (B.9)."""

    method: Literal["ours", "threshold"] = "ours"  # paper §4.1: Threshold is the baseline
    tau_on: float = 0.55  # paper App. B.9: entry threshold (τ_on > τ_off)
    tau_off: float = 0.35  # paper App. B.9: exit threshold
    release_gap_s: float = 0.15  # paper App. B.9: χ must stay below τ_off this long to close
    min_segment_s: float = 0.25  # design: shorter verifier spans are dropped
    snap_level: float = 0.25  # design: boundary snapping walks out while χ stays above this
    snap_max_s: float = 0.2  # design: boundary snapping moves a boundary at most this far
    end_pad_frames: int = 0  # paper App. B.9: end padding
    hand_snap: bool = True  # paper App. B.9 boundary snapping, to hand events (decode.refine_with_hand)
    hand_snap_s: float = 0.4  # design: hand-event snapping moves a boundary at most this far
    min_rise: float = 0.2  # design: snap only when κ rises / falls this much around the boundary
    onset_delay_s: float = 0.1  # design: fingers meet the object this long after closure is half way
    rest_speed_mps: float = 0.05  # design: the hand rests at the place pose below this wrist speed
    release_lead_s: float = 0.25  # design: without a rest frame, the release precedes finger opening by this
    release_dwell_s: float = 0.05  # design: the object is let go this long after the smoothed wrist speed says "at rest" at the place pose (the 0.4 s speed smoothing already delays the rest start; calibrated on dev seed 777)
    release_search_s: float = 2.0  # design: the place rest is searched this far before the fingers open (the closure episode outlasts the release)
    place_height_tol_m: float = 0.05  # design: a place rest has the wrist within this of its grasp height (object back on the table)
    place_release: bool = True  # design: the release follows the carried object's arrival on the table (carry.py)
    place_dwell_s: float = 0.2  # design: the hand lets go this long after the object arrives (synthetic scripts dwell 0.15-0.3 s)
    open_min_s: float = 0.3  # design: the fingers open after the last closed run (κ ≥ half level) at least this long
    rest_gap_s: float = 0.2  # design: rest runs closer than this are one rest (speed noise)
    rest_max_s: float = 0.8  # design: a grasp-pose rest longer than this is not used for the onset (its midpoint says little)
    backbone_window_s: float = 0.5  # design: backbone C̃ = hysteresis of χ smoothed over this window
    backbone_level_rel: float = 0.8  # design: ... at τ_on, τ_off scaled by this (the backbone is more permissive)
    merge_gap_s: float = 0.4  # paper App. B.9: Ψ_seg merges spans closer than this ...
    merge_max_breaker: float = 0.5  # paper App. B.9: ... when the breaker stays below this in the gap
    merge_min_chi: float = 0.2  # paper App. B.9: ... and χ in the gap stays above this
    split_min_cover: float = 0.6  # paper App. B.9: split a backbone covered this much by ≥2 verifier spans
    min_object_support: float = 0.3  # paper App. B.8 ("hand closure without object support is insufficient"); design level of max(μ, δ) in a segment
    add_min_s: float = 0.3  # paper App. B.9: phase-supported additions: minimum length
    add_max_s: float = 1.5  # paper App. B.9: maximum length
    add_min_chi: float = 0.45  # paper App. B.9: positive-evidence check of additions (mean χ)
    add_max_breaker: float = 0.3  # paper App. B.9: breaker check of additions (max ξ)
    phase_motion_level: float = 0.4  # design: contact frames with μ or δ above this are "object_motion"
    # threshold baseline (thumb–index closure)
    threshold_ratio: float = 0.75  # design: contact when thumb–index tip distance < this × palm length
    threshold_window_s: float = 0.2  # design: SG smoothing of the distance
    threshold_min_s: float = 0.2  # design: shorter closures are dropped
