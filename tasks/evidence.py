"""evidence stage (paper App. B.3, B.7, B.8): load cues, object track and scene geometry once,
call howtransfer.contact.stages.evidence.run, convert the evidence (χ as decoded) to its
table. An empty capsule (no object bound) gives an empty table with the root note."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from howtransfer.contact.config import EvidenceConfig
from howtransfer.contact.stages.evidence import EvidenceInputs, EvidenceResult, run
from schemas.contact import EVIDENCE_FIELDS, EVIDENCE_SCHEMA
from tasks import inputs as I
from tasks.base import Stage, StageContext, with_note
from tasks.object_capsule import NO_OBJECT


def load_inputs(ctx: StageContext) -> EvidenceInputs | None:
    """The inputs, or None when object_capsule bound no object."""
    track = I.object_track(ctx)
    if track is None:
        return None
    g = ctx.table("scene_geometry")
    geo = g.filter(pc.equal(g.column("kind"), "frame")).sort_by("frame").to_pydict()
    return EvidenceInputs(I.fps(ctx), ctx.cameras(), I.joints_world(ctx), I.hand_cues(ctx), track,
                          np.array(geo["delta"], float), np.array(geo["z_motion"], float))


def to_table(ev: EvidenceResult) -> pa.Table:
    T = len(ev.chi)
    return pa.table({"frame": pa.array(np.arange(T), pa.int32()), **{k: np.asarray(getattr(ev, k), float) for k in EVIDENCE_FIELDS}},
                    schema=EVIDENCE_SCHEMA)


def empty_with_root_note(ctx: StageContext, schema: pa.Schema) -> pa.Table:
    """A zero-row artifact downstream of an empty capsule, carrying the root note."""
    note = ctx.upstream_note() or {"code": NO_OBJECT, "message": "the object capsule is empty"}
    return with_note(schema.empty_table(), note["code"], note["message"])


def compute(ctx: StageContext) -> pa.Table:
    cfg: EvidenceConfig = ctx.config
    inputs = load_inputs(ctx)
    if inputs is None:
        return empty_with_root_note(ctx, EVIDENCE_SCHEMA)
    return to_table(run(inputs, cfg))


EVIDENCE = Stage("evidence", "4", ("calibration", "wrist_track", "hand_cues", "object_capsule", "scene_geometry"),
                 EVIDENCE_SCHEMA, compute, config_section="evidence")
