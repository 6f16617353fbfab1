"""Verification of one replayed episode (paper §4.3, App. E): the checks, their measured values
and the verdict. Pure numpy over the per-control-step readings of the simulation (:class:`Trace`).

Checks, thresholds in :class:`ReplayConfig`; each is measured for every episode, also when an
earlier one failed, and fails at a step:

- ``replay.unstable``: NaN state, a reset by MuJoCo's divergence guard, or |qvel| > ``max_qvel``;
  the readings after it are NaN and no other check looks at them.
- ``replay.table_collision``: any gripper collision geom more than ``table_penetration_m`` below
  the table plane, a gripper–table contact deeper than that, or a clearance-cloud point that
  deep inside a gripper collision geom.
- ``replay.obstacle_collision``: during ``transit``, ``pregrasp`` or ``approach`` the gripper
  touches an object that is not the target (the target of a transit is the object of the
  segment it leads to; the final transit has none).
- ``replay.no_object_model``: the segment has no matched object (at its first step).
- ``replay.missed_grasp``: at the last ``close`` step, not both fingers (finger mesh or pad)
  touch the segment's object.
- ``replay.slip``: during ``contact`` the object's position in the TCP frame moves more than
  ``slip_m`` from where it was at the end of ``close``.
- ``replay.dropped``: during ``contact`` no gripper geom touches the object for ``drop_s``.
- ``replay.not_lifted`` (a code of its own, not folded into off_path, so a tally says which):
  the demonstrated object path rises more than ``demo_lift_m`` above its rest height during
  the segment but the simulated object never rises more than ``sim_lift_m`` above its height
  at the end of ``close``; it fails at the step where the demonstrated path first passes
  ``demo_lift_m`` (when the demo lifts it).
- ``replay.off_path``: during ``contact`` the object's centre is more than ``off_path_m`` from
  the demonstrated path's (at the same demo time: contact step j is the demo at onset +
  (j + 1) / control rate, as the episodes stage resampled it).
- ``replay.misplaced``: where the object has settled — the last step before the episode's next
  segment begins, or the last step — its centre is more than ``place_m`` from the
  demonstrated release pose, measured in the table plane (the height is the physics' business:
  a demo that lets go above the table drops the object onto it).

The verdict is ``verified`` or ``failed`` with the reason of the first failing check in time
order (ties in the order of ``CHECKS``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from howtransfer.geometry import so3
from howtransfer.replay.config import ReplayConfig
from howtransfer.replay.scene import SegmentObject
from howtransfer.traj import episodes as E

VERIFIED, FAILED = "verified", "failed"
UNSTABLE = "replay.unstable"
TABLE_COLLISION = "replay.table_collision"
OBSTACLE_COLLISION = "replay.obstacle_collision"
NO_OBJECT_MODEL = "replay.no_object_model"
MISSED_GRASP = "replay.missed_grasp"
SLIP = "replay.slip"
DROPPED = "replay.dropped"
NOT_LIFTED = "replay.not_lifted"
OFF_PATH = "replay.off_path"
MISPLACED = "replay.misplaced"
UNREACHABLE = "replay.unreachable"  # replay.embodiment=panda: a step out of the arm's reach or joint limits
SELF_COLLISION = "replay.self_collision"  # replay.embodiment=panda: two arm bodies in contact
CHECKS = (UNSTABLE, UNREACHABLE, SELF_COLLISION, TABLE_COLLISION, OBSTACLE_COLLISION, NO_OBJECT_MODEL, MISSED_GRASP,
          SLIP, DROPPED, NOT_LIFTED, OFF_PATH, MISPLACED)


@dataclass(frozen=True)
class Trace:
    """Simulated readings at each control step (n steps, J objects), world frame [m]:
    TCP position (n, 3) / quat_xyzw (n, 4), pad opening (n,), object centres (n, J, 3) /
    quat_xyzw (n, J, 4); contacts: finger_touch (n, J, 2) finger 1 / 2 touches object j,
    gripper_touch (n, J) any gripper geom does, table_touch (n,) the gripper touches the table,
    table_contact_depth_m (n,) its deepest gripper–table contact (0 none); gripper_low_m (n,)
    the lowest gripper collision point above the table plane; clearance_depth_m (n,) the deepest
    clearance point inside the gripper (0 none); max_qvel (n,) the largest |qvel| since the
    previous control step; gripper_low_geom (n,) the geom of that lowest point; unstable_step:
    the first unstable control step (−1 none)."""

    tcp_position_m: np.ndarray
    tcp_quat_xyzw: np.ndarray
    opening_m: np.ndarray
    object_position_m: np.ndarray
    object_quat_xyzw: np.ndarray
    finger_touch: np.ndarray
    gripper_touch: np.ndarray
    table_touch: np.ndarray
    table_contact_depth_m: np.ndarray
    gripper_low_m: np.ndarray
    clearance_depth_m: np.ndarray
    max_qvel: np.ndarray
    gripper_low_geom: np.ndarray | None = None  # (n,) name of the gripper geom with the lowest point ("" unknown)
    unstable_step: int = -1
    unstable_message: str = ""

    @property
    def valid(self) -> np.ndarray:
        n = len(self.opening_m)
        return np.arange(n) < (self.unstable_step if self.unstable_step >= 0 else n)


@dataclass(frozen=True)
class Failure:
    """A failed check: its code, the control step it failed at, the segment (−1 none), why."""

    code: str
    step: int
    segment: int
    message: str

    def to_json(self) -> dict:
        return {"code": self.code, "step": self.step, "segment": self.segment, "message": self.message}


@dataclass(frozen=True)
class Span:
    """The steps of one segment in an episode: its object (−1 none), first step, last close
    step, contact steps, the step where its placement is measured, and the demonstrated object
    centre at each contact step (len(contact), 3), at rest and at release [m]."""

    segment: int
    object: int
    first: int
    close_end: int
    contact: np.ndarray
    settle: int
    demo_position_m: np.ndarray
    demo_rest_m: np.ndarray
    demo_release_m: np.ndarray
    message: str = ""
    match_distance_m: float = float("nan")


def segment_spans(episode: E.Episode, objects: tuple[SegmentObject, ...], fps: float) -> list[Span]:
    """The spans of the episode's segments (time order), with the demonstrated path sampled at
    the contact steps (module docstring)."""
    phase = np.asarray(episode.phase)
    seg = np.asarray(episode.segment)
    order = [int(k) for k in dict.fromkeys(seg[seg >= 0].tolist())]
    firsts = [int(np.flatnonzero(seg == k)[0]) for k in order]
    by_seg = {o.segment: o for o in objects}
    out = []
    for i, k in enumerate(order):
        steps = np.flatnonzero(seg == k)
        close = steps[phase[steps] == E.CLOSE]
        contact = steps[phase[steps] == E.CONTACT]
        close_end = int(close[-1]) if len(close) else int(steps[0])
        settle = firsts[i + 1] - 1 if i + 1 < len(order) else len(phase) - 1
        so = by_seg.get(k)
        nan3 = np.full(3, np.nan)
        if so is None or so.object < 0:
            out.append(Span(k, -1, int(steps[0]), close_end, contact, settle, np.full((len(contact), 3), np.nan), nan3,
                            nan3, so.message if so else "no object model", float("nan")))
            continue
        path = so.demo_path[:, :3, 3]
        tau = np.minimum((np.arange(len(contact)) + 1) * fps / episode.rate_hz, so.release - so.onset)
        out.append(Span(k, so.object, int(steps[0]), close_end, contact, settle, _interp_rows(path, tau),
                        _first_finite(path), _first_finite(path[::-1]), "", so.match_distance_m))
    return out


def _interp_rows(path: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Rows of ``path`` (m, 3) at fractional indices tau, linearly; NaN next to a NaN row."""
    if not len(path):
        return np.full((len(tau), 3), np.nan)
    i = np.clip(np.floor(tau).astype(int), 0, len(path) - 1)
    j = np.minimum(i + 1, len(path) - 1)
    a = (tau - i)[:, None]
    return path[i] + a * (path[j] - path[i])


def _first_finite(rows: np.ndarray) -> np.ndarray:
    ok = np.flatnonzero(np.isfinite(rows).all(axis=1)) if len(rows) else []
    return rows[ok[0]].copy() if len(ok) else np.full(3, np.nan)


def _first(mask: np.ndarray, steps: np.ndarray) -> int | None:
    hit = np.flatnonzero(mask)
    return int(steps[hit[0]]) if len(hit) else None


def _nanmax(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(x.max()) if len(x) else float("nan")


def _nanmin(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(x.min()) if len(x) else float("nan")


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """(length, start index) of the longest run of True in mask ((0, -1) when none)."""
    best, start, run, s = 0, -1, 0, 0
    for i, v in enumerate(mask):
        if v:
            if run == 0:
                s = i
            run += 1
            if run > best:
                best, start = run, s
        else:
            run = 0
    return best, start


def _first_run(mask: np.ndarray, length: int) -> int | None:
    """Index where the first run of ``length`` True values starts, or None."""
    run = 0
    for i, v in enumerate(mask):
        run = run + 1 if v else 0
        if run >= length:
            return i - length + 1
    return None


def evaluate(trace: Trace, episode: E.Episode, spans: list[Span], table_normal, cfg: ReplayConfig
             ) -> tuple[list[Failure], dict, list[dict]]:
    """Every check of one episode: (failures in time order, episode metrics, per-segment metrics)."""
    n = np.asarray(table_normal, float)
    phase = np.asarray(episode.phase)
    valid = trace.valid
    steps = np.arange(len(phase))
    fails: list[Failure] = []
    if trace.unstable_step >= 0:
        fails.append(Failure(UNSTABLE, trace.unstable_step, int(episode.segment[trace.unstable_step]),
                             trace.unstable_message))

    # table: below the plane, in a contact, or clearance points inside the gripper
    pen = np.maximum.reduce([-trace.gripper_low_m, trace.table_contact_depth_m, trace.clearance_depth_m])
    s = _first(valid & (pen > cfg.table_penetration_m), steps)
    if s is not None:
        geom = f" ({trace.gripper_low_geom[s]})" if trace.gripper_low_geom is not None else ""
        what = (f"below the table plane{geom}" if -trace.gripper_low_m[s] > cfg.table_penetration_m else
                "in the table (contact)" if trace.table_contact_depth_m[s] > cfg.table_penetration_m else
                "around clearance-cloud points")
        fails.append(Failure(TABLE_COLLISION, s, int(episode.segment[s]),
                             f"the gripper is {pen[s] * 1000:.1f} mm {what} in {phase[s]} (> "
                             f"{cfg.table_penetration_m * 1000:.1f} mm)"))

    # obstacles: per free-space step, the target object (-1 none)
    target = np.full(len(phase), -1)
    span_of = {sp.segment: sp for sp in spans}
    nxt = -1
    for i in range(len(phase) - 1, -1, -1):
        k = int(episode.segment[i])
        if k >= 0:
            nxt = span_of[k].object if k in span_of else -1
            target[i] = nxt
        else:
            target[i] = nxt
    free = np.isin(phase, (E.TRANSIT, E.PREGRASP, E.APPROACH)) & valid
    J = trace.gripper_touch.shape[1]
    other = trace.gripper_touch & (np.arange(J)[None, :] != target[:, None])
    hit = free & other.any(axis=1)
    s = _first(hit, steps)
    if s is not None:
        j = int(np.flatnonzero(other[s])[0])
        fails.append(Failure(OBSTACLE_COLLISION, s, int(episode.segment[s]),
                             f"the gripper touches obj{j}, not the target, in {phase[s]}"))

    seg_metrics = []
    for sp in spans:
        m, f = _segment_checks(trace, episode, sp, n, valid, cfg)
        seg_metrics.append(m)
        fails += f
    fails.sort(key=lambda x: (x.step, CHECKS.index(x.code)))

    def agg(fn, key):
        vals = [sm[key] for sm in seg_metrics if sm[key] is not None]
        return fn(vals) if vals else float("nan")

    low = np.where(valid, trace.gripper_low_m, np.nan)
    metrics = {
        "table_clearance_min_m": _nanmin(low),
        "table_clearance_min_geom": ("" if trace.gripper_low_geom is None or not np.isfinite(low).any()
                                     else str(trace.gripper_low_geom[int(np.nanargmin(low))])),
        "table_clearance_min_phase": "" if not np.isfinite(low).any() else str(phase[int(np.nanargmin(low))]),
        "table_contact_depth_max_m": _nanmax(np.where(valid, trace.table_contact_depth_m, np.nan)),
        "clearance_depth_max_m": _nanmax(np.where(valid, trace.clearance_depth_m, np.nan)),
        "table_touch_steps": int((trace.table_touch & valid).sum()),
        "obstacle_contact_steps": int(hit.sum()),
        "grasp_fingers_min": agg(min, "grasp_fingers"),
        "slip_max_m": agg(max, "slip_max_m"),
        "drop_max_s": agg(max, "drop_max_s"),
        "path_error_max_m": agg(max, "path_error_max_m"),
        "place_error_max_m": agg(max, "place_error_m"),
        "sim_lift_min_m": agg(min, "sim_lift_m"),
        "max_qvel": _nanmax(trace.max_qvel),
        "unstable_step": trace.unstable_step,
        "segments_without_object": sum(sp.object < 0 for sp in spans),
    }
    return fails, metrics, seg_metrics


def _segment_checks(trace: Trace, episode: E.Episode, sp: Span, n: np.ndarray, valid: np.ndarray,
                    cfg: ReplayConfig) -> tuple[dict, list[Failure]]:
    k = sp.segment
    m = {"segment": k, "object": None if sp.object < 0 else f"obj{sp.object}",
         "match_distance_m": sp.match_distance_m, "grasp_fingers": None, "grip_opening_m": None, "slip_max_m": None,
         "drop_max_s": None, "demo_lift_m": None, "sim_lift_m": None, "path_error_max_m": None, "place_error_m": None,
         "place_height_error_m": None, "message": sp.message}
    if sp.object < 0:
        return m, [Failure(NO_OBJECT_MODEL, sp.first, k, sp.message)]
    fails = []
    j = sp.object
    p_obj = trace.object_position_m[:, j]
    c = sp.contact[valid[sp.contact]]
    ce = sp.close_end
    if valid[ce]:
        fingers = int(trace.finger_touch[ce, j].sum())
        m["grasp_fingers"], m["grip_opening_m"] = fingers, float(trace.opening_m[ce])
        if fingers < 2:
            fails.append(Failure(MISSED_GRASP, ce, k, f"{fingers} finger(s) on {m['object']} at the end of close"))
    if len(c) and valid[ce]:
        R = so3.quat_to_matrix(trace.tcp_quat_xyzw[np.r_[ce, c]])
        rel = np.einsum("nji,nj->ni", R, p_obj[np.r_[ce, c]] - trace.tcp_position_m[np.r_[ce, c]])
        slip = np.linalg.norm(rel[1:] - rel[0], axis=1)
        m["slip_max_m"] = float(slip.max())
        s = _first(slip > cfg.slip_m, c)
        if s is not None:
            fails.append(Failure(SLIP, s, k, f"{m['object']} moved {slip.max() * 100:.1f} cm in the TCP frame "
                                             f"(> {cfg.slip_m * 100:.1f} cm)"))
        lost = ~trace.gripper_touch[c, j]
        need = max(1, math.ceil(cfg.drop_s * episode.rate_hz - 1e-9))
        m["drop_max_s"] = _longest_run(lost)[0] / episode.rate_hz
        r = _first_run(lost, need)
        if r is not None:
            fails.append(Failure(DROPPED, int(c[r]), k, f"no gripper contact with {m['object']} for "
                                                       f"{m['drop_max_s']:.2f} s while carried"))
        demo = sp.demo_position_m[valid[sp.contact]]
        demo_rise = (demo - sp.demo_rest_m) @ n
        sim_rise = (p_obj[c] - p_obj[ce]) @ n
        m["demo_lift_m"], m["sim_lift_m"] = _nanmax(demo_rise), float(sim_rise.max())
        up = _first(demo_rise > cfg.demo_lift_m, c)
        if up is not None and m["sim_lift_m"] <= cfg.sim_lift_m:
            fails.append(Failure(NOT_LIFTED, up, k, f"the demo lifts {m['object']} {m['demo_lift_m'] * 100:.1f} cm, "
                                                    f"the replay {m['sim_lift_m'] * 100:.1f} cm"))
        err = np.linalg.norm(p_obj[c] - demo, axis=1)
        m["path_error_max_m"] = _nanmax(err)
        s = _first(np.nan_to_num(err, nan=0.0) > cfg.off_path_m, c)
        if s is not None:
            fails.append(Failure(OFF_PATH, s, k, f"{m['object']} is {m['path_error_max_m'] * 100:.1f} cm off the "
                                                 f"demonstrated path (> {cfg.off_path_m * 100:.1f} cm)"))
    st = sp.settle
    if valid[st] and np.isfinite(sp.demo_release_m).all():
        d = p_obj[st] - sp.demo_release_m
        h = float(d @ n)
        m["place_error_m"] = float(np.linalg.norm(d - h * n))
        m["place_height_error_m"] = h
        if m["place_error_m"] > cfg.place_m:
            fails.append(Failure(MISPLACED, st, k, f"{m['object']} settled {m['place_error_m'] * 100:.1f} cm from "
                                                   f"where the demo sets it down (> {cfg.place_m * 100:.1f} cm)"))
    return m, fails


def verdict(failures: list[Failure]) -> tuple[str, str, int, str]:
    """(verdict, reason code, step, message): ``verified`` with no reason, or ``failed`` with the
    first failing check in time order."""
    if not failures:
        return VERIFIED, "", -1, ""
    f = failures[0]
    return FAILED, f.code, f.step, f.message
