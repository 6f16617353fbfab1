"""Trajectory stages (paper §3.3, App. D–E): ``trajectories`` (propagated, LTE-refined and
augmented TCP trajectories per segment and grasp mode) and ``episodes`` (multi-segment robot
plans). Each loads its inputs once (tasks/inputs.py), calls one pure ``run`` in
howtransfer/traj and converts the result to its table."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa

from howtransfer.traj import episodes as E
from howtransfer.traj import trajectories as TR
from howtransfer.traj.config import EpisodesConfig, TrajectoriesConfig
from howtransfer.traj.diagnostics import trajectories_png
from schemas.traj import EPISODES_SCHEMA, TRAJECTORIES_SCHEMA
from storage.store import DIAGNOSTIC_PATH
from tasks import inputs as I
from tasks.base import Stage, StageContext, with_note


def _meta(table: pa.Table, key: bytes, payload: dict) -> pa.Table:
    return table.replace_schema_metadata({**(table.schema.metadata or {}), key: json.dumps(payload).encode()})


def _no_segments_note(ctx: StageContext, table: pa.Table, code: str) -> pa.Table:
    up = ctx.note("contacts")
    why = f" ({up['code']}: {up['message']})" if up else ""
    return with_note(table, code, f"the demo has no contact segment{why}")


# ---- trajectories -----------------------------------------------------------------------------
def load_trajectories_inputs(ctx: StageContext) -> TR.TrajectoriesInputs:
    grasps = I.grasp_tracks(ctx)
    segs = tuple(TR.SegmentGrasps(k, s, e, tuple(grasps.get(k, ()))) for k, (s, e) in enumerate(I.contact_segments(ctx)))
    _, clear = I.point_clouds(ctx)
    normal, height = I.table_plane(ctx)
    return TR.TrajectoriesInputs(segs, I.object_clouds(ctx, ctx.config.object_model), clear, normal, height, I.fps(ctx))


def trajectories_table(res: TR.TrajectoriesResult) -> pa.Table:
    cols: dict[str, list] = {k: [] for k in TRAJECTORIES_SCHEMA.names}
    for c in res.candidates:
        n = len(c.frames)
        cols["segment"] += [c.segment] * n
        cols["mode"] += [c.mode] * n
        cols["variant"] += [c.variant] * n
        cols["kind"] += [c.kind] * n
        cols["frame"] += np.asarray(c.frames).tolist()
        cols["position"] += np.asarray(c.position_m).tolist()
        cols["quat_xyzw"] += np.asarray(c.quat_xyzw).tolist()
        cols["object_width_m"] += [float(c.object_width_m) if np.isfinite(c.object_width_m) else None] * n
    tab = pa.table(cols, schema=TRAJECTORIES_SCHEMA)
    return _meta(tab, b"trajectories", {"segments": [s.to_json() for s in res.segments]})


def compute_trajectories(ctx: StageContext) -> pa.Table:
    cfg: TrajectoriesConfig = ctx.config
    inputs = load_trajectories_inputs(ctx)
    tab = trajectories_table(TR.run(inputs, cfg))
    return tab if inputs.segments else _no_segments_note(ctx, tab, E.NO_SEGMENTS)


# ---- episodes ---------------------------------------------------------------------------------
def load_episodes_inputs(ctx: StageContext) -> E.EpisodesInputs:
    normal, height = I.table_plane(ctx)
    segs = tuple((k, s, e) for k, (s, e) in enumerate(I.contact_segments(ctx)))
    return E.EpisodesInputs(I.fps(ctx), segs, I.trajectory_candidates(ctx), I.T_world_wrist_seq(ctx), normal, height)


def episodes_table(res: E.EpisodesResult) -> pa.Table:
    cols: dict[str, list] = {k: [] for k in EPISODES_SCHEMA.names}
    for ep in res.episodes:
        n = len(ep.phase)
        cols["episode"] += [ep.index] * n
        cols["step"] += list(range(n))
        cols["time_s"] += ep.time_s.tolist()
        cols["phase"] += list(ep.phase)
        cols["segment"] += ep.segment.tolist()
        cols["mode"] += ep.mode.tolist()
        cols["variant"] += ep.variant.tolist()
        cols["position"] += ep.position_m.tolist()
        cols["quat_xyzw"] += ep.quat_xyzw.tolist()
        cols["gripper"] += ep.gripper_m.tolist()
    tab = pa.table(cols, schema=EPISODES_SCHEMA)
    return _meta(tab, b"episodes", {
        "reason": res.reason, "left_out_segments": list(res.left_out),
        "episodes": [{"episode": ep.index, "rate_hz": ep.rate_hz, "steps": len(ep.phase),
                      "duration_s": len(ep.phase) / ep.rate_hz, "clamped_steps": ep.clamped_steps,
                      "choice": [{"segment": s, "mode": m, "variant": v, "kind": k} for s, m, v, k in ep.choice]}
                     for ep in res.episodes]})


def compute_episodes(ctx: StageContext) -> pa.Table:
    cfg: EpisodesConfig = ctx.config
    inputs = load_episodes_inputs(ctx)
    res = E.run(inputs, cfg)
    if cfg.qa_picture and inputs.segments:
        wrist, _ = I.wrist_pose(ctx)
        clouds = [c.points_m for c in I.bound_object_clouds(ctx)] or [I.point_clouds(ctx)[0]]  # points only: no solids fitted for a picture
        png = trajectories_png(wrist, inputs.candidates, res.episodes, np.concatenate(clouds),
                               title=f"{ctx.demo_id}: {len(inputs.segments)} segments, {len(res.episodes)} episodes")
        ctx.store.write_bytes(DIAGNOSTIC_PATH.format(demo=ctx.demo_id, name="trajectories.png"), png)
    tab = episodes_table(res)
    if res.reason == E.NO_SEGMENTS:
        return _no_segments_note(ctx, tab, E.NO_SEGMENTS)
    if res.reason:
        return with_note(tab, res.reason, f"no segment has a trajectory (segments {list(res.left_out)})")
    return tab


TRAJECTORIES = Stage("trajectories", "11", ("calibration", "contacts", "grasps", "scene_geometry"), TRAJECTORIES_SCHEMA,
                     compute_trajectories, config_section="trajectories")
EPISODES = Stage("episodes", "4", ("calibration", "wrist_track", "contacts", "trajectories", "scene_geometry"),
                 EPISODES_SCHEMA, compute_episodes, config_section="episodes")
TRAJECTORY_STAGES = (TRAJECTORIES, EPISODES)
