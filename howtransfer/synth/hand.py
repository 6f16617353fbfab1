"""Kinematic articulated right hand: 21 keypoints (CORPUS_FORMAT order) and capsule bones.

Hand frame H (metres): origin at the wrist keypoint 0, +x along the fingers (towards the
middle MCP), +y towards the little finger, +z out of the palm. With this layout the wrist
frame of CORPUS_FORMAT.md ((p5 - p0) x (p17 - p0) for a right hand) is H itself up to the
tiny angle of p9 off the x axis. Fingers flex towards +z; closure kappa in [0, 1] blends the
relaxed open hand (kappa = 0) into the full grasp of a grasp type (kappa = 1).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

GRASP_TYPES = ("pinch", "power", "lateral", "power_top")

# MCP positions in H [m] at scale 1 (index, middle, ring, little) and phalanx lengths [m].
_MCP = np.array([[0.086, -0.026, 0.0], [0.090, 0.0, 0.0], [0.085, 0.016, 0.0], [0.076, 0.034, 0.0]])
PHAL = np.array([[0.040, 0.024, 0.021], [0.044, 0.027, 0.022], [0.041, 0.026, 0.021], [0.032, 0.020, 0.019]])
_SPLAY = np.array([-0.12, -0.02, 0.08, 0.2])  # finger yaw about +z [rad], open hand
_THUMB_CMC = np.array([0.024, -0.024, 0.010])
THUMB_PHAL = np.array([0.040, 0.032, 0.027])
_THUMB_OPEN = np.array([0.62, -0.74, 0.22])

# Open (relaxed) finger flexion (MCP, PIP, DIP) [rad] and thumb (direction, MCP, IP flexion).
_OPEN_FLEX = np.array([0.12, 0.18, 0.08])
_OPEN_THUMB_FLEX = np.array([0.08, 0.1])
# Full-closure shapes per grasp type: finger flexion (4, 3), thumb direction (3,), thumb flexion (2,).
_CLOSED: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {
    "power": (np.array([[1.0, 1.25, 0.7]] * 4), np.array([0.62, -0.32, 0.72]), np.array([0.45, 0.6])),
    "power_top": (np.array([[0.75, 0.9, 0.45]] * 4), np.array([0.7, -0.3, 0.65]), np.array([0.3, 0.35])),
    "pinch": (
        np.array([[0.78, 0.75, 0.35], [0.95, 1.1, 0.6], [1.2, 1.35, 0.8], [1.3, 1.45, 0.8]]),
        np.array([0.72, -0.12, 0.68]),
        np.array([0.25, 0.3]),
    ),
    "lateral": (
        np.array([[1.3, 1.2, 0.7], [1.4, 1.4, 0.8], [1.45, 1.45, 0.8], [1.5, 1.5, 0.8]]),
        np.array([0.88, -0.4, 0.26]),
        np.array([0.15, 0.2]),
    ),
}

# Capsule bones between keypoints (parent, child) and radii [m] at scale 1.
BONES: tuple[tuple[int, int], ...] = (
    (1, 2), (2, 3), (3, 4),
    (5, 6), (6, 7), (7, 8),
    (9, 10), (10, 11), (11, 12),
    (13, 14), (14, 15), (15, 16),
    (17, 18), (18, 19), (19, 20),
)  # fmt: skip
BONE_RADII = np.array(
    [0.011, 0.0095, 0.0085]
    + [0.0088, 0.0082, 0.0075] * 2
    + [0.0085, 0.008, 0.0072]
    + [0.0078, 0.0072, 0.0066]
)


def _axis_rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def keypoints_hand(kappa: float, grasp: str, scale: float = 1.0) -> np.ndarray:
    """(21, 3) keypoints in the hand frame H [m] at closure kappa for a grasp type."""
    flex_c, thumb_dir_c, thumb_flex_c = _CLOSED[grasp]
    k = float(np.clip(kappa, 0.0, 1.0))
    kp = np.zeros((21, 3))
    z = np.array([0.0, 0.0, 1.0])
    for f in range(4):
        base = _MCP[f] * scale
        d0 = np.array([np.cos(_SPLAY[f] * (1 - 0.6 * k)), np.sin(_SPLAY[f] * (1 - 0.6 * k)), 0.0])
        axis = np.cross(d0, z)
        flex = _OPEN_FLEX + k * (flex_c[f] - _OPEN_FLEX)
        p, ang = base, 0.0
        kp[5 + 4 * f] = p
        for j in range(3):
            ang += flex[j]
            p = p + _axis_rot(axis, ang) @ d0 * PHAL[f, j] * scale
            kp[6 + 4 * f + j] = p
    # thumb: CMC fixed, metacarpal direction blends open -> opposed, then MCP/IP flexion
    d = _THUMB_OPEN + k * (thumb_dir_c - _THUMB_OPEN)
    d /= np.linalg.norm(d)
    axis = np.cross(d, np.array([0.2, 0.5, 1.0]))  # thumb flexes towards palm and fingers
    flex = _OPEN_THUMB_FLEX + k * (thumb_flex_c - _OPEN_THUMB_FLEX)
    p = _THUMB_CMC * scale
    kp[1] = p
    p = p + d * THUMB_PHAL[0] * scale
    kp[2] = p
    ang = 0.0
    for j in range(2):
        ang += flex[j]
        p = p + _axis_rot(axis, ang) @ d * THUMB_PHAL[j + 1] * scale
        kp[3 + j] = p
    return kp


def keypoints_world(
    T_world_hand_seq: np.ndarray, kappa: np.ndarray, grasp_seq: list[str], scale: float
) -> np.ndarray:
    """(T, 21, 3) world keypoints [m] from hand poses (T, 4, 4), closures (T,) and grasp types."""
    out = np.empty((len(kappa), 21, 3))
    for t, (T, k, g) in enumerate(zip(T_world_hand_seq, kappa, grasp_seq, strict=True)):
        out[t] = keypoints_hand(k, g, scale) @ T[:3, :3].T + T[:3, 3]
    return out


def grasp_point_hand(grasp: str, kappa: float, scale: float) -> np.ndarray:
    """(3,) point in H [m] where a small object sits at closure kappa: between thumb tip and the
    index tip (pinch) or index PIP (lateral)."""
    kp = keypoints_hand(kappa, grasp, scale)
    other = kp[8] if grasp == "pinch" else kp[6]
    return 0.5 * (kp[4] + other)


def wrist_frame(keypoints: np.ndarray, hand: str = "right") -> np.ndarray:
    """(T, 4, 4) T_world_wrist from (T, 21, 3) keypoints by the CORPUS_FORMAT.md definition."""
    p0, p5, p9, p17 = keypoints[:, 0], keypoints[:, 5], keypoints[:, 9], keypoints[:, 17]
    z = np.cross(p5 - p0, p17 - p0)
    if hand == "left":
        z = -z
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    x = p9 - p0
    x -= np.sum(x * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    T = np.tile(np.eye(4), (len(keypoints), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, p0
    return T


def bone_poses(keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Capsule bones of one frame: centres (B, 3) [m], quat_xyzw (B, 4) turning +z onto the bone,
    half-lengths (B,) [m]."""
    a = keypoints[[b[0] for b in BONES]]
    b = keypoints[[b[1] for b in BONES]]
    d = b - a
    L = np.linalg.norm(d, axis=1)
    u = d / L[:, None]
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, u)
    s = np.linalg.norm(axis, axis=1)
    ang = np.arctan2(s, u @ z)
    rv = np.where(s[:, None] > 1e-9, axis / np.maximum(s, 1e-12)[:, None] * ang[:, None], 0.0)
    return 0.5 * (a + b), Rotation.from_rotvec(rv).as_quat(), 0.5 * L
