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
GENERATOR_VERSION = "3"  # 2: cameras frame the hand path, palm never below the table; 3: rig sees the hand (occlusions <= 0.5 s), detector tracks partly occluded hands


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
            yield (
                i,
                self.T_world_hand[i],
                self.keypoints_3d[i],
                {k: v[i] for k, v in self.T_world_objects.items()},
            )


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
    det_rng = np.random.default_rng(ss_det)
    dets = {v: detector.simulate(uv[v], vis[v], sc.cameras[v], cfg, det_rng) for v in sc.cameras}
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


def _visibility(sc, T_wh, kp, tracks, uv) -> dict[str, np.ndarray]:
    """(T, 21) per view: inside the image and not hidden behind an object, the table or the body."""
    vis = {v: detector.in_image(c, uv[v]) for v, c in sc.cameras.items()}
    sm = render.SceneModel(sc)
    for i in range(len(kp)):
        if not any(vis[v][i].any() for v in vis):
            continue
        sm.set_state(T_wh[i], kp[i], {k: v[i] for k, v in tracks.items()})
        for v, c in sc.cameras.items():
            if vis[v][i].any():
                vis[v][i] &= sm.unoccluded(c, kp[i])
    return vis
