"""``generate_demo``: one synthetic calibrated two-view demo with ground truth (issue 3).

Randomness: ``numpy.random.default_rng`` over ``SeedSequence([seed, index])`` split into
scene, script and detector streams, so a demo depends only on (seed, index, family, config).
Ground truth follows CORPUS_FORMAT.md: contacts [onset, release] inclusive 0-based frames,
per-frame wrist [x, y, z, qx, qy, qz, qw] and 21 keypoints in the world frame [m], objects'
poses, the object held in each contact. Frames are rendered lazily by ``SyntheticDemo.frames``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from howtransfer.geometry.camera import CameraModel
from howtransfer.synth import detector, hand, motion, render, scene, tasks
from howtransfer.synth.config import TASK_FAMILIES, SynthConfig

GRAVITY = 9.81  # [m/s^2]
PALM_KEYPOINTS = (0, 1, 5, 9, 13, 17)  # wrist, thumb CMC, finger MCPs: never below the table top
GENERATOR_VERSION = "4"  # 2: cameras frame the hand path, palm never below the table; 3: rig sees the hand (occlusions <= 0.5 s), detector tracks partly occluded hands; 4: metric 3D hand keypoints in hands_<view>.parquet, occluder option (2D detections, videos unchanged)
# extra random streams (issue 14), seeded apart so the scene, script, camera and 2D detector streams stay as before
_HAND_3D_STREAM, _OCCLUDER_STREAM = 3, 4
OCCLUDER_RGBA = (0.55, 0.45, 0.33, 1.0)  # a cardboard panel
# the occluder's pose outside its window: inside the torso box (render.py), unseen; not far away,
# which would grow the model's extent and with it MuJoCo's near clipping plane (znear is relative)
PARKED_POSE = np.eye(4)
PARKED_POSE[:3, 3] = (0.05, -0.78, 0.05)


@dataclass(frozen=True)
class SyntheticDemo:
    """Arrays of one demo; T frames, world frame, metres. Views are ``cameras``' keys."""

    demo_id: str
    task_family: str
    task: str
    fps: float
    seed: int
    index: int
    config: SynthConfig
    scene: scene.Scene
    T_world_hand: np.ndarray  # (T, 4, 4) hand frame H of hand.py
    kappa: np.ndarray  # (T,) finger closure in [0, 1]
    keypoints_3d: np.ndarray  # (T, 21, 3)
    T_world_wrist: np.ndarray  # (T, 4, 4) wrist frame of CORPUS_FORMAT.md, from the keypoints
    T_world_objects: dict[str, np.ndarray]  # {object_id: (T, 4, 4)}
    contacts: list[list[int]]
    manipulated: list[str]
    free_motion: list[list[int]]  # frames where a released object falls (no contact)
    keypoints_2d_clean: dict[str, np.ndarray]  # {view: (T, 21, 2)} noise-free projections [px]
    visible: dict[str, np.ndarray]  # {view: (T, 21) bool}
    detections: dict[str, detector.Detections] = field(default_factory=dict)
    T_world_occluder: np.ndarray | None = None  # (T, 4, 4) the occluder panel (parked in the torso outside its window)
    occluder: dict | None = None  # {"view": hidden view, "frames": [first, last]} (inclusive)

    @property
    def n_frames(self) -> int:
        return len(self.kappa)

    @property
    def cameras(self) -> dict[str, CameraModel]:
        return self.scene.cameras

    def demo_json(self) -> dict:
        """demo.json content (CORPUS_FORMAT.md); videos named <view>.mp4."""
        views = {
            n: {
                "video": f"{n}.mp4",
                "image_size": list(c.image_size),
                "K": c.K.tolist(),
                "dist": c.dist.tolist(),
                "T_world_camera": c.T_world_camera.tolist(),
            }
            for n, c in self.cameras.items()
        }
        return {
            "fps": self.fps,
            "task": self.task,
            "views": views,
            "units": "m",
            "table": {"normal": [0.0, 0.0, 1.0], "height": 0.0},
        }

    def annotations(self) -> dict:
        """annotations.json content: CORPUS_FORMAT ground truth plus extension keys."""
        return {
            "contacts": self.contacts,
            "hand": "right",
            "manipulated": self.manipulated,
            "wrist": _round(_pose7(self.T_world_wrist)),
            "keypoints_3d": _round(self.keypoints_3d.reshape(self.n_frames, 63)),
            "objects": {k: _round(_pose7(v)) for k, v in self.T_world_objects.items()},
            "task_family": self.task_family,
            "free_motion": self.free_motion,
            "closure": _round(self.kappa, 4),
            "object_kinds": {o.object_id: o.kind for o in self.scene.objects},
            **({"occluder": self.occluder} if self.occluder else {}),
            "generator": {
                "name": "howtransfer.synth",
                "version": GENERATOR_VERSION,
                "seed": self.seed,
                "index": self.index,
            },
        }

    def frames(self) -> Iterator[tuple[int, dict[str, np.ndarray], dict[str, np.ndarray | None]]]:
        """Render lazily: (frame, {view: (H, W, 3) uint8}, {view: (H, W) uint16 mm or None})."""
        with render.SceneRenderer(self.scene) as r:
            yield from render.frames(r, self._states(), self.config.depth)

    def _states(self):
        for i in range(self.n_frames):
            objs = {k: v[i] for k, v in self.T_world_objects.items()}
            if self.T_world_occluder is not None:
                objs["occluder"] = self.T_world_occluder[i]
            yield i, self.T_world_hand[i], self.keypoints_3d[i], objs


def _pose7(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:, :3, 3], Rotation.from_matrix(T[:, :3, :3]).as_quat()], axis=1)


def _round(a: np.ndarray, nd: int = 6) -> list:
    return np.round(np.asarray(a, dtype=float), nd).tolist()


def demo_id_for(index: int, family: str) -> str:
    return f"s{index:04d}_{family}"


def family_for(index: int, tasks_: tuple[str, ...] = TASK_FAMILIES) -> str:
    return tasks_[index % len(tasks_)]


def _object_tracks(sc: scene.Scene, T_wh: np.ndarray, events: list, fps: float):
    """Object poses (T, 4, 4): at rest, rigid with the hand in [onset, release], at rest after
    a place, ballistic after a drop until it lands. Also the fall intervals."""
    n = len(T_wh)
    tracks = {o.object_id: np.tile(o.T_world_object, (n, 1, 1)) for o in sc.objects}
    free = []
    for on, rel, oid, mode in events:
        tr = tracks[oid]
        T_ho = np.linalg.inv(T_wh[on]) @ tr[on]
        tr[on : rel + 1] = T_wh[on : rel + 1] @ T_ho
        tr[rel + 1 :] = tr[rel]
        if mode == "drop":
            prims = sc.object(oid).prims
            v = (tr[rel, :3, 3] - tr[rel - 1, :3, 3]) * fps
            for f in range(rel + 1, n):
                tau = (f - rel) / fps
                T = tr[rel].copy()
                T[:3, 3] += v * tau - np.array([0, 0, 0.5 * GRAVITY * tau**2])
                low = scene.lowest_z(prims, T)
                if low <= 0:
                    T[2, 3] -= low
                    tr[f:] = T
                    free.append([rel + 1, f])
                    break
                tr[f] = T
            else:
                raise ValueError("dropped object does not land within the demo")
    return tracks, free


def _plan(family: str, sc: scene.Scene, cfg: SynthConfig, rng: np.random.Generator):
    ctx = tasks.Ctx(rng, float(rng.uniform(*cfg.speed)), sc.hand_scale)
    s = tasks.build(family, sc, ctx)
    lo, hi = cfg.duration_s
    if s.t > hi:
        s.scale_time(hi / s.t * rng.uniform(0.93, 1.0))
    if s.t < lo:
        s.wait(lo - s.t + rng.uniform(0.0, 0.4))
    n = int(np.floor(s.t * cfg.fps)) + 1
    T_wh, kappa, grasp = motion.realize(s, cfg.fps, n)
    events = []
    for c in s.contacts:
        on, rel = int(np.ceil(c.onset_s * cfg.fps - 1e-9)), int(np.floor(c.release_s * cfg.fps + 1e-9))
        if not 0 < on < rel < n - 1:
            raise ValueError(f"contact frames {on}..{rel} invalid for {n} frames")
        events.append((on, rel, c.object_id, c.mode))
    for (_, r0, _, _), (o1, _, _, _) in zip(events[:-1], events[1:], strict=True):
        if o1 <= r0 + 1:
            raise ValueError("contacts overlap")
    tracks, free = _object_tracks(sc, T_wh, events, cfg.fps)
    for oid, tr in tracks.items():
        prims = sc.object(oid).prims
        if np.any(np.abs(tr[:, :2, 3]) > [0.5, 0.38]):
            raise ValueError(f"object {oid} leaves the table top")
        if min(scene.lowest_z(prims, T) for T in tr) < -1e-6:
            raise ValueError(f"object {oid} enters the table")
    return T_wh, kappa, grasp, events, tracks, free


def generate_demo(
    seed: int, index: int, family: str | None = None, config: SynthConfig | None = None
) -> SyntheticDemo:
    """One demo, deterministic in (seed, index, family, config); frames render lazily.

    family defaults to ``TASK_FAMILIES[index % 11]``. Raises ValueError when no valid script is
    found in ``config.max_attempts`` draws (never seen with the defaults).
    """
    cfg = config or SynthConfig()
    family = family or family_for(index)
    if family not in tasks.FAMILIES:
        raise ValueError(f"unknown task family {family!r}; valid: {', '.join(TASK_FAMILIES)}")
    ss_scene, ss_script, ss_det, ss_cam = np.random.SeedSequence([seed, index]).spawn(4)
    sc = scene.sample_scene(family, np.random.default_rng(ss_scene), cfg)
    cam_rng = np.random.default_rng(ss_cam)
    err = None
    for ss in ss_script.spawn(cfg.max_attempts):
        try:
            T_wh, kappa, grasp, events, tracks, free = _plan(family, sc, cfg, np.random.default_rng(ss))
            kp = hand.keypoints_world(T_wh, kappa, grasp, sc.hand_scale)
            z_palm = kp[:, list(PALM_KEYPOINTS), 2].min()
            if z_palm < cfg.table_clearance_m:
                raise ValueError(f"the palm enters the table (keypoint z {z_palm:.3f} m)")
            for _ in range(cfg.camera_attempts):
                cams = scene.sample_cameras(cam_rng, cfg.image_size, cfg, workspace=_workspace(sc, kp, tracks))
                if cams is None:
                    raise ValueError("no camera pair frames the hand path")
                sc_c = replace(sc, cameras=cams)
                vis = _visibility(sc_c, T_wh, kp, tracks, {v: detector.project_keypoints(c, kp) for v, c in cams.items()})
                if max(_longest_run(v.mean(axis=1) < cfg.min_visible_fraction) for v in vis.values()) <= (
                    cfg.max_occluded_s * cfg.fps
                ):
                    break
            else:
                raise ValueError("no camera pair sees the hand without long occlusions")
            sc = sc_c
            break
        except ValueError as e:  # resample the script; the scene stays
            err = e
    else:
        raise ValueError(f"no valid {family} script for seed {seed} index {index}: {err}")
    uv = {v: detector.project_keypoints(c, kp) for v, c in sc.cameras.items()}
    T_occ, occ_info = None, None
    if cfg.occluder_s > 0:
        occ_rng = np.random.default_rng(np.random.SeedSequence([seed, index, _OCCLUDER_STREAM]))
        sc, T_occ, occ_info = _place_occluder(sc, kp, events, cfg, occ_rng)
        vis = _visibility(sc, T_wh, kp, tracks, uv, T_occ)
    det_rng = np.random.default_rng(ss_det)
    dets = {v: detector.simulate(uv[v], vis[v], sc.cameras[v], cfg, det_rng) for v in sc.cameras}
    if cfg.detector_hand_3d:
        rng3 = np.random.default_rng(np.random.SeedSequence([seed, index, _HAND_3D_STREAM]))
        dets = {v: detector.hand_3d(d, sc.cameras[v], kp, cfg.fps, cfg, rng3) for v, d in dets.items()}
    return SyntheticDemo(
        demo_id=demo_id_for(index, family),
        task_family=family,
        task=tasks.task_text(family, sc),
        fps=cfg.fps,
        seed=seed,
        index=index,
        config=cfg,
        scene=sc,
        T_world_hand=T_wh,
        kappa=kappa,
        keypoints_3d=kp,
        T_world_wrist=hand.wrist_frame(kp),
        T_world_objects=tracks,
        contacts=[[on, rel] for on, rel, _, _ in events],
        manipulated=[oid for _, _, oid, _ in events],
        free_motion=free,
        keypoints_2d_clean=uv,
        visible=vis,
        detections=dets,
        T_world_occluder=T_occ,
        occluder=occ_info,
    )


def _longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of True in a (T,) bool array."""
    best = run = 0
    for m in mask:
        run = run + 1 if m else 0
        best = max(best, run)
    return best


def _workspace(sc: scene.Scene, kp: np.ndarray, tracks: dict[str, np.ndarray]) -> np.ndarray:
    """Points both views must frame: every hand keypoint of the demo and the task objects'
    centres along their tracks (approach, object, place positions and the hand path) [m]."""
    objs = [tracks[o.object_id][:, :3, 3] for o in sc.objects if not o.distractor]
    return np.concatenate([kp.reshape(-1, 3), *objs], axis=0)


def _visibility(sc, T_wh, kp, tracks, uv, T_occluder=None) -> dict[str, np.ndarray]:
    """(T, 21) per view: inside the image and not hidden behind an object, the table, the body
    or the occluder (T_occluder (T, 4, 4), when the scene has one)."""
    vis = {v: detector.in_image(c, uv[v]) for v, c in sc.cameras.items()}
    sm = render.SceneModel(sc)
    for i in range(len(kp)):
        if not any(vis[v][i].any() for v in vis):
            continue
        objs = {k: v[i] for k, v in tracks.items()}
        if T_occluder is not None:
            objs["occluder"] = T_occluder[i]
        sm.set_state(T_wh[i], kp[i], objs)
        for v, c in sc.cameras.items():
            if vis[v][i].any():
                vis[v][i] &= sm.unoccluded(c, kp[i])
    return vis


def _segments_hit_box(c: np.ndarray, points: np.ndarray, T_world_box: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(N,) bool: the segment from c (3,) to each point (N, 3) [m] passes through the box (slab test)."""
    T_bw = np.linalg.inv(T_world_box)
    o = T_bw[:3, :3] @ c + T_bw[:3, 3]
    d = points @ T_bw[:3, :3].T + T_bw[:3, 3] - o
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - o) / d, (half - o) / d
    lo = np.nanmax(np.minimum(t1, t2), axis=1)
    hi = np.nanmin(np.maximum(t1, t2), axis=1)
    return (lo <= hi) & (hi >= 0) & (lo <= 1)


def _place_occluder(sc: scene.Scene, kp: np.ndarray, events: list, cfg: SynthConfig, rng: np.random.Generator):
    """A panel facing one view, between it and the hand, covering the hand's path for
    ``cfg.occluder_s`` inside the longest contact (centred on it when it is shorter; the demo's
    middle without contacts), placed so the other view still sees the hand.
    Returns (scene with extra["occluder"], (T, 4, 4) track, {"view", "frames": [a, b]})."""
    T = len(kp)
    n = int(min(max(2, np.ceil(cfg.occluder_s * cfg.fps)), T - 2))
    on, rel = (0, T - 1)
    if events:
        on, rel = max(((e[0], e[1]) for e in events), key=lambda e: e[1] - e[0])
    if rel - on + 1 >= n:
        a = int(rng.integers(on, rel - n + 2))
    else:
        a = int(np.clip((on + rel) // 2 - n // 2, 0, T - n))
    b = a + n - 1
    names = list(sc.cameras)
    best = None
    for vi in rng.permutation(len(names)):
        view, other = names[vi], names[1 - vi]
        cam = sc.cameras[view]
        pts = kp[a : b + 1].reshape(-1, 3)
        pc = cam.to_camera(pts)
        xn = pc[:, :2] / pc[:, 2:3]
        for frac in (0.5, 0.35, 0.25, 0.15):
            dist = frac * float(pc[:, 2].min())
            lo, hi = xn.min(axis=0), xn.max(axis=0)
            half = np.array([*((hi - lo) / 2 * dist + 0.015), 0.004])
            T_co = np.eye(4)
            T_co[:3, 3] = [*((lo + hi) / 2 * dist), dist]
            T_wo = cam.T_world_camera @ T_co
            blocked = _segments_hit_box(sc.cameras[other].center_world, pts, T_wo, half).reshape(n, 21).mean(axis=1)
            score = float(blocked.max())
            if best is None or score < best[0]:
                best = (score, view, T_wo, half)
            if score == 0.0:
                break
        if best[0] == 0.0:
            break
    _, view, T_wo, half = best
    track = np.tile(PARKED_POSE, (T, 1, 1))
    track[a : b + 1] = T_wo
    extra = {**sc.extra, "occluder": {"half_size": [float(x) for x in half], "rgba": list(OCCLUDER_RGBA)}}
    return replace(sc, extra=extra), track, {"view": view, "frames": [a, b]}
