"""MuJoCo scene building (MJCF) and offscreen rendering of both views.

Everything is kinematic: the hand (palm + forearm body and one capsule per phalanx) and the
objects are mocap bodies whose poses are set per frame. Shadows and multisampling are off
(DESIGN §10: a frame costs 40x more otherwise). MuJoCo's wxyz quaternions and its camera axes
(looking along -z, +y up) appear only here. Rendering is pinhole; a view with lens distortion
is warped afterwards with a per-pixel map so that pixels obey ``CameraModel.project``.
Keypoint occlusion is found by ray casts (``SceneModel.unoccluded``), no GL needed.
The GL backend comes from MUJOCO_GL, which the caller sets (flows/, bench/, tests/).
"""

from __future__ import annotations

from collections.abc import Iterator

import cv2
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from howtransfer.geometry.camera import CameraModel
from howtransfer.synth.hand import BONE_RADII, BONES, PHAL, THUMB_PHAL, bone_poses
from howtransfer.synth.scene import Scene

_CV_TO_MJ_CAMERA = np.diag([1.0, -1.0, -1.0])  # OpenCV camera axes -> MuJoCo camera axes


def wxyz(quat_xyzw: np.ndarray) -> np.ndarray:
    """The one conversion to MuJoCo's scalar-first quaternion (DESIGN §6)."""
    q = np.asarray(quat_xyzw, dtype=float)
    return q[..., [3, 0, 1, 2]]


def _f(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.atleast_1d(v))


def _bone_half_lengths(scale: float) -> np.ndarray:
    lens = [THUMB_PHAL[0], THUMB_PHAL[1], THUMB_PHAL[2]] + [L for f in range(4) for L in PHAL[f]]
    return 0.5 * np.asarray(lens) * scale


def _camera_xml(cam: CameraModel) -> str:
    W, H = cam.image_size
    R = cam.T_world_camera[:3, :3] @ _CV_TO_MJ_CAMERA
    q = wxyz(Rotation.from_matrix(R).as_quat())
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    pp = ((W - 1) / 2 - cx, (H - 1) / 2 - cy)  # measured: MuJoCo's offset sign and pixel-centre convention
    return (
        f'<camera name="{cam.name}" pos="{_f(cam.T_world_camera[:3, 3])}" quat="{_f(q)}" resolution="{W} {H}" '
        f'focalpixel="{_f([fx, fy])}" principalpixel="{_f(pp)}" sensorsize="{_f([W * 1e-5, H * 1e-5])}"/>'
    )


def build_mjcf(scene: Scene) -> str:
    """MJCF text of the scene: table, floor, torso, lights, hand, objects and both cameras."""
    ap = scene.appearance
    s = scene.hand_scale
    W, H = next(iter(scene.cameras.values())).image_size
    skin = _f([*ap.skin_rgb, 1.0])
    assets = [
        f'<texture name="sky" type="skybox" builtin="gradient" rgb1="{_f(ap.sky_rgb[0])}" rgb2="{_f(ap.sky_rgb[1])}" width="64" height="64"/>'
    ]
    if ap.table_texture == "flat":  # untextured: ~6 ms cheaper per 640x480 frame on llvmpipe
        table = f'rgba="{_f([*ap.table_rgb[0], 1])}"'
    else:
        tex = {"checker": 'builtin="checker"', "random": 'builtin="flat" mark="random" random="0.25"'}[
            ap.table_texture
        ]
        assets.append(
            f'<texture name="tabletex" type="2d" {tex} rgb1="{_f(ap.table_rgb[0])}" rgb2="{_f(ap.table_rgb[1])}" markrgb="{_f(ap.table_rgb[1])}" width="128" height="128"/>'
        )
        assets.append('<material name="table" texture="tabletex" texrepeat="5 5" specular="0.1"/>')
        table = 'material="table"'

    objs = []
    for o in scene.objects:
        mat = ""
        if o.textured:
            dark = _f(np.asarray(o.rgba[:3]) * 0.55)
            assets.append(
                f'<texture name="t_{o.object_id}" type="cube" builtin="checker" rgb1="{_f(o.rgba[:3])}" rgb2="{dark}" width="32" height="32"/>'
            )
            assets.append(f'<material name="m_{o.object_id}" texture="t_{o.object_id}" texrepeat="3 3"/>')
            mat = f' material="m_{o.object_id}"'
        geoms = "".join(
            f'<geom type="{p.type}" size="{_f(p.size)}" pos="{_f(p.pos)}" quat="{_f(wxyz(p.quat_xyzw))}" rgba="{_f(o.rgba)}"{mat}/>'
            for p in o.prims
        )
        objs.append(f'<body name="o_{o.object_id}" mocap="true">{geoms}</body>')
    occ = scene.extra.get("occluder")
    if occ is not None:  # a panel that hides the hand from one view for a while (parked in the torso otherwise)
        objs.append(f'<body name="occluder" mocap="true" pos="0.05 -0.78 0.05"><geom type="box" size="{_f(occ["half_size"])}" '
                    f'rgba="{_f(occ["rgba"])}"/></body>')
    lights = "".join(
        f'<light pos="{_f(p)}" dir="{_f(-np.asarray(p))}" diffuse="{_f([i] * 3)}" specular="0.1 0.1 0.1" directional="false"/>'
        for p, i in ap.lights
    )
    bones = "".join(
        f'<body name="bone{i}" mocap="true"><geom type="capsule" size="{_f([r * s, hl])}" rgba="{skin}" group="1"/></body>'
        for i, (r, hl) in enumerate(zip(BONE_RADII, _bone_half_lengths(s), strict=True))
    )
    hand = (
        '<body name="hand" mocap="true" childclass="hand">'
        f'<geom type="box" pos="{_f(np.array([0.045, 0.004, 0.0]) * s)}" size="{_f(np.array([0.042, 0.038, 0.0125]) * s)}" rgba="{skin}"/>'
        f'<geom type="capsule" fromto="{_f(np.array([0.086, -0.026, 0, 0.076, 0.034, 0]) * s)}" size="{0.012 * s:.4g}" rgba="{skin}"/>'
        f'<geom type="capsule" fromto="{_f(np.array([0.004, -0.018, 0, 0.006, 0.02, 0]) * s)}" size="{0.018 * s:.4g}" rgba="{skin}"/>'
        f'<geom type="ellipsoid" pos="{_f(np.array([0.03, -0.02, 0.006]) * s)}" size="{_f(np.array([0.026, 0.015, 0.011]) * s)}" rgba="{skin}"/>'
        f'<geom type="capsule" fromto="{_f(np.array([-0.005, 0, 0, -0.13, 0, -0.004]) * s)}" size="{0.025 * s:.4g}" rgba="{skin}"/>'
        f'<geom type="capsule" fromto="{_f(np.array([-0.13, 0, -0.004, -0.3, 0, -0.01]) * s)}" size="{0.036 * s:.4g}" rgba="{_f([*ap.sleeve_rgb, 1])}"/>'
        "</body>"
    )
    return f"""<mujoco model="howtransfer_synth">
  <visual><global offwidth="{W}" offheight="{H}"/><quality shadowsize="0" offsamples="0" numslices="16" numstacks="8"/>
    <headlight ambient="0.38 0.38 0.38" diffuse="0.3 0.3 0.3" specular="0 0 0"/><map znear="0.01" zfar="20"/></visual>
  <default><geom contype="0" conaffinity="0"/><default class="hand"><geom group="1"/></default></default>
  <asset>{"".join(assets)}</asset>
  <worldbody>
    {lights}
    <geom name="table" type="box" pos="0 0 -0.02" size="0.55 0.42 0.02" {table}/>
    <geom name="floor" type="plane" pos="0 0 -0.74" size="4 4 0.1" rgba="{_f([*ap.wall_rgb, 1])}"/>
    <geom name="torso" type="box" pos="0.05 -0.78 0.05" size="0.2 0.12 0.45" rgba="{_f([*ap.sleeve_rgb, 1])}"/>
    {hand}{bones}{"".join(objs)}
    {"".join(_camera_xml(c) for c in scene.cameras.values())}
  </worldbody>
</mujoco>"""


def _set_mocap(d: mujoco.MjData, mocap_id: int, T: np.ndarray) -> None:
    """Pose one mocap body from a (4, 4) T_world_body (mju_mat2Quat: wxyz, fast)."""
    d.mocap_pos[mocap_id] = T[:3, 3]
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(T[:3, :3]).reshape(9))
    d.mocap_quat[mocap_id] = q


class SceneModel:
    """The MuJoCo model of a scene, posed per frame; no GL context (ray casts only)."""

    HAND_GROUP = 1  # geom group of the hand; everything else is group 0

    def __init__(self, scene: Scene):
        self.scene = scene
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(scene))
        self.model.vis.quality.shadowsize = 0
        self.model.vis.quality.offsamples = 0
        self.data = mujoco.MjData(self.model)
        m = self.model
        names = (
            ["hand"] + [f"bone{i}" for i in range(len(BONES))] + [f"o_{o.object_id}" for o in scene.objects]
            + (["occluder"] if "occluder" in scene.extra else [])
        )
        ids = {n: m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)] for n in names}
        self._mocap = {n.removeprefix("o_"): i for n, i in ids.items()}
        self._not_hand = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)

    def set_state(
        self, T_world_hand: np.ndarray, keypoints: np.ndarray, objects: dict[str, np.ndarray]
    ) -> None:
        """Pose hand (4, 4), bones from keypoints (21, 3) and objects {id: (4, 4)} [m], world frame
        (the occluder, when the scene has one, is the object "occluder")."""
        d = self.data
        _set_mocap(d, self._mocap["hand"], T_world_hand)
        c, q, _ = bone_poses(keypoints)
        for i in range(len(BONES)):
            d.mocap_pos[self._mocap[f"bone{i}"]] = c[i]
            d.mocap_quat[self._mocap[f"bone{i}"]] = wxyz(q[i])
        for oid, T in objects.items():
            _set_mocap(d, self._mocap[oid], T)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)  # camera poses (mj_kinematics alone leaves them at 0)

    def unoccluded(self, cam: CameraModel, points_world: np.ndarray, tol: float = 0.004) -> np.ndarray:
        """(N,) bool: no object, table or body geom lies on the segment from the camera centre
        to each point (the hand itself is ignored: self-occlusion is not an occlusion here)."""
        c = cam.center_world
        out = np.ones(len(points_world), dtype=bool)
        gid = np.zeros(1, dtype=np.int32)
        for k, p in enumerate(points_world):
            v = p - c
            dist = float(np.linalg.norm(v))
            hit = mujoco.mj_ray(self.model, self.data, c, v / dist, self._not_hand, True, -1, gid)
            out[k] = not (0 <= hit < dist - tol)
        return out


class SceneRenderer(SceneModel):
    """Offscreen renderer of one scene. Use as a context manager (frees the GL context)."""

    def __init__(self, scene: Scene):
        super().__init__(scene)
        W, H = next(iter(scene.cameras.values())).image_size
        self._rgb = mujoco.Renderer(self.model, H, W)
        self._maps = {n: distortion_map(c) for n, c in scene.cameras.items() if np.any(c.dist)}

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._rgb is not None:
            self._rgb.close()
            self._rgb = None

    def colour(self, view: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB of the view, with the view's lens distortion applied."""
        self._rgb.update_scene(self.data, camera=view)
        img = self._rgb.render()
        if view in self._maps:
            img = cv2.remap(img, *self._maps[view], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return img

    def depth_mm(self, view: str) -> np.ndarray:
        """(H, W) uint16 depth along the optical axis [mm], 0 = no reading."""
        self._rgb.enable_depth_rendering()
        self._rgb.update_scene(self.data, camera=view)
        z = self._rgb.render()
        self._rgb.disable_depth_rendering()
        if view in self._maps:
            z = cv2.remap(z, *self._maps[view], cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        mm = np.where((z > 0.05) & (z < 10.0), np.round(z * 1000.0), 0)
        return mm.astype(np.uint16)


def distortion_map(cam: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps: for every raw (distorted) pixel, where it lies in the pinhole render."""
    W, H = cam.image_size
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    xn = cam.undistort_normalized(np.c_[u.ravel(), v.ravel()])
    K = cam.K
    mx = (K[0, 0] * xn[:, 0] + K[0, 1] * xn[:, 1] + K[0, 2]).reshape(H, W).astype(np.float32)
    my = (K[1, 1] * xn[:, 1] + K[1, 2]).reshape(H, W).astype(np.float32)
    return cv2.convertMaps(mx, my, cv2.CV_16SC2)  # fixed-point maps remap about twice as fast


def frames(renderer: SceneRenderer, states: Iterator, depth: bool) -> Iterator[tuple[int, dict, dict]]:
    """Render (frame, {view: rgb (H, W, 3) uint8}, {view: depth (H, W) uint16 mm or None})
    for states (frame, T_world_hand, keypoints, objects)."""
    for i, T_wh, kp, objs in states:
        renderer.set_state(T_wh, kp, objs)
        rgb = {v: renderer.colour(v) for v in renderer.scene.cameras}
        dep = {v: (renderer.depth_mm(v) if depth else None) for v in renderer.scene.cameras}
        yield i, rgb, dep
