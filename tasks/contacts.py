"""contacts stage (paper App. B.9): load the stored evidence (its χ is the one decoded), the
hand's speed and height and the carried object's arrival once, call
howtransfer.contact.stages.contacts.run, convert the segments to their table. Zero contact
segments is a result, noted (``contacts.none``, or the upstream root note)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from howtransfer.contact.config import ContactsConfig, EvidenceConfig
from howtransfer.contact.stages.contacts import ContactsInputs, ContactsResult, run
from schemas.contact import CONTACTS_SCHEMA
from tasks import inputs as I
from tasks.base import Stage, StageContext, with_note
from tasks.evidence import empty_with_root_note

NO_SEGMENT = ("contacts.none", "no contact segment found")  # the contacts stage found none (note)


def load_inputs(ctx: StageContext, cfg: ContactsConfig) -> ContactsInputs | None:
    """The inputs the method reads, or None when the evidence is empty (no object bound)."""
    fps = I.fps(ctx)
    if cfg.method == "threshold":
        return ContactsInputs(fps, I.joints_world(ctx), None, False, False, None, None, None)
    ev = I.evidence(ctx)
    if ev is None:
        return None
    ecfg = ctx.upstream_config("evidence", EvidenceConfig)  # the switches the stored χ was fused with
    speed = np.array(ctx.table("hand_cues").sort_by("frame").column("wrist_speed").to_pylist(), float)
    n, height = I.table_plane(ctx)
    wrist, _ = I.wrist_pose(ctx)
    return ContactsInputs(fps, None, ev, ecfg.use_geometry, ecfg.use_motion, speed, wrist @ n - height, I.object_placed(ctx))


def to_table(dec: ContactsResult) -> pa.Table:
    rows = ([("contact", s, e, None) for s, e in dec.contacts] + [("verifier", s, e, None) for s, e in dec.verifier]
            + [("backbone", s, e, None) for s, e in dec.backbone] + [("phase", s, e, lab) for s, e, lab in dec.phases])
    return pa.table({"kind": [r[0] for r in rows], "start": pa.array([r[1] for r in rows], pa.int32()),
                     "end": pa.array([r[2] for r in rows], pa.int32()), "label": pa.array([r[3] for r in rows], pa.string())},
                    schema=CONTACTS_SCHEMA)


def compute(ctx: StageContext) -> pa.Table:
    cfg: ContactsConfig = ctx.config
    inputs = load_inputs(ctx, cfg)
    if inputs is None:  # no object bound upstream: no segment, the root note says why
        return empty_with_root_note(ctx, CONTACTS_SCHEMA)
    dec = run(inputs, cfg)
    tab = to_table(dec)
    if not dec.contacts:  # zero segments is a result; say so (an upstream note, if any, is the root cause)
        note = ctx.upstream_note()
        return with_note(tab, *((note["code"], note["message"]) if note else NO_SEGMENT))
    return tab


def _contacts_reads(section) -> tuple[str, ...]:
    """The threshold baseline reads only the hand: a demo whose object stages failed or are
    empty (contact.no_object) still gets its baseline segments."""
    if section is not None and section.method == "threshold":
        return ("calibration", "wrist_track")
    return CONTACTS.inputs


CONTACTS = Stage("contacts", "7", ("calibration", "wrist_track", "hand_cues", "object_capsule", "evidence"), CONTACTS_SCHEMA,
                 compute, config_section="contacts", reads=_contacts_reads)
