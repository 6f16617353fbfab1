"""The replay stage, pure (paper §4.3 "Success Rate of Evaluative Replay", App. E): every
episode replayed with the floating Panda gripper in MuJoCo and verified; with
``embodiment="panda"`` the Panda arm (howtransfer/replay/arm.py) also tracks every commanded TCP
target by IK, and an unreachable step or a self-collision fails the episode.

Per episode: the scene (howtransfer/replay/scene.py) — the table plane, the episode's objects
as upright cylinders fitted to their bound clouds — then the episode's TCP targets and gripper
opening commands, given at the control rate (``time_s``), are interpolated to every 2 ms
physics step (positions and openings linearly, orientations by slerp) and run open loop with
``mujoco.rollout`` (one C loop, the GIL released) from the first pose, the objects at rest.
The state is read back at each control step (the physics step nearest its time, at most 1 ms
off; ``set_state`` recomputes positions and contacts, so nothing lags) and the checks of
howtransfer/replay/checks.py give the verdict.

Frames and units: world frame, metres, seconds, quat_xyzw (MuJoCo's wxyz stays inside
gripper.py); the TCP is DESIGN §6's (+z approach, +y closing); openings are pad gaps [m].

Same input, same result: each episode gets its own model and MjData, MuJoCo is deterministic
on one thread, and episodes run in ``threads`` worker threads whose results are collected in
episode order, so the schedule changes nothing.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from howtransfer.geometry import se3, so3
from howtransfer.replay import arm as A
from howtransfer.replay import checks as C
from howtransfer.replay import gripper as G
from howtransfer.replay.config import ReplayConfig
from howtransfer.replay.scene import (
    BOX,
    BoundCloud,
    GripperGeometry,
    ObjectModel,
    SegmentObject,
    match_objects,
)
from howtransfer.traj import episodes as E

GRIPPER_MODEL = f"robosuite 1.5.2 {G.GRIPPER_XML} (MIT)"


@dataclass(frozen=True)
class ReplayInputs:
    """episodes: the episodes stage's plans (T_world_tcp [m, xyzw] and gripper opening commands
    [m] per control step); fps [Hz] of the demo, whose frames number ``segments`` (segment,
    onset, release) and the smoothed wrist T_world_wrist_seq (T, 4, 4) [m] (NaN where unknown);
    bound_clouds: scene_geometry's per-candidate object clouds at rest; clearance_points_m (M, 3)
    the clearance cloud, world [m]; the table plane n·x = table_height_m; asset_dir: the
    robosuite model folder (`make env`)."""

    episodes: tuple[E.Episode, ...]
    fps: float
    segments: tuple[tuple[int, int, int], ...]
    T_world_wrist_seq: np.ndarray
    bound_clouds: tuple[BoundCloud, ...]
    clearance_points_m: np.ndarray
    table_normal: np.ndarray
    table_height_m: float
    asset_dir: Path | str
    # (segment, mode, variant) of an augmented trajectory -> (frames (n,), offset (n, 3) [m], world): how far the
    # variant moves the TCP from the refined trajectory it was made from at each frame (trajectories stage)
    path_offsets: dict = field(default_factory=dict)


@dataclass(frozen=True)
class EpisodeReplay:
    """One replayed episode: verdict (``verified`` | ``failed``), reason (the first failing
    check's code, "" when verified), the step it failed at (−1), every failure in time order,
    metrics (episode and per segment), the objects; and per control step (n): the simulated
    TCP pose (n, 3) [m] / (n, 4) xyzw, pad opening (n,) [m], every object's pose (n, J, 3) /
    (n, J, 4), the current segment's object index (n,) (−1 outside segments or without one),
    both fingers on that object (n,), the gripper touching the table (n,)."""

    index: int
    verdict: str
    reason: str
    step: int
    message: str
    failures: tuple[C.Failure, ...]
    metrics: dict
    segments: tuple[dict, ...]
    objects: tuple[ObjectModel, ...]
    time_s: np.ndarray
    phase: tuple[str, ...]
    segment: np.ndarray
    tcp_position_m: np.ndarray
    tcp_quat_xyzw: np.ndarray
    opening_m: np.ndarray
    object_index: np.ndarray
    object_position_m: np.ndarray
    object_quat_xyzw: np.ndarray
    pads_on_object: np.ndarray
    gripper_on_table: np.ndarray
    joints: np.ndarray | None = None  # replay.embodiment=panda: the arm's IK joint positions (n, 7) [rad]


@dataclass(frozen=True)
class ReplayResult:
    episodes: tuple[EpisodeReplay, ...]
    table_normal: np.ndarray
    table_height_m: float
    gripper: dict = field(default_factory=dict)  # model, TCP offset, timestep, grip force: what re-rendering needs


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo's wxyz -> quat_xyzw with w >= 0 (as gripper.GripperScene's readings)."""
    q = wxyz[[1, 2, 3, 0]]
    return -q if q[3] < 0 else q


# ---- commands ----------------------------------------------------------------------------------
def physics_commands(time_s: np.ndarray, position_m: np.ndarray, quat_xyzw: np.ndarray, gripper_m: np.ndarray,
                     dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Control-rate commands at every physics step c = 1 … N (time c·dt up to the last control
    time): TCP position (N, 3) lerped, quat_xyzw (N, 4) slerped, opening (N,) lerped between
    the control steps; and for each control step the number of physics steps done at its time."""
    t = np.asarray(time_s, float)
    n_phys = int(round(t[-1] / dt)) if len(t) else 0
    tc = np.arange(1, n_phys + 1) * dt
    i = np.clip(np.searchsorted(t, tc, side="right") - 1, 0, max(len(t) - 2, 0))
    j = np.minimum(i + 1, len(t) - 1)
    span = np.where(t[j] > t[i], t[j] - t[i], 1.0)
    a = np.clip((tc - t[i]) / span, 0.0, 1.0)
    pos = position_m[i] + a[:, None] * (position_m[j] - position_m[i])
    quat = so3.slerp(quat_xyzw[i], quat_xyzw[j], a)
    width = gripper_m[i] + a * (gripper_m[j] - gripper_m[i])
    done = np.clip(np.round(t / dt).astype(int), 0, n_phys)
    return pos, quat, width, done


# ---- scene --------------------------------------------------------------------------------------
def gripper_params(cfg: ReplayConfig) -> G.GripperParams:
    """The floating gripper's physics as the replay configures it."""
    return G.GripperParams(max_force_n=cfg.grip_force_n, pad_solref=tuple(cfg.pad_solref), pad_solimp=tuple(cfg.pad_solimp),
                           pad_solmix=cfg.pad_solmix)


def build_scene(inputs: ReplayInputs, objects: tuple[ObjectModel, ...], ep: E.Episode, cfg: ReplayConfig
                ) -> G.GripperScene:
    """The table (centred under the episode's mean TCP), the gripper and the episode's objects."""
    n = np.asarray(inputs.table_normal, float)
    known = ep.position_m[np.isfinite(ep.position_m).all(axis=1)]
    spec = G.scene_spec(inputs.asset_dir, params=gripper_params(cfg),
                        table_height_m=inputs.table_height_m, table_normal=n,
                        table_center=known.mean(axis=0) if len(known) else None)
    for o in objects:
        if o.kind == BOX:
            G.add_box(spec, o.name, o.size_m, o.rest_position_m, o.rest_quat_xyzw,
                      density=cfg.density_kg_m3, friction=cfg.object_friction, condim=cfg.object_condim)
        else:
            G.add_cylinder(spec, o.name, *o.size_m, o.rest_position_m, o.rest_quat_xyzw,
                           density=cfg.density_kg_m3, friction=cfg.object_friction, condim=cfg.object_condim)
    return G.compile_scene(spec)


# ---- simulation ---------------------------------------------------------------------------------
def simulate(sc: G.GripperScene, ep: E.Episode, objects: tuple[ObjectModel, ...], inputs: ReplayInputs,
             cfg: ReplayConfig) -> C.Trace:
    """Replay the episode's commands from its first pose and read the state at every control step."""
    m, d = sc.model, sc.data
    nrm = np.asarray(inputs.table_normal, float)
    n, J = len(ep.phase), len(objects)
    out = {
        "tcp_position_m": np.full((n, 3), np.nan), "tcp_quat_xyzw": np.full((n, 4), np.nan),
        "opening_m": np.full(n, np.nan), "object_position_m": np.full((n, J, 3), np.nan),
        "object_quat_xyzw": np.full((n, J, 4), np.nan), "finger_touch": np.zeros((n, J, 2), bool),
        "gripper_touch": np.zeros((n, J), bool), "table_touch": np.zeros(n, bool),
        "table_contact_depth_m": np.zeros(n), "gripper_low_m": np.full(n, np.nan), "clearance_depth_m": np.zeros(n),
        "max_qvel": np.zeros(n),
    }
    bad = np.flatnonzero(~(np.isfinite(ep.position_m).all(axis=1) & np.isfinite(ep.quat_xyzw).all(axis=1)
                           & np.isfinite(ep.gripper_m)))
    n_ok = int(bad[0]) if len(bad) else n  # simulate up to the first non-finite command
    if n_ok == 0:
        return C.Trace(**out, unstable_step=0, unstable_message="non-finite command at step 0")
    pos, quat, width, done = physics_commands(ep.time_s[:n_ok], ep.position_m[:n_ok], ep.quat_xyzw[:n_ok],
                                              ep.gripper_m[:n_ok], sc.timestep_s)
    sc.reset(ep.position_m[0], ep.quat_xyzw[0], float(ep.gripper_m[0]))
    state0 = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(m, d, state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    states = sc.rollout(pos, quat, width) if len(pos) else np.zeros((0, len(state0)))
    # divergence: NaN, MuJoCo's reset on a bad acceleration (time jumps back), exploding velocity
    qvel = np.abs(states[:, 1 + m.nq:1 + m.nq + m.nv])
    speed = np.where(np.isfinite(qvel).all(axis=1), qvel.max(axis=1, initial=0.0), np.inf)
    expected = np.arange(1, len(states) + 1) * sc.timestep_s
    broken = ~np.isfinite(states).all(axis=1) | (np.abs(states[:, 0] - expected) > sc.timestep_s / 2) | (speed > cfg.max_qvel)
    first_bad = int(np.flatnonzero(broken)[0]) if broken.any() else -1
    unstable, why = -1, ""
    if first_bad >= 0:
        unstable = int(np.searchsorted(done, first_bad + 1))  # the first control step at or after it
        why = ("NaN state" if not np.isfinite(states[first_bad]).all() else
               "MuJoCo reset the simulation (bad acceleration)" if abs(states[first_bad, 0] - expected[first_bad]) > sc.timestep_s / 2
               else f"|qvel| {speed[first_bad]:.0f} > {cfg.max_qvel:g}")
        why = f"{why} at t = {expected[first_bad]:.3f} s"
    if n_ok < n and (unstable < 0 or n_ok < unstable):
        unstable, why = n_ok, f"non-finite command at step {n_ok}"
    gg = GripperGeometry(sc)
    obj_body = [m.body(o.name).id for o in objects]
    body_obj = {b: j for j, b in enumerate(obj_body)}
    finger_of = {g: f for f, gs in enumerate(sc.finger_geom_ids) for g in gs}
    gripper_geoms = set(sc.collision_geom_ids)
    table = m.geom(G.TABLE).id
    clear = np.asarray(inputs.clearance_points_m, float).reshape(-1, 3)
    clear = clear[np.isfinite(clear).all(axis=1)]
    low_geom = np.full(n, -1)
    tcp, wxyz = m.site(G.TCP_SITE).id, np.empty(4)
    prev = 0
    for i in range(n if unstable < 0 else unstable):
        c = int(done[i])
        sc.set_state(state0 if c == 0 else states[c - 1])
        out["max_qvel"][i] = float(speed[prev:c].max()) if c > prev else (out["max_qvel"][i - 1] if i else 0.0)
        prev = c
        mujoco.mju_mat2Quat(wxyz, d.site_xmat[tcp])
        out["tcp_position_m"][i], out["tcp_quat_xyzw"][i], out["opening_m"][i] = d.site_xpos[tcp], _xyzw(wxyz), sc.opening_m()
        for j, o in enumerate(objects):
            out["object_position_m"][i, j], out["object_quat_xyzw"][i, j] = sc.object_pose(o.name)
        for g1, g2, dist in zip(d.contact.geom[: d.ncon, 0], d.contact.geom[: d.ncon, 1], d.contact.dist[: d.ncon]):
            for mine, other in ((int(g1), int(g2)), (int(g2), int(g1))):
                if mine not in gripper_geoms:
                    continue
                if other == table:
                    out["table_touch"][i] = True
                    out["table_contact_depth_m"][i] = max(out["table_contact_depth_m"][i], -float(dist))
                j = body_obj.get(int(m.geom_bodyid[other]))
                if j is not None:
                    out["gripper_touch"][i, j] = True
                    if mine in finger_of:
                        out["finger_touch"][i, j, finger_of[mine]] = True
        out["gripper_low_m"][i], low_geom[i] = gg.lowest_height(d, nrm, inputs.table_height_m)
        out["clearance_depth_m"][i] = gg.max_depth(d, clear)
    names = np.array([""] + [m.geom(g).name.removeprefix(G.PREFIX) for g in range(m.ngeom)], dtype=object)
    return C.Trace(**out, gripper_low_geom=names[low_geom + 1], unstable_step=unstable, unstable_message=why)


# ---- one episode ---------------------------------------------------------------------------------
def episode_objects(ep: E.Episode, inputs: ReplayInputs, cfg: ReplayConfig
                    ) -> tuple[tuple[ObjectModel, ...], tuple[SegmentObject, ...]]:
    """The episode's objects and each of its segments' object (scene.match_objects), matched at
    the segment's first contact-phase TCP (its last close step when it has no contact step)."""
    phase = np.asarray(ep.phase)
    order = [int(k) for k in dict.fromkeys(ep.segment[ep.segment >= 0].tolist())]
    first = []
    for k in order:
        steps = np.flatnonzero((ep.segment == k) & (phase == E.CONTACT))
        if not len(steps):
            steps = np.flatnonzero((ep.segment == k) & (phase == E.CLOSE))[::-1]
        first.append((k, ep.position_m[steps[0]] if len(steps) else np.full(3, np.nan)))
    segs = {k: (s, e) for k, s, e in inputs.segments}
    for k in order:  # a segment the episodes stage planned but contacts no longer has: no frames
        segs.setdefault(k, (0, -1))
    n = np.asarray(inputs.table_normal, float)
    return match_objects(first, segs, inputs.bound_clouds, inputs.T_world_wrist_seq, n / np.linalg.norm(n),
                         inputs.table_height_m, cfg, inputs.fps)


# ---- arm -----------------------------------------------------------------------------------------
def arm_base(ep: E.Episode, inputs: ReplayInputs, cfg: ReplayConfig) -> np.ndarray:
    """T_world_base (4, 4) of the Panda: ``arm_base_pose`` (x, y, z [m], yaw [rad] about the table
    normal from world x projected on the table) or arm.default_base at ``arm_base_offset_m``."""
    n = np.asarray(inputs.table_normal, float)
    n = n / np.linalg.norm(n)
    if cfg.arm_base_pose is None:
        ok = np.isfinite(ep.position_m).all(axis=1)
        T = se3.make(np.broadcast_to(np.eye(3), (int(ok.sum()), 3, 3)), ep.position_m[ok])  # default_base reads positions
        return A.default_base(T, n, inputs.table_height_m, cfg.arm_base_offset_m)
    x0 = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x0 = x0 - (x0 @ n) * n
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(n, x0)
    yaw = cfg.arm_base_pose[3]
    x = np.cos(yaw) * x0 + np.sin(yaw) * y0
    return se3.make(np.stack([x, np.cross(n, x), n], axis=1), np.asarray(cfg.arm_base_pose[:3], float))


def arm_check(ep: E.Episode, inputs: ReplayInputs, cfg: ReplayConfig, tcp_offset_m: float
              ) -> tuple[np.ndarray, list[C.Failure], dict]:
    """The Panda's joints (n, 7) [rad] from mink IK along the episode's commanded TCP targets (up to
    the first non-finite one; NaN after), its failures (``replay.unreachable`` /
    ``replay.self_collision`` at the first failing step) and metrics."""
    n = len(ep.phase)
    ok = np.isfinite(ep.position_m).all(axis=1) & np.isfinite(ep.quat_xyzw).all(axis=1)
    n_ok = int(np.argmin(ok)) if not ok.all() else n
    q = np.full((n, 7), np.nan)
    base = arm_base(ep, inputs, cfg)
    if n_ok == 0:
        return q, [], {"arm_base": base[:3, 3].tolist()}
    seq = se3.make(so3.quat_to_matrix(ep.quat_xyzw[:n_ok]), ep.position_m[:n_ok])
    r = A.reachability(A.arm_model(inputs.asset_dir, base, tcp_offset_m), seq,
                       A.ArmParams(pos_tol_m=cfg.arm_pos_tol_m, rot_tol_rad=cfg.arm_rot_tol_rad))
    q[:n_ok] = r.q
    metrics = {"arm_pos_err_max_m": float(r.pos_err_m.max()), "arm_rot_err_max_rad": float(r.rot_err_rad.max()),
               "arm_base": base[:3, 3].tolist()}
    fails = []
    if r.first_failure >= 0:
        t = r.first_failure
        seg = int(ep.segment[t])
        if r.reason == "self_collision":
            fails.append(C.Failure(C.SELF_COLLISION, t, seg, f"two Panda links collide in {ep.phase[t]}"))
        else:
            why = ("a joint at its limit" if r.reason == "joint_limit" else
                   f"TCP {r.pos_err_m[t] * 1000:.0f} mm / {np.degrees(r.rot_err_rad[t]):.0f}° from its target")
            fails.append(C.Failure(C.UNREACHABLE, t, seg, f"the Panda cannot reach step {t} ({ep.phase[t]}): {why}"))
    return q, fails, metrics


def planned_paths(ep: E.Episode, seg_objects: tuple[SegmentObject, ...], path_offsets: dict
                  ) -> tuple[SegmentObject, ...]:
    """The object path each segment of the episode plans (design): the demonstrated path, moved
    at every frame by the offset of the episode's trajectory variant from the refined one (an
    augmented variant deforms the carry on purpose; App. D). Positions only: augmentation keeps
    the orientations."""
    chosen = {s: (m, v) for s, m, v, _ in ep.choice}
    out = []
    for so in seg_objects:
        off = path_offsets.get((so.segment, *chosen.get(so.segment, (-1, -1))))
        if off is None or not len(so.demo_path):
            out.append(so)
            continue
        frames, d = off
        path = so.demo_path.copy()
        at = np.asarray(frames, int) - so.onset
        ok = (at >= 0) & (at < len(path))
        path[at[ok], :3, 3] += np.asarray(d, float)[ok]
        out.append(replace(so, demo_path=path))
    return tuple(out)


def replay_episode(ep: E.Episode, inputs: ReplayInputs, cfg: ReplayConfig) -> EpisodeReplay:
    """Build the episode's scene, replay it, check it (and, for ``panda``, the arm's reach)."""
    objects, seg_objects = episode_objects(ep, inputs, cfg)
    seg_objects = planned_paths(ep, seg_objects, inputs.path_offsets)
    sc = build_scene(inputs, objects, ep, cfg)
    trace = simulate(sc, ep, objects, inputs, cfg)
    n = np.asarray(inputs.table_normal, float)
    spans = C.segment_spans(ep, seg_objects, inputs.fps)
    fails, metrics, seg_metrics = C.evaluate(trace, ep, spans, n / np.linalg.norm(n), cfg)
    joints = None
    if cfg.embodiment == "panda":
        joints, arm_fails, arm_metrics = arm_check(ep, inputs, cfg, sc.tcp_offset_m)
        fails = sorted(fails + arm_fails, key=lambda x: (x.step, C.CHECKS.index(x.code)))
        metrics = {**metrics, **arm_metrics}
    verdict, reason, step, message = C.verdict(fails)
    obj_of_seg = {sp.segment: sp.object for sp in spans}
    obj_idx = np.array([obj_of_seg.get(int(k), -1) if k >= 0 else -1 for k in ep.segment], np.int32)
    rows = np.arange(len(obj_idx))
    pads = np.zeros(len(obj_idx), bool)
    has = obj_idx >= 0
    pads[has] = trace.finger_touch[rows[has], obj_idx[has]].all(axis=1)
    return EpisodeReplay(ep.index, verdict, reason, step, message, tuple(fails), metrics, tuple(seg_metrics), objects,
                         ep.time_s, tuple(ep.phase), np.asarray(ep.segment, np.int32), trace.tcp_position_m,
                         trace.tcp_quat_xyzw, trace.opening_m, obj_idx, trace.object_position_m, trace.object_quat_xyzw,
                         pads, trace.table_touch, joints)


def gripper_info(asset_dir: Path | str, cfg: ReplayConfig) -> dict:
    """What a later re-rendering needs to know about the simulated gripper."""
    sc = G.compile_scene(G.scene_spec(asset_dir, params=gripper_params(cfg)))
    return {"model": GRIPPER_MODEL, "embodiment": cfg.embodiment, "tcp_offset_m": sc.tcp_offset_m, "gap_at_zero_m": sc.gap_at_zero_m,
            "timestep_s": sc.timestep_s, "max_force_n": cfg.grip_force_n, "mujoco": mujoco.__version__}


def run(inputs: ReplayInputs, config: ReplayConfig) -> ReplayResult:
    """Replay and verify every episode (none: an empty result, without looking for the models).
    A missing gripper model raises gripper.ModelMissingError (``backend.model_missing``);
    everything else about an episode is a reason code in its result."""
    n = np.asarray(inputs.table_normal, float)
    n = n / np.linalg.norm(n)
    if not inputs.episodes:  # nothing to simulate: no model needed
        return ReplayResult((), n, inputs.table_height_m, {"model": GRIPPER_MODEL})
    info = gripper_info(inputs.asset_dir, config)  # also: the model files exist
    if config.threads == 1 or len(inputs.episodes) == 1:
        eps = [replay_episode(ep, inputs, config) for ep in inputs.episodes]
    else:
        with ThreadPoolExecutor(max_workers=min(config.threads, len(inputs.episodes))) as pool:
            eps = list(pool.map(lambda ep: replay_episode(ep, inputs, config), inputs.episodes))
    return ReplayResult(tuple(eps), n, inputs.table_height_m, info)


def simulated_seconds(result: ReplayResult) -> float:
    """Total simulated time [s] of a result (for speed figures)."""
    return float(sum(ep.time_s[-1] for ep in result.episodes if len(ep.time_s)))

