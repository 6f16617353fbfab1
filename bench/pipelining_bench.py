"""Per-demo pipelining (issue 15 item 7): wall time and memory of a cold convert, whole process tree.

Runs ``howtransfer convert CORPUS --out FRESH --set hands_2d.backend=precomputed --until UNTIL``
as a user does (a fresh ``python -m flows.cli`` process, no ``PREFECT_API_URL``: Prefect's
temporary server is part of the tree) from ``--repo`` (default: this checkout; point it at a
checkout of the wave-per-stage commit for "before"), and samples every 0.25 s with psutil:

- CPU seconds (user + sys) of the CLI and the processes it waited for (its Prefect server),
  less sensitive than wall time to other jobs on the machine;
- peak RSS of the whole process tree and of the CLI process alone [MB];
- when the first demo had every stage finished, from the run record the run rewrites as stages
  finish (at most every 1 s) [s after start];
- the CLI process's RSS when 25 / 50 / 75 / 100 % of the demos had finished (flat = memory does
  not grow with the demos done);
- with ``--runner process`` or ``dask`` (a local cluster the CLI starts), the same for the worker
  processes that run the stages (the CLI's children started by multiprocessing's spawn): the
  largest worker's RSS at 25 / 50 / 75 / 100 %, the sum over workers there, and each worker's peak.

Usage: ``.venv/bin/python bench/pipelining_bench.py [--corpus DIR] [--repo DIR] [--until STAGE]
[--runner thread|process|dask]``.
Without ``--corpus`` it uses /tmp/contact_bench/corpus when present, else renders
``sample-corpus --demos 40 --seed 9100`` into .cache/corpora/pipelining-40-9100 once.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]


def _corpus(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    if Path("/tmp/contact_bench/corpus").is_dir():
        return Path("/tmp/contact_bench/corpus")
    dest = REPO / ".cache/corpora/pipelining-40-9100"
    if not dest.is_dir():
        subprocess.run([sys.executable, "-m", "flows.cli", "sample-corpus", str(dest), "--demos", "40", "--seed", "9100"],
                       cwd=REPO, check=True, env={**os.environ, "PYTHONPATH": str(REPO)})
    return dest


def _tree_rss(p: psutil.Process) -> tuple[int, int]:
    """(RSS of p and all its descendants, RSS of p) in bytes; processes that just ended count 0."""
    try:
        own = p.memory_info().rss
        kids = p.children(recursive=True)
    except psutil.Error:
        return 0, 0
    total = own
    for k in kids:
        try:
            total += k.memory_info().rss
        except psutil.Error:
            pass
    return total, own


def _workers(p: psutil.Process) -> dict[int, int]:
    """{pid: RSS} of the descendants multiprocessing spawned (process-pool or dask workers), not
    its resource tracker or Prefect's server."""
    found = {}
    try:
        kids = p.children(recursive=True)
    except psutil.Error:
        return found
    for k in kids:
        try:
            if any("spawn_main" in part for part in k.cmdline()):
                found[k.pid] = k.memory_info().rss
        except psutil.Error:
            pass
    return found


def _demos_done(out: Path, n_stages: int | None) -> tuple[int, int | None]:
    """(demos with every stage finished in the newest run record, that record's stage count)."""
    runs = sorted((out / "runs").glob("*.json")) if (out / "runs").is_dir() else []
    if not runs:
        return 0, n_stages
    try:
        rec = json.loads(runs[-1].read_text())
    except (OSError, json.JSONDecodeError):  # being replaced
        return -1, n_stages
    n = len(rec.get("stages", [])) or n_stages
    return sum(1 for st in rec.get("demos", {}).values() if n and len(st) == n), n


def run(corpus: Path, repo: Path, until: str, workers: int, extra: list[str], runner: str = "thread") -> dict:
    out = Path(tempfile.mkdtemp(prefix="pipelining-bench-"))
    n_demos = sum(1 for p in corpus.iterdir() if p.is_dir() and not p.name.startswith("."))
    env = {k: v for k, v in os.environ.items() if k != "PREFECT_API_URL"}
    env.update(PYTHONPATH=str(repo), MUJOCO_GL=env.get("MUJOCO_GL", "egl"),
               PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS="300")  # a loaded machine starts it slowly
    cmd = [sys.executable, "-m", "flows.cli", "convert", str(corpus), "--out", str(out), "--quiet",
           "--workers", str(workers), "--set", "hands_2d.backend=precomputed", "--until", until, "--runner", runner, *extra]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=repo, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ps = psutil.Process(proc.pid)
    peak_tree = peak_own = 0
    first_done = None
    rss_at: dict[int, float] = {}  # quartile -> CLI RSS [MB] when that share of demos had finished
    n_stages = None
    worker_peak: dict[int, int] = {}
    worker_at: dict[int, tuple[float, float]] = {}  # quartile -> (largest worker, sum over workers) [MB]
    while proc.poll() is None:
        tree, own = _tree_rss(ps)
        peak_tree, peak_own = max(peak_tree, tree), max(peak_own, own)
        wk = _workers(ps) if runner != "thread" else {}
        for pid, rss in wk.items():
            worker_peak[pid] = max(worker_peak.get(pid, 0), rss)
        done, n_stages = _demos_done(out, n_stages)
        if done > 0 and first_done is None:
            first_done = time.perf_counter() - t0
        for q in (25, 50, 75, 100):
            if done >= 0 and q not in rss_at and done * 100 >= q * n_demos:
                rss_at[q] = own / 2**20
                if wk:
                    worker_at[q] = (max(wk.values()) / 2**20, sum(wk.values()) / 2**20)
        time.sleep(0.25)
    stdout, stderr = proc.communicate()
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the CLI and what it waited for (its Prefect server)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    runs = sorted((out / "runs").glob("*.json"))
    rec = json.loads(runs[-1].read_text()) if runs else {}
    counts: dict[str, int] = {}
    for st in rec.get("demos", {}).values():
        for e in st.values():
            counts[e["status"]] = counts.get(e["status"], 0) + 1
    more = {}
    if runner != "thread":
        more = {"worker_rss_mb_at_demos_done_pct": {q: [round(a), round(b)] for q, (a, b) in sorted(worker_at.items())},
                "worker_peak_rss_mb": sorted(round(v / 2**20) for v in worker_peak.values())}
    return {"repo": str(repo), "runner": runner, "exit": proc.returncode, "demos": n_demos, "until": until,
            "workers": workers, **more,
            "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "flow_s": round(rec.get("seconds", float("nan")), 1),
            "first_demo_done_s": None if first_done is None else round(first_done, 1),
            "peak_rss_tree_mb": round(peak_tree / 2**20), "peak_rss_cli_mb": round(peak_own / 2**20),
            "cli_rss_mb_at_demos_done_pct": {q: round(v) for q, v in sorted(rss_at.items())},
            "statuses": counts, "out": str(out), "stderr_tail": stderr[-800:] if proc.returncode not in (0, 1) else ""}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus")
    ap.add_argument("--repo", default=str(REPO), help="the checkout whose howtransfer runs (default: this one)")
    ap.add_argument("--until", default="contacts")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runner", choices=("thread", "process", "dask"), default="thread",
                    help="process / dask: also the RSS of the worker processes")
    ap.add_argument("--load", action="store_true", help="print the load average before and after")
    ap.add_argument("extra", nargs="*", help="more convert options after --")
    a = ap.parse_args()
    load0 = os.getloadavg()
    r = run(_corpus(a.corpus), Path(a.repo), a.until, a.workers, a.extra, a.runner)
    r["loadavg_before_after"] = [round(load0[0], 1), round(os.getloadavg()[0], 1)]
    print(json.dumps(r, indent=1))


if __name__ == "__main__":
    main()
