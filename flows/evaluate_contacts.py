"""``howtransfer evaluate contacts OUT --corpus CORPUS``: App. H metrics of the latest run's
contact segments against the corpus annotations (annotations are read here only).

A demo whose contacts stage failed (e.g. ``contact.no_object``) is scored as predicting no
segment and listed with its reason code under "failed". A demo whose annotations.json is
malformed is not scored: "failed" says ``annotations.malformed``, "errors" names the file.
"""

from __future__ import annotations

from pathlib import Path

from howtransfer.errors import CorpusError
from howtransfer.evaluation.contacts import evaluate
from schemas.contact import CONTACTS_SCHEMA, EVIDENCE_SCHEMA
from storage.corpus import read_annotations
from storage.runs import latest_run
from storage.store import ArtifactStore


def _n_frames(ann: dict) -> int | None:
    for k in ("closure", "wrist", "keypoints_3d"):
        if isinstance(ann.get(k), list) and ann[k]:
            return len(ann[k])
    return None


def evaluate_contacts(out_dir: str | Path, corpus_dir: str | Path, plots_dir: str | Path | None = None) -> dict:
    """Report dict (see ``howtransfer.evaluation.contacts.evaluate``) plus "failed", "errors" and "run_id"."""
    store = ArtifactStore(str(out_dir))
    run = latest_run(store)
    demos, failed, errors = {}, {}, {}
    for demo_id, stages in sorted(run.get("demos", {}).items()):
        try:
            ann = read_annotations(corpus_dir, demo_id)
        except CorpusError as exc:  # only this demo goes unscored
            failed[demo_id], errors[demo_id] = exc.code, str(exc)
            continue
        if ann is None:
            continue
        rec = stages.get("contacts", {})
        pred = []
        if rec.get("status") in ("computed", "cached") and rec.get("key"):
            t = store.load(demo_id, "contacts", rec["key"], CONTACTS_SCHEMA).to_pylist()
            pred = [[r["start"], r["end"]] for r in t if r["kind"] == "contact"]
        else:
            # the root cause (e.g. object_capsule's contact.no_object), not the contacts stage's "upstream.failed"
            err = next((s.get("error") for s in stages.values() if s.get("status") == "failed"), None) or rec.get("error")
            failed[demo_id] = (err or {}).get("code", rec.get("status", "missing"))
        demos[demo_id] = {"predicted": pred, "ground_truth": ann.get("contacts", []), "n_frames": _n_frames(ann),
                          "task_family": ann.get("task_family", "unknown")}
        ev = stages.get("evidence", {})
        if plots_dir is not None and ev.get("status") in ("computed", "cached"):
            from howtransfer.contact.diagnostics import diagnostic_png

            e = store.load(demo_id, "evidence", ev["key"], EVIDENCE_SCHEMA).to_pydict()
            Path(plots_dir).mkdir(parents=True, exist_ok=True)
            (Path(plots_dir) / f"{demo_id}.png").write_bytes(
                diagnostic_png(e, pred, demos[demo_id]["ground_truth"], title=demo_id))
    report = evaluate(demos)
    report["failed"] = failed
    report["errors"] = errors
    report["run_id"] = run.get("run_id")
    return report
