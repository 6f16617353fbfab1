"""Task families as scripts (issue 3): each draws geometry and timing, returns a ``Script``.

Timing rules shared by all families: the hand arrives at the grasp pose and rests; finger
closure starts a random lag *before* the contact onset; the hand rests at the place pose,
the object is released, and the fingers open a random lag *after* the release. So closure
and contact differ, as in the paper's recordings. Times in s, lengths in m, world z up.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from howtransfer.synth.grasps import grasp_for, home_pose, pregrasp, rot_about
from howtransfer.synth.motion import Script
from howtransfer.synth.scene import Scene, SceneObject, lowest_z, pose

TASK_TEXT = {
    "pick_place": "pick up the {a} and place it somewhere else on the table",
    "pour": "pick up the {a}, pour from it and put it back down",
    "lay_down": "pick up the standing {a} and lay it down on its side",
    "wipe": "wipe the table with the {a}",
    "drop": "pick up the {a} and drop or toss it while moving",
    "multi_stage": "move the {a}, then move the {b}",
    "regrasp": "place the {a}, let go and pick it up again",
    "tool_use": "pick up the {a} and make a few strokes with it",
    "neg_close_air": "close the hand in the air near the {a} without touching it",
    "neg_hover": "reach over the {a}, hover and retreat",
    "neg_wave": "wave the hand",
}
KIND_NAMES = {
    "box": "box",
    "cylinder": "can",
    "sphere": "ball",
    "mug": "mug",
    "tool": "spatula",
    "eraser": "eraser",
}


@dataclass
class Ctx:
    """Per-demo script context: randomness, speed factor, hand scale."""

    rng: np.random.Generator
    speed: float
    scale: float

    def dur(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi) / self.speed)

    def u(self, lo, hi):
        return self.rng.uniform(lo, hi)


def _translate(T: np.ndarray, d) -> np.ndarray:
    out = T.copy()
    out[:3, 3] += d
    return out


def _free_spot(
    scene: Scene, obj: SceneObject, occupied: list[np.ndarray], ctx: Ctx, near=None, dist=(0.1, 0.22)
) -> np.ndarray:
    """An (x, y) on the table [m] away from other objects' current positions."""
    start = obj.T_world_object[:2, 3] if near is None else near
    xy = start
    for _ in range(200):
        ang = ctx.u(-np.pi, np.pi)
        xy = start + ctx.u(*dist) * np.array([np.cos(ang), np.sin(ang)])
        if not (-0.24 < xy[0] < 0.24 and -0.12 < xy[1] < 0.18):
            continue
        if all(np.linalg.norm(xy - p) > obj.radius_xy + 0.08 for p in occupied):
            return xy
    return xy


def _grasp(
    s: Script,
    ctx: Ctx,
    T_world_object: np.ndarray,
    T_obj_hand: np.ndarray,
    kappa: float,
    grasp: str,
    oid: str,
) -> np.ndarray:
    """Approach, close and hold: returns the grasp pose T_world_hand."""
    G = T_world_object @ T_obj_hand
    s.set_grasp(grasp)
    s.move(pregrasp(G, back=ctx.u(0.05, 0.09), up=ctx.u(0.03, 0.07)), ctx.dur(0.6, 1.1))
    s.close(s.t - ctx.dur(0.2, 0.4), ctx.dur(0.2, 0.35), ctx.u(0.05, 0.2))  # pre-shape
    s.move(G, ctx.dur(0.4, 0.7))
    dwell = ctx.dur(0.12, 0.28)
    t_on = s.t + dwell
    lag = ctx.dur(0.12, 0.45)
    s.close(t_on - lag, lag + ctx.dur(0.03, 0.12), kappa)
    s.wait(dwell + ctx.dur(0.12, 0.25))
    s.grasp_event(oid, t_on)
    return G


def _release(s: Script, ctx: Ctx, T_place_hand: np.ndarray, move_s: float) -> None:
    """Move to the place pose, rest, release, open after a lag, back off."""
    s.move(T_place_hand, move_s)
    dwell = ctx.dur(0.15, 0.3)
    t_rel = s.t + dwell
    lag, d_open = ctx.dur(0.1, 0.4), ctx.dur(0.25, 0.45)
    s.close(t_rel + lag, d_open, 0.0)
    s.wait(dwell + lag + 0.5 * d_open)
    s.release_event(t_rel)
    s.move(pregrasp(s.pose, back=ctx.u(0.04, 0.08), up=ctx.u(0.05, 0.09)), ctx.dur(0.4, 0.7))


def _place_target(obj: SceneObject, xy: np.ndarray, R: np.ndarray) -> np.ndarray:
    T = pose([xy[0], xy[1], 0.0])
    T[:3, :3] = R
    T[2, 3] = -lowest_z(obj.prims, T)
    return T


def _yawed(R: np.ndarray, ctx: Ctx, amp: float = 0.4) -> np.ndarray:
    return Rotation.from_euler("z", ctx.u(-amp, amp)).as_matrix() @ R


def _pick_place(
    s: Script, ctx: Ctx, scene: Scene, obj: SceneObject, T_wo: np.ndarray, xy_target: np.ndarray
) -> np.ndarray:
    """One pick-and-place of obj from pose T_wo; returns the new rest pose."""
    T_oh, kappa, grasp = grasp_for(_at(obj, T_wo), ctx.scale, ctx.rng)
    G = _grasp(s, ctx, T_wo, T_oh, kappa, grasp, obj.object_id)
    lift = ctx.u(0.08, 0.16)
    s.move(_translate(G, [0, 0, lift]), ctx.dur(0.45, 0.8))
    T_t = _place_target(obj, xy_target, _yawed(T_wo[:3, :3], ctx))
    s.move(_translate(T_t @ T_oh, [0, 0, lift]), ctx.dur(0.6, 1.1))
    _release(s, ctx, T_t @ T_oh, ctx.dur(0.4, 0.7))
    return T_t


def _at(obj: SceneObject, T_wo: np.ndarray) -> SceneObject:
    return replace(obj, T_world_object=T_wo)


def _home(s: Script, ctx: Ctx) -> None:
    s.move(home_pose(ctx.rng), ctx.dur(0.6, 1.1))
    s.wait(ctx.dur(0.1, 0.5))


def build(family: str, scene: Scene, ctx: Ctx) -> Script:
    """The script of one demo of ``family`` in ``scene``."""
    s = Script(home_pose(ctx.rng))
    s.wait(ctx.dur(0.15, 0.6))
    objs = [o for o in scene.objects if not o.distractor]
    occupied = [o.T_world_object[:2, 3] for o in scene.objects]
    FAMILIES[family](s, ctx, scene, objs, occupied)
    _home(s, ctx)
    return s


def _fam_pick_place(s, ctx, scene, objs, occ):
    o = objs[0]
    _pick_place(s, ctx, scene, o, o.T_world_object, _free_spot(scene, o, occ[1:], ctx))


def _fam_pour(s, ctx, scene, objs, occ):
    o = objs[0]
    T_wo = o.T_world_object
    T_oh, kappa, grasp = grasp_for(o, ctx.scale, ctx.rng)
    G = _grasp(s, ctx, T_wo, T_oh, kappa, grasp, o.object_id)
    lift = ctx.u(0.12, 0.2)
    s.move(_translate(G, [0, 0, lift]), ctx.dur(0.5, 0.8))
    xy = _free_spot(scene, o, occ[1:], ctx, dist=(0.06, 0.14))
    above = _translate(G, [xy[0] - T_wo[0, 3], xy[1] - T_wo[1, 3], lift + ctx.u(0.0, 0.04)])
    s.move(above, ctx.dur(0.5, 0.9))
    centre = (above @ np.linalg.inv(T_oh))[:3, 3]
    tilted = rot_about(above, centre, above[:3, 0], ctx.rng.choice([-1, 1]) * np.deg2rad(ctx.u(65, 105)))
    s.move(tilted, ctx.dur(0.6, 1.0))
    s.wait(ctx.dur(0.4, 1.0))
    s.move(above, ctx.dur(0.5, 0.9))
    T_t = _place_target(o, T_wo[:2, 3] + ctx.rng.uniform(-0.04, 0.04, 2), T_wo[:3, :3])
    s.move(_translate(T_t @ T_oh, [0, 0, 0.05]), ctx.dur(0.5, 0.8))
    _release(s, ctx, T_t @ T_oh, ctx.dur(0.3, 0.5))


def _fam_lay_down(s, ctx, scene, objs, occ):
    o = objs[0]
    T_wo = o.T_world_object
    T_oh, kappa, grasp = grasp_for(o, ctx.scale, ctx.rng)
    G = _grasp(s, ctx, T_wo, T_oh, kappa, grasp, o.object_id)
    lift = ctx.u(0.12, 0.18)
    up = _translate(G, [0, 0, lift])
    s.move(up, ctx.dur(0.5, 0.8))
    centre = T_wo[:3, 3] + np.array([0, 0, lift])
    # roll about the box axis closest to the forearm: a face of the box lands on the table
    ax = T_wo[:3, :3][:, int(np.argmax(np.abs(T_wo[:3, :2].T @ G[:3, 0])))]
    rolled = rot_about(up, centre, ax, ctx.rng.choice([-1, 1]) * np.pi / 2)
    s.move(rolled, ctx.dur(0.7, 1.1))
    R_new = (rolled @ np.linalg.inv(T_oh))[:3, :3]
    xy = _free_spot(scene, o, occ[1:], ctx, dist=(0.04, 0.12))
    T_t = _place_target(o, xy, R_new)
    s.move(_translate(T_t @ T_oh, [0, 0, 0.06]), ctx.dur(0.4, 0.7))
    _release(s, ctx, T_t @ T_oh, ctx.dur(0.35, 0.6))


def _fam_wipe(s, ctx, scene, objs, occ):
    o = objs[0]
    T_wo = o.T_world_object
    T_oh, kappa, grasp = grasp_for(o, ctx.scale, ctx.rng)
    G = _grasp(s, ctx, T_wo, T_oh, kappa, grasp, o.object_id)
    ang = ctx.u(-np.pi, np.pi)
    d = np.array([np.cos(ang), np.sin(ang), 0.0])
    amp = ctx.u(0.06, 0.12)
    n = int(ctx.rng.integers(2, 5))
    for i in range(n):
        sign = 1 if i % 2 == 0 else -1
        shift = d * amp * (sign if i < n - 1 else 0.5 * sign) + np.r_[ctx.rng.normal(0, 0.01, 2), 0.0]
        s.move(_translate(G, shift), ctx.dur(0.35, 0.6))
    _release(s, ctx, s.pose, 0.05)


def _fam_drop(s, ctx, scene, objs, occ):
    o = objs[0]
    T_wo = o.T_world_object
    T_oh, kappa, grasp = grasp_for(o, ctx.scale, ctx.rng)
    G = _grasp(s, ctx, T_wo, T_oh, kappa, grasp, o.object_id)
    lift = ctx.u(0.08, 0.16)
    up = _translate(G, [0, 0, lift])
    s.move(up, ctx.dur(0.5, 0.8))
    toss = ctx.rng.random() < 0.4  # a quick upward toss instead of a drop while moving
    xy = _free_spot(scene, o, occ[1:], ctx, dist=(0.12, 0.18) if toss else (0.16, 0.26))
    end = _translate(
        up, [xy[0] - T_wo[0, 3], xy[1] - T_wo[1, 3], ctx.u(0.06, 0.1) if toss else ctx.u(-0.02, 0.04)]
    )
    t0 = s.t
    dur = ctx.dur(0.4, 0.55) if toss else ctx.dur(0.6, 0.9)
    s.move(end, dur)
    t_rel = t0 + dur * ctx.u(0.4, 0.6)  # let go while moving
    s.close(t_rel + ctx.dur(0.03, 0.12), ctx.dur(0.2, 0.35), 0.0)
    s.release_event(t_rel, mode="drop")
    s.wait(ctx.dur(0.2, 0.4))


def _fam_multi(s, ctx, scene, objs, occ):
    a, b = objs[0], objs[1]
    occ_b = [p for p in occ if np.linalg.norm(p - a.T_world_object[:2, 3]) > 1e-9]
    Ta = _pick_place(s, ctx, scene, a, a.T_world_object, _free_spot(scene, a, occ_b, ctx))
    s.wait(ctx.dur(0.1, 0.4))
    occ_a = [
        p
        for p in occ
        if np.linalg.norm(p - b.T_world_object[:2, 3]) > 1e-9
        and np.linalg.norm(p - a.T_world_object[:2, 3]) > 1e-9
    ]
    occ_a.append(Ta[:2, 3])
    _pick_place(s, ctx, scene, b, b.T_world_object, _free_spot(scene, b, occ_a, ctx))


def _fam_regrasp(s, ctx, scene, objs, occ):
    o = objs[0]
    T1 = _pick_place(
        s, ctx, scene, o, o.T_world_object, _free_spot(scene, o, occ[1:], ctx, dist=(0.06, 0.14))
    )
    s.wait(ctx.dur(0.2, 0.6))
    _pick_place(s, ctx, scene, o, T1, _free_spot(scene, o, occ[1:], ctx, near=T1[:2, 3], dist=(0.08, 0.16)))


def _fam_tool(s, ctx, scene, objs, occ):
    o = objs[0]
    T_wo = o.T_world_object
    T_oh, kappa, grasp = grasp_for(o, ctx.scale, ctx.rng)
    G = _grasp(s, ctx, T_wo, T_oh, kappa, grasp, o.object_id)
    lift = ctx.u(0.1, 0.15)
    up = _translate(G, [0, 0, lift])
    s.move(up, ctx.dur(0.45, 0.7))
    for _ in range(int(ctx.rng.integers(3, 6))):  # strokes: dip and tilt, then back up
        down = rot_about(
            _translate(up, [0, 0, -ctx.u(0.03, 0.06)]), up[:3, 3], up[:3, 0], np.deg2rad(ctx.u(10, 25))
        )
        s.move(down, ctx.dur(0.22, 0.35))
        s.move(_translate(up, np.r_[ctx.rng.normal(0, 0.02, 2), 0.0]), ctx.dur(0.22, 0.35))
    T_t = _place_target(o, T_wo[:2, 3] + ctx.rng.normal(0, 0.03, 2), T_wo[:3, :3])
    s.move(_translate(T_t @ T_oh, [0, 0, 0.05]), ctx.dur(0.4, 0.6))
    _release(s, ctx, T_t @ T_oh, ctx.dur(0.3, 0.5))


def _fam_close_air(s, ctx, scene, objs, occ):
    o = objs[0]
    T_oh, kappa, grasp = grasp_for(o, ctx.scale, ctx.rng)
    G = o.T_world_object @ T_oh
    near = pregrasp(G, back=ctx.u(0.0, 0.05), up=ctx.u(0.07, 0.12))
    s.set_grasp(grasp)
    s.move(near, ctx.dur(0.9, 1.4))
    s.close(s.t - ctx.dur(0.0, 0.2), ctx.dur(0.3, 0.5), ctx.u(0.6, 1.0))
    s.wait(ctx.dur(0.5, 1.0))
    s.close(s.t, ctx.dur(0.3, 0.5), 0.0)
    s.wait(ctx.dur(0.4, 0.6))


def _fam_hover(s, ctx, scene, objs, occ):
    o = objs[0]
    T_oh, _kappa, grasp = grasp_for(o, ctx.scale, ctx.rng)
    hover = pregrasp(o.T_world_object @ T_oh, back=ctx.u(0.0, 0.04), up=ctx.u(0.08, 0.14))
    s.set_grasp(grasp)
    s.move(hover, ctx.dur(0.9, 1.4))
    s.close(s.t - 0.3, 0.3, ctx.u(0.0, 0.15))
    for _ in range(2):
        s.move(_translate(hover, np.r_[ctx.rng.normal(0, 0.015, 2), ctx.u(-0.01, 0.02)]), ctx.dur(0.4, 0.7))
    s.wait(ctx.dur(0.2, 0.5))
    s.close(s.t, 0.3, 0.0)


def _fam_wave(s, ctx, scene, objs, occ):
    up = pose([ctx.u(-0.1, 0.15), ctx.u(-0.12, 0.06), ctx.u(0.22, 0.3)])
    # fingers up and forward (+x of H), palm facing the cameras' side (+y), forearm down-back
    tilt = ctx.u(0.6, 0.85)
    R = np.stack([[0, np.sin(tilt), np.cos(tilt)], [1.0, 0, 0], [0, np.cos(tilt), -np.sin(tilt)]], axis=1)
    up[:3, :3] = Rotation.from_euler("z", ctx.u(-0.5, 0.5)).as_matrix() @ R
    s.move(up, ctx.dur(0.9, 1.3))
    amp = np.deg2rad(ctx.u(18, 30))
    for i in range(int(ctx.rng.integers(3, 7))):
        sgn = 1 if i % 2 == 0 else -1
        w = rot_about(up, up[:3, 3], up[:3, 2], sgn * amp)
        s.move(_translate(w, up[:3, 1] * sgn * ctx.u(0.02, 0.05)), ctx.dur(0.28, 0.42))
    s.move(up, ctx.dur(0.3, 0.4))


FAMILIES = {
    "pick_place": _fam_pick_place,
    "pour": _fam_pour,
    "lay_down": _fam_lay_down,
    "wipe": _fam_wipe,
    "drop": _fam_drop,
    "multi_stage": _fam_multi,
    "regrasp": _fam_regrasp,
    "tool_use": _fam_tool,
    "neg_close_air": _fam_close_air,
    "neg_hover": _fam_hover,
    "neg_wave": _fam_wave,
}


def task_text(family: str, scene: Scene) -> str:
    """The natural-language task for demo.json "task"."""
    names = [KIND_NAMES[o.kind] for o in scene.objects if not o.distractor] + ["object", "object"]
    return TASK_TEXT[family].format(a=names[0], b=names[1])
