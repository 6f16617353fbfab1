"""Pipeline contact benchmark (issue 5): generate a synthetic corpus with seeds no test uses,
convert it once per Table-1 row with that row's ``--set``, evaluate, print the table.

    .venv/bin/python bench/contact_bench.py --out /tmp/cbench --demos 44 --seed 9100 [--noise 5 --dropout 0.1]

Needs the wrist_track stage and the contact stages registered in tasks/registry.py, and the
contact sections in schemas/config.PipelineConfig (hand_cues, object_proposals,
object_capsule, scene_geometry, evidence, contacts). Rows share every artifact up to
``evidence``; only the contacts stage reruns per row.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROWS = {
    "Threshold": ["contacts.method=threshold"],
    "ours w/o geometry": ["contacts.use_geometry=false"],
    "ours w/o motion": ["contacts.use_motion=false"],
    "ours": [],
}


def main() -> None:
    from flows.convert import convert
    from flows.evaluate_contacts import evaluate_contacts
    from flows.sample_corpus import sample_corpus
    from howtransfer.evaluation.contacts import format_table
    from schemas.config import build_config

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="/tmp/contact_bench")
    ap.add_argument("--demos", type=int, default=44)
    ap.add_argument("--seed", type=int, default=9100)  # no test uses 9100+
    ap.add_argument("--noise", type=float, default=None)
    ap.add_argument("--dropout", type=float, default=None)
    a = ap.parse_args()
    out = Path(a.out)
    corpus = out / "corpus"
    if not corpus.exists():
        kw = {k: v for k, v in (("detector_noise_px", a.noise), ("dropout", a.dropout)) if v is not None}
        sample_corpus(corpus, demos=a.demos, seed=a.seed, **kw)
    reports = {}
    for name, sets in ROWS.items():
        convert(corpus, str(out / "artifacts"), config=build_config({}, sets), until="contacts")
        reports[name] = evaluate_contacts(out / "artifacts", corpus)
    print(format_table({k: r["overall"] for k, r in reports.items()}))
    for k, r in reports.items():
        print(f"{k}: negatives without contact {r['negatives']['no_contact_fraction']}, failed {len(r['failed'])}")
    (out / "report.json").write_text(json.dumps(reports, indent=1))


if __name__ == "__main__":
    main()
