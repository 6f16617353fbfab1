"""``howtransfer evaluate hands OUT --corpus CORPUS``: detection rate, reprojection error and,
where annotations.json has ``wrist``, trajectory accuracy and jitter of the latest run."""

from __future__ import annotations

import json
from pathlib import Path

from howtransfer.evaluation.hands import evaluate_hands as _evaluate
from schemas.hands import HANDS_2D_SCHEMA, WRIST_TRACK_SCHEMA
from storage.runs import latest_run
from storage.store import ArtifactStore
from tasks.hands import hands_eval_input


def evaluate_hands(out_dir: str | Path, corpus_dir: str | Path) -> dict:
    """{"overall": {...}, "demos": {demo: {...}}, "failed": {demo: code}, "run_id": str}."""
    store = ArtifactStore(str(out_dir))
    run = latest_run(store)
    inputs, failed = {}, {}
    for demo_id, stages in sorted(run.get("demos", {}).items()):
        h, w = stages.get("hands_2d", {}), stages.get("wrist_track", {})
        if not (h.get("key") and w.get("status") in ("computed", "cached")):
            err = next((s.get("error") for s in stages.values() if s.get("status") == "failed"), None)
            failed[demo_id] = (err or {}).get("code", "missing")
            continue
        ann_path = Path(corpus_dir) / demo_id / "annotations.json"
        ann = json.loads(ann_path.read_text(encoding="utf-8")) if ann_path.is_file() else None
        inputs[demo_id] = hands_eval_input(store.load(demo_id, "hands_2d", h["key"], HANDS_2D_SCHEMA),
                                           store.load(demo_id, "wrist_track", w["key"], WRIST_TRACK_SCHEMA), ann)
    report = _evaluate(inputs)
    report["failed"] = failed
    report["run_id"] = run.get("run_id")
    return report
