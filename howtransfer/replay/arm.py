"""Arm reachability of a TCP trajectory with the Franka Panda (issue 12, ``replay.embodiment=panda``).

Model: robosuite 1.5.2's ``robots/panda/robot.xml`` with ``grippers/panda_gripper.xml`` attached
unrotated at its ``right_hand`` flange (as robosuite does), both installed by ``make env``; the
TCP site sits ``tcp_offset_m`` along the hand's +z (the same TCP as the floating gripper of
:mod:`howtransfer.replay.gripper`, DESIGN §6).

Method: differential IK with mink (a frame task on the TCP site, the model's joint limits as
constraints, the daqp QP solver) along the episode, warm-started from the previous step's
joints; per step it iterates until the TCP is within ``pos_tol_m`` / ``rot_tol_rad`` of its
target or ``max_iters`` is spent. Each step's solution is then checked: joints inside their
limits, the TCP error within tolerance (reachable), and no contact between two robot bodies
(self-collision; MuJoCo already ignores parent–child pairs). This is a kinematic check on the
physically replayed TCP path (the floating gripper carries the contact physics), not a torque-
controlled arm simulation. Frames: world [m], quat_xyzw at the boundary; the base pose is
T_world_base (4, 4).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from howtransfer.geometry import se3
from howtransfer.replay.gripper import arm_model_path, gripper_model_path

FLANGE = "right_hand"
TCP_SITE = "arm_tcp"
JOINTS = tuple(f"joint{i}" for i in range(1, 8))
Q_HOME = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)  # design: robosuite's Panda init_qpos, elbow up, hand down


@dataclass(frozen=True)
class ArmParams:
    """IK and check parameters (all design choices; documented in the module docstring)."""

    pos_tol_m: float = 0.005  # a step is reachable when the TCP ends within 5 mm …
    rot_tol_rad: float = 0.05  # … and 3° of its target
    max_iters: int = 30  # IK iterations per step (warm-started: 1–3 suffice while tracking)
    first_iters: int = 400  # IK iterations for the first step, reached from q_home (a long way)
    ik_dt_s: float = 0.05  # integration step of the differential IK [s]
    damping: float = 1e-4  # Levenberg–Marquardt damping of the IK QP
    orientation_cost: float = 0.5  # relative weight of the TCP orientation in the frame task
    q_home: tuple[float, ...] = Q_HOME


@dataclass(frozen=True)
class ArmResult:
    """Per step (T,): joint positions q (T, 7) [rad], TCP position error [m], orientation error
    [rad], joints within limits, self-collision; the first unreachable step (−1: none)."""

    q: np.ndarray
    pos_err_m: np.ndarray
    rot_err_rad: np.ndarray
    within_limits: np.ndarray
    self_collision: np.ndarray
    first_failure: int
    reason: str  # "" | "unreachable" | "joint_limit" | "self_collision"


def arm_model(asset_dir: Path | str, T_world_base: np.ndarray, tcp_offset_m: float) -> mujoco.MjModel:
    """The Panda arm at T_world_base with the Franka hand on its flange and a TCP site."""
    spec = mujoco.MjSpec.from_file(str(arm_model_path(asset_dir)))  # both raise ModelMissingError when absent
    gripper = mujoco.MjSpec.from_file(str(gripper_model_path(asset_dir)))
    for act in list(spec.actuators):  # torque motors are not used by a kinematic check
        spec.delete(act)
    base = spec.worldbody.first_body()
    p, q = se3.to_pos_quat(np.asarray(T_world_base, float))
    base.pos = p.tolist()
    base.quat = [q[3], q[0], q[1], q[2]]  # MuJoCo wxyz
    flange = spec.body(FLANGE)
    flange.add_frame().attach_body(gripper.worldbody.first_body(), "hand_", "")
    for act in list(spec.actuators):
        spec.delete(act)
    flange.add_site(name=TCP_SITE, pos=[0.0, 0.0, tcp_offset_m], size=[0.004] * 3)
    return spec.compile()


def _self_collision(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
    """A contact between two robot bodies, not both of the hand (its fingers touch each other
    when closed, as in the floating gripper, which excludes them)."""
    for i in range(data.ncon):
        c = data.contact[i]
        a, b = model.body(model.geom_bodyid[c.geom1]).name, model.body(model.geom_bodyid[c.geom2]).name
        if not (a.startswith("hand_") and b.startswith("hand_")):
            return True
    return False


def reachability(model: mujoco.MjModel, T_world_tcp_seq: np.ndarray, params: ArmParams = ArmParams()) -> ArmResult:
    """Track the TCP targets (T, 4, 4) [m] with differential IK and check every step."""
    import mink

    T_world_tcp_seq = np.asarray(T_world_tcp_seq, float)
    n = len(T_world_tcp_seq)
    conf = mink.Configuration(model)
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in JOINTS]
    qadr = np.array([model.jnt_qposadr[j] for j in jids])
    lo, hi = model.jnt_range[jids, 0], model.jnt_range[jids, 1]
    q0 = conf.q.copy()
    q0[qadr] = params.q_home
    conf.update(q0)
    task = mink.FrameTask(TCP_SITE, "site", position_cost=1.0, orientation_cost=params.orientation_cost)
    limits = [mink.ConfigurationLimit(model)]
    q = np.zeros((n, 7))
    perr, rerr = np.zeros(n), np.zeros(n)
    inside, selfc = np.ones(n, bool), np.zeros(n, bool)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, TCP_SITE)
    data = conf.data
    for t in range(n):
        target = T_world_tcp_seq[t]
        task.set_target(mink.SE3.from_matrix(target))
        for _ in range(params.first_iters if t == 0 else params.max_iters):
            v = mink.solve_ik(conf, [task], params.ik_dt_s, "daqp", damping=params.damping, limits=limits)
            conf.integrate_inplace(v, params.ik_dt_s)
            R = data.site_xmat[site].reshape(3, 3)
            perr[t] = float(np.linalg.norm(data.site_xpos[site] - target[:3, 3]))
            c = np.clip((np.trace(R.T @ target[:3, :3]) - 1) / 2, -1.0, 1.0)
            rerr[t] = float(np.arccos(c))
            if perr[t] <= params.pos_tol_m and rerr[t] <= params.rot_tol_rad:
                break
        q[t] = conf.q[qadr]
        inside[t] = bool(np.all(q[t] >= lo - 1e-6) & np.all(q[t] <= hi + 1e-6))
        mujoco.mj_collision(model, data)
        selfc[t] = _self_collision(model, data)
    reach = (perr <= params.pos_tol_m) & (rerr <= params.rot_tol_rad)
    fails = [(np.flatnonzero(~reach), 0, "unreachable"), (np.flatnonzero(~inside), 1, "joint_limit"),
             (np.flatnonzero(selfc), 2, "self_collision")]  # at one step, an unreachable target explains the rest
    first = min(((int(ix[0]), k, why) for ix, k, why in fails if len(ix)), default=(-1, 0, ""))
    return ArmResult(q, perr, rerr, inside, selfc, first[0], first[2])


REACH_MIN_M = 0.25  # design: targets closer than this to the base's vertical axis fold the arm onto itself (link1-link6)
REACH_MAX_M = 0.80  # Franka datasheet: 855 mm maximum reach from the shoulder (joint 2), less a margin
SHOULDER_M = 0.333  # Panda: joint 2 sits 0.333 m above the base
COMFORT_M = 0.05  # design: a placement whose every target is this far inside both limits is good enough


def reach_margin(P: np.ndarray, T_world_base: np.ndarray) -> float:
    """The smallest margin [m] of the targets P (N, 3) inside the Panda's reach from T_world_base:
    min over targets of (distance from the base's vertical axis − REACH_MIN_M) and (REACH_MAX_M −
    distance from the shoulder); negative when some target is out of that shell."""
    B = np.asarray(T_world_base, float)
    d = np.asarray(P, float) - B[:3, 3]
    up = B[:3, 2]
    h = d @ up
    radial = np.linalg.norm(d - h[:, None] * up, axis=1)
    shoulder = np.linalg.norm(d - SHOULDER_M * up, axis=1)
    return float(min((radial - REACH_MIN_M).min(), (REACH_MAX_M - shoulder).min()))


def default_base(T_world_tcp_seq: np.ndarray, table_normal, table_height_m: float, offset_m: float = 0.55) -> np.ndarray:
    """T_world_base (4, 4) on the table plane, facing the work area's centre (the mean TCP position
    projected on the plane; +x of the base towards it). Preferred: ``offset_m`` from the centre
    towards where the episode starts (the person's hand at rest: the robot stands where the person
    sat; robosuite mounts the Panda 0.56 m behind the table centre). When that placement leaves a
    target within COMFORT_M of the reach limits (a start near the centre puts the base under the
    hand), the placement (24 directions × offsets 0.40–0.75 m) that is comfortable and nearest
    the preferred direction and offset is taken, or else the one with the largest reach margin
    (:func:`reach_margin`). Falls back to world −x when the start is over the centre."""
    P = np.asarray(T_world_tcp_seq, float)[:, :3, 3]
    P = P[np.isfinite(P).all(axis=1)]
    n = np.asarray(table_normal, float)
    n = n / np.linalg.norm(n)
    flat = lambda v: v - (v @ n) * n  # noqa: E731
    centre = P.mean(axis=0)
    centre = centre - (centre @ n - table_height_m) * n
    d = flat(P[0] - centre)
    if np.linalg.norm(d) < 0.05:
        d = flat(np.array([-1.0, 0.0, 0.0]))
    d = d / np.linalg.norm(d)
    e = np.cross(n, d)

    def place(direction: np.ndarray, r: float) -> np.ndarray:
        x = -direction
        return se3.make(np.stack([x, np.cross(n, x), n], axis=1), centre + r * direction)

    best = place(d, offset_m)
    if reach_margin(P, best) >= COMFORT_M:
        return best
    options = []
    for k in range(24):
        a = 2 * np.pi * k / 24
        direction = np.cos(a) * d + np.sin(a) * e
        for r in np.arange(0.40, 0.751, 0.05):
            T = place(direction, float(r))
            cost = min(a, 2 * np.pi - a) + abs(r - offset_m)  # how far from the preferred placement
            options.append((reach_margin(P, T), cost, T))
    comfy = [o for o in options if o[0] >= COMFORT_M]
    return min(comfy, key=lambda o: o[1])[2] if comfy else max(options, key=lambda o: o[0])[2]
