"""Pipeline contact benchmark (issue 5): generate a synthetic corpus with seeds no test uses,
convert it through the real stage graph once per Table-1 row with that row's ``--set``,
evaluate, print a markdown table and write it to ``bench/out/contact_table.md``.

    .venv/bin/python bench/contact_bench.py --out /tmp/cbench --demos 44 --seed 9100

Rows: Threshold, ours w/o geometry, ours w/o motion, ours (default corpus: default detector
noise 2.5 px, dropout 0.05) and "ours (2x noise+dropout)" on a second corpus of the same
seeds generated with ``--robust-noise`` / ``--robust-dropout`` (default 5 px, 0.10). Rows
of one corpus share every artifact up to ``scene_geometry``; evidence (which fuses χ with the
ablation switches, issue 16) and contacts rerun per row. Hands come from the corpus's precomputed detections (``hands_2d.backend=precomputed``).
Also reported: negatives without a segment, failure codes, the real handpose3d recording
(when available: must yield no segment) and seconds per demo per stage from the run record.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
import os  # noqa: E402

for _k, _v in {"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "PREFECT_LOGGING_LEVEL": "WARNING",
               "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "240"}.items():  # the server starts slowly on a busy machine
    os.environ.setdefault(_k, _v)

BASE = ["hands_2d.backend=precomputed"]
ROWS = {
    "Threshold": ["contacts.method=threshold"],
    "ours w/o geometry": ["evidence.use_geometry=false"],
    "ours w/o motion": ["evidence.use_motion=false"],
    "ours": [],
}
CONTACT_STAGES = ("hand_cues", "object_proposals", "object_capsule", "scene_geometry", "evidence", "contacts")
COLS = ("F1", "IoU", "Precision", "MoF", "SR(3)", "SR(5)", "SR(10)", "MAE")


def _cell(v, k) -> str:
    if v is None:
        return "-"
    return f"{v:.1f}" if k == "MAE" else f"{v:.3f}"


def markdown(rows: dict[str, dict], extra: dict[str, dict]) -> str:
    head = "| Approach | " + " | ".join(COLS) + " | neg. w/o segment | failed |"
    lines = [head, "|" + "---|" * (len(COLS) + 3)]
    for name, r in rows.items():
        m = r["overall"]
        e = extra[name]
        lines.append(f"| {name} | " + " | ".join(_cell(m.get(k), k) for k in COLS)
                     + f" | {_cell(e['neg'], 'x')} | {e['failed']} |")
    return "\n".join(lines)


def stage_seconds(record: dict) -> dict[str, float]:
    """Mean computed seconds per demo of each contact stage in a run record."""
    out = {}
    for st in CONTACT_STAGES:
        xs = [d[st]["seconds"] for d in record["demos"].values() if st in d and d[st].get("status") == "computed"]
        if xs:
            out[st] = round(statistics.mean(xs), 2)
    return out


def run_corpus(corpus: Path, artifacts: Path, rows: dict[str, list[str]], workers: int) -> tuple[dict, dict, dict]:
    from flows.convert import convert
    from flows.evaluate_contacts import evaluate_contacts
    from schemas.config import build_config

    reports, extra, seconds = {}, {}, {}
    for name, sets in rows.items():
        t0 = time.perf_counter()
        rec = convert(corpus, str(artifacts), config=build_config({}, BASE + sets), until="contacts", workers=workers)
        rep = evaluate_contacts(artifacts, corpus)
        reports[name] = rep
        codes: dict[str, int] = {}
        for c in rep["failed"].values():
            codes[c] = codes.get(c, 0) + 1
        extra[name] = {"neg": rep["negatives"]["no_contact_fraction"], "failed": ", ".join(f"{k}×{v}" for k, v in sorted(codes.items())) or "0"}
        seconds[name] = {"wall_s": round(time.perf_counter() - t0, 1), "per_stage_s": stage_seconds(rec)}
        print(f"[{name}] done in {seconds[name]['wall_s']} s", flush=True)
    return reports, extra, seconds


def real_recording(out: Path, workers: int) -> str:
    """The real two-view handpose3d recording (touches a mat, grasps nothing): segments found."""
    sys.path.insert(0, str(REPO / "tests"))
    try:
        from hands import real_corpus  # tests/hands/real_corpus.py
    except Exception as exc:  # pragma: no cover - optional data
        return f"not run ({exc.__class__.__name__}: {exc})"
    if not real_corpus.HANDPOSE3D.is_dir():
        return "not run (recording not found)"
    from flows.convert import convert
    from schemas.config import build_config
    from schemas.contact import CONTACTS_SCHEMA
    from storage.store import ArtifactStore

    corpus = out / "real_corpus"
    if not (corpus / "handpose3d" / "demo.json").is_file():
        real_corpus.write_demo(corpus)  # MediaPipe hands (the recording has no precomputed detections)
    rec = convert(corpus, str(out / "real_artifacts"), config=build_config({}, []), until="contacts", workers=workers)
    store = ArtifactStore(str(out / "real_artifacts"))
    res = []
    for demo, st in rec["demos"].items():
        c = st.get("contacts", {})
        if c.get("status") in ("computed", "cached"):
            t = store.load(demo, "contacts", c["key"], CONTACTS_SCHEMA).to_pylist()
            res.append(f"{demo}: {sum(r['kind'] == 'contact' for r in t)} segment(s)")
        else:
            err = next((s.get("error") for s in st.values() if s.get("status") == "failed"), None) or {}
            res.append(f"{demo}: no segment ({err.get('code', c.get('status'))})")
    return "; ".join(res)


def main() -> None:
    from flows.sample_corpus import sample_corpus

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="/tmp/contact_bench")
    ap.add_argument("--demos", type=int, default=44)
    ap.add_argument("--seed", type=int, default=9100)  # no test uses 9100+
    ap.add_argument("--robust-noise", type=float, default=5.0)
    ap.add_argument("--robust-dropout", type=float, default=0.10)
    ap.add_argument("--no-robust", action="store_true")
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--table", default=str(REPO / "bench" / "out" / "contact_table.md"))
    a = ap.parse_args()
    out = Path(a.out)
    corpus = out / "corpus"
    if not corpus.exists():
        sample_corpus(corpus, demos=a.demos, seed=a.seed, workers=a.workers)
    reports, extra, seconds = run_corpus(corpus, out / "artifacts", ROWS, a.workers)
    fps_len = []
    for d in sorted(corpus.iterdir()):
        ann = d / "annotations.json"
        if ann.is_file():
            n = len(json.loads(ann.read_text()).get("closure", []))
            fps_len.append(n / 30.0)
    real = "not run yet"

    def write() -> None:  # after every part, so a long run leaves a table behind
        table = markdown(reports, extra)
        ours = seconds["ours"]["per_stage_s"] or seconds["ours w/o geometry"]["per_stage_s"]
        per_stage = {**seconds["Threshold"]["per_stage_s"], **ours}
        text = "\n".join([
            f"Contact benchmark: {a.demos} synthetic demos, seed {a.seed} (sample-corpus, all families cycled), "
            f"precomputed detections; mean demo length {statistics.mean(fps_len):.1f} s." if fps_len else "",
            "", table, "",
            f"Real handpose3d recording: {real}", "",
            "Mean seconds per demo per contact stage (first computation, 2 workers): "
            + ", ".join(f"{k} {v}" for k, v in per_stage.items()),
            "Wall seconds per row: " + ", ".join(f"{k} {v['wall_s']}" for k, v in seconds.items()),
        ])
        print(text, flush=True)
        Path(a.table).parent.mkdir(parents=True, exist_ok=True)
        Path(a.table).write_text(text + "\n")
        (out / "report.json").write_text(json.dumps({"reports": reports, "seconds": seconds, "real": real}, indent=1))

    write()
    if not a.no_real:
        real = real_recording(out, a.workers)
        write()
    if not a.no_robust:
        rc = out / "corpus_robust"
        if not rc.exists():
            sample_corpus(rc, demos=a.demos, seed=a.seed, detector_noise_px=a.robust_noise, dropout=a.robust_dropout, workers=a.workers)
        r2, e2, s2 = run_corpus(rc, out / "artifacts_robust", {"ours": []}, a.workers)
        name = f"ours ({a.robust_noise:g} px noise, {a.robust_dropout:g} dropout)"
        reports[name], extra[name], seconds[name] = r2["ours"], e2["ours"], s2["ours"]
        write()


if __name__ == "__main__":
    import tempfile

    from flows.output import native_stderr_to_log

    # Prefect's temporary server (flows run in-process) logs to fd 2, also while it shuts down
    with native_stderr_to_log(Path(tempfile.gettempdir()) / "howtransfer-contact_bench.log", keep=True):
        main()
