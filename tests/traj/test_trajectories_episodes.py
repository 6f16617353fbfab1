"""The trajectories and episodes stages' pure runs on crafted segments: LTE refinement and
augmentation properties (App. D), the plan's geometry (pre-grasp 8 cm behind along +z, never
below the table, free-space speed limit) and the reason codes of incomplete input."""

from __future__ import annotations

import numpy as np
import pytest

from howtransfer.geometry import se3, so3
from howtransfer.geometry.so3 import quat_from_matrix, quat_to_matrix
from howtransfer.traj import episodes as E
from howtransfer.traj import lte
from howtransfer.traj import trajectories as TR
from howtransfer.traj.config import EpisodesConfig, TrajectoriesConfig

FPS = 30.0
UP = np.array([0.0, 0.0, 1.0])  # the table plane z = 0


def _grasp_track(rng, onset=20, n=60, lift=0.15, mode=0):
    """A pick: the TCP starts 4 cm above the table, closing axis world x, approach world −z
    (top grasp), rises by ``lift`` and moves sideways, with a little noise in the path."""
    s = np.linspace(0, 1, n)
    pos = np.c_[0.3 * s, 0.05 * np.sin(np.pi * s), 0.04 + lift * np.sin(np.pi * s)] + rng.normal(0, 1e-4, (n, 3))
    R = np.stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]], axis=1)  # columns x, y (closing), z (approach)
    q = np.tile(quat_from_matrix(R), (n, 1))
    return TR.GraspTrack(mode, 5, np.arange(onset, onset + n), pos, q)


def _box_cloud(centre, half, n=800, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(np.asarray(centre) - half, np.asarray(centre) + half, (n, 3))


def _inputs(rng, offset=(0.012, 0.0, 0.0), clearance=None, modes=1):
    g = [_grasp_track(rng, mode=m) for m in range(modes)]
    centre = g[0].position_m[0] + np.asarray(offset)
    cloud = TR.ObjectCloud(20, centre, _box_cloud(centre, [0.02, 0.015, 0.02]))
    elsewhere = TR.ObjectCloud(-1, centre + [0.0, 0.3, 0.0], _box_cloud(centre + [0.0, 0.3, 0.0], 0.02))
    seg = TR.SegmentGrasps(0, 20, 79, tuple(g))
    return TR.TrajectoriesInputs((seg,), (elsewhere, cloud), np.zeros((0, 3)) if clearance is None else clearance, UP, 0.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("refine_end", ["carried", "fixed"])
def test_refinement_moves_the_onset_by_delta_bar_and_the_end_as_configured(seed, refine_end):
    rng = np.random.default_rng(seed)
    off = rng.uniform(-0.015, 0.015)
    inputs = _inputs(rng, offset=(off, 0.0, 0.0))
    res = TR.run(inputs, TrajectoriesConfig(refine_end=refine_end))
    base = next(c for c in res.candidates if c.kind == TR.BASE)
    ref = next(c for c in res.candidates if c.kind == TR.REFINED)
    d = np.array(res.segments[0].delta_bar_m)
    assert abs(d[0] - off) < 0.004 and np.abs(d[1:]).max() < 1e-9  # the box centre along the closing axis (x)
    assert np.linalg.norm(ref.position_m[0] - (base.position_m[0] + d)) < 0.001  # onset moved by δ̄ within 1 mm
    # carried: the grasp keeps its place on the object to the release (orientation constant here: + δ̄);
    # fixed (App. D as written): the segment end stays where propagation put it
    end = base.position_m[-1] + (d if refine_end == "carried" else 0.0)
    assert np.linalg.norm(ref.position_m[-1] - end) < 0.001
    np.testing.assert_allclose(ref.quat_xyzw, base.quat_xyzw)  # orientations from propagation
    assert abs(ref.object_width_m - 0.04) < 0.004  # the box is 4 cm wide along the closing axis


@pytest.mark.parametrize("turn_deg", [45.0, 90.0, -120.0])
def test_a_carried_correction_turns_with_the_gripper_so_the_object_ends_where_the_demo_sets_it_down(turn_deg):
    """The wrist turns the grasped object about the vertical while carrying it: the object's pose in
    the gripper at the onset is kept, so every refined frame is the base frame plus δ̄ turned by
    R_t R_onsetᵀ (a held end would leave the object δ̄ away from where the demo puts it)."""
    rng = np.random.default_rng(7)
    g = _grasp_track(rng)
    ang = np.radians(turn_deg) * np.linspace(0, 1, len(g.frames))
    Rz = np.stack([np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) for a in ang])
    R = Rz @ quat_to_matrix(g.quat_xyzw[0])
    g = TR.GraspTrack(0, 5, g.frames, g.position_m, quat_from_matrix(R))
    centre = g.position_m[0] + [0.01, 0.0, 0.0]
    inputs = TR.TrajectoriesInputs((TR.SegmentGrasps(0, 20, 79, (g,)),),
                                   (TR.ObjectCloud(20, centre, _box_cloud(centre, [0.02, 0.015, 0.02])),),
                                   np.zeros((0, 3)), UP, 0.0)
    res = TR.run(inputs, TrajectoriesConfig(augment=False))
    ref = next(c for c in res.candidates if c.kind == TR.REFINED)
    d = np.array(res.segments[0].delta_bar_m)
    want = g.position_m[-1] + R[-1] @ R[0].T @ d
    assert np.linalg.norm(ref.position_m[-1] - want) < 0.001
    rigid = g.position_m + np.einsum("tij,kj,k->ti", R, R[0], d)  # every frame, not only the ends
    assert np.linalg.norm(ref.position_m - rigid, axis=1).max() < 0.001
    fixed = next(c for c in TR.run(inputs, TrajectoriesConfig(augment=False, refine_end="fixed")).candidates if c.kind == TR.REFINED)
    assert np.linalg.norm(fixed.position_m[-1] - want) > 0.008  # the paper's held end misses by ~|δ̄|


def test_augmented_variants_keep_both_ends_and_the_shape():
    res = TR.run(_inputs(np.random.default_rng(3)), TrajectoriesConfig())
    ref = next(c for c in res.candidates if c.kind == TR.REFINED)
    augs = [c for c in res.candidates if c.kind == TR.AUGMENTED]
    assert len(augs) == 5 and res.segments[0].to_json()["augmentations_accepted"] == 5
    L = lte.laplacian(len(ref.position_m))
    D = np.linalg.norm(ref.position_m[-1] - ref.position_m[1])
    for a in augs:
        assert np.linalg.norm(a.position_m[0] - ref.position_m[0]) < 0.001
        assert np.linalg.norm(a.position_m[-1] - ref.position_m[-1]) < 0.001
        mid = np.linalg.norm(a.position_m[len(a.position_m) // 2] - ref.position_m[len(ref.position_m) // 2])
        assert 0.1 * D < mid < 0.3 * D  # the centre moved by r ∈ [0.15 D, 0.25 D] (LTE pulls it almost there)
        resid = np.linalg.norm(L @ a.position_m - L @ ref.position_m, axis=1).max()
        assert resid < 0.002  # a smooth deformation: second differences barely change


def test_same_input_gives_the_same_variants_and_the_seed_changes_them():
    a = TR.run(_inputs(np.random.default_rng(4)), TrajectoriesConfig())
    b = TR.run(_inputs(np.random.default_rng(4)), TrajectoriesConfig())
    c = TR.run(_inputs(np.random.default_rng(4)), TrajectoriesConfig(seed=1))
    pa_ = [x.position_m for x in a.candidates if x.kind == TR.AUGMENTED]
    assert all(np.array_equal(x, y.position_m) for x, y in zip(pa_, [x for x in b.candidates if x.kind == TR.AUGMENTED]))
    assert not np.allclose(pa_[0], [x.position_m for x in c.candidates if x.kind == TR.AUGMENTED][0])


def test_clearance_check_rejects_variants_through_an_obstacle():
    rng = np.random.default_rng(5)
    free = TR.run(_inputs(rng), TrajectoriesConfig())
    ref = next(c for c in free.candidates if c.kind == TR.REFINED)
    mid = ref.position_m[len(ref.position_m) // 2]
    wall = _box_cloud(mid, [0.08, 0.08, 0.08], n=4000, seed=1)  # a dense obstacle around the whole middle
    res = TR.run(_inputs(np.random.default_rng(5), clearance=wall), TrajectoriesConfig())
    rep = res.segments[0].to_json()
    assert rep["augmentations_accepted"] == 0 and rep["augmentations_rejected"] == TrajectoriesConfig().aug_tries
    assert min(rep["clearance_counts"]) > TrajectoriesConfig().clearance_max_points
    assert not [c for c in res.candidates if c.kind == TR.AUGMENTED]


def test_incomplete_segments_get_reasons_and_the_others_go_on():
    rng = np.random.default_rng(6)
    ok = _inputs(rng)
    no_grasp = TR.SegmentGrasps(1, 100, 140, ())
    res = TR.run(TR.TrajectoriesInputs((ok.segments[0], no_grasp), ok.object_clouds, ok.clearance_cloud_m, UP, 0.0), TrajectoriesConfig())
    assert [s.reason for s in res.segments] == ["", TR.NO_GRASP]
    assert res.segments[0].object_grasp_frame == 20  # the cloud at the grasp, not the one 30 cm away
    for clouds in ((), ok.object_clouds[:1]):  # no cloud at all; only a cloud of another object, far away
        empty = TR.run(TR.TrajectoriesInputs(ok.segments, clouds, np.zeros((0, 3)), UP, 0.0), TrajectoriesConfig())
        assert empty.segments[0].reason == TR.NO_OBJECT_CLOUD and empty.segments[0].delta_bar_m is None
        kinds = {c.kind for c in empty.candidates}
        assert TR.BASE in kinds and TR.REFINED not in kinds  # the base trajectory is kept


def _episodes(rng, n_segments=2, cfg=None, modes=2, moving_wrist=False):
    cands, segs = [], []
    T = 40 + 90 * n_segments
    for k in range(n_segments):
        onset = 20 + 90 * k
        centre = _grasp_track(rng, onset=onset).position_m[0]
        tr = TR.run(TR.TrajectoriesInputs((TR.SegmentGrasps(k, onset, onset + 59, tuple(
            _grasp_track(rng, onset=onset, mode=m) for m in range(modes))),),
            (TR.ObjectCloud(onset, centre, _box_cloud(centre, 0.015)),), np.zeros((0, 3)), UP, 0.0), TrajectoriesConfig())
        cands += [TR.Candidate(k, c.mode, c.variant, c.kind, c.frames, c.position_m + [0.4 * k, 0, 0], c.quat_xyzw,
                               c.object_width_m) for c in tr.candidates]
        segs.append((k, onset, onset + 59))
    Tw = np.tile(np.eye(4), (T, 1, 1))
    Tw[:, :3, 3] = [0.1, -0.3, 0.2]
    if moving_wrist:  # the hand comes from the side and leaves upwards, turning about z
        Tw[:, :3, 3] = np.c_[np.linspace(-0.2, 0.3, T), np.linspace(-0.3, 0.1, T), np.linspace(0.1, 0.3, T)]
        Tw[:, :3, :3] = [quat_to_matrix(np.r_[0, 0, np.sin(a / 2), np.cos(a / 2)]) for a in np.linspace(0, 1.0, T)]
    inputs = E.EpisodesInputs(FPS, tuple(segs), tuple(cands), Tw, np.array([0.0, 0.0, 1.0]), 0.0)
    return inputs, E.run(inputs, cfg or EpisodesConfig())


def test_every_pregrasp_is_8cm_behind_the_segment_start_along_the_approach_axis():
    inputs, res = _episodes(np.random.default_rng(7))
    assert len(res.episodes) == EpisodesConfig().max_per_demo
    for ep in res.episodes:
        for k in (0, 1):
            contact = np.flatnonzero((ep.segment == k) & (np.array(ep.phase) == E.CLOSE))
            pre = np.flatnonzero((ep.segment == k) & (np.array(ep.phase) == E.PREGRASP))
            start_p, start_q = ep.position_m[contact[0]], ep.quat_xyzw[contact[0]]
            z = quat_to_matrix(start_q)[:, 2]
            for i in pre:
                assert np.linalg.norm(ep.position_m[i] - (start_p - 0.08 * z)) < 0.001
            assert np.array(ep.phase)[pre[0] - 1] == E.TRANSIT and np.array(ep.phase)[pre[-1] + 1] == E.APPROACH


def test_no_step_below_the_table_and_free_space_moves_respect_the_speed_limit():
    cfg = EpisodesConfig(transit_speed_mps=0.3, approach_speed_mps=0.05)
    inputs, res = _episodes(np.random.default_rng(8), cfg=cfg)
    for ep in res.episodes:
        assert (ep.position_m[:, 2] >= cfg.min_tcp_height_m - 1e-9).all()
        v = np.linalg.norm(np.diff(ep.position_m, axis=0), axis=1) * ep.rate_hz
        ph = np.array(ep.phase)[1:]
        assert v[ph == E.TRANSIT].max() <= cfg.transit_speed_mps * 1.001
        assert v[(ph == E.APPROACH) | (ph == E.RETREAT)].max() <= cfg.approach_speed_mps * 1.001
        assert set(ph) == set(E.PHASES)
        np.testing.assert_allclose(np.linalg.norm(ep.quat_xyzw, axis=1), 1.0, atol=1e-9)


def test_the_gripper_body_is_kept_over_the_table_not_only_its_tcp():
    """A side grasp whose TCP is 2 cm over the table with the closing axis vertical would sweep
    the 21 cm wide hand through the table: the step is lifted until the box clears it."""
    cfg = EpisodesConfig()
    R = np.stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], axis=1)  # closing axis = world z
    q = quat_from_matrix(R)
    h = E.lowest_corner_height(np.array([[0.0, 0.0, 0.02]]), q[None], np.array([0.0, 0.0, 1.0]), 0.0, cfg)
    assert h[0] == pytest.approx(0.02 - cfg.gripper_half_extent_m[1])
    top = quat_from_matrix(np.stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]], axis=1))
    h2 = E.lowest_corner_height(np.array([[0.0, 0.0, 0.02]]), top[None], np.array([0.0, 0.0, 1.0]), 0.0, cfg)
    assert h2[0] == pytest.approx(0.02 - cfg.finger_z_range_m[1])  # top-down: the fingertips are lowest


def test_a_tcp_below_the_table_is_lifted_to_the_minimum_height():
    rng = np.random.default_rng(9)
    inputs, _ = _episodes(rng, n_segments=1)
    low = tuple(TR.Candidate(c.segment, c.mode, c.variant, c.kind, c.frames, c.position_m - [0, 0, 0.06], c.quat_xyzw,
                             c.object_width_m) for c in inputs.candidates)
    res = E.run(E.EpisodesInputs(FPS, inputs.segments, low, inputs.T_world_wrist_seq, inputs.table_normal, 0.0),
                EpisodesConfig())
    assert res.episodes[0].clamped_steps > 0
    assert res.episodes[0].position_m[:, 2].min() >= EpisodesConfig().min_tcp_height_m - 1e-9
    ep = res.episodes[0]
    low = E.lowest_corner_height(ep.position_m, ep.quat_xyzw, np.array([0.0, 0.0, 1.0]), 0.0, EpisodesConfig())
    assert low.min() >= EpisodesConfig().min_gripper_height_m - 1e-9


def test_episodes_enumerate_distinct_combinations_spread_over_segments():
    inputs, res = _episodes(np.random.default_rng(10))
    choices = [ep.choice for ep in res.episodes]
    assert len(set(choices)) == len(choices)
    first = choices[0]
    assert all(kind == TR.REFINED and mode == 0 for _, mode, _, kind in first)  # every segment's best candidate first
    varied = {k for ch in choices[1:4] for k, (a, b) in enumerate(zip(ch, first)) if a != b}
    assert varied == {0, 1}  # the first variations touch both segments
    _, again = _episodes(np.random.default_rng(10))
    assert [ep.choice for ep in again.episodes] == choices
    assert E.combinations([3, 1, 4], 100, 0) == sorted(set(E.combinations([3, 1, 4], 100, 0)), key=E.combinations([3, 1, 4], 100, 0).index)
    assert len(E.combinations([3, 1, 4], 100, 0)) == 12


def test_gripper_command_opens_to_the_object_width_plus_clearance_and_closes_in_contact():
    cfg = EpisodesConfig()
    inputs, res = _episodes(np.random.default_rng(11), n_segments=1)
    ep = res.episodes[0]
    ph = np.array(ep.phase)
    c = next(c for c in inputs.candidates if c.kind == TR.REFINED)
    assert abs(ep.gripper_m[ph == E.APPROACH][0] - min(c.object_width_m + cfg.gripper_clearance_m, cfg.gripper_stroke_m)) < 1e-9
    assert (ep.gripper_m[ph == E.CONTACT] == 0).all()
    assert ep.gripper_m[np.flatnonzero(ph == E.CLOSE)[-1]] == 0.0


def test_no_segments_and_no_trajectories_are_reasons_not_errors():
    rng = np.random.default_rng(12)
    inputs, _ = _episodes(rng, n_segments=1)
    none = E.run(E.EpisodesInputs(FPS, (), (), inputs.T_world_wrist_seq, inputs.table_normal, 0.0), EpisodesConfig())
    assert none.episodes == () and none.reason == E.NO_SEGMENTS
    empty = E.run(E.EpisodesInputs(FPS, inputs.segments, (), inputs.T_world_wrist_seq, inputs.table_normal, 0.0), EpisodesConfig())
    assert empty.episodes == () and empty.reason == E.NO_TRAJECTORIES and empty.left_out == (0,)


def test_control_rate_resamples_the_segment_and_keeps_its_ends():
    inputs, _ = _episodes(np.random.default_rng(13), n_segments=1)
    res = E.run(inputs, EpisodesConfig(control_hz=10.0))
    ep = res.episodes[0]
    c = next(c for c in inputs.candidates if c.kind == TR.REFINED)
    contact = ep.position_m[np.array(ep.phase) == E.CONTACT]
    assert abs(len(contact) - (len(c.frames) - 1) / FPS * 10) <= 1.5
    np.testing.assert_allclose(contact[-1], c.position_m[-1], atol=1e-9)
    assert ep.rate_hz == 10.0 and np.allclose(np.diff(ep.time_s), 0.1)


def test_with_start_end_demo_start_and_end_follow_the_demonstrated_wrist():
    inputs, res = _episodes(np.random.default_rng(14), n_segments=1, moving_wrist=True, cfg=EpisodesConfig(start_end="demo"))
    ep = res.episodes[0]
    c = next(c for c in inputs.candidates if (c.mode, c.variant) == ep.choice[0][1:3])
    Tw = inputs.T_world_wrist_seq
    start = Tw[0] @ se3.inverse(Tw[c.frames[0]]) @ se3.from_pos_quat(c.position_m[0], c.quat_xyzw[0])
    end = Tw[-1] @ se3.inverse(Tw[c.frames[-1]]) @ se3.from_pos_quat(c.position_m[-1], c.quat_xyzw[-1])
    for got, want in ((ep.position_m[0], start[:3, 3]), (ep.position_m[-1], end[:3, 3])):
        np.testing.assert_allclose(got[:2], want[:2], atol=1e-9)  # where the hand was, on the table plane ...
        assert want[2] - 1e-9 <= got[2] <= max(want[2], 0.02)  # ... lifted at most to keep the gripper over the table
    assert np.linalg.norm(ep.position_m[0] - c.position_m[0]) > 0.05  # the start is where the hand was, not the grasp


def test_a_coarse_cloud_off_the_jaws_still_corrects_along_the_closing_axis():
    """A capsule sphere 5 cm below the fingertips has no point between the jaws; its centre,
    1 cm along the closing axis (world x here), is still where the object is along it."""
    g = _grasp_track(np.random.default_rng(15))
    centre = g.position_m[0] + [0.01, 0.0, -0.05]
    sphere = centre + 0.03 * np.random.default_rng(0).normal(size=(500, 3)) / np.sqrt(3)
    res = TR.run(TR.TrajectoriesInputs((TR.SegmentGrasps(0, 20, 79, (g,)),), (TR.ObjectCloud(20, centre, sphere),),
                                       np.zeros((0, 3)), UP, -0.1), TrajectoriesConfig(jaw_radial_m=0.005))  # the sphere's centre over the table
    rep = res.segments[0]
    assert rep.correction == ("centre",) and rep.reason == ""
    # 1 cm along the closing axis, and 5 cm down the approach axis (the top grasp's −z) to the centre's depth
    np.testing.assert_allclose(rep.delta_bar_m, [0.01, 0.0, -0.05], atol=1e-9)


def test_a_side_pinch_closing_top_to_bottom_is_turned_level_about_its_approach_axis():
    """A hand approaching sideways (+x) and pinching top-to-bottom (closing axis world z): the
    gripper is turned about x so the jaws close horizontally; the TCP stays, the turn is the
    same at every frame (still rigid with the wrist)."""
    n = 40
    R = np.stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], axis=1)  # x, y = world z (closing), z = world x
    yaw = np.linspace(0, 0.5, n)  # the wrist turns about world z while carrying
    Rt = np.stack([np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ R for a in yaw])
    g = TR.GraspTrack(0, 4, np.arange(n), np.tile([0.3, 0.0, 0.05], (n, 1)), quat_from_matrix(Rt))
    lev = TR.level_closing_axis(g, UP)
    R0, R1 = quat_to_matrix(lev.quat_xyzw[0]), quat_to_matrix(lev.quat_xyzw[-1])
    assert abs(R0[:, 1] @ UP) < 1e-9 and abs(R1[:, 1] @ UP) < 1e-9  # closing axis level, first and last frame
    np.testing.assert_allclose(R0[:, 2], R[:, 2], atol=1e-9)  # the approach is kept
    rel0 = quat_to_matrix(g.quat_xyzw[0]).T @ R0
    rel1 = quat_to_matrix(g.quat_xyzw[-1]).T @ R1
    np.testing.assert_allclose(rel0, rel1, atol=1e-9)  # one turn in the gripper frame for every frame
    np.testing.assert_array_equal(lev.position_m, g.position_m)


def _side_grasp_track(elevation_deg: float, n: int = 40, height_m: float = 0.04):
    """A side grasp of a mug (TCP ``height_m`` over the table at x = 0.3, closing axis world y) whose
    approach axis is ``elevation_deg`` above level (positive: the wrist lower than the fingertips,
    the hand comes from under the grasp point), then carried 10 cm up and 20 cm along x."""
    e = np.radians(elevation_deg)
    z = np.array([np.cos(e), 0.0, np.sin(e)])
    y = np.array([0.0, 1.0, 0.0])
    R = np.stack([np.cross(y, z), y, z], axis=1)
    s = np.linspace(0, 1, n)
    pos = np.c_[0.3 + 0.2 * s, np.zeros(n), height_m + 0.1 * np.sin(np.pi * s / 2)]
    return TR.GraspTrack(0, 4, np.arange(n), pos, np.tile(quat_from_matrix(R), (n, 1)))


@pytest.mark.parametrize("elevation_deg", [17.0, 40.0, 89.0])
def test_an_approach_from_below_is_pitched_about_the_closing_line_to_point_down(elevation_deg):
    """s0041's second grasp came 17° upward (its pre-grasp 8 cm back lies 2.3 cm lower, towards
    the table; 0 of 10 episodes verified): the mode is pitched about its closing line through the
    TCP until its approach points upward_approach_below_deg down; the TCP, the closing axis and
    the object it carries (rigidly from the onset) stay as they were."""
    cfg = TrajectoriesConfig()
    g = _side_grasp_track(elevation_deg)
    t, deg = TR.pitch_upward_approach(g, UP, 0.0, cfg.upward_approach_below_deg, cfg.table_turn_step_deg)
    R0, R1 = quat_to_matrix(g.quat_xyzw[0]), quat_to_matrix(t.quat_xyzw[0])
    assert R1[:, 2] @ UP == pytest.approx(-np.sin(np.radians(cfg.upward_approach_below_deg)), abs=1e-9)
    assert abs(deg) == pytest.approx(elevation_deg + cfg.upward_approach_below_deg, abs=1e-6)  # the smaller turn
    np.testing.assert_allclose(R1[:, 1], R0[:, 1], atol=1e-9)
    np.testing.assert_allclose(t.position_m[0], g.position_m[0], atol=1e-12)
    T = lambda trk, i: se3.make(quat_to_matrix(trk.quat_xyzw[i]), trk.position_m[i])  # noqa: E731
    mug = se3.make(np.eye(3), [0.33, 0.0, 0.045])
    for i in range(len(g.frames)):
        np.testing.assert_allclose(T(t, i) @ se3.inverse(T(t, 0)) @ mug, T(g, i) @ se3.inverse(T(g, 0)) @ mug, atol=1e-9)
    # and run() applies it (the refined trajectory's onset approaches downward), unless switched off
    seg = TR.SegmentGrasps(0, 0, len(g.frames) - 1, (g,))
    inputs = TR.TrajectoriesInputs((seg,), (), np.zeros((0, 3)), UP, 0.0)
    on = TR.run(inputs, TrajectoriesConfig(augment=False, table_turn=False)).candidates[0]
    off = TR.run(inputs, TrajectoriesConfig(augment=False, table_turn=False, pitch_upward_approach=False)).candidates[0]
    assert quat_to_matrix(on.quat_xyzw[0])[:, 2] @ UP < 0.0
    assert quat_to_matrix(off.quat_xyzw[0])[:, 2] @ UP == pytest.approx(np.sin(np.radians(elevation_deg)))


@pytest.mark.parametrize("elevation_deg", [0.0, -10.0, -60.0])
def test_a_level_or_downward_approach_keeps_the_demonstrated_grasp(elevation_deg):
    g = _side_grasp_track(elevation_deg)
    t, deg = TR.pitch_upward_approach(g, UP, 0.0, 15.0, 15.0)
    assert t is g and deg == 0.0


def test_an_approach_from_below_low_over_the_table_is_pitched_to_straight_down():
    """The make-demo eraser (1.6 cm tall): the hand reached it 20° upward with the TCP 8 mm over the
    table. Pitched to 15° down, the 6 cm deep hand body would go 2 cm into the table (lift, the
    pads off the object); from straight above it needs none, so that is the pitch chosen."""
    g = _side_grasp_track(20.0, height_m=0.008)
    t, deg = TR.pitch_upward_approach(g, UP, 0.0, 15.0, 15.0)
    assert quat_to_matrix(t.quat_xyzw[0])[:, 2] @ UP == pytest.approx(-1.0, abs=1e-9)
    y0 = quat_to_matrix(g.quat_xyzw[0])[:, 1]
    shallow = [TR.turned(g, g.position_m[0], y0, np.radians(d)) for d in (-35.0, 35.0)]
    shallow = min(shallow, key=lambda k: abs(quat_to_matrix(k.quat_xyzw[0])[:, 2] @ UP + np.sin(np.radians(15.0))))
    assert quat_to_matrix(shallow.quat_xyzw[0])[:, 2] @ UP == pytest.approx(-np.sin(np.radians(15.0)), abs=1e-9)
    assert TR.gripper_lift_needed(shallow, UP, 0.0) > 0.01 > TR.gripper_lift_needed(t, UP, 0.0)


def test_a_tcp_far_past_the_solids_centre_is_brought_back_onto_it():
    """s0008 regrasp: the propagated TCP ended 6.7 cm past the centre of the replay's solid along
    the approach axis; the onset correction brings it back (up to the 8 cm pre-grasp distance), not
    5 cm of it (the pads 1.7 cm off the centre pushed the 7.5 cm model as they closed)."""
    rng = np.random.default_rng(3)
    g = _grasp_track(rng)  # approach world −z
    x0 = g.position_m[0]
    centre = x0 + np.array([0.0, 0.0, 0.067])  # 6.7 cm back up the approach axis
    shape = TR.ObjectShape("cylinder", (0.0375, 0.0225), centre, np.eye(3))
    cloud = TR.ObjectCloud(20, centre, shape.surface_points(), shape)
    delta, width, how = TR.onset_correction(g, cloud, TrajectoriesConfig())
    assert how == "solid"
    np.testing.assert_allclose(x0 + delta, centre, atol=1e-3)
    short, _, _ = TR.onset_correction(g, cloud, TrajectoriesConfig(approach_max_m=0.05))
    assert np.linalg.norm(x0 + short - centre) == pytest.approx(0.017, abs=1e-3)


def test_per_mode_correction_centres_every_mode_on_the_object_the_mean_only_on_average():
    """Two modes 2 cm apart along the closing axis: App. D's δ̄ (their mean) leaves each 1 cm off the
    object's centre; correction=per_mode moves each onto it."""
    rng = np.random.default_rng(11)
    a, b = _grasp_track(rng, mode=0), _grasp_track(rng, mode=1)
    b = TR.GraspTrack(1, 5, b.frames, b.position_m + [0.02, 0.0, 0.0], b.quat_xyzw)
    centre = a.position_m[0] + [0.01, 0.0, 0.0]
    inputs = TR.TrajectoriesInputs((TR.SegmentGrasps(0, 20, 79, (a, b)),),
                                   (TR.ObjectCloud(20, centre, _box_cloud(centre, [0.02, 0.015, 0.02])),),
                                   np.zeros((0, 3)), UP, 0.0)
    for how, off in (("mean", 0.01), ("per_mode", 0.0)):
        res = TR.run(inputs, TrajectoriesConfig(augment=False, approach_correction=False, correction=how))
        for c in (c for c in res.candidates if c.kind == TR.REFINED):
            miss = abs((c.position_m[0] - centre)[0])  # closing axis = world x
            assert abs(miss - off) < 0.003, (how, c.mode, miss)


@pytest.mark.parametrize("width, how, want", [(0.03, "object", 0.05), (0.07, "object", 0.08), (float("nan"), "object", 0.08),
                                              (0.03, "stroke", 0.08)])
def test_the_open_width_is_the_objects_extent_plus_clearance_within_the_stroke_or_the_stroke(width, how, want):
    c = TR.Candidate(0, 0, 1, TR.REFINED, np.arange(3), np.zeros((3, 3)), np.tile([0, 0, 0, 1.0], (3, 1)), width)
    assert E.open_width(c, EpisodesConfig(open_width=how)) == pytest.approx(want)


def test_episodes_from_home_start_and_end_above_the_work_area_pointing_down():
    from howtransfer.traj.episodes import EpisodesInputs

    rng = np.random.default_rng(21)
    g = _grasp_track(rng)
    c = TR.Candidate(0, 0, 1, TR.REFINED, g.frames, g.position_m, g.quat_xyzw, 0.04)
    Tw = np.full((120, 4, 4), np.nan)
    Tw[g.frames] = se3.make(quat_to_matrix(g.quat_xyzw), g.position_m)
    inputs = EpisodesInputs(FPS, ((0, 20, 79),), (c,), Tw, UP, 0.0)
    demo = E.plan_episode(0, [c], inputs, EpisodesConfig(start_end="demo"))
    home = E.plan_episode(0, [c], inputs, EpisodesConfig(start_end="home", home_height_m=0.3))
    for k in (0, -1):
        assert home.position_m[k][2] == pytest.approx(0.3)
        np.testing.assert_allclose(quat_to_matrix(home.quat_xyzw[k])[:, 2], [0.0, 0.0, -1.0], atol=1e-9)
    mid = 0.5 * (g.position_m[0] + g.position_m[-1])
    np.testing.assert_allclose(home.position_m[0][:2], mid[:2], atol=1e-9)
    np.testing.assert_allclose(home.position_m[-1], home.position_m[0])
    # the grasp part of the plan is the same; only the free-space moves at both ends differ
    ph_d, ph_h = np.array(demo.phase), np.array(home.phase)
    np.testing.assert_allclose(home.position_m[ph_h == E.CONTACT], demo.position_m[ph_d == E.CONTACT])
    assert not np.allclose(home.position_m[0], demo.position_m[0])


def _lay_down_track(roll_deg: float, n: int = 40):
    """A side grasp of an upright cup (approach world +x, closing world y, TCP 5 cm over the
    table, 4 cm in front of the cup's axis at x = 0.34) whose wrist then rolls about the approach
    axis by ``roll_deg`` (lays the cup down), rigidly: the TCP stays on the roll axis."""
    R0 = np.stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], axis=1)  # x = −world z, y = world y, z = world x
    a = np.radians(np.linspace(0.0, roll_deg, n))
    Rx = [np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]]) for t in a]
    R = np.stack([r @ R0 for r in Rx])
    return TR.GraspTrack(0, 4, np.arange(n), np.tile([0.3, 0.0, 0.05], (n, 1)), quat_from_matrix(R))


@pytest.mark.parametrize("roll_deg", [80.0, 90.0, -90.0])
def test_a_mode_whose_hand_would_sweep_the_table_is_turned_about_its_object_and_still_carries_it(roll_deg):
    """Rolling the wrist 90° with the jaws closing horizontally puts the 21 cm wide hand through
    the table (it needs ≥ 4 cm of lift). Turned about the vertical through the cup's centre, the
    mode needs (almost) none, and the object it holds — carried rigidly from the onset, as the
    replay's demonstrated path is — follows exactly the same path."""
    g = _lay_down_track(roll_deg)
    cup = np.array([0.34, 0.0, 0.05])
    inputs = TR.TrajectoriesInputs((), (), np.zeros((0, 3)), UP, 0.0)
    cfg = TrajectoriesConfig()
    assert TR.gripper_lift_needed(g, UP, 0.0) > 0.04
    t, deg = TR.table_turn(g, cup, inputs, cfg)
    assert deg != 0.0
    assert TR.gripper_lift_needed(t, UP, 0.0) <= cfg.table_turn_min_lift_m
    T = lambda trk, i: se3.make(quat_to_matrix(trk.quat_xyzw[i]), trk.position_m[i])  # noqa: E731
    obj0 = se3.make(np.eye(3), cup)
    for i in range(len(g.frames)):  # the object carried by either grasp from the onset is the same object pose
        carried_g = T(g, i) @ se3.inverse(T(g, 0)) @ obj0
        carried_t = T(t, i) @ se3.inverse(T(t, 0)) @ obj0
        np.testing.assert_allclose(carried_t, carried_g, atol=1e-9)
    assert abs(np.linalg.norm(t.position_m[0] - cup) - np.linalg.norm(g.position_m[0] - cup)) < 1e-9  # same grasp, turned


def test_a_mode_that_clears_the_table_keeps_the_demonstrated_grasp():
    g = _lay_down_track(0.0)
    t, deg = TR.table_turn(g, np.array([0.34, 0.0, 0.05]), TR.TrajectoriesInputs((), (), np.zeros((0, 3)), UP, 0.0),
                           TrajectoriesConfig())
    assert deg == 0.0 and t is g
    res = TR.run(TR.TrajectoriesInputs((TR.SegmentGrasps(0, 0, 39, (_lay_down_track(90.0),)),), (), np.zeros((0, 3)), UP, 0.0),
                 TrajectoriesConfig(augment=False))
    assert res.segments[0].table_turn_deg[0] != 0.0
    off = TR.run(TR.TrajectoriesInputs((TR.SegmentGrasps(0, 0, 39, (_lay_down_track(90.0),)),), (), np.zeros((0, 3)), UP, 0.0),
                 TrajectoriesConfig(augment=False, table_turn=False))
    assert off.segments[0].table_turn_deg == ()


@pytest.mark.parametrize("along", [-0.013, 0.0, 0.013])
def test_a_surface_cloud_wider_than_the_stroke_moves_the_tcp_to_its_centre_not_to_one_side(along):
    """The capsule's object clouds are spheres' surfaces, often wider than the 8 cm stroke: with
    the closing line 2.5 cm off the centre, the points between the jaws are the two ends of a
    chord; both count, so the TCP moves to the chord's middle (the centre's projection on the
    closing axis) and the width is the whole chord (before: the points were cut at half the
    stroke, one end was left, and the TCP moved 3-5 cm the wrong way)."""
    rng = np.random.default_rng(5)
    g = _grasp_track(rng)  # closing axis world x, approach −z
    x0 = g.position_m[0]
    centre = x0 + np.array([along, 0.025, 0.0])  # along the closing axis, and 2.5 cm across it
    d = rng.normal(size=(3000, 3))
    shell = centre + 0.06 * d / np.linalg.norm(d, axis=1, keepdims=True)
    cloud = TR.ObjectCloud(20, centre, shell)
    delta, width, how = TR.onset_correction(g, cloud, TrajectoriesConfig(approach_correction=False, lateral_correction=False))
    assert how == "jaws"
    assert abs(delta[0] - along) < 0.004 and abs(delta[1]) < 1e-9 and abs(delta[2]) < 1e-9
    assert 2 * np.sqrt(0.06**2 - 0.025**2) - 0.003 <= width <= 0.12  # the chord within the jaws' 2 cm band, not one end
    # with the lateral correction (default) the pads also move across to the centre: the chord is the diameter
    delta, width, how = TR.onset_correction(g, cloud, TrajectoriesConfig(approach_correction=False))
    assert how == "jaws" and abs(delta[0] - along) < 0.004 and abs(delta[1] - 0.025) < 1e-9 and abs(delta[2]) < 1e-9
    assert 0.12 - 0.006 <= width <= 0.12


def _transits(ep):
    """(steps of each transit, height before it, height at its end) of an episode (table z = 0)."""
    ph = np.array(ep.phase)
    z = ep.position_m[:, 2]
    runs = np.split(np.arange(len(ph)), np.flatnonzero(np.diff((ph == E.TRANSIT).astype(int))) + 1)
    return [(r, z[r[0] - 1] if r[0] > 0 else z[r[0]], z[r[-1]]) for r in runs if ph[r[0]] == E.TRANSIT and len(r) > 1]


@pytest.mark.parametrize("start_end", ["home", "demo"])
def test_free_space_moves_go_over_what_stands_on_the_table_not_through_it(start_end):
    """transit=over: every transit rises to transit_height_m (or the higher of its ends), crosses
    there and comes down, so no transit step is lower than the lower of its two ends and each
    transit reaches the crossing height; transit=direct is one straight move, which between two
    low ends stays low."""
    cfg = EpisodesConfig(start_end=start_end)
    inputs, res = _episodes(np.random.default_rng(3), n_segments=2, cfg=cfg, moving_wrist=True)
    for ep in res.episodes:
        for r, z0, z1 in _transits(ep):
            z = ep.position_m[r, 2]
            assert z.min() >= min(z0, z1) - 1e-9
            assert z.max() >= max(cfg.transit_height_m, z0, z1) - 1e-6
    direct = E.run(inputs, EpisodesConfig(start_end=start_end, transit="direct"))
    low = [ep.position_m[r, 2].max() for ep in direct.episodes for r, z0, z1 in _transits(ep)
           if max(z0, z1) < cfg.transit_height_m - 0.05]
    assert low and max(low) < cfg.transit_height_m - 0.05


def _slide_track(onset, start, shift, n=40):
    """A top grasp at ``start`` (closing axis world x) that lifts the object 10 cm, carries it by
    ``shift`` and sets it down at its start height."""
    s = np.linspace(0, 1, n)[:, None]
    pos = np.asarray(start, float) + s * np.asarray(shift, float) + np.c_[0 * s[:, 0], 0 * s[:, 0], 0.1 * np.sin(np.pi * s[:, 0])]
    R = np.stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]], axis=1)
    return TR.GraspTrack(0, 5, np.arange(onset, onset + n), pos, np.tile(quat_from_matrix(R), (n, 1)))


def test_a_regrasp_corrects_its_second_grasp_onto_the_object_where_the_first_set_it_down():
    """As the replay does: the second segment's object is the one the first carried to its new
    place (no cloud was bound there), not a cloud under the table or the first rest place's
    cloud; and a cloud bound at a segment's onset wins over a nearer one bound at another time."""
    rest = np.array([0.10, 0.0, 0.04])
    shift = np.array([0.0, 0.12, 0.0])
    cloud = TR.ObjectCloud(20, rest, _box_cloud(rest, 0.02))
    junk = TR.ObjectCloud(-1, rest + [0.0, 0.12, -0.08], _box_cloud(rest + [0.0, 0.12, -0.08], 0.02))  # under the table
    first = _slide_track(20, rest + [0.01, 0.0, 0.0], shift)  # the grasp 1 cm beside the object along the closing axis
    second = _slide_track(100, rest + shift + [-0.015, 0.0, 0.0], -shift)  # 1.5 cm beside it at its new place
    inputs = TR.TrajectoriesInputs((TR.SegmentGrasps(0, 20, 59, (first,)), TR.SegmentGrasps(1, 100, 139, (second,))),
                                   (cloud, junk), np.zeros((0, 3)), UP, 0.0, FPS)
    res = TR.run(inputs, TrajectoriesConfig(augment=False))
    r0, r1 = res.segments
    assert r0.object_grasp_frame == 20 and r1.object_grasp_frame == TR.CARRIED_FRAME
    np.testing.assert_allclose(r0.delta_bar_m, [-0.01, 0.0, 0.0], atol=0.003)
    np.testing.assert_allclose(r1.delta_bar_m, [0.015, 0.0, 0.0], atol=0.003)  # onto the carried object
    # a cloud of the same object bound at the second onset, farther than another bound at the first
    later = TR.ObjectCloud(101, rest + shift + [0.0, 0.0, 0.0], _box_cloud(rest + shift, 0.02))
    near = TR.ObjectCloud(300, second.position_m[0] + [0.0, 0.0, 0.005], _box_cloud(second.position_m[0], 0.02))
    obj, i = TR.segment_cloud(TR.SegmentGrasps(1, 100, 139, (second,)), (near, later), TrajectoriesConfig(), inputs)
    assert obj is later and i == 1


def test_the_palm_backs_off_a_tall_object_under_a_tilted_approach_and_the_opening_is_its_chord():
    """A 12 cm tall cylinder of radius 3 cm grasped at its centre from 45° above: the Franka palm,
    2.7 cm behind the TCP, would go through the cylinder's rim. With the replay's solid the TCP
    backs off along −z until the palm clears it, and the opening is the cylinder's chord between the fingers."""
    c = np.array([0.1, 0.0, 0.06])
    shape = TR.ObjectShape("cylinder", (0.03, 0.06), c, np.eye(3))
    z = np.array([1.0, 0.0, -1.0]) / np.sqrt(2)  # approach: forwards and down
    y = np.array([0.0, 1.0, 0.0])
    R = np.stack([np.cross(y, z), y, z], axis=1)
    n = 30
    g = TR.GraspTrack(0, 5, np.arange(20, 20 + n), np.tile(c, (n, 1)), np.tile(quat_from_matrix(R), (n, 1)))
    pts = shape.surface_points()
    back = TR.palm_backoff(shape, c, R, 0.005)
    assert back > 0.02  # at the centre, the palm is inside the rim
    for with_shape, want_back in ((True, True), (False, False)):
        cloud = TR.ObjectCloud(20, c, pts, shape if with_shape else None)
        res = TR.run(TR.TrajectoriesInputs((TR.SegmentGrasps(0, 20, 20 + n - 1, (g,)),), (cloud,), np.zeros((0, 3)), UP, 0.0, FPS),
                     TrajectoriesConfig(augment=False, palm_clearance="always"))
        d = np.array(res.segments[0].delta_bar_m)
        ref = next(k for k in res.candidates if k.kind == TR.REFINED)
        if want_back:
            assert abs(d @ z + back) < 0.002 and np.linalg.norm(d - (d @ z) * z) < 0.002  # straight back along −z
            assert TR.palm_backoff(shape, ref.position_m[0], R, 0.005) < 1e-6  # the palm clears it
            assert 0.04 < ref.object_width_m <= 0.0601  # the cylinder's chord between the fingers, not the sphere cloud's
        else:
            assert np.linalg.norm(d) < 0.002  # without the solid, the cloud's centre is where the TCP is


def test_a_mode_whose_fingers_cannot_straddle_the_object_is_left_out_when_another_can():
    """A 10 × 5 cm box standing on the table: a mode closing across its 10 cm length cannot
    straddle it with the 8 cm stroke (the fingers push it away), one closing across its 5 cm
    width can; the first is left out and reported. With only the long mode, it is kept."""
    c = np.array([0.1, 0.0, 0.05])
    shape = TR.ObjectShape("box", (0.05, 0.025, 0.05), c, np.eye(3))
    n = 30

    def top(closing):  # a top grasp at the centre closing along ``closing``
        y = np.asarray(closing, float)
        z = np.array([0.0, 0.0, -1.0])
        return np.tile(quat_from_matrix(np.stack([np.cross(y, z), y, z], axis=1)), (n, 1))

    long_ = TR.GraspTrack(0, 9, np.arange(20, 20 + n), np.tile(c, (n, 1)), top([1.0, 0.0, 0.0]))
    short = TR.GraspTrack(1, 5, np.arange(20, 20 + n), np.tile(c, (n, 1)), top([0.0, 1.0, 0.0]))
    cloud = TR.ObjectCloud(20, c, shape.surface_points(), shape)
    for modes, kept, dropped in (((long_, short), {1}, [0]), ((long_,), {0}, [])):
        res = TR.run(TR.TrajectoriesInputs((TR.SegmentGrasps(0, 20, 20 + n - 1, modes),), (cloud,), np.zeros((0, 3)), UP, 0.0, FPS),
                     TrajectoriesConfig(augment=False, table_turn=False, level_closing_axis=False))
        assert {k.mode for k in res.candidates} == kept
        assert res.segments[0].to_json()["dropped_modes"] == dropped
    w = {k.mode: k.object_width_m for k in TR.run(TR.TrajectoriesInputs((TR.SegmentGrasps(0, 20, 20 + n - 1, (long_, short)),),
         (cloud,), np.zeros((0, 3)), UP, 0.0, FPS), TrajectoriesConfig(augment=False, drop_wide_modes=False)).candidates}
    assert abs(w[0] - 0.10) < 0.005 and abs(w[1] - 0.05) < 0.005  # the box's extent between each mode's fingers


def test_a_carry_that_would_push_the_solid_into_the_table_is_lifted_by_the_depth():
    """A cup laid on its side: the demo lowers the grasp so that the true cup (radius 2.5 cm) ends
    lying on the table, but the replay's solid has a radius of 3.4 cm. The carry is lifted where
    the solid would go into the table, by the depth (0.9 cm at the end), and not at all at rest."""
    n = 40
    c = np.array([0.1, 0.0, 0.05])
    shape = TR.ObjectShape("cylinder", (0.034, 0.05), c, np.eye(3))
    ang = np.linspace(0.0, np.pi / 2, n)  # rolled about world x from upright to lying
    R0 = np.stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]], axis=1)  # the onset TCP orientation (any: the solid keeps its pose in it)
    Rx = np.stack([np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]) for a in ang])
    pos = np.c_[np.full(n, 0.1), np.zeros(n), 0.05 + (0.025 - 0.05) * ang / ang[-1]]  # the centre ends 2.5 cm up
    quat = quat_from_matrix(Rx @ R0)
    inputs = TR.TrajectoriesInputs((), (), np.zeros((0, 3)), UP, 0.0, FPS)
    Y = TR.object_above_table(pos, quat, shape, inputs, TrajectoriesConfig())
    lift = Y[:, 2] - pos[:, 2]
    np.testing.assert_allclose(Y[:, :2], pos[:, :2])  # only along the normal
    assert lift[0] == 0.0  # at rest the solid stands on the table
    assert abs(lift[-1] - 0.009) < 0.001  # lying: 3.4 cm radius at a centre 2.5 cm up
    assert np.all(np.diff(lift[lift > 0]) > -0.002)  # no jumps back down on the way


def test_the_palm_backs_off_only_while_the_object_hangs_from_the_grip():
    """``hanging``: a pick that lifts the object upright backs off; a carry that turns the object
    90° (a cup laid down) or drags it over the table without lifting (a wipe) keeps the pads'
    line through the object's centre. The default is off."""
    rng = np.random.default_rng(3)
    pick = _grasp_track(rng)  # rises 15 cm, no turn
    wipe = _grasp_track(rng, lift=0.0)
    ang = np.linspace(0.0, np.pi / 2, len(pick.frames))
    Rx = np.stack([np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]) for a in ang])
    lay = TR.GraspTrack(0, 5, pick.frames, pick.position_m, quat_from_matrix(Rx @ quat_to_matrix(pick.quat_xyzw[0])))
    assert not TR.palm_backoff_applies(pick, UP, TrajectoriesConfig())
    cfg = TrajectoriesConfig(palm_clearance="hanging")
    assert TR.palm_backoff_applies(pick, UP, cfg)
    assert not TR.palm_backoff_applies(lay, UP, cfg) and not TR.palm_backoff_applies(wipe, UP, cfg)
    assert TR.palm_backoff_applies(lay, UP, TrajectoriesConfig(palm_clearance="always"))
    assert not TR.palm_backoff_applies(pick, UP, TrajectoriesConfig(palm_clearance="off"))


def _tilted_lay_down(over_deg: float, end_height_m: float, n: int = 40):
    """An upright cylinder model (radius 3 cm, half-height 6.35 cm, centre 6.35 cm up) held by a
    side grasp at its centre and laid down by turning the wrist about world y by 90° + ``over_deg``
    (a hand track that over-rotates), the centre lowered to ``end_height_m``: with 24° too much
    the lower end reaches the table while the centre is 6 cm up (make demo s0003)."""
    c0 = np.array([0.1, 0.0, 0.0635])
    shape = TR.ObjectShape("cylinder", (0.03, 0.0635), c0, np.eye(3))
    R0 = np.stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], axis=1)  # approach world x, closing world y
    ang = np.radians(np.linspace(0.0, 90.0 + over_deg, n))
    Ry = np.stack([np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]) for a in ang])
    centre = np.c_[np.linspace(0.1, 0.2, n), np.zeros(n), np.linspace(0.0635, end_height_m, n)]
    X = centre  # the TCP at the solid's centre (pads on its middle)
    return X, quat_from_matrix(Ry @ R0), shape


def _carried_solid(X, quat, shape):
    R = quat_to_matrix(quat)
    rel = R[0].T @ (shape.centre_m - X[0])
    return X + np.einsum("tij,j->ti", R, rel), np.einsum("tij,jk,kl->til", R, R[0].T, shape.R)


def test_a_solid_set_down_tilted_arrives_in_the_pose_it_rests_in_on_the_same_centre_path():
    """The carry turns 24° too far, so the cylinder would be let go with one end on the table and
    fall over 2 cm away. Settled, it arrives lying (axis in the table plane), its centre path
    is the demonstrated one at every frame, the onset grasp is unchanged and the turn grows
    smoothly; with settle_release off (or a tilt beyond settle_max_deg) the carry is kept."""
    X, q, shape = _tilted_lay_down(24.0, 0.06)
    inputs = TR.TrajectoriesInputs((), (), np.zeros((0, 3)), UP, 0.0, FPS)
    c_before, Rs_before = _carried_solid(X, q, shape)
    assert np.degrees(np.arcsin(abs(Rs_before[-1][:, 2] @ UP))) > 23.0  # tilted 24° below the table plane
    X2, q2, phi = TR.settle_release(X, q, shape, inputs, TrajectoriesConfig())
    c_after, Rs_after = _carried_solid(X2, q2, shape)
    assert abs(np.degrees(np.linalg.norm(phi)) - 24.0) < 0.5
    assert abs(Rs_after[-1][:, 2] @ UP) < 1e-6  # lying
    np.testing.assert_allclose(c_after, c_before, atol=1e-9)  # the object keeps the demonstrated centre path
    np.testing.assert_allclose(X2[0], X[0], atol=1e-12)
    np.testing.assert_allclose(q2[0], q[0], atol=1e-12)
    def steps(Rs):
        return np.degrees([np.linalg.norm(so3.log(a.T @ b)) for a, b in zip(Rs[:-1], Rs[1:])])
    assert steps(Rs_after).max() < steps(Rs_before).max() + 1.5  # no jump: the turn is spread over the segment
    Xoff, qoff, phioff = TR.settle_release(X, q, shape, inputs, TrajectoriesConfig(settle_max_deg=20.0))
    assert not np.any(phioff) and np.array_equal(Xoff, X) and np.array_equal(qoff, q)


def test_a_solid_let_go_high_over_the_table_keeps_its_pose():
    """A drop (the solid's lowest point 10 cm over the table at the release) is not being set down."""
    X, q, shape = _tilted_lay_down(24.0, 0.20)
    inputs = TR.TrajectoriesInputs((), (), np.zeros((0, 3)), UP, 0.0, FPS)
    X2, q2, phi = TR.settle_release(X, q, shape, inputs, TrajectoriesConfig())
    assert not np.any(phi) and np.array_equal(X2, X) and np.array_equal(q2, q)


def _set_down(shape, turn_deg, axis, end_centre, n=40):
    """A carry holding ``shape`` at its centre (the TCP there) from where it rests to end_centre,
    turning it by turn_deg about the world ``axis`` on the way."""
    phi = np.radians(turn_deg) * np.asarray(axis, float) / np.linalg.norm(axis)
    u = np.linspace(0.0, 1.0, n)
    X = shape.centre_m + u[:, None] * (np.asarray(end_centre) - shape.centre_m)
    return X, quat_from_matrix(np.stack([so3.exp(t * phi) for t in u]))


@pytest.mark.parametrize("kind, size, R0, tilt_deg, axis, end_z, turned", [
    # a 4 cm disc set down 15° off flat: its rim pivot is nearly level with its centre, so it falls flat 1.5 mm over
    ("cylinder", (0.02, 0.003), np.eye(3), 15.0, [1.0, 0.0, 0.0], 0.009, False),
    # a box (half 2.2 x 5.9 cm) standing 15° off upright rocks back onto its face: its centre, 6 cm up, swings 1.6 cm
    ("box", (0.022, 0.022, 0.059), np.eye(3), 15.0, [1.0, 0.0, 0.0], 0.064, True),
    # ... 2° off, 2.1 mm
    ("box", (0.022, 0.022, 0.059), np.eye(3), 2.0, [1.0, 0.0, 0.0], 0.060, False),
    # a tall cylinder set down 20° off lying falls flat about the end it lands on, 6 cm from its centre: 1.4 cm
    ("cylinder", (0.03, 0.0635), so3.exp(np.radians(90.0) * np.array([0.0, 1.0, 0.0])), 20.0, [0.0, 1.0, 0.0], 0.051, True),
    # ... 12° off lying, 7.6 mm
    ("cylinder", (0.03, 0.0635), so3.exp(np.radians(90.0) * np.array([0.0, 1.0, 0.0])), 12.0, [0.0, 1.0, 0.0], 0.045, False),
])
def test_a_set_down_is_turned_where_letting_go_as_demonstrated_would_tumble_the_solid_away(kind, size, R0, tilt_deg,
                                                                                         axis, end_z, turned):
    """Whether the set-down is turned follows the quasi-static tumble of the solid let go as
    demonstrated (release_move, against settle_move_m), not the tilt: a thin disc 15° off keeps
    its pose and a tall box 15° off is turned; turned, the solid arrives where it rests."""
    hz = size[1] if kind == "cylinder" else size[2]
    shape = TR.ObjectShape(kind, size, np.array([0.1, 0.0, 0.0]) + [0.0, 0.0, hz if kind == "box" or R0[2, 2] else size[0]], R0)
    X, q = _set_down(shape, tilt_deg, axis, [0.2, 0.0, end_z])
    inputs = TR.TrajectoriesInputs((), (), np.zeros((0, 3)), UP, 0.0, FPS)
    cfg = TrajectoriesConfig()
    _, Rs = _carried_solid(X, q, shape)
    c_end = _carried_solid(X, q, shape)[0][-1]
    move, _ = TR.release_move(TR.ObjectShape(kind, size, c_end, Rs[-1]), UP, 0.0, cfg.settle_contact_m)
    assert (move > cfg.settle_move_m) == turned
    X2, q2, phi = TR.settle_release(X, q, shape, inputs, cfg)
    assert bool(np.any(phi)) == turned
    if turned:
        _, Rs2 = _carried_solid(X2, q2, shape)
        after, _ = TR.release_move(TR.ObjectShape(kind, size, c_end, Rs2[-1]), UP, 0.0, cfg.settle_contact_m)
        assert after < 1e-4 and abs(np.degrees(np.linalg.norm(phi)) - tilt_deg) < 0.5
    else:
        assert np.array_equal(X2, X) and np.array_equal(q2, q)
    kept = TR.settle_release(X, q, shape, inputs, TrajectoriesConfig(settle_move_m=0.05))[2]
    assert not np.any(kept)  # no tumble here moves it 5 cm


def _rot_y(deg):
    return so3.exp(np.radians(deg) * np.array([0.0, 1.0, 0.0]))


@pytest.mark.parametrize("case", ["lying_tilted", "box_rocks_back", "box_falls_over", "on_a_face", "lying"])
def test_a_solid_let_go_comes_to_rest_as_it_tips_about_its_support(case):
    """release_move against the rigid-body geometry: a cylinder let go 20° off lying with one end on
    the table falls flat about that end's rim, its centre moving hh (1 - cos a) + r sin a; a box
    (half 2.2 x 5.9 cm) let go on an edge 15° off upright (under its 20.4° balance angle) rocks back,
    w (1 - cos a) + h sin a, and 25° off falls onto its side, h (1 - sin a) + w cos a, its long
    axis then in the table plane; a solid on a face, or lying, stays."""
    c = np.array([0.1, 0.0, 0.3])
    r, hh, w, h = 0.03, 0.0635, 0.022, 0.059
    a = np.radians({"lying_tilted": 20.0, "box_rocks_back": 15.0, "box_falls_over": 25.0}.get(case, 0.0))
    shape, want, upright_after = {
        "lying_tilted": (TR.ObjectShape("cylinder", (r, hh), c, _rot_y(90.0 + 20.0)), hh * (1 - np.cos(a)) + r * np.sin(a), False),
        "box_rocks_back": (TR.ObjectShape("box", (w, w, h), c, _rot_y(15.0)), w * (1 - np.cos(a)) + h * np.sin(a), True),
        "box_falls_over": (TR.ObjectShape("box", (w, w, h), c, _rot_y(25.0)), h * (1 - np.sin(a)) + w * np.cos(a), False),
        "on_a_face": (TR.ObjectShape("box", (w, w, h), c, np.eye(3)), 0.0, True),
        "lying": (TR.ObjectShape("cylinder", (r, hh), c, _rot_y(90.0)), 0.0, False),
    }[case]
    move, R_rest = TR.release_move(shape, UP, 0.0, 0.001)
    assert abs(move - want) < 3e-4  # the 0.1° tipping grid, the 48-gon rims
    assert abs(abs(R_rest[:, 2] @ UP) - (1.0 if upright_after else 0.0)) < 5e-3


@pytest.mark.parametrize("kind, tilt_deg, want_deg", [("cylinder", 20.0, 20.0), ("cylinder", 70.0, 20.0),
                                                      ("cylinder", 40.0, 0.0), ("box", 10.0, 10.0), ("box", 80.0, 10.0)])
def test_the_rest_turn_is_the_smallest_turn_to_a_resting_pose_within_the_limit(kind, tilt_deg, want_deg):
    """Tilted about world x by tilt_deg from upright: a cylinder 20° off upright goes upright, 70°
    off (20° off lying) goes lying, 40° (45° is the ambiguous middle) is beyond 30° either way; a
    box goes onto its nearest face (80° off one face is 10° off the next)."""
    t = np.radians(tilt_deg)
    R = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    phi = TR.rest_turn(kind, R, UP, 30.0)
    assert abs(np.degrees(np.linalg.norm(phi)) - want_deg) < 1e-6
    if want_deg:
        R2 = so3.exp(phi) @ R
        if kind == "box" or tilt_deg < 45.0:
            assert np.isclose(np.abs(R2.T @ UP).max(), 1.0)  # a body axis along the normal
        else:
            assert abs(R2[:, 2] @ UP) < 1e-9  # the cylinder's axis in the table plane


def test_the_segment_report_says_how_far_the_set_down_would_tumble_and_how_far_it_was_turned():
    """The trajectories stage's report (what a store keeps) gives each refined mode's predicted
    tumble and its settle turn: the over-rotated lay-down of a tall cylinder reports a tumble of
    more than settle_move_m and a turn of about the over-rotation; with settle_release off the
    same tumble and no turn, and the refined carry is the demonstrated one."""
    X, q, shape = _tilted_lay_down(24.0, 0.06)
    cloud = TR.ObjectCloud(0, shape.centre_m, shape.surface_points(12), shape)
    seg = TR.SegmentGrasps(0, 0, len(X) - 1, (TR.GraspTrack(0, 5, np.arange(len(X)), X, q),))
    inputs = TR.TrajectoriesInputs((seg,), (cloud,), np.zeros((0, 3)), UP, 0.0, FPS)
    on = TR.run(inputs, TrajectoriesConfig(augment=False, table_turn=False)).segments[0].to_json()
    off_res = TR.run(inputs, TrajectoriesConfig(augment=False, table_turn=False, settle_release=False))
    off = off_res.segments[0].to_json()
    assert on["release_move_mm"][0] > 1000 * TrajectoriesConfig().settle_move_m
    assert abs(on["settle_turn_deg"][0] - 24.0) < 1.0
    assert off["release_move_mm"] == on["release_move_mm"] and off["settle_turn_deg"] == [0.0]
    ref = next(c for c in off_res.candidates if c.kind == TR.REFINED)
    _, Rs = _carried_solid(ref.position_m, ref.quat_xyzw, shape)
    assert abs(np.degrees(np.arcsin(abs(Rs[-1][:, 2] @ UP))) - 24.0) < 1.0  # let go tilted as demonstrated
