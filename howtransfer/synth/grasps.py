"""Grasp poses per object kind: where the hand frame H sits relative to the object.

All grasps return ``T_object_hand`` (4, 4) [m], the hand pose in the object frame, and the
closure kappa at which the fingers meet the object. Issue 3: pinch for small things, power
grasp for cylinders (from the side, thumb up), lateral grasp for flat things, a top power
grasp for large boxes, a power grasp across the handle for tools.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from howtransfer.synth.hand import grasp_point_hand, keypoints_hand
from howtransfer.synth.scene import SceneObject, lowest_z, pose

_PALM_HALF_THICKNESS = 0.013  # [m]


def _frame(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Rotation with columns (x, y = z cross x, z) from a z axis and an approximate x axis."""
    z = z / np.linalg.norm(z)
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def palm_down(yaw: float, pitch: float) -> np.ndarray:
    """(3, 3) R_world_hand with the palm facing down, fingers along yaw (0 = world +y), tipped
    down by pitch [rad]."""
    fwd = np.array([-np.sin(yaw) * np.cos(pitch), np.cos(yaw) * np.cos(pitch), -np.sin(pitch)])
    return _frame(fwd, np.array([0.0, 0.0, -1.0]))


def _kappa_for_width(grasp: str, width: float, scale: float, tip_a: int, tip_b: int) -> float:
    ks = np.linspace(0.2, 1.0, 41)
    gaps = np.array(
        [np.linalg.norm(np.subtract(*keypoints_hand(k, grasp, scale)[[tip_a, tip_b]])) for k in ks]
    )
    return float(ks[np.argmin(np.abs(gaps - width - 0.012))])  # finger pads have thickness


def _aligned_yaw(obj: SceneObject, rng: np.random.Generator) -> tuple[float, np.ndarray]:
    """A hand yaw (0 = fingers along +y) aligned with a horizontal object axis, facing away
    from the person; also that axis (3,)."""
    R = obj.T_world_object[:3, :3]
    best = None
    for col in (0, 1):
        for sgn in (1, -1):
            a = sgn * R[:, col]
            yaw = np.arctan2(-a[0], a[1])
            if best is None or abs(yaw) < abs(best[0]):
                best = (yaw, a, col)
    return float(best[0] + rng.normal(0, 0.02)), best[1]


def grasp_for(obj: SceneObject, scale: float, rng: np.random.Generator) -> tuple[np.ndarray, float, str]:
    """(T_object_hand (4, 4), kappa_grip, grasp type) for an object at its rest pose."""
    T_wo = obj.T_world_object
    c = T_wo[:3, 3]
    grasp = obj.grasp
    main = obj.prims[0]
    if obj.kind in ("cylinder", "mug"):
        r, hh = main.size
        ang = rng.uniform(-0.6, 0.6)
        a = np.array([-np.cos(ang), np.sin(ang), 0.0])  # palm normal, hand on the right side
        if obj.kind == "mug":  # keep the palm off the handle (object +x)
            hx = T_wo[:3, 0]
            if -a @ hx > 0.3:
                a = -a
        R = _frame(np.cross([0.0, 0.0, -1.0], a), a)
        axis_pt = c + np.array([0, 0, rng.uniform(-0.15, 0.25) * hh])
        palm_pt = axis_pt - (r + _PALM_HALF_THICKNESS + 0.004) * a
        o = palm_pt - R @ np.array([0.072, 0.0, 0.0]) * scale
        kappa = float(np.clip(0.92 - (r - 0.025) * 5.0, 0.6, 0.92))
    elif obj.kind == "tool":
        hr = main.size[0]
        u = T_wo[:3, 0]
        fwd = np.cross([0.0, 0.0, 1.0], u)
        fwd *= np.sign(fwd[1]) or 1.0
        R = _frame(fwd, np.array([0.0, 0.0, -1.0]))
        hp = T_wo @ np.array([-0.02 - main.size[1] * rng.uniform(0.0, 0.4), 0, 0, 1.0])
        o = hp[:3] + np.array([0, 0, hr + _PALM_HALF_THICKNESS]) - R @ np.array([0.07, 0.0, 0.0]) * scale
        kappa = 0.55
    elif grasp == "power_top":
        yaw, _ = _aligned_yaw(obj, rng)
        R = palm_down(yaw, rng.uniform(0.0, 0.15))
        top = -_lowest_local(obj)
        o = c + np.array([0, 0, top + _PALM_HALF_THICKNESS]) - R @ np.array([0.06, 0.0, 0.0]) * scale
        kappa = 0.62
    else:  # pinch / lateral across the narrow horizontal width
        yaw, fwd = _aligned_yaw(obj, rng)
        if main.type == "box":
            Rl = T_wo[:3, :3]
            side = np.cross([0.0, 0.0, 1.0], fwd)
            width = 2 * float(np.abs(Rl.T @ side) @ np.asarray(main.size))
            height = main.size[2]
        else:
            width = height = 2 * main.size[0]
        tip = 8 if grasp == "pinch" else 6
        kappa = _kappa_for_width(grasp, width, scale, 4, tip)
        R = palm_down(yaw, rng.uniform(0.15, 0.45))
        g = grasp_point_hand(grasp, kappa, scale)
        target = c + np.array([0, 0, 0.3 * height if main.type == "box" else 0.0])
        o = target - R @ g
    T_wh = pose(o)
    T_wh[:3, :3] = R
    return np.linalg.inv(T_wo) @ T_wh, kappa, grasp


def _lowest_local(obj: SceneObject) -> float:
    """Lowest z of the object relative to its origin at rest (negative) [m]."""
    return lowest_z(obj.prims, obj.T_world_object) - obj.T_world_object[2, 3]


def pregrasp(T_world_hand: np.ndarray, back: float = 0.07, up: float = 0.05) -> np.ndarray:
    """Approach pose: backed off along -z of H (away from the palm side) and raised [m]."""
    T = T_world_hand.copy()
    T[:3, 3] = T[:3, 3] - back * T[:3, 2] + np.array([0, 0, up])
    return T


def home_pose(rng: np.random.Generator) -> np.ndarray:
    """Resting hand near the person (-y side), palm down, fingers forward."""
    T = pose(rng.uniform([0.08, -0.36, 0.1], [0.28, -0.26, 0.2]))
    T[:3, :3] = palm_down(rng.uniform(-0.35, 0.35), rng.uniform(0.0, 0.3))
    return T


def rot_about(T: np.ndarray, point: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotate the pose T (4, 4) about a world axis through a world point by angle [rad]."""
    Rm = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
    out = T.copy()
    out[:3, :3] = Rm @ T[:3, :3]
    out[:3, 3] = Rm @ (T[:3, 3] - point) + point
    return out
