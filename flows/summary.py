"""What a run record says beyond stage statuses: the demos without contact segments, by reason.

A demo without segments is a result, not a failure (exit code 0): its contacts stage succeeded
with a note — ``contact.no_object`` (nothing was bound: a hand that waves, hovers or closes in
the air; object_capsule's note, carried down) or ``contacts.none`` (an object was bound, no
segment decoded). Plain dicts only (no Prefect import), so ``status --json`` stays fast.
"""

from __future__ import annotations

from typing import Any

SEGMENT_STAGE = "contacts"
_OK = ("computed", "cached")
STATUSES = ("computed", "cached", "failed", "blocked")


def summarize(record: dict[str, Any]) -> dict[str, int]:
    """How many (demo, stage) entries of a run record have each status."""
    counts = dict.fromkeys(STATUSES, 0)
    for stages in record["demos"].values():
        for e in stages.values():
            counts[e["status"]] += 1
    return counts


def repaired(record: dict[str, Any]) -> list[dict[str, Any]]:
    """Every damaged artifact the run quarantined and recomputed: {"demo", "stage", "code", "quarantined"}."""
    return [{"demo": d, **r} for d, st in record["demos"].items() for e in st.values() for r in e.get("repaired") or []]


def demo_failed(stages: dict[str, Any]) -> bool:
    """A stage failed or was blocked; a note (e.g. contact.no_object) is a result, not a failure."""
    return any(e["status"] in ("failed", "blocked") for e in stages.values())


def demo_note(stages: dict[str, Any]) -> dict[str, str] | None:
    """Why a demo has no contact segment: the contacts stage's note, or (in a run that stopped
    before contacts) the last note upstream of it; None when it has segments, or did not get
    that far. Entries of run records from before notes existed have no "note" (None)."""
    if SEGMENT_STAGE in stages:
        e = stages[SEGMENT_STAGE]
        return e.get("note") if e["status"] in _OK else None
    return next((e["note"] for e in reversed(list(stages.values())) if e.get("note")), None)


def without_segments(record: dict[str, Any]) -> dict[str, Any]:
    """{"count": n, "by_reason": {code: n}, "demos": {demo: code}} over the run's demos."""
    demos = {d: n["code"] for d, st in record["demos"].items() if (n := demo_note(st))}
    by_reason: dict[str, int] = {}
    for code in demos.values():
        by_reason[code] = by_reason.get(code, 0) + 1
    return {"count": len(demos), "by_reason": dict(sorted(by_reason.items())), "demos": demos}


def without_segments_line(record: dict[str, Any]) -> str:
    """E.g. "demos without contact segments: 3 (contact.no_object 2, contacts.none 1)"."""
    w = without_segments(record)
    reasons = ", ".join(f"{code} {n}" for code, n in w["by_reason"].items())
    return f"demos without contact segments: {w['count']}" + (f" ({reasons})" if reasons else "")
