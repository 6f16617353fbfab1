"""object_proposals stage (paper App. B.4): load frames, cameras, hand and active ranges once,
call howtransfer.contact.stages.object_proposals.run, convert the proposals to their table."""

from __future__ import annotations

import pyarrow as pa

from howtransfer.contact.config import ObjectProposalsConfig
from howtransfer.contact.proposals import background_indices, seed_frames
from howtransfer.contact.stages.object_proposals import ObjectProposalsInputs, ObjectProposalsResult, run
from schemas.contact import OBJECT_PROPOSALS_SCHEMA
from tasks import inputs as I
from tasks.base import Stage, StageContext


def load_inputs(ctx: StageContext, cfg: ObjectProposalsConfig) -> ObjectProposalsInputs:
    normal, height = I.table_plane_calibrated(ctx)
    ranges = tuple(I.hand_cues(ctx).active_ranges)
    n = int(ctx.demo_info()["n_frames"])
    used = set(background_indices(n, cfg.background_frames)) | set(seed_frames(ranges, n, cfg.seed_frames))
    return ObjectProposalsInputs(ctx.cameras(), I.joints_world(ctx), I.frames_small(ctx, cfg.scale, used), normal, height,
                                 ranges, I.known_view_models(ctx, cfg))


def to_table(res: ObjectProposalsResult) -> pa.Table:
    rows = [p for v in sorted(res.proposals) for p in res.proposals[v]]
    return pa.table({
        "view": [p.view for p in rows], "index": pa.array([p.index for p in rows], pa.int32()),
        "kind": [p.kind for p in rows], "frame": pa.array([p.frame for p in rows], pa.int32()),
        "mask_rle": pa.array([p.mask_rle for p in rows], pa.list_(pa.int32())),
        "mask_h": pa.array([p.mask_shape[0] for p in rows], pa.int32()),
        "mask_w": pa.array([p.mask_shape[1] for p in rows], pa.int32()),
        "box": pa.array([list(p.box) for p in rows], pa.list_(pa.float64(), 4)),
        "centroid_px": pa.array([list(p.centroid_px) for p in rows], pa.list_(pa.float64(), 2)),
        "area_px": [p.area_px for p in rows], "solidity": [p.solidity for p in rows],
        "actor_overlap": [p.actor_overlap for p in rows], "change": [p.change for p in rows]},
        schema=OBJECT_PROPOSALS_SCHEMA)


def compute(ctx: StageContext) -> pa.Table:
    cfg: ObjectProposalsConfig = ctx.config
    if cfg.backend == "sam":
        from howtransfer.contact.sam_backend import check_available

        check_available(cfg)
    res = run(load_inputs(ctx, cfg), cfg)
    I.keep_view_models(ctx, cfg, res.view_models)  # object_capsule of this demo builds the same ones
    return to_table(res)


def _sam_backend(section) -> tuple[str, str]:
    if section.backend == "sam":
        return "sam", str(section.sam_checkpoint)
    return "classical", ""


OBJECT_PROPOSALS = Stage("object_proposals", "3", ("ingest", "calibration", "wrist_track", "hand_cues"),
                         OBJECT_PROPOSALS_SCHEMA, compute, config_section="object_proposals", backend=_sam_backend)
