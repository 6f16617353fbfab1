"""Replay scenes: object models fitted to the bound object clouds, matched to an episode's
contact segments, the demonstrated object path, and the gripper's convex collision geometry
for the table and clearance checks. Pure numpy (+ mujoco / scipy for the gripper geometry).

Object model (design; ``object_model``). scene_geometry keeps two kinds of evidence per bound
object at rest: the ``bound_object_cloud`` (the centroid [m] triangulated from the masks and a
radius r, the disc of the mask area — a sphere) and the ``object_model``, a box standing on
the table fitted to the two-view visual hull of the object's masks (howtransfer/contact/hull.py:
voxels above the table plane carved by both views' hole-filled silhouettes at the candidate's
reference frame, the largest connected component; footprint axes by PCA of the voxels, half
extents √3 × their standard deviation, top where a layer's area falls under half the median
of the layers below). ``hull``: that box (body frame: its centre, z = the table
normal, x its longer footprint axis), mass = its volume × ``density_kg_m3``; a cloud without
a box, or a box thinner than ``min_object_size_m``, is no model. ``volume`` / ``cloud``: the
previous model, an **upright cylinder** with half-height h = the centroid's height above the
table, centred at the centroid, radius sqrt(2 r³ / (3 h)) (the sphere's volume) / r; a flat or
lying object (a tool: centroid 4–5 cm below the table) gives h < ``min_object_size_m``: no
model. ``fitted`` (session 10): that cylinder with the volume spread over the taller of h and
the hull box's half-height, its radius at most the mean of the box's two footprint half
extents (the object's measured horizontal extent; without a box the ``volume`` radius). The
mask's centroid sits low when the lower part of the object is hidden, and h then inflates the
``volume`` radius (a 5.5 cm box as an 8.7 cm cylinder, a 6.5 cm one as 10.4 cm), wider than
the fingers' stroke. ``auto`` (default): the ``fitted`` cylinder, the hull box where that is
degenerate (session 8, with the ``volume`` cylinder: 39 / 240 verified as with ``volume``, 22
fewer ``no_object_model``; ``hull`` alone 23: its outliers move the fingers off the object, 54
missed grasps). Against the
synthetic ground truth (44-demo benchmark, bench/object_model_bench.py) the box has a model for
35 / 35 bound objects (cylinder 32, none for the 3 tools), sizes within a median 1.1–1.2 cm per
extent (cylinder 0.9–1.2 cm), volume 1.4× the true one (cylinder 1.1×), centre 0.5 cm off
(cylinder 0.4 cm): two views over-estimate (the cones' wedges), and the classical masks of
textured objects are incomplete, which the carving cannot recover. Friction ``object_friction``.

Which object (design). Per episode, the segments in time order; a segment's object is,
among the candidates within ``object_match_m`` of the episode's first ``contact`` TCP of that
segment, an unclaimed usable bound cloud whose grasp candidate bound it within
``object_match_s`` of the segment's onset (the nearest such), else the nearest candidate:
such a cloud, another unclaimed one, or an object an earlier segment of this episode already
uses, at the pose where the demo left it (its demonstrated release pose, set back onto the
table). The time comes first because the onset grasp can be several cm off its object (on
the 44-demo benchmark a top grasp lies a median 6–7 cm past the object's centre along the
approach axis), nearer a cloud of the same object at its next rest place. A cloud whose centroid lies inside an
existing object's footprint there is that object seen again (a regrasp binds the same object
at its new place), not a second body. Every object matched by any segment of the episode is
in the scene, so a multi-segment episode moves several objects and the other segments'
objects are obstacles. Clouds no segment matches are left out. scene_geometry's
``clearance_cloud`` (a patch of the table plane) is not geometry: it is only checked against
the gripper (points inside a gripper collision geom, howtransfer/replay/checks.py).

Demonstrated object path (:func:`demonstrated_path`): the object keeps its rest pose until
the onset s, then moves rigidly with the smoothed wrist:
T_world_object(t) = T_world_wrist(t) T_world_wrist(s)⁻¹ T_world_object(s), t = s … release.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from howtransfer.geometry import se3, so3
from howtransfer.replay import gripper as G
from howtransfer.replay.config import ReplayConfig

CYLINDER = "cylinder"
BOX = "box"


@dataclass(frozen=True)
class HullBox:
    """scene_geometry's ``object_model`` of a bound object: the box standing on the table fitted
    to its two-view visual hull (howtransfer/contact/hull.py): centre (3,) world [m], quat_xyzw
    (box → world, box z = the table normal), half extents (3,) [m]."""

    centre_world_m: np.ndarray
    quat_xyzw: np.ndarray
    half_extents_m: np.ndarray


@dataclass(frozen=True)
class BoundCloud:
    """An object a grasp candidate bound at its rest place (scene_geometry ``bound_object_cloud``):
    the candidate's grasp frame, the object's centroid (3,) at rest and radius [m], the
    cloud (n, 3), world [m], and its visual-hull box (None when scene_geometry fitted none)."""

    grasp_frame: int
    centroid_m: np.ndarray
    radius_m: float
    points_m: np.ndarray
    box: HullBox | None = None


@dataclass(frozen=True)
class ObjectModel:
    """One simulated object: a box (``size_m`` = half extents x, y, z [m]) or an upright
    cylinder (radius, half-height [m]), mass [kg], whose body frame (its centre; z along the
    table normal) starts at T_world_object = rest pose (position [m], quat_xyzw); made from
    the bound cloud of ``cloud_grasp_frame``; the episode's segments that manipulate it."""

    name: str
    kind: str
    size_m: tuple[float, ...]
    mass_kg: float
    rest_position_m: np.ndarray
    rest_quat_xyzw: np.ndarray
    cloud_grasp_frame: int
    segments: tuple[int, ...] = ()

    @property
    def half_height_m(self) -> float:
        """Half its extent along the table normal [m] (the centre's height above the table at rest)."""
        return float(self.size_m[2] if self.kind == BOX else self.size_m[1])

    @property
    def footprint_radius_m(self) -> float:
        """Its footprint's reach [m] from the centre: a cylinder's radius, a box's larger half extent."""
        return float(max(self.size_m[:2]) if self.kind == BOX else self.size_m[0])

    def to_json(self) -> dict:
        return {"name": self.name, "type": self.kind, "size_m": [float(x) for x in self.size_m],
                "size": "half extents x, y, z [m]" if self.kind == BOX else "radius, half-height [m]",
                "mass_kg": self.mass_kg,
                "rest_position_m": self.rest_position_m.tolist(), "rest_quat_xyzw": self.rest_quat_xyzw.tolist(),
                "cloud_grasp_frame": self.cloud_grasp_frame, "segments": list(self.segments)}


@dataclass(frozen=True)
class SegmentObject:
    """A segment's object in one episode: its index into the episode's objects (−1: none, then
    ``message`` says why), the distance [m] from the first contact TCP to the matched source,
    and the demonstrated object path over the segment's frames onset … release: (n, 4, 4)
    T_world_object (NaN where the wrist is unknown; empty without an object)."""

    segment: int
    onset: int
    release: int
    object: int
    message: str = ""
    match_distance_m: float = float("nan")
    demo_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))


def table_rotation(normal) -> np.ndarray:
    """The rotation (3x3) taking +z to the table normal (the upright cylinders' orientation)."""
    return G.rotation_z_to(normal)


def cloud_problem(c: BoundCloud, normal, height_m: float, cfg: ReplayConfig) -> str:
    """Why the cloud gives no object model ("" when it does): with ``object_model=hull`` a
    missing or non-finite box, or one thinner than ``min_object_size_m``; else the cylinder's
    (``auto``: the box's when the cylinder's is degenerate)."""
    if cfg.object_model == "auto":
        cyl = cloud_problem(c, normal, height_m, cfg.model_copy(update={"object_model": "fitted"}))
        if not cyl:
            return ""
        box = cloud_problem(c, normal, height_m, cfg.model_copy(update={"object_model": "hull"}))
        return f"{cyl}; {box}" if box else ""
    if cfg.object_model == "hull":
        b = c.box
        if b is None:
            return f"scene_geometry fitted no object model to grasp frame {c.grasp_frame} (no visual hull)"
        if not all(np.isfinite(x).all() for x in (b.centre_world_m, b.quat_xyzw, b.half_extents_m)):
            return f"the object model of grasp frame {c.grasp_frame} is not finite"
        if 2 * float(np.min(b.half_extents_m)) < cfg.min_object_size_m:
            return (f"the object model of grasp frame {c.grasp_frame} is "
                    f"{2 * float(np.min(b.half_extents_m)) * 100:.1f} cm thin")
        return ""
    if not (np.isfinite(c.centroid_m).all() and np.isfinite(c.radius_m)):
        return f"the object cloud of grasp frame {c.grasp_frame} is not finite"
    if c.radius_m < cfg.min_object_size_m:
        return f"the object cloud of grasp frame {c.grasp_frame} has radius {c.radius_m * 100:.1f} cm"
    h = float(np.asarray(c.centroid_m) @ normal - height_m)
    if h < cfg.min_object_size_m:
        return f"the object cloud of grasp frame {c.grasp_frame} has its centre {h * 100:.1f} cm above the table"
    return ""


def cylinder_radius(cloud_radius_m: float, half_height_m: float, how: str) -> float:
    """The cylinder's radius [m] for a cloud radius r and half-height h (module docstring):
    ``volume`` sqrt(2 r³ / (3 h)), the cylinder of the cloud sphere's volume; ``cloud`` r."""
    if how == "cloud":
        return float(cloud_radius_m)
    return float(math.sqrt(2 * cloud_radius_m**3 / (3 * half_height_m)))


def usable_box(c: BoundCloud) -> bool:
    """Whether the cloud's visual-hull box is there and finite (its size is then a measurement)."""
    b = c.box
    return b is not None and all(np.isfinite(x).all() for x in (b.centre_world_m, b.quat_xyzw, b.half_extents_m))


def fitted_radius(c: BoundCloud, half_height_m: float) -> float:
    """The ``fitted`` cylinder's radius [m] (module docstring): the cloud sphere's volume over
    the taller of the centroid's half-height and the hull box's, at most the mean of the hull
    box's two footprint half extents (the object's measured horizontal extent). Without a box:
    the ``volume`` radius."""
    if not usable_box(c):
        return cylinder_radius(c.radius_m, half_height_m, "volume")
    h = np.asarray(c.box.half_extents_m, float)
    r = cylinder_radius(c.radius_m, max(half_height_m, float(h[2])), "volume")
    return float(min(r, 0.5 * (h[0] + h[1])))


def fit_cylinder(c: BoundCloud, name: str, normal, height_m: float, cfg: ReplayConfig) -> ObjectModel:
    """The upright cylinder of a usable cloud (module docstring): half-height = the centroid's
    height above the table, centred at the centroid, radius by ``object_model`` (fitted, also
    for ``auto`` / volume / cloud)."""
    hh = float(np.asarray(c.centroid_m) @ normal - height_m)
    if cfg.object_model in ("fitted", "auto"):
        r = fitted_radius(c, hh)
    else:
        r = cylinder_radius(c.radius_m, hh, "cloud" if cfg.object_model == "cloud" else "volume")
    mass = math.pi * r**2 * 2 * hh * cfg.density_kg_m3
    q = so3.quat_from_matrix(table_rotation(normal))
    return ObjectModel(name, CYLINDER, (r, hh), mass, np.asarray(c.centroid_m, float).copy(), q, int(c.grasp_frame))


def box_model(c: BoundCloud, name: str, cfg: ReplayConfig) -> ObjectModel:
    """The object model of a cloud with a usable hull box (``object_model=hull``): that box,
    mass = its volume × ``density_kg_m3``."""
    h = np.asarray(c.box.half_extents_m, float)
    mass = float(8 * np.prod(h) * cfg.density_kg_m3)
    return ObjectModel(name, BOX, tuple(float(x) for x in h), mass, np.asarray(c.box.centre_world_m, float).copy(),
                       np.asarray(c.box.quat_xyzw, float).copy(), int(c.grasp_frame))


def object_model(c: BoundCloud, name: str, normal, height_m: float, cfg: ReplayConfig) -> ObjectModel:
    """The model of a usable cloud by ``object_model``: the hull box, or the upright cylinder
    (``auto``: the cylinder unless it is degenerate, then the box)."""
    if cfg.object_model == "auto":
        cyl = cfg.model_copy(update={"object_model": "fitted"})
        hull = cfg.model_copy(update={"object_model": "hull"})
        use = cyl if not cloud_problem(c, normal, height_m, cyl) else hull
        return object_model(c, name, normal, height_m, use)
    return box_model(c, name, cfg) if cfg.object_model == "hull" else fit_cylinder(c, name, normal, height_m, cfg)


def demonstrated_path(T_world_wrist_seq: np.ndarray, onset: int, release: int, T_world_object_rest: np.ndarray
                      ) -> np.ndarray:
    """(release − onset + 1, 4, 4) T_world_object over frames onset … release: the rest pose
    carried rigidly by the smoothed wrist from the onset (module docstring). The anchor is the
    onset, or the segment's first frame with a known wrist; NaN where the wrist is unknown
    (all NaN when it is unknown over the whole segment)."""
    n = release - onset + 1
    out = np.full((max(n, 0), 4, 4), np.nan)
    if n <= 0:
        return out
    T = np.full((n, 4, 4), np.nan)
    lo, hi = max(onset, 0), min(release + 1, len(T_world_wrist_seq))
    if hi > lo:
        T[lo - onset:hi - onset] = T_world_wrist_seq[lo:hi]
    known = np.flatnonzero(np.isfinite(T).all(axis=(1, 2)))
    if not len(known) or not np.isfinite(T_world_object_rest).all():
        return out
    carry = se3.inverse(T[known[0]]) @ T_world_object_rest
    out[known] = T[known] @ carry
    return out


def _on_table(T: np.ndarray, half_height_m: float, normal, height_m: float) -> np.ndarray:
    """T with its position moved along the normal so the centre is half_height_m above the table."""
    out = T.copy()
    p = out[:3, 3]
    out[:3, 3] = p + (height_m + half_height_m - p @ normal) * np.asarray(normal)
    return out


def match_objects(first_tcp: list[tuple[int, np.ndarray]], segments: dict[int, tuple[int, int]],
                  clouds: tuple[BoundCloud, ...], T_world_wrist_seq: np.ndarray, normal, height_m: float,
                  cfg: ReplayConfig, fps: float = 30.0) -> tuple[tuple[ObjectModel, ...], tuple[SegmentObject, ...]]:
    """The episode's objects and each segment's object (module docstring). ``first_tcp``: per
    segment of the episode in time order, its first contact-phase TCP position [m];
    ``segments``: segment -> (onset, release) frames at ``fps`` [Hz]."""
    normal = np.asarray(normal, float)
    problems = [cloud_problem(c, normal, height_m, cfg) for c in clouds]
    models: list[ObjectModel] = []
    current: list[np.ndarray] = []  # per object: its demonstrated pose now (4x4)
    uses: list[list[int]] = []
    claimed: set[int] = set()
    out: list[SegmentObject] = []
    for k, p in first_tcp:
        onset, release = segments[k]
        if not np.isfinite(p).all():
            out.append(SegmentObject(k, onset, release, -1, "the episode has no finite contact TCP for the segment"))
            continue
        # (tier, distance, kind, index): tier 0 a cloud bound at the onset; kind 0 an object, 1 a cloud
        cands = [(1, float(np.linalg.norm(T[:3, 3] - p)), 0, j) for j, T in enumerate(current)]
        cands += [(0 if abs(c.grasp_frame - onset) <= cfg.object_match_s * fps else 1,
                   float(np.linalg.norm(c.centroid_m - p)), 1, i) for i, c in enumerate(clouds)
                  if i not in claimed and not problems[i]]
        cands = [c for c in cands if c[1] <= cfg.object_match_m]
        if not cands:
            near = min((float(np.linalg.norm(c.centroid_m - p)) for i, c in enumerate(clouds)
                        if i not in claimed and not problems[i]), default=None)
            out.append(SegmentObject(k, onset, release, -1, _no_match_message(p, clouds, problems, near, cfg)))
            continue
        _, d, kind, idx = min(cands)
        if kind == 1:
            c = clouds[idx]
            claimed.add(idx)
            same = sorted((_horizontal(c.centroid_m - current[j][:3, 3], normal), j) for j in range(len(current))
                          if _horizontal(c.centroid_m - current[j][:3, 3], normal) < max(c.radius_m, models[j].footprint_radius_m))
            if same:
                j = same[0][1]
            else:
                models.append(object_model(c, f"obj{len(models)}", normal, height_m, cfg))
                current.append(se3.from_pos_quat(models[-1].rest_position_m, models[-1].rest_quat_xyzw))
                uses.append([])
                j = len(models) - 1
        else:
            j = idx
        path = demonstrated_path(T_world_wrist_seq, onset, release, current[j])
        known = np.flatnonzero(np.isfinite(path).all(axis=(1, 2)))
        if len(known):
            current[j] = _on_table(path[known[-1]], models[j].half_height_m, normal, height_m)
        uses[j].append(k)
        out.append(SegmentObject(k, onset, release, j, "", d, path))
    objs = tuple(ObjectModel(m.name, m.kind, m.size_m, m.mass_kg, m.rest_position_m, m.rest_quat_xyzw,
                             m.cloud_grasp_frame, tuple(u)) for m, u in zip(models, uses))
    return objs, tuple(out)


def _horizontal(v: np.ndarray, normal: np.ndarray) -> float:
    v = np.asarray(v, float)
    return float(np.linalg.norm(v - (v @ normal) * normal))


def _no_match_message(p, clouds, problems, best, cfg: ReplayConfig) -> str:
    if not clouds:
        return "scene_geometry has no bound object cloud"
    near = min(range(len(clouds)), key=lambda i: float(np.linalg.norm(np.nan_to_num(clouds[i].centroid_m, nan=1e9) - p)))
    if problems[near]:
        return problems[near]
    if best is None:
        return "every bound object cloud is degenerate or used by another object"
    return (f"no object within {cfg.object_match_m * 100:.0f} cm of the first contact TCP "
            f"(nearest cloud {best * 100:.1f} cm)")


# ---- the gripper's collision geometry --------------------------------------------------------


class GripperGeometry:
    """The gripper's collision geoms of a compiled scene as convex vertex sets and facet
    half-spaces in their geom frames (MuJoCo collides meshes as their convex hulls): the lowest
    point above the table plane and the depth of outside points (the clearance cloud) inside
    the gripper, from the current data."""

    def __init__(self, scene: G.GripperScene):
        from scipy.spatial import ConvexHull  # only here: the rest of the replay needs no scipy

        m = scene.model
        self.geoms = scene.collision_geom_ids
        self.verts, self.facets, self.rbound = [], [], []
        for g in self.geoms:
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                mesh = int(m.geom_dataid[g])
                v = np.array(m.mesh_vert[m.mesh_vertadr[mesh]:m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]], float)
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float) * m.geom_size[g]
            else:  # the Panda hand has only meshes and boxes
                raise ValueError(f"gripper geom {m.geom(g).name}: unsupported type {int(m.geom_type[g])}")
            self.verts.append(v)
            self.facets.append(ConvexHull(v).equations)  # a·x + b <= 0 inside
            self.rbound.append(float(np.linalg.norm(v, axis=1).max()))
        self._points: np.ndarray | None = None  # the last points given to max_depth and their bounding box
        self._box = (np.zeros(3), np.zeros(3))

    def lowest_height(self, data: mujoco.MjData, normal: np.ndarray, height_m: float) -> tuple[float, int]:
        """(height [m] above the table plane of the lowest gripper collision point (negative:
        below), the geom it belongs to)."""
        low, which = np.inf, -1
        for g, v in zip(self.geoms, self.verts):
            R = data.geom_xmat[g].reshape(3, 3)
            h = float(data.geom_xpos[g] @ normal + (v @ (R.T @ normal)).min())
            if h < low:
                low, which = h, g
        return low - height_m, which

    def max_depth(self, data: mujoco.MjData, points: np.ndarray) -> float:
        """How deep [m] the deepest of ``points`` (M, 3, world) lies inside a gripper collision geom (0: none inside)."""
        if not len(points):
            return 0.0
        if self._points is not points:
            self._points, self._box = points, (points.min(axis=0), points.max(axis=0))
        lo, hi = self._box
        deepest = 0.0
        for g, eq, rb in zip(self.geoms, self.facets, self.rbound):
            p = data.geom_xpos[g]
            if (p + rb < lo).any() or (p - rb > hi).any():  # the geom's bounding sphere misses the points' box
                continue
            near = points[np.sum((points - p) ** 2, axis=1) <= rb**2]
            if not len(near):
                continue
            local = (near - p) @ data.geom_xmat[g].reshape(3, 3)
            depth = -(local @ eq[:, :3].T + eq[:, 3]).max(axis=1)
            deepest = max(deepest, float(depth.max()))
        return deepest
