"""Per-grasp-candidate binding and the vacated-rest-place displacement V_t, on hand-made
images and cues (interactions.py), and release snapping to the place rest (decode.py)."""

import numpy as np
import pytest
from corpus_factory import orbit_camera

from howtransfer.contact.carry import WristPose, carried_object, continue_carries, place_arrival
from howtransfer.contact.config import ContactsConfig, ObjectCapsuleConfig, ObjectProposalsConfig
from howtransfer.contact.decode import refine_with_hand
from howtransfer.contact.interactions import (
    Interaction,
    candidate_spans,
    displaced_score,
    displacement,
    grasp_frame,
    grasp_hypotheses,
    last_rise_before_move,
    object_seen_at,
    place_ring,
    reference_frame,
    reference_mask,
    rest_spans,
)
from howtransfer.contact.pipeline import interaction_support
from howtransfer.contact.proposals import build_view_model, to_lab
from howtransfer.geometry import se3
from howtransfer.geometry.camera import CameraModel
from howtransfer.geometry.so3 import quat_from_rotvec

TABLE = (200, 170, 150)
OBJECT = (30, 90, 200)


def _scene(rng, obj_at=None, hand_at=None):
    """(60, 80, 3) uint8 table with noise, an object square at obj_at (x, y) and an
    occluder (a sleeve-coloured square) at hand_at."""
    img = np.clip(np.array(TABLE, float) + rng.normal(0, 2, (60, 80, 3)), 0, 255).astype(np.uint8)
    if obj_at is not None:
        x, y = obj_at
        img[y : y + 12, x : x + 12] = OBJECT
    if hand_at is not None:
        x, y = hand_at
        img[y : y + 16, x : x + 16] = (70, 50, 120)
    return img


@pytest.fixture
def vm():
    rng = np.random.default_rng(0)
    return build_view_model(_scene(rng), None, None, ObjectProposalsConfig(), 0.5)


def _place():
    m = np.zeros((60, 80), bool)
    m[20:32, 30:42] = True
    return m


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_moved_object_vacates_its_place_and_a_still_one_does_not(vm, seed):
    rng = np.random.default_rng(seed)
    pcfg = ObjectProposalsConfig()
    ref = to_lab(_scene(rng, obj_at=(30, 20)))
    no_actor = np.zeros((60, 80), bool)
    moved = displacement(vm, ref, _scene(rng, obj_at=(55, 40)), no_actor, _place(), pcfg, 0.25)
    still = displacement(vm, ref, _scene(rng, obj_at=(30, 20)), no_actor, _place(), pcfg, 0.25)
    assert moved > 0.9
    assert still < 0.05


def test_an_occluder_over_the_place_is_not_a_vacated_place(vm):
    """Something over the rest place changes its colour, but not to the table's: V stays
    low (a skin-toned table cannot tell skin from table: that is why V is only read where
    the hand is known, so its actor region excludes it); where the actor region covers the
    place it is not observed at all."""
    rng = np.random.default_rng(4)
    pcfg = ObjectProposalsConfig()
    ref = to_lab(_scene(rng, obj_at=(30, 20)))
    covered = _scene(rng, obj_at=(30, 20), hand_at=(28, 18))
    actor = np.zeros((60, 80), bool)
    assert displacement(vm, ref, covered, actor, _place(), pcfg, 0.25) < 0.2
    actor[10:40, 20:50] = True
    assert np.isnan(displacement(vm, ref, covered, actor, _place(), pcfg, 0.25))


def test_a_table_coloured_panel_in_front_of_the_place_is_not_a_vacated_place(vm):
    """A panel whose colour the table model takes for table (issue 14's stress corpus: a
    cardboard panel hides the hand from one view) covers the rest place and the table around
    it: without the ring test it reads as a vacated place; with it the place is not observed.
    A lifted object leaves the ring as it was, so it still reads as vacated."""
    rng = np.random.default_rng(5)
    pcfg = ObjectProposalsConfig()
    ref = to_lab(_scene(rng, obj_at=(30, 20)))
    panel = _scene(rng, obj_at=(30, 20))
    panel[10:45, 20:55] = (228, 170, 94)  # 34 Lab units from the table, inside its colour model
    none = np.zeros((60, 80), bool)
    ring = place_ring(_place())
    assert ring.any() and not (ring & _place()).any()
    assert displacement(vm, ref, panel, none, _place(), pcfg, 0.25) > 0.9  # the weakness the ring removes
    assert np.isnan(displacement(vm, ref, panel, none, _place(), pcfg, 0.25, ring, 0.5))
    moved = _scene(rng, obj_at=(55, 40))
    assert displacement(vm, ref, moved, none, _place(), pcfg, 0.25, ring, 0.5) > 0.9


def test_candidates_grasp_frame_and_reference_frame():
    fps, cfg = 30.0, ObjectCapsuleConfig()
    k = np.zeros(120)
    k[40:50] = np.linspace(0, 1, 10)  # closing over 1/3 s
    k[50:90] = 1.0
    k[90:95] = np.linspace(1, 0, 5)
    spans = candidate_spans(k, fps, cfg)
    assert len(spans) == 1 and spans[0][0] <= 45 <= spans[0][1]
    tg = grasp_frame(k, spans[0], fps, cfg)
    assert 46 <= tg <= 49  # 80 % of the rise
    # the hand covers the place from frame 30 on; before that only while unknown (frame 10)
    region = np.zeros((10, 10), bool)
    region[4:6, 4:6] = True
    actors = [np.zeros((10, 10), bool) for _ in range(120)]
    for t in list(range(30, 120)) + [25]:
        actors[t] = region.copy()
    known = np.ones(120, bool)
    known[25] = False  # unknown hand: its (empty) actor mask says nothing
    assert reference_frame(actors, known, region, before=spans[0][0]) == 29
    known[:] = True
    assert reference_frame(actors, known, region, before=spans[0][0]) == 29
    assert reference_frame(actors, known, region, before=spans[0][0], after=31) is None


def test_a_reclosure_inside_a_merged_episode_is_a_grasp_hypothesis():
    """A noisy κ opens the episode at the first frame (half-closed home pose) and dips below
    the entry level for less than the release gap before the real closure: the re-closure
    must be tried as a grasp, since nothing before frame 0 can be a reference."""
    fps, cfg = 30.0, ObjectCapsuleConfig()
    k = np.zeros(150)
    k[:6] = 0.7  # home pose looks closed
    k[6:14] = 0.35  # dip above the exit level: the hysteresis stays on
    k[14:20] = np.linspace(0.35, 1.0, 6)
    k[20:100] = 1.0
    spans = candidate_spans(k, fps, cfg)
    assert spans[0][0] == 0
    hyps = grasp_hypotheses(k, None, spans[0], fps, cfg)
    assert any(14 <= h <= 18 for h in hyps), hyps
    k[6:14] = 0.7  # no dip: only the κ rise
    assert not any(10 <= h <= 18 for h in grasp_hypotheses(k, None, candidate_spans(k, fps, cfg)[0], fps, cfg))


def test_rest_candidates_are_wrist_rests_at_the_table():
    """A grasp the closure cue misses still shows as the wrist dwelling with the fingertips
    at the table; a rest in the air (home pose above the table) is not a grasp candidate."""
    fps, cfg = 30.0, ObjectCapsuleConfig()
    speed = np.full(200, 0.4)
    speed[40:52] = 0.01  # at the table
    speed[120:140] = 0.01  # in the air
    tips = np.full(200, 0.05)
    tips[110:150] = 0.35
    assert rest_spans(speed, tips, fps, cfg) == [(40, 51)]
    speed[40:52:3] = 0.2  # a jittery wrist never rests
    assert rest_spans(speed, tips, fps, cfg) == []


def test_the_reference_mask_keeps_what_rests_and_drops_a_moving_hand_part(vm):
    """A finger the noisy hand hull misses looks like object foreground touching the object
    at the reference frame; it is elsewhere an earlier free-place frame, so it drops out of
    the mask (else the hand leaving would "vacate" it like a lifted object)."""
    rng = np.random.default_rng(5)
    pcfg = ObjectProposalsConfig()
    no_actor = np.zeros((60, 80), bool)
    ref = _scene(rng, obj_at=(30, 20))
    ref[20:32, 42:50] = (60, 60, 140)  # the missed finger, right of the object
    earlier = _scene(rng, obj_at=(30, 20), hand_at=(0, 40))  # the hand was elsewhere
    roi = np.ones((60, 80), bool)
    grasp_hull = np.zeros((60, 80), bool)
    grasp_hull[15:35, 25:55] = True
    center = np.array([40.0, 26.0])
    plain = reference_mask(vm, ref, no_actor, grasp_hull, roi, center, pcfg)
    stable = reference_mask(vm, ref, no_actor, grasp_hull, roi, center, pcfg, (earlier, no_actor))
    assert plain is not None and plain[20:32, 43:49].mean() > 0.5  # without the check the finger is "object"
    assert stable is not None and stable[20:32, 43:49].mean() < 0.1
    assert stable[22:30, 32:40].all()  # the object itself stays


def test_the_grasp_moves_to_the_last_rise_at_the_table_before_the_object_leaves():
    fps, cfg = 30.0, ObjectCapsuleConfig()
    k = np.zeros(150)
    k[30:40], k[40:50], k[50:56], k[56:120] = 1.0, 0.2, np.linspace(0.2, 1.0, 6), 1.0  # pre-shape, open, grasp
    k[90:95] = 0.2  # a blip while carrying
    disp = np.full(150, np.nan)
    disp[30:100] = 0.0
    disp[100:] = 1.0  # the place shows empty from frame 100
    tips = np.full(150, 0.03)
    tips[70:130] = 0.3  # lifted
    assert 53 <= last_rise_before_move(k, (30, 120), 31, disp, fps, cfg, tips) <= 56
    tips[:] = 0.03  # were the blip at the table, it would be the last rise
    assert last_rise_before_move(k, (30, 120), 31, disp, fps, cfg, tips) >= 94


def _interaction(span, tg, disp):
    return Interaction(span, tg, {}, {}, np.zeros(3), 0.03, 0.0, 0.0, disp, "")


def test_only_displaced_candidates_couple_the_object():
    cfg = ObjectCapsuleConfig()
    T = 100
    moved = np.full(T, np.nan)
    moved[20:40] = 0.9
    still = np.full(T, np.nan)
    still[60:80] = 0.0
    few = np.full(T, np.nan)
    few[85:87] = 1.0  # seen on fewer than displaced_min_frames frames
    its = [_interaction((15, 45), 18, moved), _interaction((55, 82), 58, still), _interaction((83, 95), 84, few)]
    assert displaced_score(its[0], cfg) == pytest.approx(0.9)
    assert displaced_score(its[2], cfg) == 0.0
    delta, coupled = interaction_support(its, T, cfg)
    assert coupled[18:46].all() and not coupled[:18].any() and not coupled[46:].any()
    assert delta[30] == pytest.approx(0.9) and delta[70] == 0.0


def test_release_snaps_to_the_place_rest_not_to_the_finger_opening():
    fps, cfg = 30.0, ContactsConfig()
    T = 150
    k = np.zeros(T)
    k[30:40] = np.linspace(0, 1, 10)
    k[40:110] = 1.0
    k[110:120] = np.linspace(1, 0, 10)  # fingers open from frame 110
    speed = np.full(T, 0.3)
    speed[95:112] = 0.0  # the hand rests at the place pose from 95, then retreats
    speed[36:44] = 0.0  # ... and at the grasp pose
    (s, e), = refine_with_hand([(35, 118)], k, speed, fps, cfg)
    assert abs(e - (95 + round(cfg.release_dwell_s * fps))) <= 1
    assert 36 <= s <= 44


def _lay_down_motion(T=150, seed=0):
    """A wrist that grasps a box (centroid 0.1 m in front of it, 0.06 m over the table) at
    frame 20, lifts it 0.15 m from frame 30, rolls 90° about the world x axis through the box centre, comes
    down so the box lies on its side (centroid 0.025 m over the table) at frame 100, then
    retreats upwards. Returns (wrist_pos, wrist_quat, box centroid (T, 3))."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)
    X0 = np.array([0.2, 0.0, 0.06]) + rng.uniform(-0.05, 0.05, 3) * [1, 1, 0]
    off = np.array([0.0, -0.1, 0.0])  # box centre in the wrist frame (wrist frame = world at the grasp)
    lift = np.interp(t, [30, 50, 80, 100], [0.0, 0.15, 0.15, 0.025 - 0.06])
    roll = np.interp(t, [50, 80], [0.0, np.pi / 2])
    box = X0 + np.stack([np.zeros(T), np.zeros(T), lift], 1)
    box[101:] = box[100]  # released at rest
    q = quat_from_rotvec(np.stack([roll, np.zeros(T), np.zeros(T)], 1))
    from howtransfer.geometry.so3 import quat_to_matrix

    R = quat_to_matrix(q)
    wrist = box - np.einsum("tij,j->ti", R, off)
    wrist[101:] = wrist[100] + np.stack([np.zeros(T - 101), np.zeros(T - 101), np.linspace(0, 0.1, T - 101)], 1)
    return wrist, q, box, X0


def test_carried_object_follows_the_wrist_from_the_attachment():
    cfg = ObjectCapsuleConfig()
    for seed in range(3):
        wrist, q, box, X0 = _lay_down_motion(seed=seed)
        T = len(wrist)
        disp = np.full(T, np.nan)
        disp[20:] = np.where(np.arange(20, T) >= 45, 1.0, 0.0)  # the box rises from 30; its place is seen vacated from 45
        it = Interaction((15, 100), 18, {}, {}, X0, 0.03, 0.0, 0.0, disp, "")  # t_g before the attachment
        rise, placed = carried_object([it], WristPose(wrist, q, [0, 0, 1]), 30.0, cfg)
        att = 18  # the wrist is lowest (at the grasp pose) from t_g until the lift
        assert np.isnan(rise[:att]).all() and np.isnan(rise[101:]).all()
        assert np.allclose(rise[att:101], box[att:101, 2] - X0[2], atol=1e-9)
        unmoved = Interaction((15, 100), 18, {}, {}, X0, 0.03, 0.0, 0.0, np.where(np.isfinite(disp), 0.0, np.nan), "")
        assert np.isnan(carried_object([unmoved], WristPose(wrist, q, [0, 0, 1]), 30.0, cfg)[0]).all()
        assert np.flatnonzero(placed).tolist() == [place_arrival(rise, att, 100, 30.0, cfg)]


def test_release_follows_the_object_set_down_while_the_fingers_stay_closed():
    """A laid-down box ends lower than it stood, and a noisy closure cue can stay high long
    after the hand let go: the release is where the carried object arrives on the table."""
    fps, cfg, ocfg = 30.0, ContactsConfig(), ObjectCapsuleConfig()
    wrist, q, box, X0 = _lay_down_motion()
    T = len(wrist)
    disp = np.full(T, np.nan)
    disp[20:] = 1.0
    rise, placed = carried_object([Interaction((15, 140), 20, {}, {}, X0, 0.03, 0.0, 0.0, disp, "")], WristPose(wrist, q, [0, 0, 1]), fps, ocfg)
    assert place_arrival(rise, 20, 140, fps, ocfg) in range(97, 101)
    k = np.zeros(T)
    k[14:20] = np.linspace(0, 1, 6)
    k[20:140] = 1.0  # never opens in the search window
    speed = np.linalg.norm(np.gradient(wrist, axis=0), axis=1) * fps
    (s, e), = refine_with_hand([(16, 139)], k, speed, fps, cfg, wrist[:, 2], placed)
    assert abs(e - (100 + round(cfg.place_dwell_s * fps))) <= 3
    flat = np.where(np.isfinite(rise), np.minimum(rise, 0.0), np.nan)  # slid on the table, never lifted
    assert place_arrival(flat, 20, 140, fps, ocfg) is None
    dip = rise.copy()
    dip[70:100] = np.interp(np.arange(70, 100), [70, 78, 86, 99], [0.15, 0.0, 0.15, 0.15])  # a tool touches the table and comes back up
    assert place_arrival(dip, 20, 99, fps, ocfg) is None


def test_a_carry_cut_off_mid_air_continues_to_where_the_object_is_set_down():
    """κ opens while the box is up (frames 60-75) and closes again for the set-down: one
    carry; had the box been set down in the gap, or the next episode moved another object,
    it stays two."""
    fps, cfg = 30.0, ObjectCapsuleConfig()
    wrist, q, box, X0 = _lay_down_motion()
    T = len(wrist)
    wp = WristPose(wrist, q, [0, 0, 1])
    disp = np.full(T, np.nan)
    disp[20:60] = 1.0
    first = Interaction((15, 59), 20, {}, {}, X0, 0.03, 0.0, 0.0, disp, "")
    second = Interaction((76, 130), 77, {}, {}, np.full(3, np.nan), np.nan, np.nan, np.inf, np.full(T, np.nan), "no_mask")
    joined = continue_carries([first, second], wp, fps, cfg)
    assert [it.span for it in joined] == [(15, 130)]
    rise, placed = carried_object(joined, wp, fps, cfg)
    assert np.flatnonzero(placed)[0] in range(97, 101)
    other = Interaction((76, 130), 80, {}, {}, X0 + [0.2, 0, 0], 0.03, 0.0, 0.0, np.where(np.arange(T) >= 80, 1.0, np.nan), "")
    assert len(continue_carries([first, other], wp, fps, cfg)) == 2
    wrist2 = wrist.copy()
    wrist2[40:] = wrist[20]  # the box is put back on its place at frame 40, before κ opens
    q2 = q.copy()
    q2[40:] = q[20]
    assert len(continue_carries([first, second], WristPose(wrist2, q2, [0, 0, 1]), fps, cfg)) == 2

    assert len(continue_carries([first, second], wp, fps, cfg, seen_at=lambda X, r, a, b: False)) == 2  # nothing rests there


def test_an_object_is_seen_where_it_was_set_down_once_the_hand_has_left(vm):
    """A top-down camera 1 m over the table (160 x 120 px; images at proposal scale 0.5);
    the object square is drawn where world point X projects."""
    pcfg = ObjectProposalsConfig()
    R = np.stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]], 1)
    cam = CameraModel("top", np.array([[100.0, 0, 80], [0, 100.0, 60], [0, 0, 1]]), np.zeros(5), se3.make(R, np.array([0, 0, 1.0])), (160, 120))
    X = np.array([0.1, -0.04, 0.0])
    ctr = cam.project(X.reshape(1, 3))[0] * pcfg.scale
    rng = np.random.default_rng(5)
    T = 10
    obj = (int(ctr[0]) - 6, int(ctr[1]) - 6)
    with_obj = [_scene(rng, obj_at=obj) for _ in range(T)]
    empty = [_scene(rng) for _ in range(T)]
    free = [np.zeros((60, 80), bool)] * T
    known = np.ones(T, bool)
    args = (known, X, 0.06, 2, T, pcfg)
    assert object_seen_at({"top": with_obj}, {"top": free}, {"top": vm}, {"top": cam}, *args)
    assert not object_seen_at({"top": empty}, {"top": free}, {"top": vm}, {"top": cam}, *args)
    hand = np.zeros((60, 80), bool)
    hand[10:50, 10:70] = True  # the hand never leaves the place: unobserved, not seen
    assert not object_seen_at({"top": with_obj}, {"top": [hand] * T}, {"top": vm}, {"top": cam}, *args)


def _cylinder_mask(cam, base, radius, height, scale):
    """The silhouette (bool, at ``scale``) of an upright cylinder standing on ``base`` (3,) [m]."""
    import cv2

    a = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)], axis=1)
    pts = np.concatenate([base + ring, base + ring + [0.0, 0.0, height]])
    uv = (cam.project(pts) + 0.5) * scale - 0.5
    m = np.zeros((int(480 * scale), int(640 * scale)), np.uint8)
    cv2.fillConvexPoly(m, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    return m.astype(bool)


RIGS = [((60, 30), (110, 55)), ((20, 45), (80, 62)), ((150, 28), (200, 40)), ((-30, 35), (30, 50))]  # (azimuth, elevation) per view [deg], the synthetic corpus's ranges


def _bind_cylinder(rig, base, radius, height, hand_over_lower=None):
    """bind_masks on an upright cylinder's two silhouettes; ``hand_over_lower`` (a fraction):
    in the second view a hand region covers that lower part of the object and the rows below
    it, and the reference mask leaves it out, as object_capsule's does."""
    from howtransfer.contact.interactions import bind_masks

    scale = ObjectProposalsConfig().scale
    cams = [orbit_camera(name, *v) for name, v in zip(("left", "right"), rig)]
    masks = [_cylinder_mask(c, np.asarray(base, float), radius, height, scale) for c in cams]
    hidden = [np.zeros_like(m) for m in masks]
    if hand_over_lower is not None:
        ys = np.flatnonzero(masks[1].any(axis=1))
        cut = int(round(ys[-1] - hand_over_lower * (ys[-1] - ys[0])))
        hidden[1][cut:, :] = True
        masks[1] &= ~hidden[1]
    return bind_masks(cams, masks, scale, np.array([0.0, 0.0, 1.0]), 0.0, ObjectCapsuleConfig(), hidden)


@pytest.mark.parametrize("rig", RIGS)
def test_a_tall_object_standing_on_the_table_binds(rig):
    """A 20 cm bottle (3 cm radius) standing on the table: its masks' centroid sits ~11 cm
    up and its equivalent-disc radius is ~6 cm, so centroid − radius (the old rest test)
    put it 4.5–5.7 cm over the table and rejected it as not_on_table. Its lowest point is
    at the table, within the less steep view's reach past its bottom (radius × tan elevation)."""
    mb = _bind_cylinder(rig, [0.02, -0.01, 0.0], 0.03, 0.20)
    assert mb.reason == ""
    assert -0.03 * np.tan(np.deg2rad(min(e for _, e in rig))) - 0.005 <= mb.clearance_m <= 0.005


@pytest.mark.parametrize("rig", RIGS)
@pytest.mark.parametrize(("radius", "height", "lift"), [(0.04, 0.094, 0.10), (0.03, 0.20, 0.08)], ids=["mug_10cm_up", "bottle_8cm_up"])
def test_an_object_held_in_the_air_is_not_on_the_table(rig, radius, height, lift):
    """A mug held 10 cm above the table, a tall bottle 8 cm above it: their lowest points
    float more than rest_margin_m (4 cm) up, whatever their height."""
    mb = _bind_cylinder(rig, [0.0, 0.01, lift], radius, height)
    assert mb.reason == "not_on_table"
    assert mb.clearance_m > ObjectCapsuleConfig().rest_margin_m


@pytest.mark.parametrize("rig", RIGS)
def test_a_tall_object_whose_lower_part_the_hand_hides_in_one_view_binds(rig):
    """The hand covers the bottle's lower 40 % in one view at the reference frame (s0007 and
    s0019 of the benchmark): that view's mask ends 8 cm over the table, where the hand region
    begins, so it does not bound the object's bottom; the other view sees it reach the table.
    The truncated mask's centroid sits high, so the triangulated centroid does too (2–2.5 cm
    here); the centroid comes from the view that sees the whole object, at its mid-height."""
    mb = _bind_cylinder(rig, [0.02, -0.01, 0.0], 0.03, 0.20, hand_over_lower=0.4)
    assert mb.reason == ""
    assert mb.clearance_m <= 0.005
    assert abs(mb.centroid_world[2] - 0.10) < 0.012
    assert np.linalg.norm(mb.centroid_world[:2] - [0.02, -0.01]) < 0.025

