"""Grasp stage (paper §3.3): load the inputs once, call howtransfer.grasp.stage.run, convert
the result to its table. The method is in howtransfer/grasp."""

from __future__ import annotations

import json

import pyarrow as pa

from howtransfer.geometry import se3
from howtransfer.grasp.config import GraspsConfig
from howtransfer.grasp.stage import GraspsInputs, GraspsResult, run
from schemas.grasp import GRASPS_SCHEMA
from tasks import inputs as I
from tasks.base import Stage, StageContext


def load_inputs(ctx: StageContext) -> GraspsInputs:
    return GraspsInputs(I.fps(ctx), I.contact_segments(ctx), I.joints_world(ctx), I.T_world_wrist_seq(ctx))


def to_table(res: GraspsResult) -> pa.Table:
    cols: dict[str, list] = {k: [] for k in GRASPS_SCHEMA.names}
    for seg in res.segments:
        for m, (mode, g) in enumerate(zip(seg.modes, seg.T_world_grasp_seqs)):
            gp, gq = se3.to_pos_quat(g)
            n = len(g)
            cols["segment"] += [seg.segment] * n
            cols["mode"] += [m] * n
            cols["frame"] += list(range(seg.onset, seg.release + 1))
            cols["position"] += gp.tolist()
            cols["quat_xyzw"] += gq.tolist()
            cols["support"] += [mode.support] * n
    tab = pa.table(cols, schema=GRASPS_SCHEMA)
    meta = {"backend": res.backend, "segments": [s.to_json() for s in res.segments]}
    return tab.replace_schema_metadata({**(tab.schema.metadata or {}), b"grasps": json.dumps(meta).encode()})


def compute_grasps(ctx: StageContext) -> pa.Table:
    cfg: GraspsConfig = ctx.config
    return to_table(run(load_inputs(ctx), cfg))


GRASPS = Stage("grasps", "5", ("calibration", "wrist_track", "contacts"), GRASPS_SCHEMA, compute_grasps,
               config_section="grasps")
