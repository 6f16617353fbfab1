"""The local articulation vector theta_t of the closure cue (paper App. B.3 "Closure cue").

With MANO (WiLoR), theta_t is MANO's local pose: theta[3:48], the 15 finger joints as axis-angle
(global orientation excluded), averaged over the views that have it (local pose does not depend
on the camera). Without MANO, theta_t is the vector of 15 finger flexion angles [rad] from the
3D keypoints; for each finger the chain is wrist -> base -> ... -> tip and the angle at a joint
is the angle between the incoming and outgoing bone (0 = straight):

    index   0 thumb CMC (0-1-2), 1 thumb MCP (1-2-3),  2 thumb IP (2-3-4)
            3 index MCP (0-5-6), 4 index PIP (5-6-7),  5 index DIP (6-7-8)
            6 middle MCP (0-9-10), 7 middle PIP (9-10-11), 8 middle DIP (10-11-12)
            9 ring MCP (0-13-14), 10 ring PIP (13-14-15), 11 ring DIP (14-15-16)
           12 little MCP (0-17-18), 13 little PIP (17-18-19), 14 little DIP (18-19-20)

Both are zero for a flat, open hand and grow as the hand closes, so ||theta|| / sqrt(D) is a
closure measure either way (D = 45 for MANO, 15 for flexion).
"""

from __future__ import annotations

import numpy as np

FLEXION_TRIPLES = np.array([
    (0, 1, 2), (1, 2, 3), (2, 3, 4),
    (0, 5, 6), (5, 6, 7), (6, 7, 8),
    (0, 9, 10), (9, 10, 11), (10, 11, 12),
    (0, 13, 14), (13, 14, 15), (14, 15, 16),
    (0, 17, 18), (17, 18, 19), (18, 19, 20),
])
FLEXION_NAMES = tuple(
    f"{finger}_{joint}"
    for finger, joints in (("thumb", ("cmc", "mcp", "ip")), ("index", ("mcp", "pip", "dip")),
                           ("middle", ("mcp", "pip", "dip")), ("ring", ("mcp", "pip", "dip")),
                           ("little", ("mcp", "pip", "dip")))
    for joint in joints
)


def flexion_angles(joints: np.ndarray) -> np.ndarray:
    """(..., 21, 3) keypoints [m] -> (..., 15) flexion angles [rad] in [0, pi]; NaN if a joint is missing."""
    j = np.asarray(joints, dtype=np.float64)
    a, b, c = (j[..., FLEXION_TRIPLES[:, i], :] for i in range(3))
    u, v = b - a, c - b
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(u * v, axis=-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def mano_local_pose(mano_pose: np.ndarray) -> np.ndarray:
    """(V, T, 48) per-view MANO theta (NaN where absent) -> (T, 45) local pose, mean over views."""
    local = np.asarray(mano_pose, dtype=np.float64)[..., 3:]
    ok = np.isfinite(local).all(axis=-1)
    n = ok.sum(axis=0)
    s = np.where(ok[..., None], local, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n[:, None] > 0, s / n[:, None], np.nan)
