"""QA picture of one demo's trajectories and episodes (issue 11): top (x–y) and side (x–z)
views of the wrist path, the grasp modes at the onsets (closing axis +y in red, approach +z
in blue), base / refined / augmented TCP trajectories and the object cloud, all world [m];
below, the gripper command [m] of every episode over time [s] with its phases shaded.

Returns PNG bytes (matplotlib Agg); the caller writes the file.
"""

from __future__ import annotations

import io

import numpy as np

from howtransfer.geometry.so3 import quat_to_matrix
from howtransfer.traj.episodes import PHASES, Episode
from howtransfer.traj.trajectories import AUGMENTED, BASE, REFINED, Candidate

STYLE = {BASE: ("0.45", "--", 1.2), REFINED: ("tab:green", "-", 1.8), AUGMENTED: ("tab:orange", "-", 0.7)}
PHASE_COLOURS = dict(zip(PHASES, ("white", "tab:purple", "tab:blue", "tab:red", "tab:green", "tab:orange", "tab:cyan")))


def trajectories_png(wrist_m: np.ndarray, candidates: tuple[Candidate, ...], episodes: tuple[Episode, ...],
                     object_cloud_m: np.ndarray, *, title: str = "", axis_len_m: float = 0.04) -> bytes:
    """wrist_m (T, 3) smoothed wrist positions (NaN where unknown); candidates and episodes of
    the demo; object_cloud_m (N, 3). Everything in the world frame [m]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 8))
    grid = fig.add_gridspec(2, 2, height_ratios=[3, 1.3])
    views = ((fig.add_subplot(grid[0, 0]), (0, 1), "top (x–y) [m]"), (fig.add_subplot(grid[0, 1]), (0, 2), "side (x–z) [m]"))
    for ax, (a, b), name in views:
        ax.plot(wrist_m[:, a], wrist_m[:, b], color="0.75", lw=1, label="wrist")
        if len(object_cloud_m):
            ax.scatter(object_cloud_m[:, a], object_cloud_m[:, b], s=2, color="tab:brown", alpha=0.4, label="object cloud")
        seen = set()
        for c in candidates:
            col, ls, lw = STYLE[c.kind]
            ax.plot(c.position_m[:, a], c.position_m[:, b], color=col, ls=ls, lw=lw, label=None if c.kind in seen else c.kind)
            seen.add(c.kind)
            if c.kind == BASE:  # the grasp mode at the onset
                R = quat_to_matrix(c.quat_xyzw[0])
                p = c.position_m[0]
                for axis, col2 in ((1, "tab:red"), (2, "tab:blue")):
                    ax.plot([p[a], p[a] + axis_len_m * R[a, axis]], [p[b], p[b] + axis_len_m * R[b, axis]], color=col2, lw=1.5)
        for e in episodes[:1]:
            ax.plot(e.position_m[:, a], e.position_m[:, b], color="k", lw=0.6, alpha=0.6, label="episode 0")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
    views[0][0].legend(fontsize=7, loc="best")
    ax = fig.add_subplot(grid[1, :])
    for e in episodes:
        ax.plot(e.time_s, e.gripper_m, lw=1, label=f"episode {e.index}" if e.index < 3 else None)
    if episodes:
        e = episodes[0]
        t = e.time_s
        for i, ph in enumerate(e.phase):
            if ph != "transit":
                ax.axvspan(t[i] - 0.5 / e.rate_hz, t[i] + 0.5 / e.rate_hz, color=PHASE_COLOURS[ph], alpha=0.12, lw=0)
        ax.legend(fontsize=7, loc="upper right")
    else:
        ax.text(0.5, 0.5, "no episode", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("time [s]", fontsize=8)
    ax.set_ylabel("gripper command [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()
