"""The episodes stage, pure (paper App. E "Trajectory planning"): multi-segment robot plans at a
fixed control rate, each picking one trajectory candidate per contact segment.

One episode, per segment in time order: ``transit`` (minimum-jerk free-space move to the
pre-grasp) → ``pregrasp`` (settle there) → ``approach`` (straight along +z of the TCP, the
approach axis) → ``close`` (at the grasp pose; the gripper command ramps to 0) → ``contact``
(the segment trajectory, resampled to the control rate) → ``open`` (at the release pose; the
command ramps back to the open width) → ``retreat`` (straight along −approach); then the
next segment's transit, and a final transit to the end pose. Start and end poses: a robot home
pose above the work area, pointing down (``start_end="home"``, default; :func:`home_pose`), or
(``"demo"``) the TCP carried rigidly by the demonstrated wrist from its first and last known
frame, with the TCP-in-wrist offset of the first onset and the last release (the robot starts
and ends where the person's hand did).

Frames and units: T_world_tcp as position [m] and quat_xyzw; time [s]; the gripper command
is the opening width [m] (object extent along the closing axis + clearance, clipped to the
stroke). Every TCP step is kept at least ``min_tcp_height_m`` above the table plane, and the
gripper (the Franka hand as two boxes: its 21 cm wide body, 12 cm behind the TCP to 3 cm
behind it, and the fingers around the opening, to 1.3 cm past the TCP) at least
``min_gripper_height_m``: a step that would put it lower is lifted
along the table normal.

Which candidates (design): per segment, each mode's refined trajectory (its base when it
could not be refined) followed by its augmented variants, modes in support order. The first
episode takes every segment's first candidate; later ones are the combinations ordered by
their largest candidate index, then their sum, ties broken by a seeded shuffle, so that
early episodes vary one segment at a time and the variants are spread over the segments.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from howtransfer.geometry import se3
from howtransfer.geometry.so3 import quat_angle, quat_normalize, quat_to_matrix, slerp
from howtransfer.traj.config import EpisodesConfig
from howtransfer.traj.gripper_box import lowest_corner_height
from howtransfer.traj.trajectories import AUGMENTED, BASE, REFINED, Candidate

TRANSIT, PREGRASP, APPROACH, CLOSE, CONTACT, OPEN, RETREAT = ("transit", "pregrasp", "approach", "close", "contact",
                                                               "open", "retreat")
PHASES = (TRANSIT, PREGRASP, APPROACH, CLOSE, CONTACT, OPEN, RETREAT)
FREE_PHASES = (TRANSIT, APPROACH, RETREAT)  # moves planned here (speed-limited), not replayed from the demo
NO_SEGMENTS = "episodes.no_segments"  # the demo has no contact segment: no episode, not a failure
NO_TRAJECTORIES = "episodes.no_trajectories"  # segments exist, but none has a trajectory candidate
MIN_JERK_PEAK = 1.875  # peak speed of a minimum-jerk move = 1.875 × distance / duration


@dataclass(frozen=True)
class EpisodesInputs:
    """fps [Hz] of the demo; segments: (segment, onset, release) frames in time order;
    candidates: every trajectory candidate (trajectories stage); T_world_wrist_seq (T, 4, 4)
    the smoothed wrist [m] (NaN where unknown); the table plane n·x = height [m] (world)."""

    fps: float
    segments: tuple[tuple[int, int, int], ...]
    candidates: tuple[Candidate, ...]
    T_world_wrist_seq: np.ndarray
    table_normal: np.ndarray
    table_height_m: float


@dataclass(frozen=True)
class Episode:
    """One plan: per step (n,) phase, segment (−1 outside), mode and variant (−1 outside),
    T_world_tcp position_m (n, 3) and quat_xyzw (n, 4), gripper opening command [m]."""

    index: int
    rate_hz: float
    phase: tuple[str, ...]
    segment: np.ndarray
    mode: np.ndarray
    variant: np.ndarray
    position_m: np.ndarray
    quat_xyzw: np.ndarray
    gripper_m: np.ndarray
    choice: tuple[tuple[int, int, int, str], ...]  # (segment, mode, variant, kind) per included segment
    clamped_steps: int

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(len(self.phase)) / self.rate_hz


@dataclass(frozen=True)
class EpisodesResult:
    episodes: tuple[Episode, ...]
    reason: str  # "" when there are episodes
    left_out: tuple[int, ...]  # segments without any candidate


# ---- motion primitives ---------------------------------------------------------------------
def min_jerk_move(p0, q0, p1, q1, rate_hz: float, v_max: float, w_max: float, min_s: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk move from pose (p0 [m], q0 xyzw) to (p1, q1), position lerp and orientation
    slerp on one profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵; the duration keeps the peak speed ≤ v_max
    [m/s] and the peak angular speed ≤ w_max [rad/s]. Samples after the start: ((n, 3), (n, 4))."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    dist = float(np.linalg.norm(p1 - p0))
    ang = float(quat_angle(q0, q1))
    dur = max(min_s, MIN_JERK_PEAK * dist / v_max, MIN_JERK_PEAK * ang / w_max)
    n = max(1, math.ceil(dur * rate_hz - 1e-9))
    tau = np.arange(1, n + 1) / n
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return p0 + s[:, None] * (p1 - p0), slerp(np.broadcast_to(q0, (n, 4)), np.broadcast_to(q1, (n, 4)), s)


def transit_move(p0, q0, p1, q1, normal: np.ndarray, table_height_m: float, cfg: EpisodesConfig, rate_hz: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A free-space move from (p0 [m], q0 xyzw) to (p1, q1) (design, ``transit``): ``direct``
    is one minimum-jerk move; ``over`` rises along the table normal to h = max(height of p0,
    height of p1, ``transit_height_m``), crosses at h (turning to q1 on the way) and comes down
    onto p1, each part a minimum-jerk move (a part shorter than 5 mm is left out), so a move
    never sweeps through what stands on the table between its ends."""
    free = (rate_hz, cfg.transit_speed_mps, cfg.angular_speed_radps, cfg.min_move_s)
    if cfg.transit == "direct":
        return min_jerk_move(p0, q0, p1, q1, *free)
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    h0, h1 = p0 @ n - table_height_m, p1 @ n - table_height_m
    h = max(h0, h1, cfg.transit_height_m)
    up, down = p0 + (h - h0) * n, p1 + (h - h1) * n
    parts = []
    if h - h0 > 0.005:
        parts.append(min_jerk_move(p0, q0, up, q0, *free))
    else:
        up = p0
    across_to = down if h - h1 > 0.005 else p1
    parts.append(min_jerk_move(up, q0, across_to, q1, *free))
    if h - h1 > 0.005:
        parts.append(min_jerk_move(down, q1, p1, q1, *free))
    return np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])


def hold(p, q, duration_s: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose (p [m], q xyzw) repeated for duration_s at rate_hz: ((n, 3), (n, 4))."""
    n = max(1, math.ceil(duration_s * rate_hz - 1e-9))
    return np.tile(np.asarray(p, float), (n, 1)), np.tile(np.asarray(q, float), (n, 1))


def resample(c: Candidate, fps: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """A candidate (one pose per video frame at fps) at rate_hz, first and last pose kept:
    positions lerped, orientations slerped. ((n, 3) [m], (n, 4) xyzw)."""
    t = (np.asarray(c.frames, float) - c.frames[0]) / fps
    if len(t) == 1 or rate_hz == fps:
        return np.asarray(c.position_m, float), quat_normalize(c.quat_xyzw)
    tn = np.arange(0.0, t[-1] + 1e-9, 1.0 / rate_hz)
    if t[-1] - tn[-1] > 1e-9:
        tn = np.r_[tn, t[-1]]
    i = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, len(t) - 2)
    a = np.clip((tn - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)
    pos = c.position_m[i] + a[:, None] * (c.position_m[i + 1] - c.position_m[i])
    return pos, slerp(c.quat_xyzw[i], c.quat_xyzw[i + 1], a)


def open_width(c: Candidate, cfg: EpisodesConfig) -> float:
    """Commanded open width [m]: the object's extent on the closing axis + clearance, within the
    stroke (``open_width="object"``), or the whole stroke (``"stroke"``, or when the extent is unknown)."""
    if cfg.open_width == "stroke" or not np.isfinite(c.object_width_m):
        return cfg.gripper_stroke_m
    return float(np.clip(c.object_width_m + cfg.gripper_clearance_m, 0.0, cfg.gripper_stroke_m))


# ---- candidates and their combinations ----------------------------------------------------
def segment_candidates(cands: tuple[Candidate, ...], segment: int) -> list[Candidate]:
    """Episode candidates of one segment: per mode (support order) the refined trajectory, or
    the base one when there is none, then its augmented variants."""
    own = [c for c in cands if c.segment == segment]
    out = []
    for m in sorted({c.mode for c in own}):
        mode = sorted((c for c in own if c.mode == m), key=lambda c: c.variant)
        primary = [c for c in mode if c.kind == REFINED] or [c for c in mode if c.kind == BASE]
        out += primary[:1] + [c for c in mode if c.kind == AUGMENTED]
    return out


def combinations(sizes: list[int], limit: int, seed: int) -> list[tuple[int, ...]]:
    """Up to ``limit`` index tuples into per-segment candidate lists of ``sizes``: ordered by the
    largest index, then the sum, ties in a seeded random order (module docstring)."""
    if not sizes:
        return []
    total = math.prod(sizes)
    m = 0
    while math.prod(min(n, m + 1) for n in sizes) < min(limit, total):
        m += 1
    combos = list(itertools.product(*(range(min(n, m + 1)) for n in sizes)))
    tie = np.random.default_rng(seed).permutation(len(combos))
    order = sorted(range(len(combos)), key=lambda i: (max(combos[i]), sum(combos[i]), tie[i]))
    return [combos[i] for i in order[:limit]]


# ---- one episode ---------------------------------------------------------------------------
def _carried_tcp(T_world_wrist_seq: np.ndarray, frame: int, c: Candidate, at: int, first: bool) -> tuple[np.ndarray, np.ndarray]:
    """The TCP carried rigidly by the wrist to its first (or last) known frame, with the
    TCP-in-wrist offset of candidate c at its frame index ``at``; the candidate's own pose
    when the wrist is unknown there."""
    known = np.flatnonzero(np.isfinite(T_world_wrist_seq).all(axis=(1, 2)))
    T_tcp = se3.from_pos_quat(c.position_m[at], c.quat_xyzw[at])
    if not len(known) or not np.isfinite(T_world_wrist_seq[frame]).all():
        return c.position_m[at], c.quat_xyzw[at]
    t = known[0] if first else known[-1]
    T = T_world_wrist_seq[t] @ se3.inverse(T_world_wrist_seq[frame]) @ T_tcp
    return se3.to_pos_quat(T)


def home_pose(chosen: list[Candidate], inputs: EpisodesInputs, cfg: EpisodesConfig) -> tuple[np.ndarray, np.ndarray]:
    """The robot's home TCP pose (design, ``start_end="home"``): ``home_height_m`` above the table
    over the middle of the episode's grasp and release positions, approaching straight down (+z =
    −normal), closing along the first grasp's closing axis laid in the table plane (world x when
    that is vertical)."""
    n = np.asarray(inputs.table_normal, float)
    n = n / np.linalg.norm(n)
    ends = np.array([p for c in chosen for p in (c.position_m[0], c.position_m[-1])], float)
    mid = ends.mean(axis=0)
    pos = mid - (mid @ n - inputs.table_height_m - cfg.home_height_m) * n
    y = quat_to_matrix(chosen[0].quat_xyzw[0])[:, 1]
    y = y - (y @ n) * n
    if np.linalg.norm(y) < 1e-3:
        y = np.array([1.0, 0.0, 0.0]) - n[0] * n
    y = y / np.linalg.norm(y)
    z = -n
    R = np.stack([np.cross(y, z), y, z], axis=1)
    return pos, quat_normalize(se3.to_pos_quat(se3.make(R, pos))[1])


def plan_episode(index: int, chosen: list[Candidate], inputs: EpisodesInputs, cfg: EpisodesConfig) -> Episode:
    """The steps of one episode through the chosen candidates (one per segment, time order)."""
    rate = cfg.control_hz or inputs.fps
    parts: list[tuple[str, int, int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def add(phase, c, pos, quat, grip):  # + the fingers' extent: a closed command stops them at the object (≤ the open width)
        seg, mode, var = (c.segment, c.mode, c.variant) if c is not None else (-1, -1, -1)
        g = np.broadcast_to(np.asarray(grip, float), (len(pos),))
        parts.append((phase, seg, mode, var, pos, quat, g, g if c is None else np.full(len(pos), open_width(c, cfg))))

    first, last = chosen[0], chosen[-1]
    if cfg.start_end == "home":
        p, q = home_pose(chosen, inputs, cfg)
    else:
        p, q = _carried_tcp(inputs.T_world_wrist_seq, int(first.frames[0]), first, 0, True)
    p, q = np.asarray(p, float), quat_normalize(q)
    add(TRANSIT, None, p[None], q[None], open_width(first, cfg))
    slow = (rate, cfg.approach_speed_mps, cfg.angular_speed_radps, cfg.min_move_s)
    for c in chosen:
        w = open_width(c, cfg)
        seg_p, seg_q = resample(c, inputs.fps, rate)
        z0 = quat_to_matrix(seg_q[0])[:, 2]
        pre = seg_p[0] - cfg.pregrasp_m * z0
        add(TRANSIT, None, *transit_move(p, q, pre, seg_q[0], inputs.table_normal, inputs.table_height_m, cfg, rate), w)
        add(PREGRASP, c, *hold(pre, seg_q[0], cfg.pregrasp_hold_s, rate), w)
        add(APPROACH, c, *min_jerk_move(pre, seg_q[0], seg_p[0], seg_q[0], *slow), w)
        cp, cq = hold(seg_p[0], seg_q[0], cfg.close_s, rate)
        add(CLOSE, c, cp, cq, w * (1.0 - np.arange(1, len(cp) + 1) / len(cp)))
        add(CONTACT, c, seg_p[1:] if len(seg_p) > 1 else seg_p, seg_q[1:] if len(seg_q) > 1 else seg_q, 0.0)
        op, oq = hold(seg_p[-1], seg_q[-1], cfg.open_s, rate)
        add(OPEN, c, op, oq, w * np.arange(1, len(op) + 1) / len(op))
        z1 = quat_to_matrix(seg_q[-1])[:, 2]
        rp, rq = min_jerk_move(seg_p[-1], seg_q[-1], seg_p[-1] - cfg.retreat_m * z1, seg_q[-1], *slow)
        add(RETREAT, c, rp, rq, w)
        p, q = rp[-1], rq[-1]
    ep, eq = (home_pose(chosen, inputs, cfg) if cfg.start_end == "home" else
              _carried_tcp(inputs.T_world_wrist_seq, int(last.frames[-1]), last, -1, False))
    add(TRANSIT, None, *transit_move(p, q, ep, quat_normalize(eq), inputs.table_normal, inputs.table_height_m, cfg, rate),
        open_width(last, cfg))

    pos = np.concatenate([x[4] for x in parts])
    quats = quat_normalize(np.concatenate([x[5] for x in parts]))
    n = np.asarray(inputs.table_normal, float)
    n = n / np.linalg.norm(n)
    lift = cfg.min_tcp_height_m - (pos @ n - inputs.table_height_m)
    if cfg.keep_gripper_above_table:
        fingers = np.concatenate([x[7] for x in parts])
        lift = np.maximum(lift, cfg.min_gripper_height_m - lowest_corner_height(pos, quats, n, inputs.table_height_m, cfg, fingers))
    low = lift > 0
    pos = pos + np.where(low, lift, 0.0)[:, None] * n
    counts = [len(x[4]) for x in parts]
    rep = lambda k: np.repeat([x[k] for x in parts], counts)  # noqa: E731
    return Episode(index, rate, tuple(rep(0)), rep(1).astype(np.int32), rep(2).astype(np.int32), rep(3).astype(np.int32),
                   pos, quats, np.concatenate([x[6] for x in parts]),
                   tuple((c.segment, c.mode, c.variant, c.kind) for c in chosen), int(low.sum()))


def run(inputs: EpisodesInputs, config: EpisodesConfig) -> EpisodesResult:
    """Up to ``config.max_per_demo`` episodes; none (with a reason) when there is nothing to plan."""
    if not inputs.segments:
        return EpisodesResult((), NO_SEGMENTS, ())
    per_seg = [(k, segment_candidates(inputs.candidates, k)) for k, _, _ in inputs.segments]
    left_out = tuple(k for k, c in per_seg if not c)
    per_seg = [(k, c) for k, c in per_seg if c]
    if not per_seg:
        return EpisodesResult((), NO_TRAJECTORIES, left_out)
    combos = combinations([len(c) for _, c in per_seg], config.max_per_demo, config.seed)
    eps = tuple(plan_episode(i, [per_seg[j][1][ix] for j, ix in enumerate(combo)], inputs, config)
                for i, combo in enumerate(combos))
    return EpisodesResult(eps, "", left_out)
