"""Re-render a replayed episode at the demo's calibrated cameras (issue 13): the robot doing the
task in the demo's own scene geometry, what the exported datasets' images show.

The scene is rebuilt from the replay artifact: the table plane, the floating Franka hand
(:func:`howtransfer.replay.gripper.scene_spec`) and each object model (upright cylinders, or
boxes) at its simulated pose per step; nothing is simulated here, every body is placed
kinematically (hand free joint from the simulated TCP, fingers from the simulated opening,
objects from their simulated poses), so a frame shows exactly the replayed state.

Cameras: OpenCV pinhole models (K (3, 3) [px], T_world_camera (4, 4) [m], camera looks along +z,
y down), scaled to the output size; MuJoCo cameras look along −z with y up, so R_mj = R_cv ·
diag(1, −1, −1). Depth is the distance along the camera's +z [m] (0 where nothing is hit).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from howtransfer.geometry import so3
from howtransfer.replay import gripper as G

CV_TO_MJ = np.diag([1.0, -1.0, -1.0])
OBJECT_RGBA = ((0.85, 0.35, 0.2, 1.0), (0.2, 0.55, 0.85, 1.0), (0.3, 0.75, 0.35, 1.0), (0.85, 0.75, 0.2, 1.0))


@dataclass(frozen=True)
class RenderCamera:
    """One view: intrinsics K (3, 3) [px] at image_size (W, H), T_world_camera (4, 4) [m]."""

    name: str
    K: np.ndarray
    T_world_camera: np.ndarray
    image_size: tuple[int, int]

    def scaled(self, size: tuple[int, int]) -> RenderCamera:
        """The same camera at another image size (pixel-centre convention kept)."""
        sx, sy = size[0] / self.image_size[0], size[1] / self.image_size[1]
        K = self.K.astype(float).copy()
        K[0, 0] *= sx
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 1] *= sy
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return RenderCamera(self.name, K, self.T_world_camera, tuple(size))


@dataclass(frozen=True)
class RenderObject:
    """An object model: kind ``cylinder`` (size (radius, half-height)) or ``box`` (half extents) [m]."""

    name: str
    kind: str
    size_m: tuple[float, ...]


def _add_camera(spec: mujoco.MjSpec, cam: RenderCamera) -> None:
    W, H = cam.image_size
    R = cam.T_world_camera[:3, :3] @ CV_TO_MJ
    q = so3.quat_from_matrix(R)
    c = spec.worldbody.add_camera(name=cam.name, pos=cam.T_world_camera[:3, 3].tolist(), quat=[q[3], q[0], q[1], q[2]])
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    c.resolution = [W, H]
    c.sensor_size = [W * 1e-5, H * 1e-5]
    c.focal_pixel = [fx, fy]
    c.principal_pixel = [(W - 1) / 2 - cx, (H - 1) / 2 - cy]  # the synthetic renderer's measured convention


class EpisodeRenderer:
    """Renders replayed states at the given cameras. Use as a context manager (frees the GL context)."""

    def __init__(self, asset_dir: Path | str, cameras: list[RenderCamera], objects: list[RenderObject],
                 table_normal, table_height_m: float, table_center=None):
        spec = G.scene_spec(asset_dir, table_height_m=table_height_m, table_normal=table_normal, table_center=table_center)
        W = max(c.image_size[0] for c in cameras)
        H = max(c.image_size[1] for c in cameras)
        spec.visual.global_.offwidth = W
        spec.visual.global_.offheight = H
        spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
        spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
        for i, o in enumerate(objects):
            rgba = OBJECT_RGBA[i % len(OBJECT_RGBA)]
            body = spec.worldbody.add_body(name=o.name, mocap=True)
            kind = mujoco.mjtGeom.mjGEOM_CYLINDER if o.kind == "cylinder" else mujoco.mjtGeom.mjGEOM_BOX
            body.add_geom(type=kind, size=list(o.size_m) + [0.0] * (3 - len(o.size_m)), rgba=list(rgba),
                          contype=0, conaffinity=0)
        for cam in cameras:
            _add_camera(spec, cam)
        self.model = spec.compile()
        self.scene = G.GripperScene(self.model)
        self.data = self.scene.data
        self.cameras = cameras
        self.objects = objects
        self._mocap = [int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, o.name)])
                       for o in objects]
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._option = mujoco.MjvOption()  # the robot and the scene only: no camera frustums, lights or sites
        for flag in (mujoco.mjtVisFlag.mjVIS_CAMERA, mujoco.mjtVisFlag.mjVIS_LIGHT):
            self._option.flags[flag] = 0
        self._option.sitegroup[:] = 0

    def __enter__(self) -> EpisodeRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def _renderer(self, size: tuple[int, int]) -> mujoco.Renderer:
        if size not in self._renderers:
            self._renderers[size] = mujoco.Renderer(self.model, height=size[1], width=size[0])
        return self._renderers[size]

    def set_state(self, tcp_position_m, tcp_quat_xyzw, opening_m: float, object_poses: np.ndarray) -> None:
        """Place the hand (TCP pose), fingers (pad gap [m]) and objects ((J, 7) x y z qx qy qz qw)."""
        self.scene.place(tcp_position_m, tcp_quat_xyzw, opening_m)
        for m, pose in zip(self._mocap, np.asarray(object_poses, float).reshape(-1, 7)):
            if np.isfinite(pose).all():
                self.data.mocap_pos[m] = pose[:3]
                self.data.mocap_quat[m] = [pose[6], pose[3], pose[4], pose[5]]
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # camera poses are computed here, not in mj_kinematics

    def render(self, view: str, depth: bool = False) -> np.ndarray:
        """RGB (H, W, 3) uint8, or depth (H, W) float32 [m] along the camera's +z (0: no hit)."""
        cam = next(c for c in self.cameras if c.name == view)
        r = self._renderer(cam.image_size)
        if depth:
            r.enable_depth_rendering()
        r.update_scene(self.data, camera=view, scene_option=self._option)
        img = r.render()
        if depth:
            r.disable_depth_rendering()
            img = np.where(img > 0.999 * self.model.vis.map.zfar * self.model.stat.extent, 0.0, img).astype(np.float32)
        return img
