"""Trajectory and episode parameters (paper §3.3, App. D, App. E) with their source."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from howtransfer.traj import lte


class TrajectoriesConfig(BaseModel):
    """Contact-aware LTE refinement and collision-aware augmentation of propagated grasps."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    refine: bool = True  # paper App. D: contact-aware refinement (off: the propagated trajectory is used as is)
    correction: Literal["mean", "per_mode"] = "per_mode"  # design: each mode by its own δ (a mode without one: δ̄; with the lateral correction and the replay's solid every mode is centred on the object: 44-demo benchmark 121 -> 124 of 240 verified, lay_down 28 -> 31 of 40); "mean" (paper App. D): every mode moves by δ̄, the mean of the modes' δ
    refine_end: Literal["carried", "fixed"] = "carried"  # design: every frame moves by δ̄ carried with the gripper (R_t R_onsetᵀ δ̄), so the object follows the demonstrated path to where the demo sets it down; "fixed": App. D's LTE with the end kept (replay: off_path on 112 of 240 episodes)
    lambda_c: float = Field(lte.LAMBDA_C, gt=0)  # paper App. D: onset (contact-corrected) constraint weight λc
    lambda_e: float = Field(lte.LAMBDA_E, gt=0)  # paper App. D: segment end constraint weight λe
    lambda_p: float = Field(lte.LAMBDA_P, ge=0)  # paper App. D: regularisation towards the propagated trajectory λp
    jaw_radial_m: float = Field(lte.JAW_RADIAL_M, gt=0)  # design: cloud points this close to the jaw axis are between the jaws
    jaw_half_opening_m: float = Field(lte.JAW_HALF_OPENING_M, gt=0)  # design: ... and this far along it (the whole chord of a hand-sized object)
    object_match_m: float = Field(0.1, gt=0)  # design: a segment's object cloud is the nearest one whose centre is this close to the onset grasp
    object_match_s: float = Field(0.5, ge=0)  # design: as replay.object_match_s, a cloud bound this close to the segment's onset comes first, then the nearest (a regrasp: the object where the earlier segment set it down)
    object_model: Literal["auto", "fitted", "hull", "volume", "cloud"] = "auto"  # design: the solid the grasps are corrected onto and the opening is sized for; set it as replay.object_model (its default), the solid the replay simulates
    min_object_height_m: float = Field(0.005, ge=0)  # design: as replay.min_object_size_m, a cloud centred lower over the table is no object (the whole-demo track's cloud of a thin object lies under the table)
    level_closing_axis: bool = True  # design: turn each mode about its approach axis so the jaws close parallel to the table (replay: 39 % of closing axes were near vertical)
    approach_correction: bool = True  # design: also move the onset along the approach axis to the object's centre depth (replay: TCPs 2.9 cm past the object centre)
    approach_max_m: float = Field(0.08, ge=0)  # design: at most this far along the approach axis: the pre-grasp distance (episodes.pregrasp_m). The propagated TCP can end up 6.7 cm past the solid's centre (s0008 regrasp); the former 5 cm left its pads 1.7 cm off it, the approach pushed the 7.5 cm model and set it down 2.4 cm from where the next grasp went (seed 9100 regrasp 20 -> 30 / 40)
    lateral_correction: bool = True  # design: also move the onset along the hand's depth axis (+x, across the pads) to the object's centre (replay: the object centre sat 1.3-4.9 cm off the 2 cm deep pads, a grip on a chord that slips)
    lateral_max_m: float = Field(0.05, ge=0)  # design: at most this far along the depth axis
    palm_clearance: Literal["off", "hanging", "always"] = "off"  # design: with the replay's solid of the object, back the TCP off along −z until the palm clears it ("always"), or only when the carry lifts the object without turning it ("hanging"); 44-demo benchmark, off -> always / hanging: 145 -> 111 / 148 of 236 verified, drop 22 -> 28 / 28 of 28, tool_use 6 -> 12 / 12, lay_down 37 -> 0 / 37 of 40 (the pads off the centre: a cup laid down turns in the grip), pick_place 18 -> 15 / 9 of 24 (a flat object is dropped)
    palm_lift_m: float = Field(0.03, ge=0)  # design: "hanging": the TCP rises more than this over its onset (replay.demo_lift_m's 3 cm) ...
    palm_max_turn_deg: float = Field(30.0, ge=0)  # design: ... and turns less than this
    object_above_table: bool = True  # design: lift the carry where the replay's solid, held as grasped, would go into the table (a solid larger than the demonstrated object is pushed out of the grip when the demo lays it down)
    object_table_tol_m: float = Field(0.002, ge=0)  # design: deeper than this is lifted (the table check's 2 mm)
    settle_release: bool = True  # design: where the carried solid is set down (its lowest point within settle_height_m of the table at the release) in a pose in which, let go, it would tip over and come to rest more than settle_move_m away (trajectories.release_move: quasi-static tipping of the solid about its support polygon), turn the carry about the solid's centre, growing from none at the onset, so that it arrives in the nearest pose it can rest in (a cylinder's axis upright or in the table plane, a box's face on the table) when that is within settle_max_deg (make demo s0003 lay_down: the hand track's onset-to-release rotation 24.5° too large, the cylinder was let go with one end on the table and fell flat 2.1 cm away, 0 of 10 verified)
    settle_move_m: float = Field(0.01, ge=0.0)  # design: a tumble that moves the solid's centre less than this, half the replay's 2 cm place check, is left to happen: the turn changes the demonstrated carry, and a smaller move is within the object model's own centre error (its fitted solid 0.5-1.5 cm off the true object's size, session 12); 5 mm tried: it also turns make demo s0009's puck (5.0 mm predicted, 2 mm in the replay), whose place error then goes from at most 1.96 to 2.02-2.03 cm, over the check (docs/RESULTS.md session 13)
    settle_contact_m: float = Field(0.001, gt=0.0)  # design: a vertex within 1 mm of the table supports the solid (half the table check's 2 mm; a lying cylinder's 48-gon rims sag 0.06 mm)
    settle_max_deg: float = Field(30.0, ge=0.0, le=90.0)  # design: the turn corrects the hand track's rotation error, at most this far (make demo's wrist tracks err 13-25° over a carry, session 12): a tilt further from every rest pose is demonstrated (a lean, a drop) and kept, and past 45° the nearest rest pose is ambiguous
    settle_height_m: float = Field(0.02, ge=0.0)  # design: the lowest point of the solid at the release at most this far over the table (set down, not dropped: a drop keeps its pose)
    drop_wide_modes: bool = True  # design: a mode whose fingers cannot straddle the replay's solid (wider than the stroke there) is left out when another mode can (replay: such modes pushed the object away or off its path)
    shape_width: bool = True  # design: open to the width of the replay's solid between the fingers, not the sphere cloud's chord (1.41x the object)
    palm_clearance_m: float = Field(0.005, ge=0)  # design: the palm stays this far from the object's solid
    palm_backoff_max_m: float = Field(0.05, ge=0)  # design: at most this far back
    min_cloud_points: int = Field(3, ge=1)  # design: fewer object points between the jaws is no usable cloud
    pitch_upward_approach: bool = True  # design: pitch a mode whose approach axis points up at its onset (the hand comes from under its grasp point) about its closing line until it points at least upward_approach_below_deg down, further down in table_turn_step_deg steps where that needs less lift (replay: s0041 regrasp's second grasp, 17° upward, 0 of 10 verified: its carry left the demonstrated path)
    upward_approach_below_deg: float = Field(15.0, ge=0.0, le=90.0)  # design: ... this far below level (one table_turn step), so that the retreat rises off the object it set down (level: s0022's retreat dragged the bottle 2.6 cm along the table)
    table_turn: bool = True  # design: turn a mode about the table normal through its object's centre when its gripper would go under the table during the segment (replay: lay_down 0 of 40, all lifted 4-8 cm off the demonstrated path)
    table_turn_step_deg: float = Field(15.0, gt=0, le=180)  # design: the turns tried, in steps of this many degrees
    table_turn_min_lift_m: float = Field(0.005, ge=0)  # design: a mode that needs no more lift than this over the segment keeps the demonstrated grasp
    pitch_turn: Literal["from_below", "always", "off"] = "from_below"  # design: when no turn about the vertical is enough and the approach comes from below ("always": any approach), also pitch the grasp about its closing line, in the same steps (replay: a hand approaching from below was lifted 4 cm, the object off its path)
    augment: bool = True  # paper App. D: collision-aware augmentation of each refined trajectory
    aug_r_min: float = Field(lte.AUG_R_MIN, gt=0)  # paper App. D: r ~ U(0.15 D, 0.25 D)
    aug_r_max: float = Field(lte.AUG_R_MAX, gt=0)  # paper App. D
    aug_keep: int = Field(lte.AUG_KEEP, ge=0)  # paper App. D: at most 5 accepted variants per base trajectory
    aug_tries: int = Field(20, ge=0)  # design: perturbations drawn per base trajectory before giving up
    clearance_radius_m: float = Field(lte.CLEARANCE_RADIUS_M, gt=0)  # paper App. D: 5 cm around the midpoint
    clearance_max_points: int = Field(lte.CLEARANCE_MAX_POINTS, ge=0)  # paper App. D: N_max = 30
    seed: int = 0  # design: augmentation draws are seeded by (seed, segment, mode): same input, same variants


class EpisodesConfig(BaseModel):
    """Multi-segment robot episodes: pre-grasp, approach, close, segment, open, retreat, transit."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_per_demo: int = Field(10, ge=1)  # paper App. E: 10 episodes per demo in the evaluative replay
    control_hz: float | None = Field(None, gt=0)  # design: control rate [Hz]; None = the demo's fps
    pregrasp_m: float = Field(0.08, gt=0)  # paper App. E: pre-grasp 8 cm behind the grasp along the approach axis
    retreat_m: float = Field(0.08, gt=0)  # design: retreat as far as the pre-grasp, along −approach
    transit_speed_mps: float = Field(0.5, gt=0)  # design: peak TCP speed of free-space moves (robosuite OSC-like)
    transit: Literal["over", "direct"] = "over"  # design: free-space moves rise to transit_height_m, cross over, and come down ("direct": one straight move; replay: the final transit home swept through the object just set down)
    transit_height_m: float = Field(0.25, ge=0)  # design: the TCP height over the table that free-space moves cross at (above the tallest household objects, ~25 cm bottles), unless both ends are higher
    approach_speed_mps: float = Field(0.1, gt=0)  # design: peak TCP speed of the straight approach and retreat
    angular_speed_radps: float = Field(1.5, gt=0)  # design: peak TCP angular speed of free-space moves
    min_move_s: float = Field(0.3, ge=0)  # design: shortest free-space move (a near-zero move still gets a smooth profile)
    pregrasp_hold_s: float = Field(0.2, ge=0)  # design: settle at the pre-grasp pose
    close_s: float = Field(0.5, gt=0)  # design: gripper closing time at the grasp pose (a Franka hand closes 8 cm in ~0.5 s)
    open_s: float = Field(0.5, gt=0)  # design: gripper opening time at the release pose
    open_width: Literal["object", "stroke"] = "object"  # design: open to the object's measured extent + clearance, or always the full stroke
    gripper_clearance_m: float = Field(0.02, ge=0)  # design: open width = object extent along the closing axis + this
    gripper_stroke_m: float = Field(0.08, gt=0)  # Franka hand: 2 × 40 mm finger travel
    min_tcp_height_m: float = Field(0.005, ge=0)  # design: TCP steps are kept at least this far above the table plane ...
    keep_gripper_above_table: bool = True  # design: lift steps so the gripper's box clears the table (off: only the TCP's own minimum height)
    # the Franka hand as two boxes in the TCP frame, the extents of robosuite's panda_gripper.xml collision
    # geoms (tests/replay/test_gripper.py checks they hold them): the hand body, and the fingers, whose
    # outer faces sit finger_outer_m beyond the pad faces (half the commanded opening from the TCP)
    gripper_half_extent_m: tuple[float, float] = (0.032, 0.104)  # Franka hand body: half its depth (x) and width (y, the closing axis) [m]
    gripper_z_range_m: tuple[float, float] = (-0.119, -0.027)  # Franka hand body: from its back to where the fingers start (+z approach), TCP frame [m]
    finger_half_depth_m: float = Field(0.010, ge=0)  # Franka fingers: half their depth (x) [m]
    finger_outer_m: float = Field(0.026, ge=0)  # Franka fingers: outer face beyond the pad face along y [m]
    finger_z_range_m: tuple[float, float] = (-0.041, 0.013)  # Franka fingers: from the hand to the fingertips, TCP frame [m]
    min_gripper_height_m: float = Field(0.003, ge=0)  # design: ... and so is every corner of that box (replay: the hand body hit the table in 68 % of episodes)
    start_end: Literal["demo", "home"] = "home"  # design: episodes start and end at a robot home pose above the work area (a fixed robot start, as robot datasets have; replay: Panda 4 -> 27 of 240 verified, floating 41 -> 39), or where the person's hand did
    home_height_m: float = Field(0.3, gt=0)  # design: the home pose's TCP height above the table (pointing down)
    seed: int = 0  # design: order in which candidate combinations become episodes
    qa_picture: bool = True  # design: write diagnostics/<demo>/trajectories.png when the stage computes
