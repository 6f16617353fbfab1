"""Training-sample arrays of one replayed episode (issue 13), pure numpy.

``observation.state`` is the simulated robot: TCP position [m] (world), quat_xyzw, and the
simulated opening between the pads [m]. ``action`` is what was commanded for the next control
step: the episode's next TCP target (position [m], quat_xyzw) and gripper command [m] (absolute
targets; the last step repeats its own command). Quaternions are sign-continuous over the
episode (a policy must not see q and −q as two states).
"""

from __future__ import annotations

import numpy as np

from howtransfer.geometry.so3 import quat_make_continuous

STATE_NAMES = ["tcp_x", "tcp_y", "tcp_z", "tcp_qx", "tcp_qy", "tcp_qz", "tcp_qw", "gripper_opening_m"]
ACTION_NAMES = ["target_x", "target_y", "target_z", "target_qx", "target_qy", "target_qz", "target_qw", "gripper_command_m"]


def state_action(sim_position_m: np.ndarray, sim_quat_xyzw: np.ndarray, sim_opening_m: np.ndarray,
                 cmd_position_m: np.ndarray, cmd_quat_xyzw: np.ndarray, cmd_gripper_m: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """((T, 8) state, (T, 8) action) float32 from the simulated (T, ·) and commanded (T, ·) steps."""
    q = quat_make_continuous(np.asarray(sim_quat_xyzw, float))
    state = np.c_[np.asarray(sim_position_m, float), q, np.asarray(sim_opening_m, float)]
    nxt = np.r_[np.arange(1, len(cmd_position_m)), len(cmd_position_m) - 1]
    qc = quat_make_continuous(np.asarray(cmd_quat_xyzw, float))
    qc = np.where((np.sum(qc * q, axis=1) < 0)[:, None], -qc, qc)  # same hemisphere as the state's
    action = np.c_[np.asarray(cmd_position_m, float)[nxt], qc[nxt], np.asarray(cmd_gripper_m, float)[nxt]]
    return state.astype(np.float32), action.astype(np.float32)


def work_area_box(positions_m: np.ndarray, table_normal, table_height_m: float, margin_m: float = 0.15,
                  height_m: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned crop box (min (3,), max (3,)) [m] around the TCP positions (N, 3) ± margin,
    from 1 cm below the table top to ``height_m`` above it (z-up tables; the box's z comes from
    the plane's height where its normal is the world z)."""
    P = np.asarray(positions_m, float)
    P = P[np.isfinite(P).all(axis=1)]
    lo, hi = P.min(axis=0) - margin_m, P.max(axis=0) + margin_m
    n = np.asarray(table_normal, float) / np.linalg.norm(table_normal)
    if abs(n[2]) > 0.9:
        top = table_height_m / n[2]
        lo[2], hi[2] = top - 0.01, top + height_m
    return lo, hi
