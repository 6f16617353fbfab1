"""A floating Franka Panda gripper in MuJoCo that lifts objects: the physics half of replaying
TCP trajectories (issue 12).

Model: robosuite 1.5.2's ``grippers/panda_gripper.xml`` (Franka hand collision meshes and
fingertip pads, MIT), installed by ``make env`` under ``.cache/models/robosuite``
(scripts/fetch_robot_models.py); the folder is a function argument here, never a fixed path.

Frames (all poses are world frame, metres; quaternions at this module's boundary are quat_xyzw,
MuJoCo's wxyz stays behind ``_mj_quat`` / ``_xyzw``):

- hand: the gripper file's own frame. robosuite attaches the gripper unrotated at the arm's
  ``right_hand`` body, so this is also the Panda flange frame a later reachability check uses.
  +z points from the palm to the fingertips, the fingers slide along ±y.
- TCP (DESIGN §6): the hand frame shifted along +z to the centre between the two fingertip pads
  (``GripperScene.tcp_offset_m``, 0.0934 m for this model), same axes: +z the approach direction,
  +y the closing axis (pointing at finger 1, robosuite's ``leftfinger``), +x = y × z.
- mocap: the kinematic target body, at the hand frame: T_world_mocap = T_world_tcp @ T_tcp_mocap
  with T_tcp_mocap a pure translation by -tcp_offset_m along z (``tcp_to_mocap``).

Why a mocap weld and not six actuated joints: the weld is a soft equality solved together with the
contacts, so the hand tracks the commanded pose without steady-state error, without per-axis gains
to tune against the hand's (robosuite's, non-physical 0.09 kg m²) inertia and without Euler-angle
joint chains, stays stable at a 2 ms step, and yields compliantly when a commanded pose presses into
the table or the object. Its anchor is the TCP, so orientation errors do not move the TCP. The
hand's own weight is cancelled by gravity compensation (an arm carries it), so the weld only
carries what the hand holds. The price: the weld's force is not limited, a pose commanded deep into
the table pushes hard (the replay has to read the contacts).

Fingers: coupled as in the Franka hand (one motor, both fingers move symmetrically): a joint
equality q2 = -q1 and one position servo on the opening tendon L = q1 - q2 [m]; the pad gap is
L + ``gap_at_zero_m``. The servo's force is limited to ``max_force_n``, the force each pad presses
with (the Franka hand's continuous grasping force, 70 N; robosuite limits each finger of this model
to 20 N). Its gain saturates that force 1 cm short of the target, so "close" (opening 0) on any
object wider than 1 cm squeezes with the full force, like the Franka grasp command.

Physics (DESIGN §10): elliptic friction cones with impratio 10 (stiff, little creep in the
friction directions: a held object does not slide out), implicitfast integration (the finger
servo's damping and the stiff joint damping are integrated implicitly), a 2 ms step (robosuite's
and MuJoCo Menagerie's Panda step; the pads' contact time constant, 10 ms, must stay at least two
steps; the pads' 4 ms is two), shadows and multisampling off for offscreen rendering (a frame costs 40x more otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from howtransfer.errors import BackendUnavailableError
from howtransfer.geometry import se3, so3

GRIPPER_XML = "grippers/panda_gripper.xml"
ARM_XML = "robots/panda/robot.xml"
PREFIX = "panda_"  # name prefix of everything attached from the gripper file
HAND = "hand"
MOCAP = "hand_mocap"
TCP_SITE = "tcp"
OPENING_TENDON = "gripper_opening"
OPENING_ACTUATOR = "gripper"
TABLE = "table"
FINGER_JOINTS = (PREFIX + "finger_joint1", PREFIX + "finger_joint2")
PADS = (PREFIX + "finger1_pad_collision", PREFIX + "finger2_pad_collision")
MAX_OPENING_M = 0.08  # Franka hand stroke: 2 x 40 mm finger travel (the joint ranges of the model)
DEFAULT_FRICTION = (1.0, 0.005, 0.0001)  # MuJoCo's default sliding, torsional, rolling coefficients
DEFAULT_DENSITY = 1000.0  # kg/m³: water, a plastic/wooden household object's order of magnitude
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS  # what rollout returns and set_state loads
_CONTROL = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT


class ModelMissingError(BackendUnavailableError):
    """A robot model file is not installed (``backend.model_missing``)."""

    default_code = "backend.model_missing"


@dataclass(frozen=True)
class GripperParams:
    """Physics and control of the floating gripper; every default says where it comes from."""

    max_force_n: float = 70.0  # Franka Hand datasheet: 70 N continuous grasping force (140 N peak)
    force_saturation_m: float = 0.01  # design: the servo reaches max_force_n this far from its target
    finger_damping_ratio: float = 1.0  # design: the opening servo is critically damped (no finger bounce)
    pad_friction: tuple[float, float, float] = (2.0, 0.05, 0.0001)  # robosuite's fingertip pads
    pad_condim: int = 4  # design: torsional friction at the pads keeps a held object from spinning about +y
    pad_solref: tuple[float, float] = (0.004, 1.0)  # design: the pads' contact time constant [s] (two steps, MuJoCo's stable minimum) and damping ratio (critical). robosuite's (0.01, 0.5) mixed with an object's defaults let a 24 g disc sink 7 mm into each pad at 70 N (MuJoCo's soft contacts give way in proportion to 1 / mass) and pop out upwards when the carry tilted
    pad_solimp: tuple[float, float, float, float, float] = (0.99, 0.99, 0.001, 0.5, 2.0)  # design: the pads' impedance (dmin, dmax, width [m], midpoint, power) near 1 (hard); with pad_solref a 24 g disc sinks 0.4 mm into each pad at 70 N (MuJoCo's default 0.9-0.95: 1.3 mm)
    pad_solmix: float = 100.0  # design: a pad-object contact takes the pads' solref / solimp (MuJoCo mixes the two geoms' by these weights; the objects keep MuJoCo's default against the table)
    weld_solref: tuple[float, float] = (0.01, 1.0)  # design: weld time constant [s] (>= 2 steps), damping ratio
    gravity_compensation: bool = True  # design: the arm carries the hand's weight, not the weld
    timestep_s: float = 0.002  # robosuite's and Menagerie's Panda step; >= 2 steps per contact time constant
    impratio: float = 10.0  # DESIGN §10: elliptic cone, impratio 10
    table_half_extent_m: float = 0.6  # design: the table box spans ±0.6 m around its centre
    table_thickness_m: float = 0.04  # design: the table box is 4 cm thick (its top is the table plane)
    table_friction: tuple[float, float, float] = DEFAULT_FRICTION


# --- quaternions at the MuJoCo boundary -------------------------------------------------------------


def _mj_quat(quat_xyzw) -> np.ndarray:
    """(..., 4) quat_xyzw (scipy order, DESIGN §6) -> MuJoCo's wxyz, normalised."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    return (q / np.linalg.norm(q, axis=-1, keepdims=True))[..., [3, 0, 1, 2]]


def _xyzw(quat_wxyz) -> np.ndarray:
    """MuJoCo's wxyz -> quat_xyzw with w >= 0."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    out = np.array([q[1], q[2], q[3], q[0]])
    return -out if out[3] < 0 else out


# --- model files ----------------------------------------------------------------------------------


def _require(path: Path, what: str) -> Path:
    if not path.is_file():
        raise ModelMissingError(None, f"{what} is not installed (file missing); run `make env` "
                                      "(scripts/fetch_robot_models.py installs the robosuite 1.5.2 models)",
                                file=str(path))
    return path


def _load_spec(asset_dir: Path | str, rel: str, what: str) -> mujoco.MjSpec:
    """The MJCF at asset_dir/rel as a spec, after checking it and every mesh file it names exist."""
    xml = _require(Path(asset_dir) / rel, what)
    spec = mujoco.MjSpec.from_file(str(xml))
    mesh_dir = xml.parent / (spec.meshdir or "")
    for mesh in spec.meshes:
        if mesh.file:
            _require(mesh_dir / mesh.file, f"{what} mesh {mesh.file}")
    return spec


def gripper_model_path(asset_dir: Path | str) -> Path:
    """asset_dir/grippers/panda_gripper.xml, or ModelMissingError naming the missing file."""
    _load_spec(asset_dir, GRIPPER_XML, "the Panda gripper model")
    return Path(asset_dir) / GRIPPER_XML


def arm_model_path(asset_dir: Path | str) -> Path:
    """asset_dir/robots/panda/robot.xml (the Panda arm, for reachability), checked like the gripper."""
    _load_spec(asset_dir, ARM_XML, "the Panda arm model")
    return Path(asset_dir) / ARM_XML


# --- the gripper geometry, read from the model file -----------------------------------------------------


@dataclass(frozen=True)
class _FingerGeometry:
    tcp_offset_m: float  # hand frame z of the pads' centre
    gap_at_zero_m: float  # pad face-to-face gap at finger joints (0, 0)
    finger_inertia_kg: float  # mass + armature one finger joint moves (finger and pad bodies)
    finger_damping: float  # the finger joint's own viscous damping [N s/m]


def _finger_geometry(gripper: mujoco.MjSpec) -> _FingerGeometry:
    """Pad centre height, closed gap and finger inertia, from the gripper alone at its reference pose."""
    model = gripper.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    pads = [model.geom(n.removeprefix(PREFIX)).id for n in PADS]
    p1, p2 = (data.geom_xpos[i] for i in pads)
    # half thickness of each pad along the hand's y axis (the closing axis)
    half = [float(np.abs(data.geom_xmat[i].reshape(3, 3)[1, :]) @ model.geom_size[i]) for i in pads]
    j = model.joint(FINGER_JOINTS[0].removeprefix(PREFIX)).id
    body = int(model.jnt_bodyid[j])
    mass = sum(float(model.body_mass[b]) for b in range(model.nbody) if b == body or model.body_parentid[b] == body)
    return _FingerGeometry(tcp_offset_m=float((p1[2] + p2[2]) / 2), gap_at_zero_m=float(p1[1] - p2[1] - sum(half)),
                           finger_inertia_kg=mass + float(model.dof_armature[model.jnt_dofadr[j]]),
                           finger_damping=float(model.dof_damping[model.jnt_dofadr[j]]))


# --- scene construction ---------------------------------------------------------------------------


def _rotation_z_to(normal) -> np.ndarray:
    """The smallest rotation taking +z to the unit vector ``normal`` (3x3)."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s, c = np.linalg.norm(axis), float(z @ n)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return so3.exp(axis / s * math.atan2(s, c))


rotation_z_to = _rotation_z_to  # public name: the orientation of objects standing upright on the table


def scene_spec(asset_dir: Path | str, *, params: GripperParams = GripperParams(), table_height_m: float = 0.0,
               table_normal=(0.0, 0.0, 1.0), table_center=None) -> mujoco.MjSpec:
    """A spec with the table (its top is the plane n·x = table_height_m, a box centred below
    ``table_center`` or the plane's point nearest the origin), the floating gripper welded to its
    mocap target, the TCP site and the coupled, force-limited finger servo. Add objects with
    add_box / add_cylinder / add_sphere / add_convex_mesh, then compile_scene."""
    gripper = _load_spec(asset_dir, GRIPPER_XML, "the Panda gripper model")
    pads = _finger_geometry(gripper)
    spec = mujoco.MjSpec()
    spec.modelname = "howtransfer_gripper_scene"
    opt = spec.option
    opt.timestep = params.timestep_s
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = params.impratio
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    spec.worldbody.add_light(name="top", pos=[0, 0, 2.0], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                              castshadow=False)

    n = np.asarray(table_normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    R = _rotation_z_to(n)
    c = np.asarray(table_center if table_center is not None else table_height_m * n, dtype=np.float64)
    c = c - (c @ n - table_height_m) * n  # onto the plane
    c = c - params.table_thickness_m / 2 * n
    spec.worldbody.add_geom(
        name=TABLE, type=mujoco.mjtGeom.mjGEOM_BOX, pos=c.tolist(), quat=_mj_quat(so3.quat_from_matrix(R)).tolist(),
        size=[params.table_half_extent_m, params.table_half_extent_m, params.table_thickness_m / 2],
        friction=list(params.table_friction), rgba=[0.55, 0.45, 0.35, 1.0])

    hand_pos = (c + (params.table_thickness_m / 2 + 0.3) * n).tolist()  # placeholder: reset() poses the hand
    spec.worldbody.add_body(name=MOCAP, mocap=True, pos=hand_pos).add_site(
        name=MOCAP + "_site", size=[0.005, 0.005, 0.005], rgba=[0, 1, 0, 0.3], group=5)
    hand = spec.worldbody.add_body(name=HAND, pos=hand_pos)
    hand.add_freejoint(name=HAND + "_free")
    hand.add_site(name=TCP_SITE, pos=[0.0, 0.0, pads.tcp_offset_m], size=[0.004, 0.004, 0.004],
                  rgba=[1, 0, 0, 0.6], group=5)
    hand.add_frame().attach_body(gripper.worldbody.first_body(), PREFIX, "")
    for act in list(spec.actuators):  # robosuite's two independent 20 N finger servos
        spec.delete(act)

    gripper_bodies = [hand] + list(hand.find_all(mujoco.mjtObj.mjOBJ_BODY))
    for b in gripper_bodies:
        b.gravcomp = 1.0 if params.gravity_compensation else 0.0
    names = [b.name for b in gripper_bodies]
    for i, a in enumerate(names):  # a gripper does not collide with itself
        for b in names[i + 1:]:
            spec.add_exclude(bodyname1=a, bodyname2=b)
    for pad in PADS:
        g = spec.geom(pad)
        g.friction = list(params.pad_friction)
        g.condim = params.pad_condim
        g.solref = list(map(float, params.pad_solref))
        g.solimp = list(map(float, params.pad_solimp))
        g.solmix = float(params.pad_solmix)

    # weld data: the anchor (the TCP) in the hand frame [0:3] and in the mocap frame [3:6] (the same:
    # the mocap sits at the hand frame), the hand's orientation in the mocap frame [6:10] (identity),
    # torquescale [10]; the joint equality's polynomial q2 = 0 - 1 q1 couples the fingers
    weld = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY, name1=MOCAP,
                             name2=HAND, name="hand_weld", solref=list(params.weld_solref))
    weld.data = _eq_data(weld.data, [0, 0, pads.tcp_offset_m, 0, 0, pads.tcp_offset_m, 1, 0, 0, 0, 1])
    coupling = spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=FINGER_JOINTS[1], name2=FINGER_JOINTS[0],
                                 name="finger_coupling")
    coupling.data = _eq_data(coupling.data, [0, -1, 0, 0, 0])
    tendon = spec.add_tendon(name=OPENING_TENDON)
    tendon.wrap_joint(FINGER_JOINTS[0], 1.0)
    tendon.wrap_joint(FINGER_JOINTS[1], -1.0)

    kp = params.max_force_n / params.force_saturation_m
    act = spec.add_actuator(name=OPENING_ACTUATOR, trntype=mujoco.mjtTrn.mjTRN_TENDON, target=OPENING_TENDON)
    # the opening L = q1 - q2 with q2 = -q1 moves each finger by L/2: its effective mass and the
    # joints' own damping are half a finger's; the servo adds the rest of the critical damping
    kv = max(0.0, 2 * params.finger_damping_ratio * math.sqrt(kp * pads.finger_inertia_kg / 2)
             - pads.finger_damping / 2)
    act.set_to_position(kp=kp, kv=kv)
    act.ctrlrange = [0.0, MAX_OPENING_M]
    act.forcerange = [-params.max_force_n, params.max_force_n]
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    spec.add_numeric(name="tcp_offset_m", data=[pads.tcp_offset_m])
    spec.add_numeric(name="gap_at_zero_m", data=[pads.gap_at_zero_m])
    return spec


def _eq_data(default, head) -> np.ndarray:
    """An equality's data vector: ``head`` first, MuJoCo's defaults after it."""
    d = np.array(default, dtype=np.float64)
    d[: len(head)] = head
    return d


def _free_body(spec: mujoco.MjSpec, name: str, pos, quat_xyzw) -> mujoco.MjsBody:
    body = spec.worldbody.add_body(name=name, pos=list(map(float, pos)), quat=_mj_quat(quat_xyzw).tolist())
    body.add_freejoint(name=name + "_free")
    return body


def _object_geom(body: mujoco.MjsBody, name: str, density: float, friction, condim: int, rgba, **kw) -> None:
    if density <= 0:
        raise ValueError(f"object {name}: density must be positive, got {density}")
    body.add_geom(name=name, density=float(density), friction=list(map(float, friction)), condim=int(condim),
                  rgba=list(rgba), **kw)


def add_box(spec: mujoco.MjSpec, name: str, half_extents_m, pos, quat_xyzw=(0, 0, 0, 1), *,
            density: float = DEFAULT_DENSITY, friction=DEFAULT_FRICTION, condim: int = 4,
            rgba=(0.8, 0.3, 0.2, 1)) -> float:
    """A free box (half extents [m] along its x, y, z) with its centre at ``pos`` (world);
    returns its mass [kg] = volume x density."""
    h = np.asarray(half_extents_m, dtype=np.float64)
    _object_geom(_free_body(spec, name, pos, quat_xyzw), name, density, friction, condim, rgba,
                 type=mujoco.mjtGeom.mjGEOM_BOX, size=h.tolist())
    return float(8 * np.prod(h) * density)


def add_cylinder(spec: mujoco.MjSpec, name: str, radius_m: float, half_height_m: float, pos,
                 quat_xyzw=(0, 0, 0, 1), *, density: float = DEFAULT_DENSITY, friction=DEFAULT_FRICTION,
                 condim: int = 4, rgba=(0.2, 0.5, 0.8, 1)) -> float:
    """A free cylinder (axis its z) centred at ``pos``; returns its mass [kg]."""
    _object_geom(_free_body(spec, name, pos, quat_xyzw), name, density, friction, condim, rgba,
                 type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[float(radius_m), float(half_height_m), 0.0])
    return float(math.pi * radius_m**2 * 2 * half_height_m * density)


def add_sphere(spec: mujoco.MjSpec, name: str, radius_m: float, pos, *, density: float = DEFAULT_DENSITY,
               friction=DEFAULT_FRICTION, condim: int = 4, rgba=(0.3, 0.7, 0.3, 1)) -> float:
    """A free sphere centred at ``pos``; returns its mass [kg]."""
    _object_geom(_free_body(spec, name, pos, (0, 0, 0, 1)), name, density, friction, condim, rgba,
                 type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[float(radius_m), 0.0, 0.0])
    return float(4 / 3 * math.pi * radius_m**3 * density)


def add_convex_mesh(spec: mujoco.MjSpec, name: str, points_m, pos, quat_xyzw=(0, 0, 0, 1), *,
                    density: float = DEFAULT_DENSITY, friction=DEFAULT_FRICTION, condim: int = 4,
                    rgba=(0.7, 0.6, 0.2, 1)) -> float:
    """A free body shaped as the convex hull of ``points_m`` (N, 3), given in the body frame, whose
    origin is put at ``pos`` / ``quat_xyzw`` (world); returns its mass [kg] (hull volume x density)."""
    from scipy.spatial import ConvexHull  # only here: the other shapes need no scipy

    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    hull = ConvexHull(pts)
    verts = pts[hull.vertices]
    spec.add_mesh(name=name + "_hull", uservert=verts.ravel().tolist())
    _object_geom(_free_body(spec, name, pos, quat_xyzw), name, density, friction, condim, rgba,
                 type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name + "_hull")
    return float(hull.volume * density)


# --- the compiled scene ---------------------------------------------------------------------------------


def opening_to_ctrl(width_m: float, gap_at_zero_m: float) -> float:
    """Opening width [m] between the pad faces (0 ... 0.08, clipped to the stroke) -> the finger
    servo's control (the tendon length q1 - q2 it drives to)."""
    return float(np.clip(width_m - gap_at_zero_m, 0.0, MAX_OPENING_M))


def tcp_to_mocap(T_world_tcp: np.ndarray, tcp_offset_m: float) -> np.ndarray:
    """T_world_mocap (4x4) that puts the TCP at T_world_tcp (the mocap sits at the hand frame)."""
    T_tcp_mocap = np.eye(4)
    T_tcp_mocap[2, 3] = -tcp_offset_m
    return np.asarray(T_world_tcp, dtype=np.float64) @ T_tcp_mocap


class GripperScene:
    """A compiled gripper scene: model, data and the few operations a replay needs.

    Poses in and out are world-frame positions [m] and quat_xyzw; widths are pad face-to-face gaps [m].
    """

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.data = mujoco.MjData(model)
        self.tcp_offset_m = float(model.numeric("tcp_offset_m").data[0])
        self.gap_at_zero_m = float(model.numeric("gap_at_zero_m").data[0])
        self._tcp_to_mocap_shift = np.array([0.0, 0.0, -self.tcp_offset_m])
        ids = mujoco.mj_name2id
        self._mocap = int(model.body_mocapid[ids(model, mujoco.mjtObj.mjOBJ_BODY, MOCAP)])
        self._hand_qpos = int(model.jnt_qposadr[ids(model, mujoco.mjtObj.mjOBJ_JOINT, HAND + "_free")])
        self._tcp = ids(model, mujoco.mjtObj.mjOBJ_SITE, TCP_SITE)
        self._act = ids(model, mujoco.mjtObj.mjOBJ_ACTUATOR, OPENING_ACTUATOR)
        self._fingers = [int(model.jnt_qposadr[ids(model, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in FINGER_JOINTS]
        self._pads = [ids(model, mujoco.mjtObj.mjOBJ_GEOM, p) for p in PADS]
        self.gripper_body_ids = frozenset(
            b for b in range(model.nbody) if b > 0 and _is_in_subtree(model, b, ids(model, mujoco.mjtObj.mjOBJ_BODY, HAND)))
        self.collision_geom_ids = tuple(  # the gripper's geoms that collide (hand, fingers, pads; not the visual meshes)
            g for g in range(model.ngeom)
            if model.geom_bodyid[g] in self.gripper_body_ids and (model.geom_contype[g] or model.geom_conaffinity[g]))
        self.finger_geom_ids = tuple(  # per finger (1 on +y, 2 on -y): its collision geoms (finger mesh and pad)
            frozenset(g for g in self.collision_geom_ids
                      if _is_in_subtree(model, int(model.geom_bodyid[g]), int(model.jnt_bodyid[ids(model, mujoco.mjtObj.mjOBJ_JOINT, j)])))
            for j in FINGER_JOINTS)

    # commands
    def set_tcp_target(self, pos, quat_xyzw) -> None:
        """Command the TCP pose (moves the mocap target; the hand follows through the weld)."""
        # tcp_to_mocap, per step without 4x4 algebra: same orientation, shifted by -tcp_offset_m along the TCP z
        q = _mj_quat(quat_xyzw)
        shift = np.empty(3)
        mujoco.mju_rotVecQuat(shift, self._tcp_to_mocap_shift, q)
        self.data.mocap_pos[self._mocap] = np.asarray(pos, dtype=np.float64) + shift
        self.data.mocap_quat[self._mocap] = q

    def set_gripper_opening(self, width_m: float) -> None:
        """Command the opening [m] between the pad faces (0 closes: squeeze what is between)."""
        self.data.ctrl[self._act] = min(max(float(width_m) - self.gap_at_zero_m, 0.0), MAX_OPENING_M)

    def reset(self, tcp_pos, tcp_quat_xyzw, opening_m: float) -> None:
        """Objects back at their spec poses; hand and target at the TCP pose, fingers at the opening, at rest."""
        mujoco.mj_resetData(self.model, self.data)
        self.set_tcp_target(tcp_pos, tcp_quat_xyzw)
        self.data.qpos[self._hand_qpos:self._hand_qpos + 3] = self.data.mocap_pos[self._mocap]
        self.data.qpos[self._hand_qpos + 3:self._hand_qpos + 7] = self.data.mocap_quat[self._mocap]
        half = opening_to_ctrl(opening_m, self.gap_at_zero_m) / 2
        self.data.qpos[self._fingers[0]], self.data.qpos[self._fingers[1]] = half, -half
        self.set_gripper_opening(opening_m)
        mujoco.mj_forward(self.model, self.data)

    def place(self, tcp_pos, tcp_quat_xyzw, opening_m: float) -> None:
        """Put the hand at the TCP pose and the fingers at the pad gap opening_m [m], kinematically
        (qpos only, objects untouched; call mj_kinematics / forward before reading or rendering)."""
        self.set_tcp_target(tcp_pos, tcp_quat_xyzw)
        self.data.qpos[self._hand_qpos:self._hand_qpos + 3] = self.data.mocap_pos[self._mocap]
        self.data.qpos[self._hand_qpos + 3:self._hand_qpos + 7] = self.data.mocap_quat[self._mocap]
        half = opening_to_ctrl(opening_m, self.gap_at_zero_m) / 2
        self.data.qpos[self._fingers[0]], self.data.qpos[self._fingers[1]] = half, -half

    def step(self, n: int = 1) -> None:
        """Advance n physics steps (n x timestep seconds). As with mj_step, the readings below
        (poses, contacts) are then those computed at the start of the last step, one step behind
        the state; ``forward()`` brings them up to it."""
        mujoco.mj_step(self.model, self.data, nstep=int(n))

    def forward(self) -> None:
        """Recompute positions and contacts for the current state (mj_forward)."""
        mujoco.mj_forward(self.model, self.data)

    def rollout(self, tcp_pos, tcp_quat_xyzw, opening_m) -> np.ndarray:
        """Run the commands (per step: TCP pose (T, 3) + (T, 4) quat_xyzw, opening (T,) [m]) from the
        current state with mujoco.rollout (C loop, one thread); returns the (T, nstate) states after
        each step (mjSTATE_FULLPHYSICS; load one with ``set_state``). Same result as stepping."""
        from mujoco import rollout as mj_rollout

        pos = np.asarray(tcp_pos, dtype=np.float64).reshape(-1, 3)
        quat = np.asarray(tcp_quat_xyzw, dtype=np.float64).reshape(-1, 4)
        width = np.broadcast_to(np.asarray(opening_m, dtype=np.float64), (len(pos),))
        T = tcp_to_mocap(se3.from_pos_quat(pos, quat), self.tcp_offset_m)
        ctrl = np.clip(width - self.gap_at_zero_m, 0.0, MAX_OPENING_M)[:, None]
        # mjtState order: ctrl, mocap pos, mocap quat (the TCP's: tcp_to_mocap only translates)
        control = np.concatenate([ctrl, T[:, :3, 3], _mj_quat(quat)], axis=1)
        state0 = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, self.data, state0, _STATE)
        states, _ = mj_rollout.rollout(self.model, self.data, state0, control[None], control_spec=_CONTROL,
                                       initial_warmstart=self.data.qacc_warmstart[None].copy())
        return states[0]

    def set_state(self, state: np.ndarray) -> None:
        """Load one row of ``rollout``'s states into data (positions computed by mj_forward)."""
        mujoco.mj_setState(self.model, self.data, np.asarray(state, dtype=np.float64), _STATE)
        mujoco.mj_forward(self.model, self.data)

    # readings
    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    def T_world_tcp(self) -> np.ndarray:
        """The TCP site's pose now (4x4)."""
        return se3.make(self.data.site_xmat[self._tcp].reshape(3, 3).copy(), self.data.site_xpos[self._tcp].copy())

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position [m], quat_xyzw) of the TCP now."""
        return se3.to_pos_quat(self.T_world_tcp())

    def pad_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """World centres of finger 1's and finger 2's pads."""
        return self.data.geom_xpos[self._pads[0]].copy(), self.data.geom_xpos[self._pads[1]].copy()

    def opening_m(self) -> float:
        """The measured gap between the pad faces [m] (from the finger joints)."""
        q1, q2 = (float(self.data.qpos[i]) for i in self._fingers)
        return q1 - q2 + self.gap_at_zero_m

    def grip_force_n(self) -> float:
        """The finger servo's force [N], negative while squeezing."""
        return float(self.data.actuator_force[self._act])

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(position [m], quat_xyzw) of an object body's frame."""
        b = self.model.body(name).id
        return self.data.xpos[b].copy(), _xyzw(self.data.xquat[b])

    def touching(self, name: str) -> set[str]:
        """Names of the gripper geoms (pads, fingers, hand) in contact with object ``name`` now."""
        b = self.model.body(name).id
        out = set()
        for c in self.data.contact[: self.data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            b1, b2 = self.model.geom_bodyid[g1], self.model.geom_bodyid[g2]
            for mine, other in ((b1, g2), (b2, g1)):
                if mine == b and self.model.geom_bodyid[other] in self.gripper_body_ids:
                    out.add(self.model.geom(other).name)
        return out


def _is_in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return body == root


def compile_scene(spec: mujoco.MjSpec) -> GripperScene:
    """Compile a scene_spec (with its objects) into a GripperScene."""
    return GripperScene(spec.compile())
