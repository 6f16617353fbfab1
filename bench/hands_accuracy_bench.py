"""Issue 4 accuracy figures on the default synthetic corpus, through the pipeline.

    MUJOCO_GL=egl .venv/bin/python bench/hands_accuracy_bench.py [--corpus DIR] [--mediapipe]

Uses (or generates once) the default corpus ``.cache/corpora/synth-v<GENERATOR_VERSION>-seed0``
(one demo per task family, seed 0, 640x480, the default simulated detector), runs
``howtransfer convert --until wrist_track`` with ``hands_2d.backend=precomputed`` (the simulated
detector's hands_<view>.parquet) for the stage defaults and for the paper-literal smoother
(root-joint wrist, constant-acceleration model), then ``evaluate hands``, and prints a markdown
table of the overall figures (frames of all demos pooled). ``--mediapipe`` adds the MediaPipe
backend on the rendered videos of the same corpus (needs ``make models``; ~10-20 frames/s).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flows.evaluate_hands import evaluate_hands  # noqa: E402
from flows.sample_corpus import default_corpus  # noqa: E402

CLI = str(REPO / ".venv" / "bin" / "howtransfer")
PAPER_LITERAL = ["wrist_track.wrist_estimate=root_joint", "wrist_track.motion_model=constant_acceleration"]


def run(corpus: Path, out: Path, overrides: list[str]) -> dict:
    cmd = [CLI, "convert", str(corpus), "--out", str(out), "--until", "wrist_track", "--quiet"]
    for o in overrides:
        cmd += ["--set", o]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return evaluate_hands(out, corpus)


def row(label: str, r: dict) -> str:
    o = r["overall"]
    det = ", ".join(f"{v} {x:.3f}" for v, x in sorted(o["detection_rate"].items()))
    p, q, j = o["position_rmse_mm"], o["rotation_median_deg"], o["jitter"]
    return (f"| {label} | {det} | {o['reprojection_median_px']:.2f} | {p['raw']:.2f} / {p['smoothed']:.2f} | "
            f"{q['raw']:.2f} / {q['smoothed']:.2f} | {j['raw']:.2f} / {j['smoothed']:.2f} "
            f"(÷{j['raw'] / j['smoothed']:.1f}) |" + (f" failed: {r['failed']}" if r["failed"] else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", type=Path, help="default: the cached default corpus (generated if absent)")
    ap.add_argument("--out", type=Path, help="artifact folder (default: a temporary one)")
    ap.add_argument("--mediapipe", action="store_true", help="also the MediaPipe backend (slow)")
    args = ap.parse_args()
    corpus = args.corpus or default_corpus(REPO / ".cache" / "corpora")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        base = args.out or Path(tmp)
        rows.append(row("precomputed, stage defaults", run(corpus, base / "pre", ["hands_2d.backend=precomputed"])))
        rows.append(row("precomputed, paper-literal (root joint, const. accel.)",
                        run(corpus, base / "pre_paper", ["hands_2d.backend=precomputed", *PAPER_LITERAL])))
        if args.mediapipe:
            rows.append(row("mediapipe, stage defaults", run(corpus, base / "mp", ["hands_2d.backend=mediapipe"])))
    print(f"corpus {corpus} (Q = 1e-5 I6, R = 1e-2 I6 per frame in all rows)\n")
    print("| run | detection rate per view | reproj. median [px] | position RMSE raw / smoothed [mm] | "
          "rotation median raw / smoothed [deg] | jitter raw / smoothed [mm/frame²] |")
    print("|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
