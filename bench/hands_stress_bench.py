"""Contact F1 with one view occluded (issue 14 item 3): the old hand stages vs the new ones.

    MUJOCO_GL=egl .venv/bin/python bench/hands_stress_bench.py [--out /tmp/hands_stress] [--demos 11]
        [--seed 9300] [--occluder 1.2] [--benchmark]

Generates (once, into --out) a stress corpus: ``sample-corpus --occluder-s 1.2`` (a panel hides the
hand from one view for 1.2 s inside the longest grasp), one demo per task family, seed 9300 (no test
or other bench uses it), and converts it through the real stage graph up to ``contacts`` with the
simulated detector (``hands_2d.backend=precomputed``) twice:

- before: the hand stages as before issue 14 (``wrist_track.single_view=false``, ``min_palm_joints=5``,
  ``gross_keypoint_frac=0``, ``hands_2d.relabel_tracks=false``): the occluded view's gap is interpolated;
- after: the defaults (single-view frames from the visible view's metric hand, etc.).

Prints the contact metrics (flows/evaluate_contacts) of both and the smoothed wrist error in the
occluded windows, over all frames, and in the frames measured in stereo vs by one view.
``--benchmark`` adds the contact benchmark's default corpus (44 demos, seed 9100, as
bench/contact_bench.py, regenerated here with the current generator so that it carries the metric
3D keypoints) for the "ours" and "Threshold" rows before and after.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "bench")]

from contact_bench import COLS, _cell, run_corpus  # noqa: E402

OLD = ["wrist_track.single_view=false", "wrist_track.min_palm_joints=5", "wrist_track.gross_keypoint_frac=0",
       "hands_2d.relabel_tracks=false"]


def _corpus(path: Path, **kw) -> Path:
    from flows.sample_corpus import sample_corpus

    marker = path / ".complete"
    if not marker.exists():
        ids = sample_corpus(path, **kw)
        marker.write_text("\n".join(ids) + "\n")
    return path


def _wrist_errors(artifacts: Path, corpus: Path) -> dict[str, float]:
    """Median smoothed wrist error [mm] in the occluded windows, in all valid frames, and by what measured
    the frame (wrist_track ``source``: stereo, single-view = mono:<view>)."""
    import numpy as np

    from schemas.hands import WRIST_TRACK_SCHEMA
    from storage.runs import latest_run
    from storage.store import ArtifactStore

    rec = latest_run(str(artifacts))
    store = ArtifactStore(str(artifacts))
    win, allv, in_stereo, in_mono = [], [], [], []
    for demo, st in rec["demos"].items():
        w = st.get("wrist_track", {})
        if w.get("status") not in ("computed", "cached"):
            continue
        ann = json.loads((corpus / demo / "annotations.json").read_text())
        t = store.load(demo, "wrist_track", w["key"], WRIST_TRACK_SCHEMA).sort_by("frame").to_pydict()
        pos = np.array([[np.nan] * 3 if p is None else p for p in t["wrist_pos"]])
        gt = np.array(ann["wrist"], float)[:, :3]
        e = 1000 * np.linalg.norm(pos - gt, axis=1)
        ok = np.isfinite(e)
        allv += list(e[ok])
        src = np.array([str(x) for x in t["source"]])
        in_stereo += list(e[ok & (src == "stereo")])
        in_mono += list(e[ok & np.char.startswith(src, "mono:")])
        if "occluder" in ann:
            a, b = ann["occluder"]["frames"]
            win += list(e[a:b + 1][ok[a:b + 1]])
    med = lambda x: float(np.median(x)) if x else float("nan")  # noqa: E731
    return {"occluded window": med(win), "all frames": med(allv), "stereo": med(in_stereo), "single-view": med(in_mono),
            "n single-view": len(in_mono)}


def _table(title: str, reports: dict, wrist: dict) -> str:
    lines = [f"\n{title}", "| row | " + " | ".join(COLS) + " | failed | wrist median [mm]: occluded window / all | stereo / single-view frames (n) |",
             "|" + "---|" * (len(COLS) + 4)]
    for name, rep in reports.items():
        m = rep["overall"]
        w = wrist.get(name, {})
        lines.append(f"| {name} | " + " | ".join(_cell(m.get(k), k) for k in COLS) + f" | {len(rep['failed'])} | "
                     f"{w.get('occluded window', float('nan')):.1f} / {w.get('all frames', float('nan')):.1f} | "
                     f"{w.get('stereo', float('nan')):.1f} / {w.get('single-view', float('nan')):.1f} "
                     f"({w.get('n single-view', 0)}) |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/hands_stress"))
    ap.add_argument("--demos", type=int, default=11)
    ap.add_argument("--seed", type=int, default=9300)
    ap.add_argument("--occluder", type=float, default=1.2)
    ap.add_argument("--benchmark", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    stress = _corpus(a.out / "corpus_stress", demos=a.demos, seed=a.seed, occluder_s=a.occluder, workers=a.workers)
    rows = {"ours, before": OLD, "ours, after": []}
    reports, wrist = {}, {}
    for name, sets in rows.items():
        art = a.out / ("artifacts_stress_" + name.split(", ")[1])
        rep, _, _ = run_corpus(stress, art, {name: sets}, a.workers)
        reports[name] = rep[name]
        wrist[name] = _wrist_errors(art, stress)
    print(_table(f"stress corpus: {a.demos} demos, seed {a.seed}, occluder {a.occluder} s, precomputed hands",
                 reports, wrist), flush=True)
    if a.benchmark:
        bench = _corpus(a.out / "corpus_9100", demos=44, seed=9100, workers=a.workers)
        reports, wrist = {}, {}
        for name, sets in {"Threshold, before": OLD + ["contacts.method=threshold"],
                           "Threshold, after": ["contacts.method=threshold"],
                           "ours, before": OLD, "ours, after": []}.items():
            art = a.out / ("artifacts_9100_" + name.split(", ")[1])
            rep, _, _ = run_corpus(bench, art, {name: sets}, a.workers)
            reports[name] = rep[name]
            wrist[name] = _wrist_errors(art, bench)
        print(_table("contact benchmark corpus: 44 demos, seed 9100, precomputed hands", reports, wrist), flush=True)


if __name__ == "__main__":
    import tempfile

    from flows.output import native_stderr_to_log

    # Prefect's temporary server (flows run in-process) logs to fd 2, also while it shuts down
    with native_stderr_to_log(Path(tempfile.gettempdir()) / "howtransfer-hands_stress_bench.log", keep=True):
        main()
