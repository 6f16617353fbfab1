"""The replay stage's pure run (howtransfer/replay/replay.py) on crafted episodes: an upright
cylinder on the table, a side or top-down grasp that lifts it 10 cm and puts it down 20 cm
away (planned by the episodes stage's own plan_episode), replayed with the floating Panda
gripper. One crafted failure per check, verified episodes for several object sizes,
determinism (twice, and one thread against two), and the object identity of a regrasp.

Needs the robot models of `make env`; without them the tests skip with that reason.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from howtransfer.contact.geometry import sphere_points
from howtransfer.geometry import se3
from howtransfer.geometry.so3 import quat_from_matrix
from howtransfer.replay import checks as C
from howtransfer.replay import gripper as G
from howtransfer.replay import replay as RP
from howtransfer.replay.config import ReplayConfig
from howtransfer.replay.scene import BoundCloud, HullBox, demonstrated_path
from howtransfer.traj import episodes as E
from howtransfer.traj import trajectories as TR
from howtransfer.traj.config import EpisodesConfig

REPO = Path(__file__).resolve().parents[2]
ASSETS = REPO / ".cache" / "models" / "robosuite"
FPS = 30.0
UP = np.array([0.0, 0.0, 1.0])
# TCP axes as columns x, y (closing), z (approach): side grasp approaching along world +x,
# top-down grasp approaching along world -z; both close along world y
SIDE = np.stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], axis=1)
TOP = np.stack([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]], axis=1)
GAP = 60  # frames between two segments


@pytest.fixture(scope="module", autouse=True)
def assets() -> Path:
    if not (ASSETS / G.GRIPPER_XML).is_file():
        pytest.skip(f"robot models not installed: {ASSETS / G.GRIPPER_XML} is absent (run `make env`)")
    return ASSETS


def _mj(s):
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _carry(lift=0.10, move=(0.0, 0.2, 0.0), hold=9, k=30) -> np.ndarray:
    """TCP offsets (n, 3) from the grasp over a segment: hold, lift, move, lower, hold (1 s each move)."""
    s = _mj(np.arange(1, k + 1) / k)[:, None]
    up, mv = np.array([0, 0, lift]), np.asarray(move, float)
    return np.concatenate([np.zeros((hold, 3)), s * up, up + s * mv, mv + up - s * up, np.tile(mv, (hold, 1))])


def _pick(centre, radius, hh, grasp="side", move=(0.0, 0.2, 0.0), lift=0.10, grasp_offset=(0, 0, 0)):
    """(rotation, grasp TCP position, carry offsets) of one pick of the cylinder at centre (x, y)."""
    c = np.array([centre[0], centre[1], hh])
    R = SIDE if grasp == "side" else TOP
    g0 = (c if grasp == "side" else c + [0, 0, hh - 0.02]) + np.asarray(grasp_offset, float)
    return R, g0, _carry(lift, move)


UNGUARDED = EpisodesConfig(keep_gripper_above_table=False, min_tcp_height_m=0.0)  # plans that may enter the table


def scenario(objects=((0.1, 0.0, 0.025, 0.04),), picks=None, clouds=None, demo_offset=None, tcp_shift=None,
             clearance=None, onset=30, plan=None) -> RP.ReplayInputs:
    """One episode: per pick (object index, grasp, move) a segment in time order. objects: (x, y,
    radius, half-height) cylinders standing on the table z = 0; their bound clouds (unless
    ``clouds``) are spheres of that radius at the centre. The demonstrated wrist is the TCP
    (T_tcp_wrist = I) over the segments, plus ``demo_offset(s)`` (s ∈ [0, 1] over the segment)
    of the first one; ``tcp_shift(s)`` moves the first segment's TCP trajectory but not the demo."""
    picks = picks or [dict(obj=0)]
    cands, segs, tracks = [], [], []
    t0 = onset
    for k, p in enumerate(picks):
        x, y, r, hh = objects[p["obj"]]
        R, g0, off = _pick((x, y), r, hh, **{a: b for a, b in p.items() if a != "obj"})
        pos = g0 + off
        n = len(pos)
        demo = pos.copy()
        s = np.arange(n) / (n - 1)
        if k == 0 and tcp_shift is not None:
            pos = pos + tcp_shift(s)
        if k == 0 and demo_offset is not None:
            demo = demo + demo_offset(s)
        q = np.tile(quat_from_matrix(R), (n, 1))
        cands.append(TR.Candidate(k, 0, 1, TR.REFINED, np.arange(t0, t0 + n), pos, q, 2 * r))
        segs.append((k, t0, t0 + n - 1))
        tracks.append((t0, R, demo))
        t0 += n + GAP
    T = t0
    Tw = np.full((T, 4, 4), np.nan)
    for start, R, demo in tracks:
        Tw[start:start + len(demo)] = se3.make(np.broadcast_to(R, (len(demo), 3, 3)), demo)
    first_R, first = tracks[0][1], tracks[0][2][0]
    Tw[0] = se3.make(first_R, first - 0.15 * first_R[:, 2])  # the hand comes from 15 cm behind the first grasp
    last_R, last = tracks[-1][1], tracks[-1][2][-1]
    Tw[-1] = se3.make(last_R, last - 0.15 * last_R[:, 2] + [0, 0, 0.05])
    einp = E.EpisodesInputs(FPS, tuple(segs), tuple(cands), Tw, UP, 0.0)
    ep = E.plan_episode(0, cands, einp, plan or EpisodesConfig())
    if clouds is None:
        clouds = tuple(BoundCloud(10 + 100 * i, np.array([x, y, hh]), r, sphere_points(np.array([x, y, hh]), r, 64))
                       for i, (x, y, r, hh) in enumerate(objects))
    clear = np.zeros((0, 3)) if clearance is None else clearance
    return RP.ReplayInputs((ep,), FPS, tuple(segs), Tw, clouds, clear, UP, 0.0, ASSETS)


def replay(inputs, **cfg) -> RP.EpisodeReplay:
    """The one episode replayed; the crafted clouds have the cylinders' radius (object_model=cloud)."""
    res = RP.run(inputs, ReplayConfig(**{"object_model": "cloud", **cfg}))
    assert len(res.episodes) == 1
    return res.episodes[0]


def _codes(ep: RP.EpisodeReplay) -> list[str]:
    return [f.code for f in ep.failures]


# --- verified ----------------------------------------------------------------------------------


@pytest.mark.parametrize("radius, hh, grasp", [
    (0.02, 0.03, "side"), (0.025, 0.04, "side"), (0.03, 0.05, "side"), (0.035, 0.04, "side"),
    (0.02, 0.04, "top"), (0.03, 0.03, "top"), (0.035, 0.05, "top"),
])
def test_a_faithful_pick_and_place_is_verified(radius, hh, grasp):
    ep = replay(scenario(objects=((0.1, 0.0, radius, hh),), picks=[dict(obj=0, grasp=grasp)]))
    assert ep.verdict == C.VERIFIED and ep.reason == "" and ep.failures == (), ep.failures
    m, seg = ep.metrics, ep.segments[0]
    assert seg["grasp_fingers"] == 2 and m["slip_max_m"] < 0.003
    assert seg["sim_lift_m"] > 0.09 and seg["demo_lift_m"] == pytest.approx(0.10, abs=1e-6)
    assert m["path_error_max_m"] < 0.015 and m["place_error_max_m"] < 0.01
    assert m["table_clearance_min_m"] > -0.002 and m["obstacle_contact_steps"] == 0  # a 3 cm side grasp: the palm grazes
    o = ep.objects[0]
    assert (o.kind, *o.size_m) == ("cylinder", radius, hh)
    assert o.mass_kg == pytest.approx(np.pi * radius**2 * 2 * hh * 1000.0)
    # the readings: the object ends 20 cm along y, both pads on it while carried
    np.testing.assert_allclose(ep.object_position_m[-1, 0], [0.1, 0.2, hh], atol=0.01)  # a 7 cm side grasp: the palm pushes it 7 mm
    contact = np.array(ep.phase) == E.CONTACT
    assert ep.pads_on_object[contact].all() and not ep.pads_on_object[np.array(ep.phase) == E.TRANSIT].any()
    assert (ep.object_index[contact] == 0).all() and (ep.object_index[ep.segment < 0] == -1).all()


# --- one failure per check -----------------------------------------------------------------------


def test_grasp_3cm_beside_the_object_is_a_missed_grasp():
    r = 0.025
    ep = replay(scenario(picks=[dict(obj=0, grasp="top", grasp_offset=(-(r + 0.03), 0, 0))]))
    assert ep.reason == C.MISSED_GRASP, ep.failures
    assert ep.segments[0]["grasp_fingers"] == 0
    assert np.array(ep.phase)[ep.step] == E.CLOSE
    assert ep.metrics["sim_lift_min_m"] < 0.005  # measured anyway: the object stayed on the table
    assert C.NOT_LIFTED in _codes(ep) or C.OFF_PATH in _codes(ep)


def test_a_trajectory_through_the_table_is_a_table_collision():
    # the side grasp at 5 mm: the finger meshes reach below the table plane on the way in
    # (planned with the episodes stage's table guard off: the guard would lift it clear)
    ep = replay(scenario(picks=[dict(obj=0, grasp="side", grasp_offset=(0, 0, -0.035))], plan=UNGUARDED))
    assert ep.reason == C.TABLE_COLLISION, ep.failures
    assert ep.metrics["table_clearance_min_m"] < -0.002
    assert np.array(ep.phase)[ep.step] in (E.TRANSIT, E.PREGRASP, E.APPROACH)


def test_lowering_the_carried_object_into_the_table_is_a_table_collision():
    def down(s):  # 6 cm down in the middle of the carry: the fingers hit the table
        return np.c_[np.zeros((len(s), 2)), -0.16 * np.sin(np.pi * s)]

    ep = replay(scenario(tcp_shift=down, plan=UNGUARDED))
    assert ep.reason == C.TABLE_COLLISION, ep.failures
    assert np.array(ep.phase)[ep.step] == E.CONTACT
    assert max(-ep.metrics["table_clearance_min_m"], ep.metrics["table_contact_depth_max_m"]) > 0.002


def test_a_demonstrated_path_5cm_away_is_off_path():
    def bump(s):  # the demo carries the object 5 cm further along x in the middle
        return np.c_[0.05 * np.sin(np.pi * s), np.zeros((len(s), 2))]

    ep = replay(scenario(demo_offset=bump))
    assert ep.reason == C.OFF_PATH, ep.failures
    assert 0.04 < ep.metrics["path_error_max_m"] < 0.06
    assert ep.metrics["slip_max_m"] < 0.003 and ep.metrics["place_error_max_m"] < 0.005  # held, and put down right


def test_an_augmented_variant_is_checked_against_the_path_it_plans_not_the_demonstrated_one():
    """An augmented trajectory bends the carry on purpose (App. D, 0.15-0.25 of its length): the
    same 5 cm bend is off the demonstrated path, but it is the variant's planned object path —
    the demonstrated one moved by the variant's offset from the refined trajectory — and the
    object follows that."""
    def bump(s):
        return np.c_[0.05 * np.sin(np.pi * s), np.zeros((len(s), 2))]

    inputs = scenario(tcp_shift=bump)
    assert replay(inputs).reason == C.OFF_PATH
    (k, onset, release), = inputs.segments
    frames = np.arange(onset, release + 1)
    planned = replace(inputs, path_offsets={(0, 0, 1): (frames, bump(np.arange(len(frames)) / (len(frames) - 1)))})
    ep = replay(planned)
    assert ep.verdict == C.VERIFIED, ep.failures
    assert ep.metrics["path_error_max_m"] < 0.01


def test_placed_elsewhere_than_the_demo_is_misplaced():
    def drift(s):  # the demo ends 2.5 cm further along x: within the path tolerance, not the placement's
        return np.c_[0.025 * s, np.zeros((len(s), 2))]

    ep = replay(scenario(demo_offset=drift))
    assert ep.reason == C.MISPLACED, ep.failures
    assert ep.metrics["path_error_max_m"] < 0.03
    assert ep.metrics["place_error_max_m"] == pytest.approx(0.025, abs=0.003)


def test_an_obstacle_on_the_transit_is_an_obstacle_collision():
    # two segments; the second object stands between the start (15 cm behind the first grasp)
    # and the first pre-grasp (8 cm behind it), in the way of the first transit
    objects = ((0.1, 0.0, 0.025, 0.04), (-0.015, 0.0, 0.02, 0.04))
    picks = [dict(obj=0), dict(obj=1, move=(0.0, -0.15, 0.0))]
    ep = replay(scenario(objects=objects, picks=picks))
    assert ep.reason == C.OBSTACLE_COLLISION, ep.failures
    assert np.array(ep.phase)[ep.step] == E.TRANSIT and ep.segment[ep.step] == -1
    assert ep.metrics["obstacle_contact_steps"] > 0 and len(ep.objects) == 2


@pytest.mark.parametrize("clouds", ["none", "far", "radius 0", "nan"])
def test_a_segment_without_a_usable_object_cloud_has_no_object_model(clouds):
    c = np.array([0.1, 0.0, 0.04])
    made = {"none": (), "far": (BoundCloud(10, c + [0.3, 0, 0], 0.025, sphere_points(c + [0.3, 0, 0], 0.025, 64)),),
            "radius 0": (BoundCloud(10, c, 0.0, np.tile(c, (64, 1))),),
            "nan": (BoundCloud(10, np.full(3, np.nan), float("nan"), np.full((64, 3), np.nan)),)}[clouds]
    ep = replay(scenario(clouds=made))
    assert ep.reason == C.NO_OBJECT_MODEL, ep.failures
    assert ep.objects == () and ep.object_position_m.shape[1] == 0
    assert ep.segments[0]["object"] is None and ep.segments[0]["message"]
    assert ep.metrics["segments_without_object"] == 1
    assert np.isfinite(ep.metrics["table_clearance_min_m"])  # the rest is still measured


@pytest.mark.parametrize("half, yaw_deg, grasp", [((0.025, 0.02, 0.03), 0.0, "side"),   # an upright box
                                                   ((0.06, 0.018, 0.012), 0.0, "top")])  # a flat bar, closed across its 3.6 cm width
def test_a_faithful_pick_of_the_hull_box_is_verified(half, yaw_deg, grasp):
    """object_model=hull: the scene's object is scene_geometry's box (its size, orientation,
    place; mass = its volume × density), not the cloud's cylinder."""
    x, y = 0.1, 0.0
    h = np.asarray(half)
    q = quat_from_matrix(np.array([[np.cos(np.deg2rad(yaw_deg)), -np.sin(np.deg2rad(yaw_deg)), 0],
                                   [np.sin(np.deg2rad(yaw_deg)), np.cos(np.deg2rad(yaw_deg)), 0], [0, 0, 1]]))
    centre = np.array([x, y, h[2]])
    # the cloud itself is the degenerate sphere of a flat object (its centre below the table)
    clouds = (BoundCloud(10, centre - [0, 0, 0.02], 0.03, sphere_points(centre, 0.03, 64), HullBox(centre, q, h)),)
    ep = RP.run(scenario(objects=((x, y, h[1], h[2]),), picks=[dict(obj=0, grasp=grasp)], clouds=clouds),
                ReplayConfig(object_model="hull")).episodes[0]
    assert ep.verdict == C.VERIFIED, ep.failures
    o = ep.objects[0]
    assert o.kind == "box" and o.size_m == pytest.approx(tuple(h))
    np.testing.assert_allclose(o.rest_position_m, centre)
    np.testing.assert_allclose(o.rest_quat_xyzw, q)
    assert o.mass_kg == pytest.approx(8 * np.prod(h) * 1000.0)
    assert ep.segments[0]["grasp_fingers"] == 2
    # without a hull box the hull model has none: no object model, the message says why
    bare = (replace(clouds[0], box=None),)
    ep = RP.run(scenario(objects=((x, y, h[1], h[2]),), picks=[dict(obj=0, grasp=grasp)], clouds=bare),
                ReplayConfig(object_model="hull")).episodes[0]
    assert ep.reason == C.NO_OBJECT_MODEL and "visual hull" in ep.segments[0]["message"]


def test_auto_takes_the_cylinder_and_the_hull_box_where_the_cylinder_is_degenerate():
    """object_model=auto (the default): an upright object's cloud gives the cylinder; a flat one
    (the mask-area sphere's centre below the table) the box; neither: no model, both reasons."""
    from howtransfer.replay.scene import cloud_problem, object_model

    box = HullBox(np.array([0.1, 0.0, 0.006]), np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.03, 0.018, 0.006]))
    cfg = ReplayConfig()
    upright = BoundCloud(10, np.array([0.1, 0.0, 0.04]), 0.03, np.zeros((0, 3)), box)
    flat = BoundCloud(10, np.array([0.1, 0.0, -0.01]), 0.03, np.zeros((0, 3)), box)
    assert cfg.object_model == "auto" and not cloud_problem(upright, UP, 0.0, cfg) and not cloud_problem(flat, UP, 0.0, cfg)
    assert object_model(upright, "o", UP, 0.0, cfg).kind == "cylinder"
    o = object_model(flat, "o", UP, 0.0, cfg)
    assert o.kind == "box" and o.size_m == pytest.approx((0.03, 0.018, 0.006)) and o.half_height_m == pytest.approx(0.006)
    msg = cloud_problem(replace(flat, box=None), UP, 0.0, cfg)
    assert "above the table" in msg and "visual hull" in msg


def test_a_weak_grip_on_a_heavy_object_slips_and_is_not_lifted():
    ep = replay(scenario(), grip_force_n=5.0, density_kg_m3=20000.0)  # 3.1 kg held by 5 N per pad (friction 2): 20 N < 31 N
    # the pads slide off the object as the gripper rises: slip, or (stiff pads: it leaves them at once) dropped
    assert ep.reason in (C.SLIP, C.DROPPED), ep.failures
    assert C.NOT_LIFTED in _codes(ep) and ep.metrics["sim_lift_min_m"] < 0.02
    assert _codes(ep).index(ep.reason) < _codes(ep).index(C.NOT_LIFTED)  # time order


def test_a_grip_that_lets_go_while_carrying_is_a_drop():
    inputs = scenario()
    ep0 = inputs.episodes[0]
    ph = np.array(ep0.phase)
    grip = ep0.gripper_m.copy()
    contact = np.flatnonzero(ph == E.CONTACT)
    grip[contact[len(contact) // 3]:contact[-1] + 1] = 0.08  # opens in the middle of the carry
    ep = replay(replace(inputs, episodes=(replace(ep0, gripper_m=grip),)))
    assert C.DROPPED in _codes(ep), ep.failures
    assert ep.metrics["drop_max_s"] >= 0.1


def test_a_non_finite_command_is_unstable_not_a_crash():
    inputs = scenario()
    ep0 = inputs.episodes[0]
    pos = ep0.position_m.copy()
    pos[100] = np.nan
    ep = replay(replace(inputs, episodes=(replace(ep0, position_m=pos),)))
    assert ep.reason == C.UNSTABLE and ep.step == 100
    assert np.isnan(ep.tcp_position_m[100:]).all() and np.isfinite(ep.tcp_position_m[:100]).all()


def test_clearance_points_inside_the_gripper_are_a_table_collision():
    inputs = scenario()
    ep0 = inputs.episodes[0]
    approach = np.flatnonzero(np.array(ep0.phase) == E.APPROACH)
    p = ep0.position_m[approach[0]]  # a clearance point right between the pads, in the way
    ep = replay(replace(inputs, clearance_points_m=p[None]))
    assert ep.reason == C.TABLE_COLLISION, ep.failures
    assert ep.metrics["clearance_depth_max_m"] > 0.002


def test_first_failure_in_time_order_is_the_verdict():
    r = 0.025
    ep = replay(scenario(picks=[dict(obj=0, grasp="top", grasp_offset=(-(r + 0.03), 0, 0))], demo_offset=lambda s: np.c_[
        0.05 * s, np.zeros((len(s), 2))]))
    steps = [f.step for f in ep.failures]
    assert steps == sorted(steps) and ep.reason == ep.failures[0].code == C.MISSED_GRASP
    assert {C.MISSED_GRASP, C.MISPLACED} <= set(_codes(ep))


# --- object identity, determinism -----------------------------------------------------------------


def test_a_regrasp_moves_one_object_twice():
    """Pick at A, set down at B (20 cm along y), pick again at B and set down at C: the cloud
    bound at B is the same object, not a second cylinder standing where the first is put down."""
    x, y, r, hh = 0.1, 0.0, 0.025, 0.04
    at_b = np.array([x, y + 0.2, hh])
    clouds = (BoundCloud(10, np.array([x, y, hh]), r, sphere_points(np.array([x, y, hh]), r, 64)),
              BoundCloud(200, at_b, r, sphere_points(at_b, r, 64)))
    objects = ((x, y, r, hh), (x, y + 0.2, r, hh))
    ep = replay(scenario(objects=objects, clouds=clouds, picks=[dict(obj=0), dict(obj=1, move=(0.15, 0.0, 0.0))]))
    assert len(ep.objects) == 1 and ep.objects[0].segments == (0, 1)
    assert ep.verdict == C.VERIFIED, ep.failures
    np.testing.assert_allclose(ep.object_position_m[-1, 0], [x + 0.15, y + 0.2, hh], atol=0.005)


def test_demonstrated_path_keeps_the_rest_pose_then_moves_with_the_wrist():
    T = 20
    Tw = np.tile(np.eye(4), (T, 1, 1))
    Tw[:, 0, 3] = np.linspace(0, 0.19, T)
    Tw[3] = np.nan  # unknown wrist: unknown object
    rest = se3.make(np.eye(3), np.array([0.5, 0.0, 0.04]))
    path = demonstrated_path(Tw, 5, 12, rest)
    assert path.shape == (8, 4, 4)
    np.testing.assert_allclose(path[0], rest)
    np.testing.assert_allclose(path[:, 0, 3], 0.5 + np.linspace(0, 0.19, T)[5:13] - 0.05)
    Tw[5] = np.nan  # the onset unknown: anchored at the segment's first known frame
    np.testing.assert_allclose(demonstrated_path(Tw, 5, 12, rest)[1], rest)


def _arrays(ep: RP.EpisodeReplay) -> list[np.ndarray]:
    return [ep.tcp_position_m, ep.tcp_quat_xyzw, ep.opening_m, ep.object_position_m, ep.object_quat_xyzw,
            ep.pads_on_object, ep.gripper_on_table, ep.object_index]


def test_same_input_same_states_and_verdicts_whatever_the_threads():
    one = scenario()
    two = scenario(demo_offset=lambda s: np.c_[0.05 * np.sin(np.pi * s), np.zeros((len(s), 2))])
    three = scenario(picks=[dict(obj=0, grasp="top")])
    eps = tuple(replace(i.episodes[0], index=k) for k, i in enumerate((one, two, three)))
    # one demo: the wrist of `one` is the demonstration of all three
    inputs = replace(one, episodes=eps)
    a = RP.run(inputs, ReplayConfig(threads=1))
    b = RP.run(inputs, ReplayConfig(threads=1))
    c = RP.run(inputs, ReplayConfig(threads=3))
    assert [e.index for e in a.episodes] == [0, 1, 2]
    for x, y, z in zip(a.episodes, b.episodes, c.episodes):
        assert (x.verdict, x.reason, x.step) == (y.verdict, y.reason, y.step) == (z.verdict, z.reason, z.step)
        assert x.metrics == y.metrics == z.metrics or _same_nan(x.metrics, z.metrics)
        for u, v, w in zip(_arrays(x), _arrays(y), _arrays(z)):
            np.testing.assert_array_equal(u, v)
            np.testing.assert_array_equal(u, w)


def _same_nan(a: dict, b: dict) -> bool:
    return all((a[k] == b[k]) or (a[k] != a[k] and b[k] != b[k]) for k in a)


def test_no_episodes_is_an_empty_result_and_a_missing_model_raises(tmp_path):
    inputs = scenario()
    res = RP.run(replace(inputs, episodes=(), asset_dir=tmp_path), ReplayConfig())  # nothing to simulate, no model needed
    assert res.episodes == () and res.gripper["model"].startswith("robosuite")
    with pytest.raises(G.ModelMissingError) as e:
        RP.run(replace(inputs, asset_dir=tmp_path), ReplayConfig())
    assert e.value.code == "backend.model_missing"


def test_the_default_cylinder_keeps_the_cloud_spheres_volume():
    """A capsule's radius is that of a disc with the object's mask area (its silhouette): for an
    upright object, taller than wide, it is too wide. The default fit keeps the sphere's volume."""
    from howtransfer.replay.scene import fit_cylinder

    c = BoundCloud(10, np.array([0.1, 0.0, 0.08]), 0.06, np.zeros((0, 3)))
    o = fit_cylinder(c, "obj0", UP, 0.0, ReplayConfig())
    assert o.half_height_m == pytest.approx(0.08) and o.size_m[0] == pytest.approx(np.sqrt(2 * 0.06**3 / (3 * 0.08)))
    assert o.mass_kg == pytest.approx(4 / 3 * np.pi * 0.06**3 * 1000.0)
    assert fit_cylinder(c, "obj0", UP, 0.0, ReplayConfig(object_model="cloud")).size_m[0] == 0.06
    np.testing.assert_allclose(o.rest_position_m, c.centroid_m)


def test_the_cloud_bound_at_the_onset_is_the_segments_object_before_a_nearer_one():
    """The onset grasp 6 cm off its object (as top grasps of the benchmark are), another cloud
    2 cm from it but bound 5 s later: the object is the one bound at the onset."""
    at_onset = np.array([0.1, 0.0, 0.04])
    later = np.array([0.1 - 0.06, 0.02, 0.04])
    clouds = (BoundCloud(300, later, 0.02, sphere_points(later, 0.02, 64)),
              BoundCloud(31, at_onset, 0.025, sphere_points(at_onset, 0.025, 64)))
    inputs = scenario(picks=[dict(obj=0, grasp="side", grasp_offset=(-0.06, 0, 0))], clouds=clouds)
    objects, seg = RP.episode_objects(inputs.episodes[0], inputs, ReplayConfig())
    assert [o.cloud_grasp_frame for o in objects] == [31] and seg[0].object == 0
    objects, _ = RP.episode_objects(inputs.episodes[0], inputs, ReplayConfig(object_match_s=0.0))
    assert [o.cloud_grasp_frame for o in objects] == [300]  # by distance alone: the wrong one


# --- replay.embodiment=panda ---------------------------------------------------------------------


def _arm_installed():
    if not (ASSETS / G.ARM_XML).is_file():
        pytest.skip(f"robot models not installed: {ASSETS / G.ARM_XML} is absent (run `make env`)")


@pytest.mark.parametrize("grasp, start_end", [("side", "demo"), ("top", "demo"), ("top", "home")])
def test_with_the_panda_a_pick_in_front_of_it_verifies_and_records_its_joints(grasp, start_end):
    _arm_installed()
    inputs = scenario(objects=((0.1, 0.0, 0.025, 0.04),), picks=[dict(obj=0, grasp=grasp)],
                      plan=EpisodesConfig(start_end=start_end))
    floating = replay(inputs)
    ep = replay(inputs, embodiment="panda")
    assert ep.verdict == C.VERIFIED and ep.failures == (), ep.failures
    assert ep.joints is not None and ep.joints.shape == (len(ep.phase), 7) and np.isfinite(ep.joints).all()
    assert ep.metrics["arm_pos_err_max_m"] <= ReplayConfig().arm_pos_tol_m
    np.testing.assert_array_equal(ep.tcp_position_m, floating.tcp_position_m)  # the physics is the floating gripper's
    assert floating.joints is None


def test_with_the_panda_based_2_m_away_the_first_step_is_unreachable():
    _arm_installed()
    inputs = scenario(objects=((0.1, 0.0, 0.025, 0.04),), picks=[dict(obj=0, grasp="top")])
    ep = replay(inputs, embodiment="panda", arm_base_pose=(-2.0, 0.0, 0.0, 0.0))
    assert ep.reason == C.UNREACHABLE and ep.step == 0, ep.failures
    assert "cannot reach step 0" in ep.message
    assert replay(inputs).verdict == C.VERIFIED  # the same episode verifies with the floating gripper


def test_a_low_centroid_does_not_widen_the_cylinder_past_the_measured_footprint():
    """A 5.5 cm box whose mask centroid sits 1.5 cm above the table (its lower part hidden) and
    whose mask-area radius is 4 cm: the volume-keeping cylinder is 10.7 cm wide, wider than the
    gripper's 8 cm stroke. The default (auto's fitted cylinder) is at most as wide as the
    visual-hull box's footprint, and no wider than the volume cylinder of the hull's height."""
    from howtransfer.replay.scene import fit_cylinder, object_model

    box = HullBox(np.array([0.1, 0.0, 0.032]), np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.030, 0.027, 0.032]))
    low = BoundCloud(10, np.array([0.1, 0.0, 0.015]), 0.04, np.zeros((0, 3)), box)
    before = fit_cylinder(low, "o", UP, 0.0, ReplayConfig(object_model="volume"))
    o = object_model(low, "o", UP, 0.0, ReplayConfig())
    assert 2 * before.size_m[0] > 0.10
    assert o.kind == "cylinder" and o.size_m[0] <= 0.5 * (0.030 + 0.027) + 1e-12
    assert o.size_m[0] <= np.sqrt(2 * 0.04**3 / (3 * 0.032)) + 1e-12
    assert o.half_height_m == pytest.approx(0.015)  # the height stays the centroid's: only the width is capped
    # the cap does not bite where the cloud's cylinder is already inside the footprint
    big = replace(box, half_extents_m=np.array([0.06, 0.05, 0.02]))
    upright = BoundCloud(10, np.array([0.1, 0.0, 0.08]), 0.06, np.zeros((0, 3)), big)
    assert object_model(upright, "o", UP, 0.0, ReplayConfig()).size_m[0] == pytest.approx(np.sqrt(2 * 0.06**3 / (3 * 0.08)))
    # without a hull box: the volume cylinder
    assert fit_cylinder(replace(low, box=None), "o", UP, 0.0, ReplayConfig()).size_m == pytest.approx(before.size_m)


def test_rolling_friction_keeps_a_laid_down_object_model_from_rolling_away():
    """The default replay.object_condim=6 with a rolling friction (object_friction's third term):
    a 5 cm wide cylinder laid on its side and let go rolling at 7.5 cm/s (as a laid-down object
    leaves the fingers) stops within 1 cm; without it (condim 4, MuJoCo's friction) it rolls 10 cm."""
    import mujoco

    def rolled(cfg: ReplayConfig) -> float:
        spec = mujoco.MjSpec()
        spec.option.timestep = 0.002
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5, 0.5, 0.01], pos=[0, 0, -0.01],
                                friction=list(G.DEFAULT_FRICTION))
        lying = (np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4))  # its axis along world y
        G.add_cylinder(spec, "o", 0.025, 0.05, [0, 0, 0.025], lying, friction=cfg.object_friction,
                       condim=cfg.object_condim)
        m = spec.compile()
        d = mujoco.MjData(m)
        d.qvel[:6] = [3.0 * 0.025, 0, 0, 0, 3.0, 0]  # rolling along +x at 3 rad/s
        for _ in range(1000):
            mujoco.mj_step(m, d)
        return float(np.linalg.norm(d.qpos[:2]))

    assert rolled(ReplayConfig()) < 0.01
    assert rolled(ReplayConfig(object_condim=4, object_friction=G.DEFAULT_FRICTION)) > 0.05
