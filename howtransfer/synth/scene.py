"""Scene sampling: table, object library, distractors, appearance and two cameras.

World frame (DESIGN §6): metres, +z up, the table top is the plane z = 0. The person sits on
the -y side; the workspace centre is the origin. Object poses are ``T_world_object`` with the
object origin at its bounding-box centre.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from howtransfer.geometry.camera import CameraModel

# Graspable kinds and the grasp each one takes (issue 3: pinch small, power cylinders, lateral flat).
KINDS = ("box", "cylinder", "sphere", "mug", "tool", "eraser")


@dataclass(frozen=True)
class Primitive:
    """One MuJoCo geom of an object: type in {box, cylinder, sphere, capsule}; size as MuJoCo's
    (box half-extents; cylinder/capsule (radius, half-height); sphere (radius,)) [m]; pose in the
    object frame."""

    type: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class SceneObject:
    """An object of the scene: geometry, appearance, grasp type and rest pose T_world_object."""

    object_id: str
    kind: str
    prims: tuple[Primitive, ...]
    rgba: tuple[float, float, float, float]
    textured: bool
    grasp: str  # "pinch" | "power" | "lateral" | "power_top"
    T_world_object: np.ndarray  # (4, 4) rest pose [m]
    radius_xy: float  # footprint bounding radius [m]
    distractor: bool = False


@dataclass(frozen=True)
class Appearance:
    """Lighting and background of one demo."""

    table_rgb: tuple[tuple[float, float, float], tuple[float, float, float]]
    table_texture: str  # "checker" | "random" | "flat"
    wall_rgb: tuple[float, float, float]
    sky_rgb: tuple[tuple[float, float, float], tuple[float, float, float]]
    lights: tuple[tuple[tuple[float, float, float], float], ...]  # (position, intensity)
    skin_rgb: tuple[float, float, float]
    sleeve_rgb: tuple[float, float, float]


@dataclass(frozen=True)
class Scene:
    """Everything static about a demo."""

    objects: tuple[SceneObject, ...]
    cameras: dict[str, CameraModel]
    appearance: Appearance
    hand_scale: float
    extra: dict = field(default_factory=dict)

    def object(self, object_id: str) -> SceneObject:
        return next(o for o in self.objects if o.object_id == object_id)


def pose(p, R: Rotation | None = None) -> np.ndarray:
    """(4, 4) rigid transform from a translation (3,) [m] and a rotation."""
    T = np.eye(4)
    T[:3, 3] = p
    if R is not None:
        T[:3, :3] = R.as_matrix()
    return T


def lowest_z(obj_prims: tuple[Primitive, ...], T_world_object: np.ndarray) -> float:
    """Lowest world z [m] of the object's geometry at pose T_world_object (exact support)."""
    low = np.inf
    for pr in obj_prims:
        T = T_world_object @ pose(pr.pos, Rotation.from_quat(pr.quat_xyzw))
        Rz = T[2, :3]  # world-z row of the geom rotation
        cz = T[2, 3]
        if pr.type == "box":
            ext = float(np.abs(Rz) @ np.asarray(pr.size))
        elif pr.type == "sphere":
            ext = pr.size[0]
        elif pr.type == "cylinder":
            r, hh = pr.size
            ext = abs(Rz[2]) * hh + r * np.sqrt(max(0.0, 1.0 - Rz[2] ** 2))
        elif pr.type == "capsule":
            r, hh = pr.size
            ext = abs(Rz[2]) * hh + r
        else:  # pragma: no cover - library only has the four
            raise ValueError(f"unknown primitive {pr.type}")
        low = min(low, cz - ext)
    return float(low)


def _colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    h = rng.uniform(0, 1)
    s = rng.uniform(0.45, 0.95)
    v = rng.uniform(0.45, 0.95)
    i = int(h * 6) % 6
    f = h * 6 - int(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return (*map(float, rgb), 1.0)


def make_object(
    kind: str, object_id: str, rng: np.random.Generator
) -> tuple[tuple[Primitive, ...], str, float]:
    """Geometry of one library object: (primitives, grasp type, footprint radius [m])."""
    if kind == "box":
        h = rng.uniform([0.018, 0.018, 0.022], [0.035, 0.035, 0.05])
        grasp = "pinch" if min(h[0], h[1]) < 0.026 else "power_top"
        return (Primitive("box", tuple(h)),), grasp, float(np.hypot(h[0], h[1]))
    if kind == "cylinder":
        r, hh = rng.uniform(0.025, 0.038), rng.uniform(0.045, 0.085)
        return (Primitive("cylinder", (r, hh)),), "power", r
    if kind == "sphere":
        r = rng.uniform(0.022, 0.038)
        return (Primitive("sphere", (r,)),), "pinch" if r < 0.03 else "power_top", r
    if kind == "mug":
        r, hh = rng.uniform(0.033, 0.042), rng.uniform(0.042, 0.055)
        hr = 0.006
        handle = (
            Primitive("capsule", (hr, hh * 0.55), (r + 0.018, 0.0, 0.0)),
            Primitive(
                "capsule",
                (hr, 0.011),
                (r + 0.008, 0.0, hh * 0.55),
                tuple(Rotation.from_euler("y", 90, degrees=True).as_quat()),
            ),
            Primitive(
                "capsule",
                (hr, 0.011),
                (r + 0.008, 0.0, -hh * 0.55),
                tuple(Rotation.from_euler("y", 90, degrees=True).as_quat()),
            ),
        )
        return (Primitive("cylinder", (r, hh)), *handle), "power", r + 0.03
    if kind == "tool":
        L, hr = rng.uniform(0.065, 0.085), rng.uniform(0.011, 0.014)
        head = rng.uniform([0.018, 0.022, 0.008], [0.028, 0.035, 0.012])
        rot = tuple(Rotation.from_euler("y", 90, degrees=True).as_quat())
        handle = Primitive("capsule", (hr, L), (-0.02, 0.0, 0.0), rot)
        # head centred so the object's lowest point is the same for handle and head
        headp = Primitive("box", tuple(head), (L + head[0] - 0.01, 0.0, head[2] - hr))
        return (handle, headp), "power", L + 2 * head[0]
    if kind == "eraser":
        h = rng.uniform([0.024, 0.013, 0.008], [0.034, 0.02, 0.012])
        return (Primitive("box", tuple(h)),), "lateral", float(np.hypot(h[0], h[1]))
    raise ValueError(f"unknown object kind {kind!r}; valid: {', '.join(KINDS)}")


# Object kinds used by each task family: manipulated ones first.
FAMILY_KINDS: dict[str, tuple[tuple[str, ...], ...]] = {
    "pick_place": (("box", "cylinder", "sphere", "mug", "eraser"),),
    "pour": (("mug", "cylinder"),),
    "lay_down": (("box",),),
    "wipe": (("eraser", "box"),),
    "drop": (("box", "sphere", "cylinder"),),
    "multi_stage": (("box", "cylinder", "sphere", "mug"), ("box", "cylinder", "eraser", "sphere")),
    "regrasp": (("box", "cylinder", "mug", "sphere"),),
    "tool_use": (("tool",),),
    "neg_close_air": (("box", "cylinder", "sphere", "mug"),),
    "neg_hover": (("box", "cylinder", "sphere", "eraser"),),
    "neg_wave": (),
}


def _rest_pose(prims, xy, yaw) -> np.ndarray:
    T = pose([xy[0], xy[1], 0.0], Rotation.from_euler("z", yaw))
    T[2, 3] = -lowest_z(prims, T)
    return T


def sample_objects(
    family: str, rng: np.random.Generator, n_distractors: tuple[int, int]
) -> tuple[SceneObject, ...]:
    """Task objects (ids obj0, obj1, ...) then distractors, placed without overlap on the table."""
    kinds = [str(rng.choice(k)) for k in FAMILY_KINDS[family]]
    if family == "lay_down":  # a box that stands on its small face, so laying it down shows
        kinds = ["box"]
    n_d = int(rng.integers(n_distractors[0], n_distractors[1] + 1))
    kinds += [str(rng.choice(("box", "cylinder", "sphere", "eraser"))) for _ in range(n_d)]
    n_task = len(FAMILY_KINDS[family])
    placed: list[SceneObject] = []
    for i, kind in enumerate(kinds):
        distractor = i >= n_task
        oid = f"obj{i}" if not distractor else f"distractor{i - n_task}"
        prims, grasp, rad = make_object(kind, oid, rng)
        if family == "lay_down" and not distractor:
            h = prims[0].size
            prims = (Primitive("box", (min(h[0], 0.026), min(h[1], 0.022), rng.uniform(0.045, 0.06))),)
            grasp = "pinch"
            rad = float(np.hypot(*prims[0].size[:2]))
        for _ in range(200):
            if distractor:
                xy = rng.uniform([-0.32, -0.05], [0.32, 0.28])
            else:
                xy = rng.uniform([-0.16, -0.08], [0.16, 0.12])
            if all(np.hypot(*(xy - o.T_world_object[:2, 3])) > rad + o.radius_xy + 0.04 for o in placed):
                break
        yaw = (
            rng.uniform(-np.pi, np.pi)
            if kind not in ("mug", "tool")
            else rng.uniform(-0.6, 0.6) + (0 if kind == "tool" else np.pi / 2)
        )
        placed.append(
            SceneObject(
                object_id=oid,
                kind=kind,
                prims=prims,
                rgba=_colour(rng),
                textured=bool(rng.random() < 0.4),
                grasp=grasp,
                T_world_object=_rest_pose(prims, xy, yaw),
                radius_xy=rad,
                distractor=distractor,
            )
        )
    return tuple(placed)


def _look_at(center: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """(4, 4) T_world_camera, OpenCV axes (+z forward, +y down), camera up near world +z."""
    z = target - center
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1) @ Rotation.from_euler("z", roll).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, center
    return T


def _camera_draw(rng: np.random.Generator, image_size: tuple[int, int], cfg, target0: np.ndarray):
    """One random view: (centre, target) and intrinsics, looking at target0 (+ 3 cm jitter)."""
    W, H = image_size
    s = W / 640.0
    az = rng.uniform(np.deg2rad(-35), np.deg2rad(215))  # not from behind the person (-y)
    el = rng.uniform(np.deg2rad(28), np.deg2rad(62))
    d = rng.uniform(*cfg.camera_distance_m)
    target = target0 + rng.normal(0, 0.03, 3)
    c = target + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    f = rng.uniform(605, 625) * s
    K = np.array(
        [
            [f, 0, (W - 1) / 2 + rng.uniform(-6, 6) * s],
            [0, f * rng.uniform(0.998, 1.002), (H - 1) / 2 + rng.uniform(-5, 5) * s],
            [0, 0, 1],
        ]
    )
    dist = np.zeros(5)
    if rng.random() < cfg.distortion_prob:
        dist = np.array(
            [
                rng.uniform(-0.08, 0.08),
                rng.uniform(-0.05, 0.05),
                rng.uniform(-1e-3, 1e-3),
                rng.uniform(-1e-3, 1e-3),
                0.0,
            ]
        )
    return c, target, K, dist, rng.normal(0, np.deg2rad(3))


def frames_points(cam: CameraModel, points_world: np.ndarray, margin_px: float) -> bool:
    """True when every point (N, 3) [m] is in front of the camera and projects inside the image
    with ``margin_px`` to spare on every side."""
    Tcw = np.linalg.inv(cam.T_world_camera)
    z = points_world @ Tcw[2, :3] + Tcw[2, 3]
    if not np.all(z > 0.1):
        return False
    uv = cam.project(points_world)
    W, H = cam.image_size
    with np.errstate(invalid="ignore"):
        return bool(
            np.isfinite(uv).all()
            and np.all((uv[:, 0] >= margin_px - 0.5) & (uv[:, 0] <= W - 0.5 - margin_px))
            and np.all((uv[:, 1] >= margin_px - 0.5) & (uv[:, 1] <= H - 0.5 - margin_px))
        )


def sample_cameras(
    rng: np.random.Generator, image_size: tuple[int, int], cfg, workspace: np.ndarray | None = None
) -> dict[str, CameraModel] | None:
    """Two RealSense-D435-like views of the workspace, baseline in cfg.baseline_m.

    workspace: optional (N, 3) points [m] the rig must frame (the hand keypoints along the whole
    demo and the task objects): both cameras aim at the centre of their bounding box, and a draw
    is kept only when every point lies inside both images with cfg.frame_margin (a fraction of
    the image width) to spare, as a person setting up a stereo rig would check. Viewpoints
    (azimuth, elevation, distance) and baselines keep their full random ranges. Returns None
    when no draw in 1000 frames the workspace (the caller resamples the script).
    """
    W, H = image_size
    target0 = np.array([0.0, 0.02, 0.05])
    if workspace is not None:
        target0 = 0.5 * (workspace.min(axis=0) + workspace.max(axis=0))
    margin = cfg.frame_margin * W
    out = None
    for _ in range(1000):
        draws = [_camera_draw(rng, image_size, cfg, target0) for _v in range(2)]
        b = np.linalg.norm(draws[0][0] - draws[1][0])
        if not cfg.baseline_m[0] <= b <= cfg.baseline_m[1]:
            continue
        out = {
            name: CameraModel(name, K, dist, _look_at(c, target, roll), (W, H))
            for name, (c, target, K, dist, roll) in zip(("left", "right"), draws, strict=True)
        }
        if workspace is None or all(frames_points(cam, workspace, margin) for cam in out.values()):
            return out
    return None if workspace is not None else out


def sample_appearance(rng: np.random.Generator) -> Appearance:
    """Table texture, wall, sky, 1-2 lights, skin tone and sleeve colour."""
    base = rng.uniform(0.35, 0.85, 3) * rng.uniform([0.8, 0.7, 0.5], [1.0, 0.9, 0.8])
    alt = np.clip(base * rng.uniform(0.75, 0.95), 0, 1)
    skins = np.array(
        [[0.95, 0.78, 0.66], [0.87, 0.67, 0.53], [0.72, 0.52, 0.39], [0.55, 0.38, 0.27], [0.40, 0.27, 0.19]]
    )
    w = rng.dirichlet(np.ones(len(skins)) * 0.5)
    lights = tuple(
        (
            (float(rng.uniform(-1, 1)), float(rng.uniform(-1, 0.8)), float(rng.uniform(1.2, 2.2))),
            float(rng.uniform(0.35, 0.7)),
        )
        for _ in range(int(rng.integers(1, 3)))
    )
    return Appearance(
        table_rgb=(tuple(map(float, base)), tuple(map(float, alt))),
        table_texture=str(rng.choice(["checker", "random", "flat"])),
        wall_rgb=tuple(map(float, rng.uniform(0.3, 0.9, 3))),
        sky_rgb=(tuple(map(float, rng.uniform(0.5, 0.9, 3))), tuple(map(float, rng.uniform(0.1, 0.4, 3)))),
        lights=lights,
        skin_rgb=tuple(map(float, w @ skins)),
        sleeve_rgb=tuple(map(float, rng.uniform(0.05, 0.7, 3))),
    )


def sample_scene(family: str, rng: np.random.Generator, cfg) -> Scene:
    """The static scene of one demo of ``family`` without cameras: they are placed once the
    hand path is known (``sample_cameras`` with a workspace, in demo.py)."""
    objects = sample_objects(family, rng, cfg.n_distractors)
    return Scene(objects, {}, sample_appearance(rng), hand_scale=float(rng.uniform(0.92, 1.08)))
