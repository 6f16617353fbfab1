"""The replay stage (paper §4.3, App. E; issue 12): every episode replayed with the floating Panda
gripper in MuJoCo and verified (``replay.embodiment=panda``: and the Panda arm's reach checked). Loads its inputs once (tasks/inputs.py), calls the pure
howtransfer.replay.replay.run and converts the result to its table (schemas/replay.py).

The robot models come from ``<repo>/.cache/models/robosuite`` (`make env`); when they are
missing the stage fails with ``backend.model_missing``. A demo without episodes publishes an
empty table carrying the episodes artifact's note (``episodes.no_segments`` …)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa

from howtransfer.replay import replay as RP
from howtransfer.replay.config import ReplayConfig
from howtransfer.traj.episodes import NO_SEGMENTS
from schemas.replay import OBJECT_POSE_WIDTH, REPLAY_META_KEY, REPLAY_SCHEMA
from tasks import inputs as I
from tasks.base import Stage, StageContext, with_note

REPO = Path(__file__).resolve().parents[1]
ROBOT_MODELS_DIR = (".cache", "models", "robosuite")  # relative to the repository root (scripts/fetch_robot_models.py)
MANIFEST = "MANIFEST.sha256"  # the installed model files' checksums, written by scripts/fetch_robot_models.py


def robot_models_dir() -> Path:
    """``<repo>/.cache/models/robosuite`` (`make env`)."""
    return REPO.joinpath(*ROBOT_MODELS_DIR)


def replay_backend(config: ReplayConfig) -> tuple[str, str]:
    """(backend name, model checksum) for the artifact key: MuJoCo's version (the physics) and the
    checksum of the installed robot models' manifest ("missing" when not installed)."""
    manifest = robot_models_dir() / MANIFEST
    digest = hashlib.sha256(manifest.read_bytes()).hexdigest() if manifest.is_file() else "missing"
    return f"mujoco-{mujoco.__version__}", digest


def augmentation_offsets(candidates) -> dict:
    """{(segment, mode, variant): (frames, offset (n, 3) [m])} of every augmented trajectory: its
    TCP minus the refined (else base) trajectory of the same mode at the same frames."""
    by = {(c.segment, c.mode, c.variant): c for c in candidates}
    out = {}
    for c in candidates:
        if c.kind != "augmented":
            continue
        ref = by.get((c.segment, c.mode, 1)) or by.get((c.segment, c.mode, 0))
        if ref is None:
            continue
        common, ia, ib = np.intersect1d(np.asarray(c.frames), np.asarray(ref.frames), return_indices=True)
        out[(c.segment, c.mode, c.variant)] = (common, np.asarray(c.position_m)[ia] - np.asarray(ref.position_m)[ib])
    return out


def load_replay_inputs(ctx: StageContext) -> RP.ReplayInputs:
    normal, height = I.table_plane(ctx)
    segs = tuple((k, s, e) for k, (s, e) in enumerate(I.contact_segments(ctx)))
    _, clearance = I.point_clouds(ctx)
    return RP.ReplayInputs(I.episodes(ctx), I.fps(ctx), segs, I.T_world_wrist_seq(ctx), I.bound_object_clouds(ctx),
                           clearance, normal, height, robot_models_dir(),
                           augmentation_offsets(I.trajectory_candidates(ctx)))


def _json(x):
    """Metrics for JSON: NaN / inf -> null, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {k: _json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _fsl(values: np.ndarray, width: int, present: np.ndarray | None = None) -> pa.Array:
    flat = pa.array(np.asarray(values, np.float64).reshape(-1), pa.float64())
    mask = None if present is None else pa.array(~np.asarray(present, bool))
    return pa.FixedSizeListArray.from_arrays(flat, width, mask=mask)


def replay_table(res: RP.ReplayResult) -> pa.Table:
    parts = []
    for ep in res.episodes:
        n, J = len(ep.phase), len(ep.objects)
        has = ep.object_index >= 0
        rows = np.arange(n)
        own_p, own_q = np.zeros((n, 3)), np.zeros((n, 4))
        own_p[has] = ep.object_position_m[rows[has], ep.object_index[has]]
        own_q[has] = ep.object_quat_xyzw[rows[has], ep.object_index[has]]
        flat = np.concatenate([ep.object_position_m, ep.object_quat_xyzw], axis=2).reshape(n, J * OBJECT_POSE_WIDTH)
        parts.append(pa.table({
            "episode": pa.array(np.full(n, ep.index), pa.int32()), "step": pa.array(rows, pa.int32()),
            "time_s": pa.array(ep.time_s, pa.float64()), "phase": pa.array(list(ep.phase), pa.string()),
            "segment": pa.array(ep.segment, pa.int32()), "position": _fsl(ep.tcp_position_m, 3),
            "quat_xyzw": _fsl(ep.tcp_quat_xyzw, 4), "gripper": pa.array(ep.opening_m, pa.float64()),
            "object": pa.array(ep.object_index, pa.int32()), "object_position": _fsl(own_p, 3, has),
            "object_quat_xyzw": _fsl(own_q, 4, has),
            "objects": pa.ListArray.from_arrays(pa.array(np.arange(n + 1) * J * OBJECT_POSE_WIDTH, pa.int32()),
                                                pa.array(flat.reshape(-1), pa.float64())),
            "pads_on_object": pa.array(ep.pads_on_object, pa.bool_()),
            "gripper_on_table": pa.array(ep.gripper_on_table, pa.bool_()),
            "joints": (_fsl(ep.joints, 7) if ep.joints is not None else
                       pa.nulls(n, pa.list_(pa.float64(), 7))),
        }, schema=REPLAY_SCHEMA))
    tab = pa.concat_tables(parts) if parts else REPLAY_SCHEMA.empty_table()
    meta = {
        "episodes": [{"episode": ep.index, "verdict": ep.verdict, "reason": ep.reason, "step": ep.step,
                      "time_s": float(ep.time_s[ep.step]) if ep.step >= 0 else None, "message": ep.message,
                      "failures": [f.to_json() for f in ep.failures], "metrics": ep.metrics,
                      "segments": list(ep.segments), "objects": [o.to_json() for o in ep.objects],
                      "steps": len(ep.phase), "simulated_s": float(ep.time_s[-1]) if len(ep.time_s) else 0.0}
                     for ep in res.episodes],
        "table": {"normal": res.table_normal.tolist(), "height_m": res.table_height_m},
        "gripper": res.gripper,
    }
    return tab.replace_schema_metadata({**(REPLAY_SCHEMA.metadata or {}),
                                        REPLAY_META_KEY: json.dumps(_json(meta), allow_nan=False).encode()})


def compute_replay(ctx: StageContext) -> pa.Table:
    cfg: ReplayConfig = ctx.config
    inputs = load_replay_inputs(ctx)
    tab = replay_table(RP.run(inputs, cfg))
    if inputs.episodes:
        return tab
    up = ctx.note("episodes")
    if up:
        return with_note(tab, up["code"], up["message"])
    return with_note(tab, NO_SEGMENTS, "the episodes artifact has no episode")


REPLAY = Stage("replay", "6", ("calibration", "wrist_track", "contacts", "scene_geometry", "trajectories", "episodes"), REPLAY_SCHEMA,
               compute_replay, config_section="replay", backend=replay_backend)
REPLAY_STAGES = (REPLAY,)
