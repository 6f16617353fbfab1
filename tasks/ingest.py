"""Stages ``ingest`` (frames index; key = hash of the raw input files) and ``calibration``."""

from __future__ import annotations

import pyarrow as pa

from schemas.ingest import CALIBRATION_SCHEMA, FRAMES_SCHEMA
from storage.corpus import check_media, content_digest, scan_demo
from tasks.base import Stage, StageContext


def _scan(ctx: StageContext):
    return scan_demo(ctx.corpus, ctx.demo_id, min_views=ctx.config.min_views)


def ingest_source(ctx: StageContext) -> str:
    return content_digest(_scan(ctx))


def compute_ingest(ctx: StageContext) -> pa.Table:
    demo = _scan(ctx)
    n = check_media(demo)
    fps = demo.spec.fps
    rows = {"view": [], "frame": [], "time_s": [], "source": [], "depth_source": []}
    for name, v in demo.views.items():
        for i in range(n):
            rows["view"].append(name)
            rows["frame"].append(i)
            rows["time_s"].append(i / fps)
            rows["source"].append(v.frame_files[i] if v.is_folder else v.video)
            rows["depth_source"].append(v.depth_files[i] if v.depth_files else None)
    return pa.table(rows, schema=FRAMES_SCHEMA)


def compute_calibration(ctx: StageContext) -> pa.Table:
    demo = _scan(ctx)
    n = int(ctx.table("ingest").num_rows // len(demo.views))
    spec = demo.spec
    scale = {"m": 1.0, "cm": 0.01, "mm": 0.001}[spec.units]
    rows = []
    for name, v in spec.views.items():
        rows.append({
            "view": name, "K": demo.K[name].reshape(-1).tolist(), "dist": demo.dist[name].tolist(),
            "T_world_camera": demo.T_world_camera[name].reshape(-1).tolist(),
            "width": v.image_size[0], "height": v.image_size[1], "fps": float(spec.fps), "n_frames": n,
            "task": spec.task, "table_normal": list(spec.table.normal) if spec.table else None,
            "table_height": spec.table.height * scale if spec.table else None,
            "has_depth": bool(demo.views[name].depth_files),
            "has_precomputed_hands": demo.views[name].hands_file is not None,
        })
    return pa.Table.from_pylist(rows, schema=CALIBRATION_SCHEMA)


INGEST = Stage("ingest", "1", (), FRAMES_SCHEMA, compute_ingest, config_section="ingest", source=ingest_source)
CALIBRATION = Stage("calibration", "1", ("ingest",), CALIBRATION_SCHEMA, compute_calibration,
                    config_section="ingest")
