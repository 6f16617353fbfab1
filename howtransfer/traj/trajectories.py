"""The trajectories stage, pure (paper §3.3, App. D): per contact segment and grasp mode, the
propagated gripper trajectory (``base``), its contact-aware LTE refinement (``refined``) and
collision-checked augmentations of the refined one (``augmented``).

Frames: every pose is T_world_tcp, the parallel-jaw TCP (DESIGN §6: origin between the pads,
+y closing, +z approach) in the world frame [m]; orientations are the propagated ones,
renormalised (LTE edits positions only).

Refinement: the segment's object is chosen as the replay chooses it (:func:`segment_cloud`: a
cloud bound at the segment's onset first, else the nearest, objects earlier segments set down
included); each bound cloud carries the solid the replay simulates for it (``shape``:
replay.scene.object_model's cylinder or hull box), and the grasp is corrected onto that solid.
For each mode, the contact centre on the closing axis (the solid's centre; without one, the
middle of the cloud points between the jaws, App. D), along the approach axis and across the
pads gives δ = c − x (:func:`onset_correction`); each mode moves by its own δ
(``correction="per_mode"``, default) or by δ̄, their mean over the segment's modes (App. D).
A mode whose fingers cannot straddle the solid is left out when another can; a carry that
would push the held solid into the table is lifted (:func:`object_above_table`).
``refine_end="carried"`` (default, design) moves every frame by the correction carried rigidly
with the gripper (R_t R_onsetᵀ δ: the grasped object keeps the demonstrated object path to where
the demo sets it down); ``"fixed"`` is App. D as written: LTE moves the onset and keeps the
release. Augmentation deforms the refined trajectory by LTE either way. The object's width at
the grasp (the episodes' gripper opening) is the solid's extent between the fingers once the TCP
has moved by its δ, or without a solid the chord of the cloud points between the jaws there.
On the 44-demo benchmark these take the replay from 90 to 145 of 236 verified episodes
(docs/RESULTS.md, issue 12 session 9).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from howtransfer.geometry import se3, so3
from howtransfer.geometry.so3 import quat_angle, quat_from_matrix, quat_normalize, quat_to_matrix
from howtransfer.traj import lte
from howtransfer.traj.config import EpisodesConfig, TrajectoriesConfig
from howtransfer.traj.gripper_box import lowest_corner_height

BASE, REFINED, AUGMENTED = "base", "refined", "augmented"
NO_GRASP = "traj.no_grasp"  # the grasps stage gave this segment no mode (no hand, or a wrist gap)
NO_OBJECT_CLOUD = "traj.no_object_cloud"  # no object cloud near the grasp, or no point between the jaws: base kept
TOO_SHORT = "traj.too_short"  # fewer than 5 frames: nothing to augment (LTE needs a centre)
UP_Z = np.array([0.0, 0.0, 1.0])  # the default table normal of onset_correction
CARRIED_FRAME = -2  # the grasp frame of an object cloud an earlier segment carried to where it set the object down


@dataclass(frozen=True)
class GraspTrack:
    """One grasp mode of a segment: frames (n,) and T_world_tcp as position_m (n, 3) [m] and
    quat_xyzw (n, 4), as the grasps stage propagated it along the wrist."""

    mode: int
    support: int
    frames: np.ndarray
    position_m: np.ndarray
    quat_xyzw: np.ndarray


@dataclass(frozen=True)
class SegmentGrasps:
    """A contact segment [onset, release] (frames, inclusive) and its grasp modes."""

    segment: int
    onset: int
    release: int
    modes: tuple[GraspTrack, ...]


@dataclass(frozen=True)
class ObjectShape:
    """The solid the replay simulates for an object (howtransfer/replay/scene.py, object_model):
    ``kind`` "cylinder" (size: radius, half-height [m]) or "box" (half extents x, y, z [m]), its
    centre (3,) and rotation (3, 3) body -> world [m]."""

    kind: str
    size_m: tuple[float, ...]
    centre_m: np.ndarray
    R: np.ndarray

    def surface_points(self, n: int = 24) -> np.ndarray:
        """Points (m, 3) on its surface, world [m]: rims, caps and sides (cylinder) or faces (box) on an n-step grid."""
        u = np.linspace(-1.0, 1.0, n)
        if self.kind == "cylinder":
            r, hh = self.size_m
            a = np.linspace(0.0, 2 * np.pi, 2 * n, endpoint=False)
            ring = np.c_[np.cos(a), np.sin(a)]
            side = np.concatenate([np.c_[r * ring, np.full(len(a), z)] for z in hh * u])
            caps = np.concatenate([np.c_[f * r * ring, np.full(len(a), z)] for z in (-hh, hh) for f in np.linspace(0, 1, n // 3)])
            local = np.concatenate([side, caps])
        else:
            h = np.asarray(self.size_m, float)
            g = np.stack(np.meshgrid(u, u), axis=-1).reshape(-1, 2)
            local = np.concatenate([np.insert(g, ax, s, axis=1) for ax in range(3) for s in (-1.0, 1.0)]) * h
        return local @ self.R.T + self.centre_m


@dataclass(frozen=True)
class ObjectCloud:
    """An object's points (n, 3) at rest and their centre (3,), world [m]; grasp_frame: the
    frame of the grasp candidate that bound it (−1 for the whole-demo track's cloud, −2 an
    object an earlier segment set down); shape: the solid the replay simulates for it (None:
    the replay has none), whose centre is then the object's centre."""

    grasp_frame: int
    centroid_m: np.ndarray
    points_m: np.ndarray
    shape: ObjectShape | None = None

    @property
    def centre_m(self) -> np.ndarray:
        return self.shape.centre_m if self.shape is not None else self.centroid_m


@dataclass(frozen=True)
class TrajectoriesInputs:
    """object_clouds: scene_geometry's object clouds (one per bound grasp candidate, and the
    whole-demo track's); clearance_cloud_m (M, 3): obstacle points, world [m]."""

    segments: tuple[SegmentGrasps, ...]
    object_clouds: tuple[ObjectCloud, ...]
    clearance_cloud_m: np.ndarray
    table_normal: np.ndarray  # (3,) unit normal of the table plane n·x = table_height_m (world)
    table_height_m: float
    fps: float = 30.0  # [Hz] of the frames that number segments and grasp frames


@dataclass(frozen=True)
class Candidate:
    """One trajectory of a (segment, mode): variant 0 is base, 1 refined, 2… augmented."""

    segment: int
    mode: int
    variant: int
    kind: str
    frames: np.ndarray
    position_m: np.ndarray
    quat_xyzw: np.ndarray
    object_width_m: float  # object extent along the closing axis at the onset [m]; NaN when unknown


@dataclass(frozen=True)
class SegmentReport:
    """What happened to one segment: δ̄ [m] (None when not refined), the reason code when
    something was left out, and every augmentation draw's clearance count and verdict."""

    segment: int
    onset: int
    release: int
    modes: int
    delta_bar_m: tuple[float, float, float] | None
    reason: str
    object_grasp_frame: int | None = None  # the object cloud used (its grasp frame; −1 whole-demo cloud, −2 carried by an earlier segment)
    correction: tuple[str, ...] = ()  # per mode: "jaws", "centre", "solid" (onset_correction) or "" (none)
    clearance_counts: tuple[int, ...] = ()
    accepted: tuple[bool, ...] = ()
    table_turn_deg: tuple[float, ...] = ()  # per mode: its turn about the table normal (table_turn), 0 kept as demonstrated
    dropped_modes: tuple[int, ...] = ()  # modes left out: the object's solid between their fingers is wider than the stroke (drop_wide_modes)
    release_move_mm: tuple[float, ...] = ()  # per refined mode: how far its solid, let go as the refined carry sets it down, tumbles (release_check; NaN not set down or no rest pose in reach)
    settle_turn_deg: tuple[float, ...] = ()  # per refined mode: the carry's turn into a rest pose (settle_release), 0 none

    def to_json(self) -> dict:
        return {"segment": self.segment, "onset": self.onset, "release": self.release, "modes": self.modes,
                "delta_bar_m": None if self.delta_bar_m is None else list(self.delta_bar_m), "reason": self.reason,
                "object_grasp_frame": self.object_grasp_frame, "correction": list(self.correction),
                "augmentations_accepted": int(sum(self.accepted)),
                "augmentations_rejected": int(len(self.accepted) - sum(self.accepted)),
                "clearance_counts": list(self.clearance_counts), "accepted": list(self.accepted),
                "table_turn_deg": list(self.table_turn_deg), "dropped_modes": list(self.dropped_modes),
                "release_move_mm": [None if v != v else round(v, 2) for v in self.release_move_mm],
                "settle_turn_deg": [round(v, 2) for v in self.settle_turn_deg]}


@dataclass(frozen=True)
class TrajectoriesResult:
    candidates: tuple[Candidate, ...]
    segments: tuple[SegmentReport, ...] = field(default_factory=tuple)


def level_closing_axis(g: GraspTrack, table_normal: np.ndarray, min_tilt: float = 0.2) -> GraspTrack:
    """The mode turned about its own approach axis (+z) so that its closing axis (+y) lies in
    the table plane (design): a human pinch may close top-to-bottom, a parallel-jaw gripper on
    an object resting on the table cannot (its 20 cm wide hand would sweep the table). The
    same rotation in the gripper frame at every frame keeps the grasp rigid with the wrist and
    the TCP where it is. A near-vertical approach (|n × z| < min_tilt) is left as it is: every
    closing axis is already nearly level."""
    n = np.asarray(table_normal, float) / np.linalg.norm(table_normal)
    R0 = quat_to_matrix(g.quat_xyzw[0])
    y, z = R0[:, 1], R0[:, 2]
    yl = np.cross(n, z)
    if np.linalg.norm(yl) < min_tilt:
        return g
    yl /= np.linalg.norm(yl)
    if yl @ y < 0:
        yl = -yl
    th = float(np.arctan2(np.cross(y, yl) @ z, y @ yl))
    c, s_ = np.cos(th), np.sin(th)
    Rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    R = quat_to_matrix(g.quat_xyzw) @ Rz
    return GraspTrack(g.mode, g.support, g.frames, g.position_m, quat_normalize(quat_from_matrix(R)))


def pitch_upward_approach(g: GraspTrack, table_normal: np.ndarray, table_height_m: float, below_deg: float,
                          step_deg: float) -> tuple[GraspTrack, float]:
    """(the mode, its pitch [deg]) (design, ``pitch_upward_approach``): a mode whose approach axis
    (+z) points up at its onset comes at the object from under its grasp point (a person's wrist
    can be lower than the fingertips), which a gripper over a table should not: its pre-grasp and
    approach lie below the grasp, towards the table, and its retreat (along −approach) runs back
    down along the object it has just set down. The mode is turned about its own closing line
    (the TCP's +y through the TCP: the pads keep their contact points) so that its approach points
    ``below_deg`` below level, or further down in steps of ``step_deg`` up to straight down: the
    first of these that needs the least gripper lift over the segment (:func:`gripper_lift_needed`;
    a flat object is best taken from straight above). The turn is carried with the wrist as
    :func:`turned` does (the object the mode holds keeps the demonstrated path). A level or
    downward approach is kept (pitch 0)."""
    n = np.asarray(table_normal, float) / np.linalg.norm(table_normal)
    R0 = quat_to_matrix(g.quat_xyzw[0])
    zn, xn = float(R0[:, 2] @ n), float(R0[:, 0] @ n)
    if zn <= 0.0:
        return g, 0.0
    # about +y by phi: z' = z cos(phi) + x sin(phi), so z'·n = A cos(phi - a) with A = |(z·n, x·n)| (1 when y is
    # level); z'·n = -sin(target) has two roots, the one nearer 0 is the smaller turn
    A, a = float(np.hypot(zn, xn)), float(np.arctan2(xn, zn))
    targets = [*np.arange(below_deg, 90.0, step_deg), 90.0]
    best, best_need, best_deg = g, np.inf, 0.0
    for tgt in targets:
        c = float(np.arccos(np.clip(-np.sin(np.radians(tgt)) / A, -1.0, 1.0)))
        phi = min((((r + np.pi) % (2 * np.pi)) - np.pi for r in (a + c, a - c)), key=abs)
        t = turned(g, g.position_m[0], R0[:, 1], phi)
        need = gripper_lift_needed(t, n, table_height_m)
        if need < best_need - 1e-3:
            best, best_need, best_deg = t, need, float(np.degrees(phi))
    return best, best_deg


def gripper_lift_needed(g: GraspTrack, table_normal: np.ndarray, table_height_m: float) -> float:
    """How far [m] the mode's gripper (the episodes' two Franka boxes, fingers at the full
    stroke) must be lifted at its worst frame to stay ``min_gripper_height_m`` over the table."""
    box = EpisodesConfig()
    n = np.asarray(table_normal, float) / np.linalg.norm(table_normal)
    low = lowest_corner_height(g.position_m, g.quat_xyzw, n, table_height_m, box)
    return float(max(0.0, box.min_gripper_height_m - low.min())) if len(low) else 0.0


def turned(g: GraspTrack, centre_m: np.ndarray, table_normal: np.ndarray, theta: float) -> GraspTrack:
    """The mode with its onset grasp turned by theta [rad] about the table normal (or any axis
    given there) through centre_m (world [m]), carried with the wrist as the mode is:
    T'(t) = T(t) D with D = T(onset)⁻¹ T'(onset), so the object it holds still follows the
    demonstrated path."""
    n = np.asarray(table_normal, float) / np.linalg.norm(table_normal)
    K = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    Rt = np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * K @ K  # Rodrigues
    R0, x0 = quat_to_matrix(g.quat_xyzw[0]), g.position_m[0]
    R_D = R0.T @ Rt @ R0
    p_D = R0.T @ (centre_m + Rt @ (x0 - centre_m) - x0)
    R = quat_to_matrix(g.quat_xyzw)
    return GraspTrack(g.mode, g.support, g.frames, g.position_m + R @ p_D, quat_normalize(quat_from_matrix(R @ R_D)))


def table_turn(g: GraspTrack, centre_m: np.ndarray, inputs: TrajectoriesInputs, cfg: TrajectoriesConfig
               ) -> tuple[GraspTrack, float]:
    """(the mode, turn [deg]) (design, ``table_turn``): a parallel-jaw grasp of an object is
    as good turned about the vertical through the object's centre (the replay's objects are
    upright cylinders), but not every turn survives the demonstrated motion: a person who lays a
    cup down rolls the wrist, and a gripper holding it the way the hand did would sweep its
    21 cm wide body through the table. When the mode needs more than ``table_turn_min_lift_m``
    of lift over the segment, the turns in steps of ``table_turn_step_deg`` (nearest first) are
    tried and the one that needs the least lift is kept (the demonstrated grasp on a tie)."""
    need = gripper_lift_needed(g, inputs.table_normal, inputs.table_height_m)
    if need <= cfg.table_turn_min_lift_m:
        return g, 0.0
    best, best_need, best_deg = g, need, 0.0
    k = int(round(180.0 / cfg.table_turn_step_deg))
    yaws = sorted({round(i * cfg.table_turn_step_deg, 6) for i in range(-k + 1, k + 1) if i}, key=lambda d: (abs(d), d))
    for deg in yaws:
        t = turned(g, centre_m, inputs.table_normal, np.radians(deg))
        nd = gripper_lift_needed(t, inputs.table_normal, inputs.table_height_m)
        if nd < best_need - 1e-3:
            best, best_need, best_deg = t, nd, deg
    n = np.asarray(inputs.table_normal, float) / np.linalg.norm(inputs.table_normal)
    from_below = float(quat_to_matrix(g.quat_xyzw[0])[:, 2] @ n) > 0.0  # the approach axis points up
    if best_need > cfg.table_turn_min_lift_m and (cfg.pitch_turn == "always" or (cfg.pitch_turn == "from_below" and from_below)):
        # design: no turn about the vertical keeps the hand over the table (an approach from below): also pitch the
        # grasp about its own closing line (the pads keep their contacts), then turn about the vertical again
        y0, x0 = quat_to_matrix(g.quat_xyzw[0])[:, 1], g.position_m[0]
        for pdeg in sorted({round(i * cfg.table_turn_step_deg, 6) for i in range(-k // 2, k // 2 + 1) if i}, key=lambda d: (abs(d), d)):
            p = turned(g, x0, y0, np.radians(pdeg))
            for deg in [0.0, *yaws]:
                t = turned(p, centre_m, inputs.table_normal, np.radians(deg)) if deg else p
                nd = gripper_lift_needed(t, inputs.table_normal, inputs.table_height_m)
                if nd < best_need - 1e-3:
                    best, best_need, best_deg = t, nd, deg
    return best, best_deg


def palm_backoff(shape: ObjectShape, x: np.ndarray, R: np.ndarray, clearance_m: float) -> float:
    """How far [m] the TCP at (x, R) must back off along −z for the Franka hand's palm (the
    episodes stage's hand box, EpisodesConfig) to stay ``clearance_m`` clear of the object's solid."""
    box = EpisodesConfig()
    P = (shape.surface_points() - x) @ R  # TCP frame
    hx, hy = box.gripper_half_extent_m
    palm = box.gripper_z_range_m[1]
    under = (np.abs(P[:, 0]) < hx) & (np.abs(P[:, 1]) < hy) & (P[:, 2] < palm + clearance_m)
    return float(max(0.0, (palm + clearance_m - P[under, 2]).max())) if under.any() else 0.0


def finger_width(shape: ObjectShape, x: np.ndarray, R: np.ndarray) -> float:
    """The width [m] the open fingers of a TCP at (x, R) must straddle: twice the object solid's
    largest reach along ±y within the fingers' depth and length (the episodes stage's finger
    boxes, EpisodesConfig); NaN when none of it is between them."""
    box = EpisodesConfig()
    P = (shape.surface_points() - x) @ R
    f0, f1 = box.finger_z_range_m
    between = (np.abs(P[:, 0]) <= box.finger_half_depth_m) & (P[:, 2] >= f0) & (P[:, 2] <= f1)
    return float(2 * np.abs(P[between, 1]).max()) if between.any() else float("nan")


def palm_backoff_applies(g: GraspTrack, normal: np.ndarray, cfg: TrajectoriesConfig) -> bool:
    """Whether the palm back-off is used for mode g (``palm_clearance``): "always", or "hanging"
    (design): only when the carry lifts the object (the TCP rises more than ``palm_lift_m``
    over its onset) without turning it (the TCP turns less than ``palm_max_turn_deg``). Backing
    off moves the pads' line off the object's centre: harmless while the object hangs upright
    from the grip, not when the carry turns it (gravity's torque about the pads: a cup laid down)
    or drags it over the table (friction's torque: a wipe)."""
    if cfg.palm_clearance == "off":
        return False
    if cfg.palm_clearance == "always":
        return True
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    rise = float(((g.position_m - g.position_m[0]) @ n).max())
    turn = float(np.degrees(quat_angle(np.broadcast_to(g.quat_xyzw[0], g.quat_xyzw.shape), g.quat_xyzw).max()))
    return rise > cfg.palm_lift_m and turn < cfg.palm_max_turn_deg


def onset_correction(g: GraspTrack, obj: ObjectCloud | None, cfg: TrajectoriesConfig, normal: np.ndarray = UP_Z
                     ) -> tuple[np.ndarray, float, str] | None:
    """(δ (3,) [m], object width on the closing axis [m], how) for mode g at its onset, or None.

    ``jaws`` (App. D): the cloud points between the jaws (within jaw_radial_m of the closing
    axis +y and jaw_half_opening_m along it) give the contact centre, the middle of their
    extremal projections. ``centre`` (design, when no point is between the jaws but the
    segment's object is matched): a coarse cloud (the capsule's sphere of the bound object,
    several cm off the fingertips) is still right about where the object is along the
    axis, so c is its centre projected on the axis, if that is within the half opening.
    ``solid`` (design, when the object has the replay's solid and ``shape_width``): c is the
    solid's centre projected on the axis (the cloud is a sphere 1.4x the object: its chord is
    not where the simulated object is). Then (design) the TCP moves along the approach axis (``approach_correction``) and the
    hand's depth axis (``lateral_correction``) to the object's centre, and, when the object has
    the replay's solid (``shape``), the width is the solid's between the fingers
    (``shape_width``), and where :func:`palm_backoff_applies` the TCP backs off along −z until
    the palm clears it (``palm_backoff_max_m`` at most).
    """
    if obj is None or len(obj.points_m) == 0:
        return None
    R0 = quat_to_matrix(g.quat_xyzw[0])
    y, z = R0[:, 1], R0[:, 2]
    x = g.position_m[0]
    centre = obj.centre_m
    span = lte.jaw_span(obj.points_m, x, y, cfg.jaw_radial_m, cfg.jaw_half_opening_m)
    depth = float(np.clip((centre - x) @ z, -cfg.approach_max_m, cfg.approach_max_m)) * z if cfg.approach_correction \
        else np.zeros(3)  # design: the pads close at the object's centre depth, not at the fingertips' (which wrap past it)
    if cfg.lateral_correction:  # design: the pads (2 cm deep along x) close across the object's centre, not on a chord beside it
        depth = depth + float(np.clip((centre - x) @ R0[:, 0], -cfg.lateral_max_m, cfg.lateral_max_m)) * R0[:, 0]
    if obj.shape is not None and cfg.shape_width:  # design: the replay's solid is the object: its centre on the closing axis too
        s_c = float(np.clip((centre - x) @ y, -cfg.jaw_half_opening_m, cfg.jaw_half_opening_m))
        delta, width, how = s_c * y + depth, float("nan"), "solid"
    elif span is not None and span[2] >= cfg.min_cloud_points:
        delta = 0.5 * (span[0] + span[1]) * y + depth
        moved = lte.jaw_span(obj.points_m, x + delta, y, cfg.jaw_radial_m, cfg.jaw_half_opening_m)
        span = moved if moved is not None and moved[2] >= cfg.min_cloud_points else span  # the chord where the jaws close
        delta, width, how = delta, float(span[1] - span[0]), "jaws"
    else:
        s_c = float((centre - x) @ y)
        if abs(s_c) > cfg.jaw_half_opening_m:
            return None
        ext = (obj.points_m - obj.centroid_m) @ y
        delta, width, how = s_c * y + depth, float(ext.max() - ext.min()), "centre"
    if obj.shape is not None and palm_backoff_applies(g, normal, cfg):
        delta = delta - min(palm_backoff(obj.shape, x + delta, R0, cfg.palm_clearance_m), cfg.palm_backoff_max_m) * z
    if obj.shape is not None and cfg.shape_width:
        w = finger_width(obj.shape, x + delta, R0)
        width = w if np.isfinite(w) else width
    return delta, width, how


def object_above_table(X: np.ndarray, quat_xyzw: np.ndarray, shape: ObjectShape, inputs: TrajectoriesInputs,
                       cfg: TrajectoriesConfig) -> np.ndarray:
    """X (T, 3) [m] lifted along the table normal at the frames where the object's solid, held
    rigidly from the onset (where it rests: its pose in the TCP frame of frame 0 is kept), would
    go more than ``object_table_tol_m`` into the table (design: the demonstration lays the true
    object down; the replay's solid is larger, and the table pushes it out of the grip)."""
    n = np.asarray(inputs.table_normal, float) / np.linalg.norm(inputs.table_normal)
    R = quat_to_matrix(quat_xyzw)
    rel = (shape.surface_points(12) - X[0]) @ R[0]  # the solid in the onset TCP frame
    low = np.einsum("tij,mj,i->tm", R, rel, n).min(axis=1) + X @ n - inputs.table_height_m
    lift = np.where(-low > cfg.object_table_tol_m, -low, 0.0)
    return X + lift[:, None] * n


def usable_cloud(c: ObjectCloud, inputs: TrajectoriesInputs, cfg: TrajectoriesConfig) -> bool:
    """A cloud with the replay's solid, or (none given) with points and a finite centre at least
    ``min_object_height_m`` over the table (replay.scene.cloud_problem's rule for its cylinder)."""
    if c.shape is not None:
        return True
    n = np.asarray(inputs.table_normal, float) / np.linalg.norm(inputs.table_normal)
    return (len(c.points_m) > 0 and bool(np.isfinite(c.centroid_m).all())
            and float(c.centroid_m @ n - inputs.table_height_m) >= cfg.min_object_height_m)


def segment_cloud(seg: SegmentGrasps, clouds: tuple[ObjectCloud, ...], cfg: TrajectoriesConfig,
                  inputs: TrajectoriesInputs | None = None, carried: tuple[ObjectCloud, ...] = (),
                  claimed: set[int] | None = None) -> tuple[ObjectCloud | None, int]:
    """(the object cloud of a segment, the index of the cloud in ``clouds`` it claims, −1 none),
    chosen as the replay chooses the segment's object (howtransfer/replay/scene.py, match_objects),
    so that the grasp is corrected onto the object the replay will simulate: among the usable
    clouds not yet ``claimed`` and the objects earlier segments carried to where they set them
    down (``carried``), within ``object_match_m`` of the onset grasp of mode 0, a cloud bound
    within ``object_match_s`` of the onset comes first, else the nearest (a carried object before
    a cloud at the same distance). A chosen cloud whose centre lies within a carried object's
    footprint there is that object seen again: the carried one is used (the replay's body)."""
    if not seg.modes:
        return None, -1
    claimed = claimed or set()
    p = seg.modes[0].position_m[0]
    fps = inputs.fps if inputs is not None else 30.0
    cands = [(1, float(np.linalg.norm(c.centroid_m - p)), 0, j) for j, c in enumerate(carried)]
    cands += [(0 if c.grasp_frame >= 0 and abs(c.grasp_frame - seg.onset) <= cfg.object_match_s * fps else 1,
               float(np.linalg.norm(c.centroid_m - p)), 1, i) for i, c in enumerate(clouds)
              if i not in claimed and (inputs is None or usable_cloud(c, inputs, cfg))]
    cands = [c for c in cands if c[1] <= cfg.object_match_m]
    if not cands:
        return None, -1
    _, _, kind, i = min(cands)
    if kind == 0:
        return carried[i], -1
    c = clouds[i]
    if carried and inputs is not None:
        n = np.asarray(inputs.table_normal, float) / np.linalg.norm(inputs.table_normal)
        for o in carried:
            v = c.centroid_m - o.centroid_m
            r = float(np.max(np.linalg.norm((o.points_m - o.centroid_m) - np.outer((o.points_m - o.centroid_m) @ n, n), axis=1)))
            if np.linalg.norm(v - (v @ n) * n) < r:
                return o, i
    return c, i


def rest_turn(kind: str, R: np.ndarray, normal: np.ndarray, max_deg: float) -> np.ndarray:
    """(3,) rotation vector [rad], world: the smallest turn that brings a solid of rotation R
    (body -> world) into a pose it can rest in on the table of normal ``normal``: a cylinder's
    axis (body z) along ±normal or in the table plane, whichever is nearer; a box's body axis
    nearest ±normal onto it. Zero when that needs more than ``max_deg``."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    if kind == "cylinder":
        a = R[:, 2]
        s = float(a @ n)
        side = a - s * n
        if np.linalg.norm(side) > 1e-9 and abs(s) < np.sqrt(0.5):  # nearer lying than upright
            target = side / np.linalg.norm(side)
        else:
            target = np.sign(s) * n if s != 0 else n
    else:
        k = int(np.argmax(np.abs(R.T @ n)))
        a = R[:, k]
        target = np.sign(float(a @ n)) * n
    axis = np.cross(a, target)
    ang = float(np.arctan2(np.linalg.norm(axis), float(a @ target)))
    if ang < 1e-9 or np.degrees(ang) > max_deg:
        return np.zeros(3)
    return axis / np.linalg.norm(axis) * ang


RIM_STEPS = 48  # design: a cylinder's rims as 48-gons (7.5° apart: a lying cylinder's lowest rim points sag 0.06 mm, far under the contact tolerance)
TIP_STEP_DEG = 0.1  # design: the tipping angle is found on a 0.1° grid (a 7 cm lever moves 0.12 mm per step)
MAX_TIPS = 8  # design: a tumble of more tips than this is stopped where it is (bounds the work: a 48-gon cylinder on its side could roll on)


def _corners(shape: ObjectShape) -> np.ndarray:
    """(m, 3) world [m]: the vertices of the solid's convex hull (a cylinder's two rims as RIM_STEPS-gons, a box's corners)."""
    if shape.kind == "cylinder":
        r, hh = shape.size_m
        a = np.linspace(0.0, 2 * np.pi, RIM_STEPS, endpoint=False)
        local = np.concatenate([np.c_[r * np.cos(a), r * np.sin(a), np.full(RIM_STEPS, z)] for z in (-hh, hh)])
    else:
        h = np.asarray(shape.size_m, float)
        local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float) * h
    return local @ np.asarray(shape.R, float).T + np.asarray(shape.centre_m, float)


def _hull_nearest(P: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(2,): the point of the convex hull of the 2-D points P (m, 2) nearest to q (2,) (q itself inside)."""
    pts = sorted(map(tuple, np.round(P, 9)))
    def half(seq):
        h: list = []
        for p in seq:
            while len(h) >= 2 and (h[-1][0] - h[-2][0]) * (p[1] - h[-2][1]) - (h[-1][1] - h[-2][1]) * (p[0] - h[-2][0]) <= 0:
                h.pop()
            h.append(p)
        return h
    hull = np.array(half(pts)[:-1] + half(pts[::-1])[:-1] if len(pts) > 2 else pts, float)
    if len(hull) >= 3:  # counter-clockwise: inside when left of every edge
        e = np.roll(hull, -1, axis=0) - hull
        if np.all(e[:, 0] * (q[1] - hull[:, 1]) - e[:, 1] * (q[0] - hull[:, 0]) >= 0):
            return q.copy()
    best, bd = hull[0], np.inf
    for a, b in zip(hull, np.roll(hull, -1, axis=0) if len(hull) > 1 else hull):
        ab = b - a
        t = 0.0 if not ab @ ab else float(np.clip((q - a) @ ab / (ab @ ab), 0.0, 1.0))
        p = a + t * ab
        if np.linalg.norm(q - p) < bd:
            best, bd = p, float(np.linalg.norm(q - p))
    return best


def release_move(shape: ObjectShape, normal: np.ndarray, table_height_m: float, contact_m: float) -> tuple[float, np.ndarray]:
    """(how far [m] in the table plane the solid's centre moves, its rest rotation (3, 3)) when the
    solid, let go in ``shape``'s pose, comes to rest on the table, by quasi-static tipping (design:
    the paper refines carries without a physics model; this is the least physics that says
    whether a set-down pose holds the solid): it is lowered onto the table; while its centre
    of mass (its centre: the replay's solids are uniform) is not over its support polygon (the
    convex hull, in the table plane, of its vertices within ``contact_m`` of the table), it turns
    about the polygon's point nearest to the centre's projection, about the horizontal axis along
    which gravity turns it, until another vertex reaches the table. A solid let go on a face, or
    tilted over a support that holds it, stays where it is; one let go on an edge or a rim point
    falls over and its centre swings round the pivot."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    E = np.stack([e1, np.cross(n, e1)], axis=1)  # (3, 2) the table plane's basis
    P = _corners(shape)
    c = np.asarray(shape.centre_m, float).copy()
    c0 = c.copy()
    Rr = np.asarray(shape.R, float).copy()
    betas = np.radians(np.arange(TIP_STEP_DEG, 180.0, TIP_STEP_DEG))
    for _ in range(MAX_TIPS + 1):
        d = float((P @ n).min()) - table_height_m  # lowered (or lifted) onto the table
        P, c = P - d * n, c - d * n
        touch = P[P @ n - table_height_m <= contact_m]
        q = c @ E
        near = _hull_nearest(touch @ E, q)
        if np.linalg.norm(q - near) <= 1e-6:  # over the support (1 µm: numerical, a solid on its balance line stays)
            break
        p = E @ near + table_height_m * n
        k = np.cross(n, c - p)
        k /= np.linalg.norm(k)
        V = P - p
        off = np.linalg.norm(V - np.outer(V @ k, k), axis=1) > contact_m  # vertices not on the pivot axis
        H = np.outer(np.cos(betas), V @ n) + np.outer(np.sin(betas), np.cross(k, V) @ n)
        hit = np.flatnonzero((H[:, off] < 0.0).any(axis=1))
        if not len(hit):
            break
        dR = so3.exp(k * betas[hit[0]])
        P, c, Rr = p + V @ dR.T, p + dR @ (c - p), dR @ Rr
    dc = c - c0
    return float(np.linalg.norm(dc - (dc @ n) * n)), Rr


def release_check(X: np.ndarray, quat_xyzw: np.ndarray, shape: ObjectShape, inputs: TrajectoriesInputs,
                  cfg: TrajectoriesConfig) -> tuple[float, float, np.ndarray]:
    """(how far [m] the solid, held rigidly from the onset (as object_above_table holds it) and let
    go at the release as demonstrated, moves as it comes to rest (:func:`release_move`); as far
    when let go turned by :func:`rest_turn`; that turn (3,) rotation vector [rad]). NaN, NaN, zero
    where it is not set down (its lowest point more than ``settle_height_m`` over the table) or no
    rest pose is within ``settle_max_deg``."""
    n = np.asarray(inputs.table_normal, float) / np.linalg.norm(inputs.table_normal)
    R = quat_to_matrix(quat_xyzw)
    R_s = R[-1] @ R[0].T @ shape.R  # the solid's rotation at the release
    c_s = X[-1] + R[-1] @ R[0].T @ (shape.centre_m - X[0])  # ... and its centre
    pts = (shape.surface_points(12) - X[0]) @ R[0] @ R[-1].T + X[-1]
    low = float((pts @ n).min()) - inputs.table_height_m
    phi = rest_turn(shape.kind, R_s, n, cfg.settle_max_deg)
    if low > cfg.settle_height_m or len(X) < 2 or not np.any(phi):
        return float("nan"), float("nan"), np.zeros(3)
    move = release_move(ObjectShape(shape.kind, shape.size_m, c_s, R_s), n, inputs.table_height_m, cfg.settle_contact_m)[0]
    turned = release_move(ObjectShape(shape.kind, shape.size_m, c_s, so3.exp(phi) @ R_s), n, inputs.table_height_m,
                          cfg.settle_contact_m)[0]
    return move, turned, phi


def settle_release(X: np.ndarray, quat_xyzw: np.ndarray, shape: ObjectShape, inputs: TrajectoriesInputs,
                   cfg: TrajectoriesConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X (T, 3) [m], quat_xyzw (T, 4), turn (3,) rotation vector [rad]) of a carry whose solid is
    set down (:func:`release_check`) in a pose it would not rest in: let go as demonstrated it
    would tip over and come to rest more than ``settle_move_m`` from where it was let go, and
    less far turned. Such a carry is turned about the solid's centre at every frame by a growing
    share (smoothstep over the segment, none at the onset) of :func:`rest_turn` at the release (at
    most ``settle_max_deg``), so the solid keeps its centre path and arrives in the nearest pose it
    can rest in (design: a hand track's rotation error lets the solid go tilted with one end on
    the table, and it falls over away from where the demo set it down). Unchanged otherwise."""
    move, turned, phi = release_check(X, quat_xyzw, shape, inputs, cfg)
    if not (move > cfg.settle_move_m and turned < move):
        return X, quat_xyzw, np.zeros(3)
    R = quat_to_matrix(quat_xyzw)
    rel_c = R[0].T @ (shape.centre_m - X[0])  # the solid's centre in the onset TCP frame
    u = np.linspace(0.0, 1.0, len(X))
    w = u * u * (3.0 - 2.0 * u)  # smoothstep: no jump at either end
    dR = so3.exp(w[:, None] * phi)  # (T, 3, 3)
    c = X + np.einsum("tij,j->ti", R, rel_c)  # the solid's centre at each frame
    X2 = c + np.einsum("tij,tj->ti", dR, X - c)
    q2 = quat_normalize(quat_from_matrix(dR @ R))
    return X2, q2, phi


def carry_cloud(obj: ObjectCloud, g: GraspTrack, inputs: TrajectoriesInputs,
                cfg: TrajectoriesConfig | None = None) -> ObjectCloud:
    """The object cloud moved rigidly with the (propagated) grasp from the segment's onset to its
    release and set back on the table at its rest height (where the replay puts the object the
    demo set down, for a later segment of the same episode), grasp frame CARRIED_FRAME; turned
    about its solid's centre as :func:`settle_release` turns the carry (``cfg.settle_release``)."""
    quat = quat_normalize(g.quat_xyzw)
    R = quat_to_matrix(quat)
    c_end = g.position_m[-1] + R[-1] @ R[0].T @ (obj.shape.centre_m - g.position_m[0]) if obj.shape is not None else None
    if cfg is not None and cfg.settle_release and obj.shape is not None:
        _, quat, _ = settle_release(g.position_m, quat, obj.shape, inputs, cfg)
    T0 = se3.from_pos_quat(g.position_m[0], quat[0])
    T1 = se3.from_pos_quat(c_end if c_end is not None else g.position_m[-1], quat[-1])
    if c_end is not None:  # the turn is about the solid's centre: it keeps the centre where the grasp carried it
        T1[:3, 3] = c_end - T1[:3, :3] @ T0[:3, :3].T @ (obj.shape.centre_m - g.position_m[0])
    M = T1 @ se3.inverse(T0)
    pts = obj.points_m @ M[:3, :3].T + M[:3, 3]
    cen = M[:3, :3] @ obj.centroid_m + M[:3, 3]
    n = np.asarray(inputs.table_normal, float) / np.linalg.norm(inputs.table_normal)
    lift = float((obj.centroid_m - cen) @ n)
    shape = None
    if obj.shape is not None:
        c = M[:3, :3] @ obj.shape.centre_m + M[:3, 3]
        shape = replace(obj.shape, centre_m=c + float((obj.shape.centre_m - c) @ n) * n, R=M[:3, :3] @ obj.shape.R)
    return ObjectCloud(CARRIED_FRAME, cen + lift * n, pts + lift * n, shape)


def run_segment(seg: SegmentGrasps, inputs: TrajectoriesInputs, cfg: TrajectoriesConfig,
                obj: ObjectCloud | None = None) -> tuple[list[Candidate], SegmentReport]:
    """Base, refined and augmented candidates of one segment (its object cloud: ``obj``), and its report."""
    if not seg.modes:
        return [], SegmentReport(seg.segment, seg.onset, seg.release, 0, None, NO_GRASP)
    if cfg.level_closing_axis:
        seg = SegmentGrasps(seg.segment, seg.onset, seg.release,
                            tuple(level_closing_axis(g, inputs.table_normal) for g in seg.modes))
    if cfg.pitch_upward_approach:
        seg = SegmentGrasps(seg.segment, seg.onset, seg.release,
                            tuple(pitch_upward_approach(g, inputs.table_normal, inputs.table_height_m, cfg.upward_approach_below_deg,
                                                        cfg.table_turn_step_deg)[0]
                                  for g in seg.modes))
    turns: tuple[float, ...] = ()
    if cfg.table_turn:
        tt = [table_turn(g, obj.centre_m if obj is not None else g.position_m[0], inputs, cfg) for g in seg.modes]
        seg = SegmentGrasps(seg.segment, seg.onset, seg.release, tuple(t[0] for t in tt))
        turns = tuple(t[1] for t in tt)
    corr = [onset_correction(g, obj, cfg, inputs.table_normal) for g in seg.modes]
    dropped: tuple[int, ...] = ()
    stroke = EpisodesConfig().gripper_stroke_m
    wide = [obj is not None and obj.shape is not None and c is not None and c[1] > stroke for c in corr]
    if cfg.drop_wide_modes and any(wide) and not all(wide):  # design: keep the modes whose fingers can straddle the solid
        dropped = tuple(g.mode for g, w in zip(seg.modes, wide) if w)
        keep = [i for i, w in enumerate(wide) if not w]
        seg = SegmentGrasps(seg.segment, seg.onset, seg.release, tuple(seg.modes[i] for i in keep))
        corr = [corr[i] for i in keep]
        turns = tuple(turns[i] for i in keep) if turns else ()
    deltas = [c[0] for c in corr if c is not None]
    delta_bar = np.mean(deltas, axis=0) if deltas and cfg.refine else None  # App. D: δ̄ = mean over the modes
    reason = "" if deltas else NO_OBJECT_CLOUD
    out: list[Candidate] = []
    counts: list[int] = []
    accepted: list[bool] = []
    moves: list[float] = []
    settled: list[float] = []
    for g, c in zip(seg.modes, corr):
        quat = quat_normalize(g.quat_xyzw)
        width = c[1] if c is not None else float("nan")
        out.append(Candidate(seg.segment, g.mode, 0, BASE, g.frames, g.position_m, quat, width))
        X = g.position_m
        d = c[0] if cfg.correction == "per_mode" and c is not None and delta_bar is not None else delta_bar
        if d is not None:
            if cfg.refine_end == "carried":
                X = lte.carried(g.position_m, d, quat_to_matrix(quat))
            else:
                X = lte.refine(g.position_m, d, cfg.lambda_c, cfg.lambda_e, cfg.lambda_p)
            if obj is not None and obj.shape is not None:
                moves.append(1000.0 * release_check(X, quat, obj.shape, inputs, cfg)[0])
                settled.append(0.0)
                if cfg.settle_release:
                    X, quat, phi = settle_release(X, quat, obj.shape, inputs, cfg)
                    settled[-1] = float(np.degrees(np.linalg.norm(phi)))
            if obj is not None and obj.shape is not None and cfg.object_above_table:
                X = object_above_table(X, quat, obj.shape, inputs, cfg)
            out.append(Candidate(seg.segment, g.mode, 1, REFINED, g.frames, X, quat, width))
        if not cfg.augment:
            continue
        if len(X) < 5:
            reason = reason or TOO_SHORT
            continue
        rng = np.random.default_rng([cfg.seed, seg.segment, g.mode])  # same input, same variants
        augs = lte.augmentations(X, rng, inputs.clearance_cloud_m, cfg.aug_tries, cfg.aug_keep, cfg.lambda_c, cfg.lambda_p,
                                 cfg.aug_r_min, cfg.aug_r_max, cfg.clearance_radius_m, cfg.clearance_max_points)
        for a in augs:
            counts.append(a.clearance_count)
            accepted.append(a.accepted)
        for i, a in enumerate(x for x in augs if x.accepted):
            Y = a.positions_m
            if obj is not None and obj.shape is not None and cfg.object_above_table and d is not None:
                Y = object_above_table(Y, quat, obj.shape, inputs, cfg)
            out.append(Candidate(seg.segment, g.mode, 2 + i, AUGMENTED, g.frames, Y, quat, width))
    db = None if delta_bar is None else tuple(float(v) for v in delta_bar)
    return out, SegmentReport(seg.segment, seg.onset, seg.release, len(seg.modes), db, reason,
                              None if obj is None else obj.grasp_frame, tuple(c[2] if c else "" for c in corr),
                              tuple(counts), tuple(accepted), turns, dropped, tuple(moves), tuple(settled))


def run(inputs: TrajectoriesInputs, config: TrajectoriesConfig) -> TrajectoriesResult:
    """Candidates of every segment; a segment without grasps or cloud gets a reason, the
    others go on."""
    cands: list[Candidate] = []
    reports: list[SegmentReport] = []
    carried: list[ObjectCloud] = []  # the objects earlier segments set down (replay: the same bodies)
    claimed: set[int] = set()
    for seg in sorted(inputs.segments, key=lambda s: s.onset):
        obj, i = segment_cloud(seg, inputs.object_clouds, config, inputs, tuple(carried), claimed)
        if i >= 0:
            claimed.add(i)
        c, r = run_segment(seg, inputs, config, obj)
        if obj is not None:
            carried = [o for o in carried if o is not obj] + [carry_cloud(obj, seg.modes[0], inputs, config)]
        cands += c
        reports.append(r)
    order = {s.segment: i for i, s in enumerate(inputs.segments)}
    reports.sort(key=lambda r: order[r.segment])
    cands.sort(key=lambda c: order[c.segment])
    return TrajectoriesResult(tuple(cands), tuple(reports))
