"""``howtransfer evaluate hands OUT --corpus CORPUS``: detection rate, reprojection error and,
where annotations.json has ``wrist``, trajectory accuracy and jitter of the latest run."""

from __future__ import annotations

from pathlib import Path

from howtransfer.errors import CorpusError
from howtransfer.evaluation.hands import evaluate_hands as _evaluate
from schemas.hands import HANDS_2D_SCHEMA, WRIST_TRACK_SCHEMA
from storage.corpus import read_annotations
from storage.runs import latest_run
from storage.store import ArtifactStore
from tasks.hands import hands_eval_input


def evaluate_hands(out_dir: str | Path, corpus_dir: str | Path) -> dict:
    """{"overall": {...}, "demos": {demo: {...}}, "failed": {demo: code}, "errors": {demo: message},
    "run_id": str}; a malformed annotations.json fails only its demo (``annotations.malformed``)."""
    store = ArtifactStore(str(out_dir))
    run = latest_run(store)
    inputs, failed, errors = {}, {}, {}
    for demo_id, stages in sorted(run.get("demos", {}).items()):
        h, w = stages.get("hands_2d", {}), stages.get("wrist_track", {})
        if not (h.get("key") and w.get("status") in ("computed", "cached")):
            err = next((s.get("error") for s in stages.values() if s.get("status") == "failed"), None)
            failed[demo_id] = (err or {}).get("code", "missing")
            continue
        try:
            ann = read_annotations(corpus_dir, demo_id)
        except CorpusError as exc:
            failed[demo_id], errors[demo_id] = exc.code, str(exc)
            continue
        inputs[demo_id] = hands_eval_input(store.load(demo_id, "hands_2d", h["key"], HANDS_2D_SCHEMA),
                                           store.load(demo_id, "wrist_track", w["key"], WRIST_TRACK_SCHEMA), ann)
    report = _evaluate(inputs)
    report["failed"] = failed
    report["errors"] = errors
    report["run_id"] = run.get("run_id")
    return report
