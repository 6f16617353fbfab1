"""The floating Panda gripper (howtransfer/replay/gripper.py): TCP frame convention (DESIGN §6),
the opening mapping, masses, the table plane, and physics: it lifts objects of several shapes and
sizes without slip, and grasps nothing when placed beside the object.

Needs the robot models that `make env` installs (scripts/fetch_robot_models.py); without them the
tests skip with that reason, except the missing-model error itself.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from howtransfer.errors import BackendUnavailableError
from howtransfer.geometry import se3, so3
from howtransfer.replay import gripper as G

REPO = Path(__file__).resolve().parents[2]
ASSETS = REPO / ".cache" / "models" / "robosuite"
# TCP +z (approach) = world -z, +y (closing) = world -y, +x = world +x: a top-down grasp
R_DOWN = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def assets() -> Path:
    if not (ASSETS / G.GRIPPER_XML).is_file():
        pytest.skip(f"robot models not installed: {ASSETS / G.GRIPPER_XML} is absent (run `make env`)")
    return ASSETS


def _angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(so3.log(R_a.T @ R_b))))


# --- model files -------------------------------------------------------------------------------------


def test_missing_models_name_the_file_and_say_make_env(tmp_path):
    with pytest.raises(G.ModelMissingError) as e:
        G.scene_spec(tmp_path)
    err = e.value
    assert isinstance(err, BackendUnavailableError)
    assert err.code == "backend.model_missing"
    assert str(tmp_path / G.GRIPPER_XML) in str(err) and "make env" in str(err)
    with pytest.raises(G.ModelMissingError, match="robot.xml"):
        G.arm_model_path(tmp_path)


def test_a_missing_mesh_is_named(assets, tmp_path):
    (tmp_path / "grippers").mkdir()
    shutil.copy(assets / G.GRIPPER_XML, tmp_path / G.GRIPPER_XML)
    with pytest.raises(G.ModelMissingError, match=r"meshes/panda_gripper/hand\.stl.*make env") as e:
        G.scene_spec(tmp_path)
    assert e.value.code == "backend.model_missing"


def test_installed_arm_model_compiles(assets):
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(G.arm_model_path(assets)))
    assert model.njnt == 7 and model.body("right_hand").id > 0


# --- the TCP frame (DESIGN §6) --------------------------------------------------------------------------


@pytest.mark.parametrize("pos, rotvec", [
    ((0.10, -0.05, 0.25), (0.3, -0.2, 0.5)),
    ((0.00, 0.10, 0.40), (0.0, 1.2, 0.0)),
    ((0.05, 0.05, 0.20), (2.0, 0.5, -0.3)),
    ((-0.2, 0.0, 0.15), (np.pi, 0.0, 0.0)),
])
def test_commanded_tcp_pose_is_reached(assets, pos, rotvec):
    sc = G.compile_scene(G.scene_spec(assets))
    sc.reset([0.0, 0.0, 0.3], so3.quat_from_matrix(R_DOWN), 0.04)
    q = so3.quat_from_rotvec(np.array(rotvec))
    sc.set_tcp_target(pos, q)
    sc.step(int(1.0 / sc.timestep_s))
    T = sc.T_world_tcp()
    assert np.linalg.norm(T[:3, 3] - pos) < 0.002
    assert _angle_deg(T[:3, :3], so3.quat_to_matrix(q)) < 2.0
    p, q_read = sc.tcp_pose()  # the same pose as position + quat_xyzw
    assert np.allclose(p, T[:3, 3]) and so3.quat_angle(q_read, q) < np.radians(2.0)


def test_tcp_to_mocap_is_the_hand_frame_behind_the_tcp(assets):
    sc = G.compile_scene(G.scene_spec(assets))
    assert 0.09 < sc.tcp_offset_m < 0.1  # robosuite's grip site is at 0.097, the pads' centre at 0.0934
    T_tcp = se3.from_pos_quat(np.array([0.1, 0.2, 0.3]), so3.quat_from_rotvec(np.array([0.4, -0.3, 1.0])))
    T_mocap = G.tcp_to_mocap(T_tcp, sc.tcp_offset_m)
    assert np.allclose(T_mocap[:3, :3], T_tcp[:3, :3])
    assert np.allclose(T_mocap[:3, 3], T_tcp[:3, 3] - sc.tcp_offset_m * T_tcp[:3, 2])
    sc.reset(T_tcp[:3, 3], so3.quat_from_matrix(T_tcp[:3, :3]), 0.04)
    assert np.allclose(sc.data.mocap_pos[0], T_mocap[:3, 3])
    assert np.allclose(sc.data.xpos[sc.model.body(G.HAND).id], T_mocap[:3, 3])


def test_fingers_close_along_plus_y_and_plus_z_points_from_palm_to_fingertips(assets):
    sc = G.compile_scene(G.scene_spec(assets))
    R = so3.quat_to_matrix(so3.quat_from_rotvec(np.array([0.7, -0.4, 0.9])))
    sc.reset([0.1, -0.1, 0.4], so3.quat_from_matrix(R), 0.07)
    sc.step(200)
    T = sc.T_world_tcp()
    x, y, z, o = T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3]
    a1, a2 = sc.pad_positions()
    assert np.allclose((a1 + a2) / 2, o, atol=1e-4)  # origin between the pads
    d = (a1 - a2) / np.linalg.norm(a1 - a2)
    assert d @ y > 0.9999  # the pads face each other along +y (finger 1 on the +y side)
    sc.set_gripper_opening(0.02)
    sc.step(300)
    b1, b2 = sc.pad_positions()
    for moved, sign in ((b1 - a1, -1), (b2 - a2, 1)):  # closing: pad 1 moves along -y, pad 2 along +y
        assert np.linalg.norm(moved) > 0.02
        assert sign * (moved / np.linalg.norm(moved)) @ y > 0.9999
    # +z: the palm (hand mesh) lies behind the TCP, the fingertips ahead of it
    m, dd = sc.model, sc.data

    def along_z(geom: str) -> np.ndarray:
        g = m.geom(geom).id
        mesh = m.geom_dataid[g]
        v = m.mesh_vert[m.mesh_vertadr[mesh]:m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
        world = v @ dd.geom_xmat[g].reshape(3, 3).T + dd.geom_xpos[g]
        return (world - o) @ z

    palm, tip = along_z(G.PREFIX + "hand_collision"), along_z(G.PREFIX + "finger1_collision")
    assert palm.max() < -0.02 and tip.max() > 0.01 and tip.min() < 0
    assert abs(float(np.cross(x, y) @ z) - 1) < 1e-9  # right-handed


# --- the opening ------------------------------------------------------------------------------------


def _pad_face_gap(sc: G.GripperScene) -> float:
    """Distance between the pads' inner faces along the TCP's +y, from the pad boxes in the world."""
    y = sc.T_world_tcp()[:3, 1]
    gap = 0.0
    for i, (geom, p) in enumerate(zip(G.PADS, sc.pad_positions())):
        g = sc.model.geom(geom).id
        half = float(np.abs(sc.data.geom_xmat[g].reshape(3, 3).T @ y) @ sc.model.geom_size[g])
        gap += (p @ y) * (1 if i == 0 else -1) - half
    return gap


@pytest.mark.parametrize("width", [0.01, 0.04, 0.07])
def test_opening_command_gives_that_gap_between_the_pads(assets, width):
    sc = G.compile_scene(G.scene_spec(assets))
    sc.reset([0.0, 0.0, 0.3], so3.quat_from_matrix(R_DOWN), 0.08)
    sc.set_gripper_opening(width)
    sc.step(int(0.5 / sc.timestep_s))
    assert abs(_pad_face_gap(sc) - width) < 0.003
    assert abs(sc.opening_m() - width) < 0.003


def test_opening_to_ctrl_clips_to_the_stroke():
    gap0 = -0.001
    assert G.opening_to_ctrl(0.04, gap0) == pytest.approx(0.041)
    assert G.opening_to_ctrl(-0.01, gap0) == 0.0
    assert G.opening_to_ctrl(0.2, gap0) == G.MAX_OPENING_M


# --- objects and table ------------------------------------------------------------------------------


def _hex_prism(across_flats: float, height: float) -> np.ndarray:
    """Vertices of a hexagonal prism (two flats facing ±y), base at z = 0, in its own frame."""
    r = across_flats / np.sqrt(3)
    ang = np.radians(np.arange(0, 360, 60))
    ring = np.stack([r * np.cos(ang), r * np.sin(ang)], 1)
    return np.concatenate([np.c_[ring, np.zeros(6)], np.c_[ring, np.full(6, height)]])


def test_object_mass_is_volume_times_density(assets):
    spec = G.scene_spec(assets)
    masses = {
        "box": G.add_box(spec, "box", [0.02, 0.025, 0.03], [0.3, 0, 0.03], density=800),
        "cyl": G.add_cylinder(spec, "cyl", 0.02, 0.03, [0.0, 0.3, 0.03], density=1200),
        "ball": G.add_sphere(spec, "ball", 0.025, [-0.3, 0, 0.025], density=500),
        "hull": G.add_convex_mesh(spec, "hull", _hex_prism(0.04, 0.05), [0, -0.3, 0], density=1000),
    }
    assert masses["box"] == pytest.approx(0.04 * 0.05 * 0.06 * 800)
    assert masses["hull"] == pytest.approx(1.5 * np.sqrt(3) * (0.04 / np.sqrt(3)) ** 2 * 0.05 * 1000)
    sc = G.compile_scene(spec)
    for name, mass in masses.items():
        assert sc.model.body(name).mass[0] == pytest.approx(mass, rel=1e-6)
    with pytest.raises(ValueError, match="density"):
        G.add_sphere(spec, "bad", 0.02, [0, 0, 0.5], density=0)


def test_table_top_is_the_given_plane_and_holds_an_object(assets):
    n = np.array([0.0, np.sin(np.radians(10)), np.cos(np.radians(10))])
    spec = G.scene_spec(assets, table_height_m=0.75, table_normal=n)
    R = G._rotation_z_to(n)
    G.add_box(spec, "box", [0.02] * 3, 0.75 * n + 0.02 * n, so3.quat_from_matrix(R))
    sc = G.compile_scene(spec)
    sc.reset(0.75 * n + 0.3 * n, so3.quat_from_matrix(R @ R_DOWN), 0.08)
    g = sc.model.geom(G.TABLE).id
    Rt = sc.data.geom_xmat[g].reshape(3, 3)
    top = sc.data.geom_xpos[g] + Rt[:, 2] * sc.model.geom_size[g][2]
    assert np.allclose(Rt[:, 2], n) and top @ n == pytest.approx(0.75)
    p0, _ = sc.object_pose("box")
    sc.step(int(1.0 / sc.timestep_s))
    p1, _ = sc.object_pose("box")
    assert np.linalg.norm(p1 - p0) < 0.002  # rests on the tilted table (friction 1 > tan 10°)


# --- physics: close, lift, hold ----------------------------------------------------------------------

SHAPES = {
    # name: (adder(spec, R_table, base point on the table) -> None, width along the TCP y, height)
    "box 4 cm": (lambda s, R, b: G.add_box(s, "obj", [0.02] * 3, b + R @ [0, 0, 0.02], so3.quat_from_matrix(R)),
                 0.04, 0.04),
    "box 6 cm": (lambda s, R, b: G.add_box(s, "obj", [0.03] * 3, b + R @ [0, 0, 0.03], so3.quat_from_matrix(R)),
                 0.06, 0.06),
    "box 5x4x6 cm": (lambda s, R, b: G.add_box(s, "obj", [0.025, 0.02, 0.03], b + R @ [0, 0, 0.03],
                                                so3.quat_from_matrix(R)), 0.04, 0.06),
    "box 6 cm, 650 g": (lambda s, R, b: G.add_box(s, "obj", [0.03] * 3, b + R @ [0, 0, 0.03],
                                                   so3.quat_from_matrix(R), density=3000), 0.06, 0.06),
    "box 5 cm, friction 0.3": (lambda s, R, b: G.add_box(s, "obj", [0.025] * 3, b + R @ [0, 0, 0.025],
                                                          so3.quat_from_matrix(R), friction=(0.3, 0.005, 1e-4)),
                               0.05, 0.05),
    "cylinder d4 h6 cm": (lambda s, R, b: G.add_cylinder(s, "obj", 0.02, 0.03, b + R @ [0, 0, 0.03],
                                                         so3.quat_from_matrix(R)), 0.04, 0.06),
    "cylinder d5 h5 cm": (lambda s, R, b: G.add_cylinder(s, "obj", 0.025, 0.025, b + R @ [0, 0, 0.025],
                                                         so3.quat_from_matrix(R)), 0.05, 0.05),
    "sphere d5 cm": (lambda s, R, b: G.add_sphere(s, "obj", 0.025, b + R @ [0, 0, 0.025]), 0.05, 0.05),
    "hex prism 4.5 x 5 cm (mesh)": (lambda s, R, b: G.add_convex_mesh(s, "obj", _hex_prism(0.045, 0.05), b,
                                                                      so3.quat_from_matrix(R)), 0.045, 0.05),
}


def _grasp_and_lift(assets, shape: str, *, beside_m: float = 0.0, table_normal=(0, 0, 1), yaw: float = 0.0,
                    params: G.GripperParams | None = None):
    """Place the open TCP around the object (or beside_m beyond its side along the TCP x), close
    (0.5 s ramp), hold 0.3 s, lift 10 cm along the table normal (1 s, minimum jerk), hold 0.5 s.
    Returns (object rise along the normal, its slip relative to the TCP, gripper geoms touching it)."""
    add, width, height = SHAPES[shape]
    n = np.asarray(table_normal, float) / np.linalg.norm(table_normal)
    R_table = G._rotation_z_to(n)
    spec = G.scene_spec(assets, params=params or G.GripperParams(), table_normal=n)
    add(spec, R_table, np.zeros(3))
    sc = G.compile_scene(spec)
    R = R_table @ so3.exp(np.array([0, 0, yaw])) @ R_DOWN
    q = so3.quat_from_matrix(R)
    depth = height / 2 if shape.startswith("sphere") else max(height - 0.02, 0.015)  # TCP height over the table
    p = depth * n + (width / 2 + beside_m) * R[:, 0] * (beside_m > 0)
    open_w = width + 0.02
    sc.reset(p, q, open_w)
    dt = sc.timestep_s
    sc.step(int(0.3 / dt))
    o0, _ = sc.object_pose("obj")
    k = int(0.5 / dt)
    for i in range(k):
        sc.set_gripper_opening(open_w * (1 - (i + 1) / k))
        sc.step()
    sc.step(int(0.3 / dt))
    rel0 = se3.inverse(sc.T_world_tcp()) @ np.r_[sc.object_pose("obj")[0], 1]
    k = int(1.0 / dt)
    for i in range(k):
        s = (i + 1) / k
        sc.set_tcp_target(p + 0.10 * (10 * s**3 - 15 * s**4 + 6 * s**5) * n, q)
        sc.step()
    sc.step(int(0.5 / dt))
    o1, _ = sc.object_pose("obj")
    rel1 = se3.inverse(sc.T_world_tcp()) @ np.r_[o1, 1]
    assert np.linalg.norm(sc.tcp_pose()[0] - (p + 0.1 * n)) < 0.002  # the TCP is where it was sent
    return float((o1 - o0) @ n), float(np.linalg.norm(rel1[:3] - rel0[:3])), sc.touching("obj")


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_grasped_object_rises_with_the_gripper_without_slip(assets, shape):
    rise, slip, touching = _grasp_and_lift(assets, shape)
    assert rise >= 0.09, f"{shape}: rose {rise * 100:.1f} cm"
    assert slip <= 0.01, f"{shape}: slipped {slip * 100:.1f} cm relative to the TCP"
    assert set(G.PADS) <= touching


@pytest.mark.parametrize("shape, table_normal, yaw", [
    ("box 5x4x6 cm", (0, 0, 1), np.pi / 2),  # closing along world x
    ("box 5 cm, friction 0.3", (0, np.sin(np.radians(15)), np.cos(np.radians(15))), 0.0),
    ("cylinder d5 h5 cm", (np.sin(np.radians(15)), 0, np.cos(np.radians(15))), 0.7),
])
def test_lift_on_a_tilted_table_and_rotated_grasp(assets, shape, table_normal, yaw):
    rise, slip, _ = _grasp_and_lift(assets, shape, table_normal=table_normal, yaw=yaw)
    assert rise >= 0.09 and slip <= 0.01


def test_the_force_limit_is_what_holds_the_object(assets):
    """1 N per pad with the pads' friction 2 holds 4 N, less than the 650 g box weighs: it slips out."""
    rise, slip, _ = _grasp_and_lift(assets, "box 6 cm, 650 g", params=G.GripperParams(max_force_n=1.0))
    assert rise < 0.05 and slip > 0.05


@pytest.mark.parametrize("shape", ["box 4 cm", "cylinder d5 h5 cm", "hex prism 4.5 x 5 cm (mesh)"])
def test_tcp_beside_the_object_grasps_nothing(assets, shape):
    """The TCP 3 cm beyond the object's side (along the TCP x, across the closing axis): the
    fingers close in the air and the object stays on the table."""
    rise, _, touching = _grasp_and_lift(assets, shape, beside_m=0.03)
    assert touching == set()
    assert abs(rise) < 0.001


def test_a_flat_light_disc_held_by_the_top_half_of_its_side_stays_in_the_grip_through_a_tilting_carry(assets):
    """The make-demo eraser's model (a 4.4 cm disc, 1.6 cm tall, 24 g): a top-down grasp cannot go
    lower than the fingertips 3 mm over the table, so the 1.6 cm pads hold only the top half of its
    side. The pads press it with 70 N; its contacts must stay stiff enough that it is not pressed
    into them (robosuite's pad contacts, mixed with the object's, let it sink 7 mm per side and it
    popped out upwards as soon as the carry tilted: 12 cm of slip), and it rides through a carry
    that lifts it 12 cm and tilts it 30° about the hand's depth axis in 0.5 s."""
    spec = G.scene_spec(assets)
    radius, half_h = 0.022, 0.008
    mass = G.add_cylinder(spec, "obj", radius, half_h, [0, 0, half_h])
    assert mass < 0.03
    sc = G.compile_scene(spec)
    q0 = so3.quat_from_matrix(R_DOWN)
    p = np.array([0.0, 0.0, 0.0128 + 0.003])  # the fingertips (1.28 cm past the TCP) 3 mm over the table
    sc.reset(p + [0, 0, 0.05], q0, 2 * radius + 0.02)
    dt = sc.timestep_s
    k = int(0.5 / dt)
    for i in range(k):
        sc.set_tcp_target(p + [0, 0, 0.05 * (1 - (i + 1) / k)], q0)
        sc.step()
    for i in range(k):
        sc.set_gripper_opening((2 * radius + 0.02) * (1 - (i + 1) / k))
        sc.step()
    sc.step(int(0.2 / dt))
    sc.forward()
    assert sc.opening_m() > 2 * radius - 0.003  # pressed less than 1.5 mm into each pad
    rel0 = se3.inverse(sc.T_world_tcp()) @ np.r_[sc.object_pose("obj")[0], 1]
    slip = 0.0
    for i in range(k):
        s = (i + 1) / k
        s = 10 * s**3 - 15 * s**4 + 6 * s**5
        sc.set_tcp_target(p + [0.15 * s, 0, 0.12 * s], so3.quat_from_matrix(so3.exp(np.array([0.5 * s, 0, 0])) @ R_DOWN))
        sc.step()
        if i % 10 == 0:
            sc.forward()
            rel = se3.inverse(sc.T_world_tcp()) @ np.r_[sc.object_pose("obj")[0], 1]
            slip = max(slip, float(np.linalg.norm(rel[:3] - rel0[:3])))
    assert slip < 0.005, f"the disc moved {slip * 100:.1f} cm in the grip"
    assert set(G.PADS) <= sc.touching("obj")


def test_rollout_matches_stepping(assets):
    def scene():
        spec = G.scene_spec(assets)
        G.add_box(spec, "obj", [0.025] * 3, [0, 0, 0.025])
        sc = G.compile_scene(spec)
        sc.reset([0, 0, 0.025], so3.quat_from_matrix(R_DOWN), 0.07)
        return sc

    n = 600
    t = np.arange(1, n + 1) / n
    pos = np.c_[np.zeros((n, 2)), 0.025 + 0.05 * np.clip(2 * t - 1, 0, 1)]
    quat = np.tile(so3.quat_from_matrix(R_DOWN), (n, 1))
    width = 0.07 * np.clip(1 - 3 * t, 0, 1)
    a = scene()
    for p, q, w in zip(pos, quat, width):
        a.set_tcp_target(p, q)
        a.set_gripper_opening(w)
        a.step()
    b = scene()
    states = b.rollout(pos, quat, width)
    assert states.shape[0] == n
    a.forward()  # readings after mj_step lag one step behind the state; set_state recomputes them
    b.set_state(states[-1])
    assert np.allclose(a.object_pose("obj")[0], b.object_pose("obj")[0], atol=1e-9)
    assert a.object_pose("obj")[0][2] > 0.06  # lifted in both


@pytest.mark.parametrize("opening", [0.0, 0.04, 0.08])
def test_the_episodes_two_box_gripper_holds_every_collision_vertex_of_the_model(assets, opening):
    """The episodes stage keeps the gripper over the table with two boxes (hand body, fingers at
    the opening; howtransfer/traj/episodes.lowest_corner_height): every collision vertex of the
    MJCF lies inside them (1 mm tolerance), so a plan that clears the table with the boxes
    clears it in the simulation too — and the boxes are no more than 5 mm larger than the model."""
    import mujoco

    from howtransfer.replay.scene import GripperGeometry
    from howtransfer.traj.config import EpisodesConfig

    cfg = EpisodesConfig()
    sc = G.compile_scene(G.scene_spec(assets))
    gg = GripperGeometry(sc)
    sc.place(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), opening)
    mujoco.mj_kinematics(sc.model, sc.data)
    P, R = sc.data.site_xpos[sc._tcp], sc.data.site_xmat[sc._tcp].reshape(3, 3)
    hx, hy = cfg.gripper_half_extent_m
    lo_hand, hi_hand = np.array([-hx, -hy, cfg.gripper_z_range_m[0]]), np.array([hx, hy, cfg.gripper_z_range_m[1]])
    fy = opening / 2 + cfg.finger_outer_m
    lo_f, hi_f = np.array([-cfg.finger_half_depth_m, -fy, cfg.finger_z_range_m[0]]), \
        np.array([cfg.finger_half_depth_m, fy, cfg.finger_z_range_m[1]])
    allv = []
    for g, v in zip(gg.geoms, gg.verts):
        local = (sc.data.geom_xpos[g] + v @ sc.data.geom_xmat[g].reshape(3, 3).T - P) @ R  # TCP frame
        inside = (((local >= lo_hand - 1e-3) & (local <= hi_hand + 1e-3)).all(axis=1)
                  | ((local >= lo_f - 1e-3) & (local <= hi_f + 1e-3)).all(axis=1))
        assert inside.all(), (sc.model.geom(g).name, local[~inside][:3])
        allv.append(local)
    allv = np.concatenate(allv)
    assert np.all(allv.min(axis=0) <= np.minimum(lo_hand, lo_f) + 5e-3)
    assert np.all(allv.max(axis=0) >= np.maximum(hi_hand, hi_f) - 5e-3)
