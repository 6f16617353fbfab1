"""hand_cues stage (paper App. B.1): load the hand once, call
howtransfer.contact.stages.hand_cues.run, convert the cues to their table."""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from howtransfer.contact.config import HandCuesConfig
from howtransfer.contact.decode import intervals_to_mask
from howtransfer.contact.stages.hand_cues import HandCuesInputs, HandCuesResult, run
from schemas.contact import HAND_CUES_SCHEMA
from tasks import inputs as I
from tasks.base import Stage, StageContext


def load_inputs(ctx: StageContext) -> HandCuesInputs:
    valid, joints, art, wrist = I.hand_stream(ctx)
    return HandCuesInputs(I.fps(ctx), valid, joints, art, wrist)


def to_table(c: HandCuesResult) -> pa.Table:
    T = len(c.valid)
    return pa.table({
        "frame": pa.array(np.arange(T), pa.int32()), "closure": c.closure,
        "closure_raw": pa.array([None if not np.isfinite(x) else float(x) for x in c.closure_raw], pa.float64()),
        "visibility": c.visibility, "valid": c.valid, "wrist_speed": c.wrist_speed, "activity": c.activity,
        "active": intervals_to_mask(c.active_ranges, T), "closure_enabled": np.full(T, c.closure_enabled)},
        schema=HAND_CUES_SCHEMA)


def compute(ctx: StageContext) -> pa.Table:
    cfg: HandCuesConfig = ctx.config
    return to_table(run(load_inputs(ctx), cfg))


HAND_CUES = Stage("hand_cues", "6", ("calibration", "wrist_track"), HAND_CUES_SCHEMA, compute, config_section="hand_cues")
