"""Grasp modes from stochastic SE(3) grasp hypotheses (paper App. C, "Post-processing of
grasp outcomes").

Hypotheses g = (p, q): position p [m] and unit quaternion q (xyzw) of a parallel-jaw
gripper frame in the world (or any common) frame. Distance (App. C):

    d_SE3 = sqrt((‖p_a − p_b‖ / ε_t)² + (2 arccos |q_aᵀ q_b| / ε_r)²),

DBSCAN on the precomputed distance matrix with radius 1 in these normalised units (a pair is
neighbouring when it is within about ε_t in position or ε_r in rotation) and a minimum
cluster size of 4; each cluster is summarised by its mean position and its sign-aligned,
normalised quaternion mean (Eq. set_avg).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.geometry.so3 import quat_mean_normalized, quat_normalize

EPS_T_M = 0.02  # paper App. C: translation normalisation ε_t [m]
EPS_R_RAD = 0.45  # paper App. C: rotation normalisation ε_r [rad]
MIN_CLUSTER = 4  # paper App. C: minimum cluster size (outlier suppression)
RADIUS = 1.0  # design: DBSCAN neighbourhood radius in the normalised distance (the ε's are the scales)


@dataclass(frozen=True)
class GraspMode:
    """One representative grasp: position (3,) [m], quaternion (4,) xyzw, support (number of
    hypotheses in the cluster) and the member indices into the input."""

    position: np.ndarray
    quat_xyzw: np.ndarray
    support: int
    members: np.ndarray


def se3_distances(p: np.ndarray, q: np.ndarray, eps_t: float = EPS_T_M, eps_r: float = EPS_R_RAD) -> np.ndarray:
    """Pairwise d_SE3 (N, N) of positions p (N, 3) [m] and quaternions q (N, 4) xyzw."""
    p = np.asarray(p, dtype=np.float64)
    q = quat_normalize(np.asarray(q, dtype=np.float64))
    dt = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    dr = 2.0 * np.arccos(np.clip(np.abs(q @ q.T), 0.0, 1.0))
    return np.sqrt((dt / eps_t) ** 2 + (dr / eps_r) ** 2)


def grasp_modes(p: np.ndarray, q: np.ndarray, eps_t: float = EPS_T_M, eps_r: float = EPS_R_RAD,
                min_cluster: int = MIN_CLUSTER, radius: float = RADIUS) -> list[GraspMode]:
    """Representative grasps of N hypotheses (p (N, 3) [m], q (N, 4) xyzw), largest support
    first; hypotheses in no cluster of ``min_cluster`` are dropped. Deterministic (DBSCAN
    on a precomputed matrix has no random state)."""
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    if len(p) != len(q):
        raise ValueError(f"{len(p)} positions but {len(q)} quaternions")
    if len(p) < min_cluster:
        return []
    from sklearn.cluster import DBSCAN  # noqa: I001 - here, not at import: sklearn costs seconds, and the config imports this module

    labels = DBSCAN(eps=radius, min_samples=min_cluster, metric="precomputed").fit_predict(se3_distances(p, q, eps_t, eps_r))
    modes = []
    for k in sorted(set(labels) - {-1}):
        idx = np.flatnonzero(labels == k)
        if len(idx) < min_cluster:
            continue
        modes.append(GraspMode(p[idx].mean(axis=0), quat_mean_normalized(q[idx]), int(len(idx)), idx))
    return sorted(modes, key=lambda m: (-m.support, int(m.members[0])))


def medoid_mode(p: np.ndarray, q: np.ndarray, eps_t: float = EPS_T_M, eps_r: float = EPS_R_RAD, radius: float = RADIUS) -> GraspMode | None:
    """The hypothesis with the smallest summed d_SE3 to the others, as one mode (design: the
    fallback when no cluster reaches the minimum size, e.g. few hypotheses spread by fingers
    still closing); support = hypotheses within ``radius`` of it (itself included)."""
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    if not len(p):
        return None
    D = se3_distances(p, q, eps_t, eps_r)
    i = int(np.argmin(D.sum(axis=1)))
    near = np.flatnonzero(D[i] <= radius)
    return GraspMode(p[i].copy(), quat_normalize(q[i]), int(len(near)), near)
