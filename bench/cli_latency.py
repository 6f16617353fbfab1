"""Whole-process latency of the commands a user waits for (issue 15 item 1).

Times ``howtransfer convert`` of a fully cached corpus (a no-op) and ``howtransfer status``, each
as a fresh process (``python -m flows.cli`` from ``--repo``), as a user meets them: no
``PREFECT_API_URL``, so a convert that starts the flow also starts Prefect's temporary server.
Makes the corpus (``sample-corpus``, 2 demos, 320x240) and the first, cold convert when absent.
Python bytecode is cached as on a user's machine, in ``<work>/pycache`` (PYTHONPYCACHEPREFIX, so
the shared .venv is not written to); ``--no-bytecode`` compiles every module in every process
instead, as with PYTHONDONTWRITEBYTECODE=1 and a venv installed without bytecode.

    .venv/bin/python bench/cli_latency.py [--repo DIR] [--work /tmp/cli_latency] [--runs 5] [--no-bytecode]

Prints per command the median, min and max wall seconds over ``--runs``, the median CPU seconds
(user + sys of the process and what it waited for: what the command costs whatever the machine's
load; on an idle machine the wall time is about this) and the load average.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


ENV: dict[str, str] = {}


CPU: list[float] = []  # CPU seconds of each run, in order


def run(repo: Path, *args: str) -> tuple[float, int]:
    env = {**os.environ, "PYTHONPATH": str(repo), "PREFECT_API_URL": "", **ENV}
    env.setdefault("MUJOCO_GL", "osmesa")
    env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "flows.cli", *args], cwd=repo, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(ru1.ru_utime - ru0.ru_utime + ru1.ru_stime - ru0.ru_stime)
    if r.returncode not in (0, 1):
        sys.exit(f"{' '.join(args)}: exit {r.returncode}\n{r.stderr[-3000:]}")
    return dt, r.returncode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", type=Path, default=REPO, help="the checkout whose code runs (default: this one)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/cli_latency"), help="corpus and output folders")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--no-bytecode", action="store_true", help="no cached bytecode: compile every import")
    a = ap.parse_args()
    corpus, out = a.work / "corpus", a.work / "out"
    if a.no_bytecode:
        ENV["PYTHONDONTWRITEBYTECODE"] = "1"
    else:
        os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
        ENV["PYTHONPYCACHEPREFIX"] = str(a.work / "pycache")
    if not corpus.is_dir():
        run(a.repo, "sample-corpus", str(corpus), "--demos", "2", "--seed", "4242", "--tasks", "pick_place,neg_wave",
            "--size", "320x240", "--workers", "1")
    convert = ["convert", str(corpus), "--out", str(out), "--set", "hands_2d.backend=precomputed", "--quiet"]
    cold, _ = run(a.repo, *convert)
    print(f"first convert (cold or already cached): {cold:.1f} s")
    for name, args in (("convert (no-op, cached)", convert), ("status", ["status", str(out)])):
        times = [run(a.repo, *args)[0] for _ in range(a.runs)]
        cpu = statistics.median(CPU[-a.runs:])
        print(f"{name:26s} median {statistics.median(times):5.2f} s  min {min(times):5.2f}  max {max(times):5.2f}"
              f"  CPU median {cpu:5.2f} s  ({a.runs} runs)")
    print(f"load average: {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores; repo {a.repo}; "
          f"bytecode {'compiled every time' if a.no_bytecode else 'cached'}")


if __name__ == "__main__":
    main()
