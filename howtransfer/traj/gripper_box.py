"""The gripper as the planner sees it: two boxes in the TCP frame (the Franka hand's body and
its fingers around the opening), and how low they reach over the table plane. Frames: TCP
(DESIGN §6: +y closing, +z approach) and world [m]."""

from __future__ import annotations

import numpy as np

from howtransfer.geometry.so3 import quat_to_matrix
from howtransfer.traj.config import EpisodesConfig


def lowest_corner_height(pos: np.ndarray, quat_xyzw: np.ndarray, normal: np.ndarray, height_m: float,
                         cfg: EpisodesConfig, opening_m: np.ndarray | float | None = None) -> np.ndarray:
    """(n,) height [m] over the table of the lowest corner of the gripper at each TCP pose
    (n, 3) / (n, 4): two boxes in the TCP frame, the hand body (±x, ±y half extents, z over
    gripper_z_range_m) and the fingers (±finger_half_depth_m, ±(opening / 2 + finger_outer_m),
    z over finger_z_range_m) at the commanded opening [m] (n,) or scalar (None: the full stroke)."""
    hx, hy = cfg.gripper_half_extent_m
    z0, z1 = cfg.gripper_z_range_m
    f0, f1 = cfg.finger_z_range_m
    hand = np.array([[sx * hx, sy * hy, z] for sx in (-1, 1) for sy in (-1, 1) for z in (z0, z1)])  # (8, 3)
    unit = np.array([[sx, sy, 0.0] for sx in (-1, 1) for sy in (-1, 1) for _ in (0, 1)])  # finger box corner signs
    fz = np.array([[0.0, 0.0, z] for _ in (-1, 1) for _ in (-1, 1) for z in (f0, f1)])
    w = np.broadcast_to(np.asarray(cfg.gripper_stroke_m if opening_m is None else opening_m, float), (len(pos),))
    fy = 0.5 * w + cfg.finger_outer_m  # (n,)
    fingers = unit[None] * np.stack([np.full_like(fy, cfg.finger_half_depth_m), fy, np.zeros_like(fy)], axis=1)[:, None] + fz
    R = quat_to_matrix(quat_xyzw)  # (n, 3, 3)
    rn = np.einsum("nij,i->nj", R, normal)  # the table normal in each TCP frame
    low = np.minimum((hand @ rn.T).min(axis=0), np.einsum("ncj,nj->nc", fingers, rn).min(axis=1))
    return pos @ normal - height_m + low
