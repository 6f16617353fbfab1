"""The carried object: where a grasped object is while the hand holds it, and where it is
set down again (design; paper App. B.6 names the wrist-coupled registration, read forward
here).

A bound object rests at its centroid X (interactions.py) until the hand lifts it; from the
attachment frame on, it moves rigidly with the wrist, so its centroid is
X_t = p_t + R_t R_a^T (X − p_a) with the smoothed wrist pose (p_t, R_t) of wrist_track.
Its *rise* (X_t − X)·n over the table normal says whether it is in the air or back on the
table, whatever the closure cue says: a noisy κ can stay closed long after the release, or
open for a while in the middle of a carry. A laid-down box ends lower than it stood.

- attachment t_a: the wrist's lowest point between t_g and the first frame with V_t ≥ 0.5
  (the place is seen vacated only once the hand has left it, the object is already up);
- arrival (:func:`place_arrival`): after rising over ``carry_lift_m``, the first frame the
  object is back within ``place_rise_m`` of its rest height (or lower), at the bottom of its
  descent (within ``place_settle_m`` of the minimum over ``place_settle_s``) and stays there
  for ``place_hold_s`` (the hand dwells before letting go; a tool dipped to the table while
  in use comes straight back up);
- carry through (:func:`continue_carries`): a carry whose object is still in the air when
  its closure episode ends continues into the next episode when that one bound no other
  moved object, the object arrives on the table inside it, and an object is seen resting
  at the arrival place once the hand has left (the fingers seemed to open mid-air; a
  dropped object is elsewhere).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from howtransfer.contact.config import ObjectCapsuleConfig
from howtransfer.contact.decode import frames
from howtransfer.contact.interactions import Interaction, object_moved
from howtransfer.geometry.so3 import quat_to_matrix


def _carried(it: Interaction, cfg: ObjectCapsuleConfig) -> bool:
    """The interaction moved its object (interactions.object_moved) and knows where it rested."""
    return object_moved(it, cfg) and np.isfinite(it.centroid_world).all()


class WristPose:
    """Smoothed wrist pose: pos (T, 3) world [m], quat (T, 4) xyzw R_world_wrist; ``ok``
    (T,) where both are known."""

    def __init__(self, pos: np.ndarray, quat: np.ndarray, table_normal) -> None:
        self.pos = np.asarray(pos, dtype=np.float64)
        q = np.asarray(quat, dtype=np.float64)
        self.ok = np.isfinite(self.pos).all(axis=1) & np.isfinite(q).all(axis=1)
        self.R = quat_to_matrix(np.where(self.ok[:, None], q, [0.0, 0.0, 0.0, 1.0]))
        n = np.asarray(table_normal, dtype=np.float64)
        self.n = n / np.linalg.norm(n)


def rise(it: Interaction, wp: WristPose) -> np.ndarray:
    """(T,) [m] rise of the interaction's object over its rest height from the attachment
    frame to the end of its span (NaN elsewhere, or where the wrist pose is unknown)."""
    X = carried_centroid(it, wp)
    return (X - it.centroid_world) @ wp.n


def carried_centroid(it: Interaction, wp: WristPose) -> np.ndarray:
    """(T, 3) world [m] centroid of the interaction's object carried by the wrist from the
    attachment frame to the end of its span (NaN elsewhere)."""
    T = len(wp.pos)
    out = np.full((T, 3), np.nan)
    a, e = it.grasp_frame, min(T - 1, it.span[1])
    moved = np.flatnonzero(np.nan_to_num(it.displaced[a : e + 1], nan=0.0) >= 0.5)
    b = a + int(moved[0]) if len(moved) else e
    h = np.where(wp.ok[a : b + 1], wp.pos[a : b + 1] @ wp.n, np.inf)
    if not np.isfinite(h).any():
        return out
    t_att = a + int(np.argmin(h))  # the hand is lowest at the grasp pose, before it lifts the object
    offset = wp.R[t_att].T @ (it.centroid_world - wp.pos[t_att])
    seg = np.arange(t_att, e + 1)
    out[seg] = np.where(wp.ok[seg, None], wp.pos[seg] + wp.R[seg] @ offset, np.nan)
    return out


def place_arrival(r: np.ndarray, start: int, stop: int, fps: float, cfg: ObjectCapsuleConfig) -> int | None:
    """The frame in [start, stop] the carried object arrives back on the table (module
    docstring), from its rise ``r`` (T,) [m]; None when it was never lifted there (slid,
    dropped in the air) or never set down."""
    c = np.asarray(r, dtype=np.float64)[start : stop + 1]
    lifted = np.flatnonzero(np.nan_to_num(c, nan=-np.inf) > cfg.carry_lift_m)
    if not len(lifted):
        return None
    W, H = frames(cfg.place_settle_s, fps), frames(cfg.place_hold_s, fps)
    for t in range(int(lifted[0]), len(c)):
        if not (np.isfinite(c[t]) and c[t] <= cfg.place_rise_m):
            continue
        after = np.nan_to_num(c[t : t + H + 1], nan=-np.inf)  # NaN: no longer carried (the episode ended)
        if c[t] <= np.nanmin(c[t : t + W + 1]) + cfg.place_settle_m and after.max() <= c[t] + cfg.place_settle_m:
            return start + t
    return None


SeenAt = Callable[[np.ndarray, float, int, int], bool]  # (X [m], radius [m], after, before) -> an object rests at X


def continue_carries(interactions: Sequence[Interaction], wp: WristPose, fps: float, cfg: ObjectCapsuleConfig,
                     seen_at: SeenAt | None = None) -> list[Interaction]:
    """Interactions with every carry that its closure episode cut off mid-air joined to the
    next episode in which the object is set down (module docstring); ``seen_at``
    (:func:`howtransfer.contact.interactions.object_seen_at` bound to the demo's images)
    checks the set-down place after the episode, before the one after it."""
    out = list(interactions)
    i = 0
    while i < len(out) - 1:
        a, b = out[i], out[i + 1]
        if _carried(a, cfg) and not (b.bound and object_moved(b, cfg)):
            r = rise(a, wp)
            up = np.flatnonzero(np.isfinite(r))
            if len(up) and r[up[-1]] > cfg.carry_lift_m and place_arrival(r, up[0], a.span[1], fps, cfg) is None:
                joined = replace(a, span=(a.span[0], b.span[1]))
                Xj = carried_centroid(joined, wp)
                t = place_arrival((Xj - a.centroid_world) @ wp.n, up[0], b.span[1], fps, cfg)
                before = out[i + 2].span[0] if i + 2 < len(out) else len(wp.pos)
                if t is not None and t >= b.span[0] and (seen_at is None or seen_at(Xj[t], a.radius, b.span[1] + 1, before)):
                    out[i : i + 2] = [joined]
                    continue
        i += 1
    return out


def carried_object(interactions: Sequence[Interaction], wp: WristPose, fps: float, cfg: ObjectCapsuleConfig) -> tuple[np.ndarray, np.ndarray]:
    """(rise (T,) [m], NaN where nothing is carried; placed (T,) bool, True at each carried
    object's arrival on the table) over the interactions that moved their object."""
    T = len(wp.pos)
    out = np.full(T, np.nan)
    placed = np.zeros(T, bool)
    for it in interactions:
        if not _carried(it, cfg):
            continue
        r = rise(it, wp)
        have = np.isfinite(r)
        out[have] = r[have]
        idx = np.flatnonzero(have)
        if len(idx):
            t = place_arrival(r, int(idx[0]), int(idx[-1]), fps, cfg)
            if t is not None:
                placed[t] = True
    return out, placed
