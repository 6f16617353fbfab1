"""Corpus-level export of the replay-verified episodes (issue 13): a LeRobot v3.0 dataset and a
DP3 zarr store, from the artifacts of the latest run in an output folder.

Per verified episode: ``observation.state`` = the simulated TCP pose + pad opening, ``action`` =
the next commanded TCP target + gripper command (howtransfer/export/frames.py), camera images
re-rendered from the replayed states at each calibrated camera (howtransfer/replay/render.py),
the demo's task text, and the lineage (demo, episode, the candidate chosen per segment, replay
metrics, artifact keys). The export's content key hashes the included artifacts' keys and the
options, so an unchanged export does nothing and a changed corpus gives a new complete dataset.
"""

from __future__ import annotations

import hashlib
import json
import logging
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from howtransfer.errors import ConfigError
from howtransfer.export.frames import ACTION_NAMES, STATE_NAMES, state_action, work_area_box
from howtransfer.export.pointcloud import DepthView, dp3_point_cloud
from howtransfer.replay.render import EpisodeRenderer, RenderCamera, RenderObject
from schemas.replay import OBJECT_POSE_WIDTH, REPLAY_META_KEY
from storage.runs import latest_run
from storage.store import ArtifactStore
from tasks import inputs as I
from tasks.base import StageContext
from tasks.registry import SCHEMAS
from tasks.replay import robot_models_dir

log = logging.getLogger("howtransfer.export")
EXPORT_VERSION = 1  # bump when what an export writes changes for the same inputs
NEEDS = ("calibration", "episodes", "replay")
DP3_IMAGE = (84, 84)  # DP3's image size
DP3_DEPTH_RENDER = (128, 96)  # design: depth rendered per camera for the point cloud (≈12 k points per view)
DP3_CANDIDATES = 4096  # design: points drawn before farthest-point sampling (bounds its cost)


@dataclass(frozen=True)
class Verified:
    """One verified episode of one demo, as read from its artifacts."""

    demo: str
    episode: int
    task: str
    rate_hz: float
    state: np.ndarray
    action: np.ndarray
    tcp_position_m: np.ndarray
    tcp_quat_xyzw: np.ndarray
    opening_m: np.ndarray
    object_poses: np.ndarray  # (T, J, 7)
    objects: tuple[RenderObject, ...]
    cameras: tuple[RenderCamera, ...]
    table_normal: np.ndarray
    table_height_m: float
    lineage: dict
    joints: np.ndarray | None = None  # (T, 7) [rad]: the Panda's IK joints (replay.embodiment=panda), else None


JOINTS_KEY = "observation.joint_positions"  # replay.embodiment=panda: a feature beside observation.state
JOINT_NAMES = [f"panda_joint{i}" for i in range(1, 8)]


@dataclass
class Selection:
    """What the latest run offers: verified episodes per demo, the demos left out and why, and
    the pipeline's counts (demos → segments → trajectories → episodes → verified)."""

    out: str
    keys: dict[str, dict[str, str]] = field(default_factory=dict)  # demo -> stage -> key of what is exported
    left_out: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)


def context(out: ArtifactStore, corpus: Path, demo: str, stages: dict) -> StageContext:
    ups = {s: (stages[s]["key"], SCHEMAS[s]) for s in ("calibration", "contacts", "trajectories", "episodes", "replay")
           if s in stages and stages[s]["status"] in ("computed", "cached")}
    return StageContext(demo, corpus, out, None, ups)


def select(out: str, demos: list[str] | None = None) -> Selection:
    """Read the latest run record and every demo's replay metadata (footers only for the counts)."""
    store = ArtifactStore(out)
    rec = latest_run(store)
    corpus = Path(rec["corpus"])
    sel = Selection(out)
    c = {"demos": 0, "segments": 0, "trajectories": 0, "episodes": 0, "verified": 0}
    for demo, stages in sorted(rec["demos"].items()):
        if demos and demo not in demos:
            continue
        c["demos"] += 1
        missing = [s for s in NEEDS if stages.get(s, {}).get("status") not in ("computed", "cached")]
        if missing:
            e = stages.get(missing[0], {})
            why = (e.get("error") or {}).get("code") or e.get("status") or "not run"
            sel.left_out[demo] = f"{missing[0]} {why}"
            continue
        ctx = context(store, corpus, demo, stages)
        c["segments"] += len(I.contact_segments(ctx))
        tr = ctx.table("trajectories")
        c["trajectories"] += len({(s, m, v) for s, m, v in zip(*(tr.column(k).to_pylist() for k in ("segment", "mode", "variant")))})
        meta = json.loads((ctx.table("replay").schema.metadata or {}).get(REPLAY_META_KEY, b"{}"))
        eps = meta.get("episodes", [])
        c["episodes"] += len(eps)
        ok = [e for e in eps if e.get("verdict") == "verified"]
        c["verified"] += len(ok)
        if not ok:
            note = stages["replay"].get("note") or {}
            reasons = sorted({e.get("reason") for e in eps if e.get("reason")})
            sel.left_out[demo] = note.get("code") or ("no verified episode: " + ", ".join(reasons) if reasons else "no episode")
            continue
        sel.keys[demo] = {s: stages[s]["key"] for s in NEEDS}
    sel.counts = c
    return sel


def content_key(sel: Selection, options: dict) -> str:
    """Hash of the included artifacts' keys and the export options."""
    payload = json.dumps({"version": EXPORT_VERSION, "keys": sel.keys, "options": options}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


def verified_episodes(sel: Selection) -> Iterator[Verified]:
    """Every verified episode of the selected demos, in (demo, episode) order."""
    store = ArtifactStore(sel.out)
    rec = latest_run(store)
    corpus = Path(rec["corpus"])
    for demo in sorted(sel.keys):
        ctx = context(store, corpus, demo, rec["demos"][demo])
        info = ctx.demo_info()
        cams = tuple(RenderCamera(v, c.K, c.T_world_camera, tuple(c.image_size)) for v, c in sorted(ctx.cameras().items()))
        normal, height = I.table_plane(ctx)
        rep = ctx.table("replay").sort_by([("episode", "ascending"), ("step", "ascending")])
        meta = json.loads(rep.schema.metadata[REPLAY_META_KEY])
        commanded = {e.index: e for e in I.episodes(ctx)}
        idx = np.asarray(rep.column("episode").to_numpy(), int)
        pos, quat = I.rows(rep, "position", 3), I.rows(rep, "quat_xyzw", 4)
        opening = np.asarray(rep.column("gripper").to_numpy(), float)
        objs_flat = rep.column("objects").to_pylist()
        # replay.embodiment=panda fills every row's joints; the floating gripper none (older artifacts: no column)
        has_joints = "joints" in rep.column_names and rep.column("joints").null_count == 0 and rep.num_rows > 0
        joints_all = I.rows(rep, "joints", 7) if has_joints else None
        for e in meta["episodes"]:
            if e.get("verdict") != "verified":
                continue
            k = int(e["episode"])
            rows = np.flatnonzero(idx == k)
            cmd = commanded[k]
            n_obj = len(e.get("objects", []))
            poses = np.array([objs_flat[r] for r in rows], float).reshape(len(rows), n_obj, OBJECT_POSE_WIDTH)
            state, action = state_action(pos[rows], quat[rows], opening[rows], cmd.position_m, cmd.quat_xyzw, cmd.gripper_m)
            objects = tuple(RenderObject(o["name"], o["type"], tuple(o["size_m"])) for o in e.get("objects", []))
            lineage = {"demo": demo, "episode": k, "choice": list(map(list, cmd.choice)),
                       "metrics": e.get("metrics", {}), "replay_key": sel.keys[demo]["replay"],
                       "episodes_key": sel.keys[demo]["episodes"], "calibration_key": sel.keys[demo]["calibration"]}
            joints = joints_all[rows] if joints_all is not None else None
            yield Verified(demo, k, info["task"] or "", cmd.rate_hz, state, action, pos[rows], quat[rows], opening[rows],
                           poses, objects, cams, normal, height, lineage, joints)


def make_renderer(cameras: list[RenderCamera], objects, table_normal, table_height_m: float,
                  tcp_position_m: np.ndarray) -> EpisodeRenderer:
    """A renderer of one episode's scene, the table centred under its mean TCP (as in the replay)."""
    return EpisodeRenderer(robot_models_dir(), cameras, list(objects), table_normal, table_height_m,
                           table_center=np.nanmean(tcp_position_m, axis=0))


def _renderer(v: Verified, cameras: list[RenderCamera]) -> EpisodeRenderer:
    return make_renderer(cameras, v.objects, v.table_normal, v.table_height_m, v.tcp_position_m)


def render_images(v: Verified, size: tuple[int, int]) -> dict[str, np.ndarray]:
    """{view: (T, H, W, 3) uint8} of the replayed states at every calibrated camera scaled to size (W, H)."""
    cams = [c.scaled(size) for c in v.cameras]
    out = {c.name: np.zeros((len(v.state), size[1], size[0], 3), np.uint8) for c in cams}
    with _renderer(v, cams) as r:
        for t in range(len(v.state)):
            r.set_state(v.tcp_position_m[t], v.tcp_quat_xyzw[t], v.opening_m[t], v.object_poses[t])
            for c in cams:
                out[c.name][t] = r.render(c.name)
    return out


def dp3_observations(v: Verified) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(point_cloud (T, 1024, 6), img (T, 84, 84, 3) of the first view, depth (T, 84, 84)) of an episode."""
    deep = [c.scaled(DP3_DEPTH_RENDER) for c in v.cameras]
    first = v.cameras[0].scaled(DP3_IMAGE)
    first = RenderCamera(first.name + "_dp3", first.K, first.T_world_camera, first.image_size)
    lo, hi = work_area_box(v.tcp_position_m, v.table_normal, v.table_height_m)
    T = len(v.state)
    pcs = np.zeros((T, 1024, 6), np.float32)
    img = np.zeros((T, *DP3_IMAGE[::-1], 3), np.uint8)
    dep = np.zeros((T, *DP3_IMAGE[::-1]), np.float32)
    with _renderer(v, [*deep, first]) as r:
        for t in range(T):
            r.set_state(v.tcp_position_m[t], v.tcp_quat_xyzw[t], v.opening_m[t], v.object_poses[t])
            views = [DepthView(r.render(c.name, depth=True), r.render(c.name), c.K, c.T_world_camera) for c in deep]
            pcs[t] = dp3_point_cloud(views, lo, hi, 1024, max_candidates=DP3_CANDIDATES, seed=t)
            img[t] = r.render(first.name)
            dep[t] = r.render(first.name, depth=True)
    return pcs, img, dep


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError as exc:
        raise ConfigError("config.bad_size", f"--image-size {text!r}: expected WIDTHxHEIGHT") from exc
    if w < 16 or h < 16:
        raise ConfigError("config.bad_size", f"--image-size {text!r}: at least 16x16")
    return w, h


def summary_line(sel: Selection, what: str) -> str:
    c = sel.counts
    return (f"{c['demos']} demos -> {c['segments']} contact segments -> {c['trajectories']} trajectories -> "
            f"{c['episodes']} episodes -> {c['verified']} verified -> {what}")


def _say(msg: str) -> None:
    """Our message to the terminal's stderr (also after a run pointed fd 2 at its log: make demo)."""
    from flows.output import user_err

    print(msg, file=user_err())


def _result(msg: str) -> None:
    """The export's result, its counts line, to stdout (as convert's summary; issue 15 item 2)."""
    print(msg, file=sys.stdout, flush=True)


def export(fmt: str, out: str, *, dataset: Path | None = None, zarr_path: Path | None = None,
           repo_id: str = "local/howtransfer", demos: list[str] | None = None,
           image_size: tuple[int, int] = (256, 192)) -> int:
    """Write (or find unchanged) the LeRobot dataset or DP3 store of the latest run in ``out``.
    Returns 0 when written or unchanged, 1 when there is no verified episode (nothing written)."""
    import os

    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 (lerobot's encoder): errors only, not its config banner
    from datasets.utils.logging import disable_progress_bar

    from storage.dp3_writer import DP3Episode, existing_dp3_content_key, write_dp3
    from storage.lerobot_writer import EpisodeFrames, LeRobotExport, existing_content_key

    disable_progress_bar()
    import av

    av.logging.set_level(av.logging.ERROR)  # FFmpeg's muxer notes ("Starting second pass…")

    sel = select(out, demos)
    for demo, why in sorted(sel.left_out.items()):
        _say(f"left out {demo}: {why}")
    target = Path(dataset if fmt == "lerobot" else zarr_path)
    if not sel.keys:
        _result(summary_line(sel, f"no {fmt} export: no verified episode, nothing written"))
        return 1
    options = {"format": fmt, "repo_id": repo_id if fmt == "lerobot" else None,
               "image_size": list(image_size) if fmt == "lerobot" else list(DP3_IMAGE)}
    key = content_key(sel, options)
    existing = existing_content_key(target) if fmt == "lerobot" else existing_dp3_content_key(target)
    if existing == key:
        _result(summary_line(sel, f"{fmt} unchanged at {target}"))
        return 0
    eps = list(verified_episodes(sel))
    frames = sum(len(v.state) for v in eps)
    if fmt == "lerobot":
        rates = sorted({round(v.rate_hz, 6) for v in eps})
        if len(rates) != 1:
            raise ConfigError("config.mixed_rates", f"episodes have control rates {rates} Hz; a LeRobot dataset has one "
                                                    "fps: set episodes.control_hz")
        views = sorted({c.name for v in eps for c in v.cameras})
        arm = {v.joints is not None for v in eps}
        if len(arm) != 1:
            raise ConfigError("config.mixed_embodiment", "some verified episodes have Panda joints and some do not: "
                                                         "convert every demo with one replay.embodiment")
        panda = arm == {True}
        with LeRobotExport(target, repo_id, rates[0], STATE_NAMES, ACTION_NAMES, views, image_size,
                           {JOINTS_KEY: JOINT_NAMES} if panda else None, content_key=key,
                           robot_type="franka_panda" if panda else "franka_hand_floating") as w:
            for v in eps:
                w.add_episode(EpisodeFrames(v.state, v.action, render_images(v, image_size), v.task, v.lineage,
                                            {JOINTS_KEY: v.joints} if panda else {}))
        _result(summary_line(sel, f"dataset {len(eps)} episodes, {frames} frames, {target}"))
        return 0
    def dp3_episodes():
        for v in eps:
            pcs, img, dep = dp3_observations(v)
            yield DP3Episode(f"{v.demo}/episode_{v.episode}", pcs, v.state, v.action, img, dep)

    left = write_dp3(target, dp3_episodes(), content_key=key)
    for name in left:
        _say(f"left out {name}: shorter than DP3's 9-step horizon")
    _result(summary_line(sel, f"dp3 {len(eps) - len(left)} episodes, {frames} steps, {target}"))
    return 0
