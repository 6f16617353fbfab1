"""Cold vs warm conversion of the default corpus: the cache must make a rerun nearly free.

Prints the flow time of a cold convert (empty output folder) and of a warm one (same corpus,
same config), their ratio, and the cold seconds per stage. Both runs share one process, so
Prefect's server start-up is excluded (each record's "seconds" is measured inside the flow).

    MUJOCO_GL=egl .venv/bin/python bench/pipeline_bench.py [--out DIR] [--set stage.param=value ...]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
for k, v in {"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "PREFECT_LOGGING_LEVEL": "WARNING",
             "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "90"}.items():
    os.environ.setdefault(k, v)

from flows.convert import convert, summarize  # noqa: E402
from flows.sample_corpus import default_corpus  # noqa: E402
from schemas.config import build_config  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    corpus = default_corpus(REPO / ".cache" / "corpora")
    out = args.out or Path(tempfile.mkdtemp(prefix="ht-bench-")) / "out"
    config = build_config(overrides=args.overrides)
    cold = convert(corpus, str(out), config=config)
    warm = convert(corpus, str(out), config=config)
    per_stage = defaultdict(float)
    for stages in cold["demos"].values():
        for name, e in stages.items():
            per_stage[name] += e["seconds"]
    n = len(cold["demos"])
    print(f"corpus {corpus} ({n} demos), out {out}")
    print(f"cold: {cold['seconds']:.1f} s  {summarize(cold)}")
    print(f"warm: {warm['seconds']:.2f} s  {summarize(warm)}")
    print(f"warm/cold ratio: {100 * warm['seconds'] / cold['seconds']:.2f} %")
    print("cold seconds per demo by stage (summed over tasks, 2 workers in parallel):")
    for name, s in per_stage.items():
        print(f"  {name:18s} {s / n:7.2f}")


if __name__ == "__main__":
    main()
