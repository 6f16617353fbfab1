"""Grasp stage (paper §3.3): parallel-jaw grasp modes at each contact onset, propagated along
the smoothed wrist trajectory over the segment. Thin: the method is in howtransfer/grasp."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa

from howtransfer.contact.decode import frames
from howtransfer.geometry import se3
from howtransfer.grasp.cluster import grasp_modes, medoid_mode
from howtransfer.grasp.config import GraspsConfig
from howtransfer.grasp.hypotheses import onset_hypotheses
from howtransfer.grasp.propagate import propagate_grasp
from schemas.grasp import GRASPS_SCHEMA
from tasks.base import Stage, StageContext
from tasks.contact import _hand_stream, _wrist_pose


def compute_grasps(ctx: StageContext) -> pa.Table:
    cfg: GraspsConfig = ctx.config
    fps = ctx.demo_info()["fps"]
    c = ctx.table("contacts").to_pydict()
    segs = [(int(s), int(e)) for kind, s, e in zip(c["kind"], c["start"], c["end"]) if kind == "contact"]
    _, joints, _, _ = _hand_stream(ctx)
    pos, quat = _wrist_pose(ctx)
    Tw = se3.from_pos_quat(pos, quat)
    cols: dict[str, list] = {k: [] for k in GRASPS_SCHEMA.names}
    meta = []
    for k, (s, e) in enumerate(sorted(segs)):
        p, q, used = onset_hypotheses(joints, Tw, s, frames(cfg.window_s, fps), frames(cfg.search_s, fps))
        modes = grasp_modes(p, q, cfg.eps_t_m, cfg.eps_r_rad, cfg.min_cluster)[: cfg.max_modes]
        info = {"segment": k, "onset": s, "release": e, "hypotheses": len(p), "frames": used, "modes": [], "reason": "", "medoid": False}
        if not modes and len(p):  # no dense cluster: the most central hypothesis stands for the segment
            modes, info["medoid"] = [medoid_mode(p, q, cfg.eps_t_m, cfg.eps_r_rad)], True
        if not modes:
            info["reason"] = "grasp.no_hand"
        if not np.isfinite(Tw[s : e + 1]).all():  # the wrist track has a gap inside the segment
            modes, info["reason"] = [], "grasp.no_wrist"
        for m, mode in enumerate(modes):
            g = propagate_grasp(Tw, s, e, se3.from_pos_quat(mode.position, mode.quat_xyzw))
            gp, gq = se3.to_pos_quat(g)
            n = len(g)
            cols["segment"] += [k] * n
            cols["mode"] += [m] * n
            cols["frame"] += list(range(s, e + 1))
            cols["position"] += gp.tolist()
            cols["quat_xyzw"] += gq.tolist()
            cols["support"] += [mode.support] * n
            info["modes"].append({"support": mode.support, "position": mode.position.tolist(), "quat_xyzw": mode.quat_xyzw.tolist()})
        meta.append(info)
    tab = pa.table(cols, schema=GRASPS_SCHEMA)
    return tab.replace_schema_metadata({**(tab.schema.metadata or {}), b"grasps": json.dumps({"backend": cfg.backend, "segments": meta}).encode()})


GRASPS = Stage("grasps", "5", ("calibration", "wrist_track", "contacts"), GRASPS_SCHEMA, compute_grasps, config_section="grasps")
