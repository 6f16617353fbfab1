"""Pinhole camera with OpenCV distortion, calibrated in a world frame.

Conventions (DESIGN §6): metres; the camera looks along its +z axis (OpenCV); pixel (0, 0)
is the centre of the top-left pixel; ``T_world_camera`` maps camera to world coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True)
class CameraModel:
    """One calibrated view.

    name: view name ("left"); K: (3, 3) intrinsics [px]; dist: (k,) OpenCV coefficients
    (k1, k2, p1, p2[, k3[, k4, k5, k6]]); T_world_camera: (4, 4) rigid transform [m];
    image_size: (width, height) [px].
    """

    name: str
    K: np.ndarray
    dist: np.ndarray
    T_world_camera: np.ndarray
    image_size: tuple[int, int]
    _T_camera_world: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", np.asarray(self.K, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "dist", np.asarray(self.dist, dtype=np.float64).reshape(-1))
        T = np.asarray(self.T_world_camera, dtype=np.float64).reshape(4, 4)
        object.__setattr__(self, "T_world_camera", T)
        R, t = T[:3, :3], T[:3, 3]
        T_cw = np.eye(4)
        T_cw[:3, :3] = R.T
        T_cw[:3, 3] = -R.T @ t
        object.__setattr__(self, "_T_camera_world", T_cw)

    @property
    def T_camera_world(self) -> np.ndarray:
        """(4, 4) world -> camera transform."""
        return self._T_camera_world

    @property
    def P_normalized(self) -> np.ndarray:
        """(3, 4) projection from world points to undistorted normalised image coordinates."""
        return self._T_camera_world[:3, :]

    @property
    def center_world(self) -> np.ndarray:
        """(3,) camera centre in the world frame [m]."""
        return self.T_world_camera[:3, 3].copy()

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points [m] -> (N, 3) camera-frame points [m]."""
        p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        return p @ self._T_camera_world[:3, :3].T + self._T_camera_world[:3, 3]

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points [m] -> (N, 2) raw (distorted) pixel coordinates [px].

        Points at or behind the camera plane come back as NaN.
        """
        pc = self.to_camera(points_world)
        out = np.full((len(pc), 2), np.nan)
        front = pc[:, 2] > 1e-9
        if front.any():
            if np.any(self.dist):
                uv, _ = cv2.projectPoints(pc[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.dist)
                out[front] = uv.reshape(-1, 2)
            else:  # no distortion: OpenCV's own arithmetic (x * (1 / z) * fx + cx), the same bytes, ~40x faster
                p = pc[front]
                iz = 1.0 / p[:, 2]
                out[front, 0] = (p[:, 0] * iz) * self.K[0, 0] + self.K[0, 2]
                out[front, 1] = (p[:, 1] * iz) * self.K[1, 1] + self.K[1, 2]
        return out

    def undistort_normalized(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) raw pixels [px] -> (N, 2) undistorted normalised coordinates (x/z, y/z)."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        out = np.full_like(uv, np.nan)
        ok = np.isfinite(uv).all(axis=1)
        if ok.any():
            if np.any(self.dist):
                crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
                und = cv2.undistortPointsIter(uv[ok].reshape(-1, 1, 2), self.K, self.dist, None, None, crit)
                out[ok] = und.reshape(-1, 2)
            else:
                Kinv = np.linalg.inv(self.K)
                h = np.c_[uv[ok], np.ones(ok.sum())] @ Kinv.T
                out[ok] = h[:, :2] / h[:, 2:3]
        return out

    def ray_world(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw pixels (N, 2) -> (origin (3,), unit directions (N, 3)) of viewing rays in world."""
        xn = self.undistort_normalized(uv)
        d_cam = np.c_[xn, np.ones(len(xn))]
        d_world = d_cam @ self.T_world_camera[:3, :3].T
        d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
        return self.center_world, d_world
