"""Speed of the whole contact localisation per demo (issue 5): convert the default synthetic
corpus with one worker (no other demo competing for the 2 cores) up to ``contacts`` and
print, per demo, the seconds of the six contact stages against the video's length.

    MUJOCO_GL=egl .venv/bin/python bench/contact_speed.py [--out DIR] [--workers 1]

Hands come from the corpus's precomputed detections (the hand backend is not part of
contact localisation). Stage seconds are the run record's (each stage's compute, including
its own frame decoding; store I/O and Prefect overhead excluded).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
for k, v in {"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "PREFECT_LOGGING_LEVEL": "WARNING",
             "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "240"}.items():
    os.environ.setdefault(k, v)

from flows.convert import convert  # noqa: E402
from flows.sample_corpus import default_corpus  # noqa: E402
from schemas.config import build_config  # noqa: E402
from storage.video import probe_video  # noqa: E402

STAGES = ("hand_cues", "object_proposals", "object_capsule", "scene_geometry", "evidence", "contacts")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path)
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args()
    corpus = default_corpus(REPO / ".cache" / "corpora")
    out = a.out or Path(tempfile.mkdtemp(prefix="ht-cspeed-")) / "out"
    rec = convert(corpus, str(out), config=build_config({}, ["hands_2d.backend=precomputed"]), until="contacts", workers=a.workers)
    rows, ratios = [], []
    for demo, st in sorted(rec["demos"].items()):
        meta = json.loads((corpus / demo / "demo.json").read_text())
        fps = float(meta.get("fps", 30.0))
        view = sorted(meta["views"])[0]
        n, _ = probe_video(corpus / demo / meta["views"][view]["video"])
        secs = {s: st[s]["seconds"] for s in STAGES if s in st and st[s].get("status") == "computed"}
        total = sum(secs.values())
        video = n / fps if n else float("nan")
        if n:
            ratios.append(total / video)
        rows.append((demo, video, total, secs))
    print(f"corpus {corpus}, out {out}, workers {a.workers}")
    print(f"{'demo':24s} {'video s':>8s} {'contact s':>9s}  " + " ".join(f"{s[:8]:>8s}" for s in STAGES))
    for demo, video, total, secs in rows:
        print(f"{demo:24s} {video:8.2f} {total:9.2f}  " + " ".join(f"{secs.get(s, float('nan')):8.2f}" for s in STAGES))
    if ratios:
        print(f"contact seconds per video second: median {statistics.median(ratios):.2f}, max {max(ratios):.2f} "
              f"(< 1 is faster than real time)")


if __name__ == "__main__":
    main()
