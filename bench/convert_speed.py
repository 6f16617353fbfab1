"""CPU cost of a cold conversion through ``contacts`` (issue 14's speed goal: ≥ 1× real time
on this 2-core machine), per stage and for the whole process.

Two parts, each optional:

- ``--serial``: runs the stages of each demo one after another in this process, without
  Prefect, into an empty store, and prints each stage's CPU seconds (this thread's and
  every thread's, ``time.thread_time`` / ``time.process_time``) and wall seconds, summed over
  the demos, and per second of video. ``--profile STAGE`` wraps that stage in cProfile and
  prints its top functions by cumulative and by own time.
- ``--cold``: runs ``python -m flows.cli convert CORPUS --out EMPTY --until contacts`` as a
  child process, as ``make demo`` does (2 workers, Prefect's server included), and prints the
  flow's seconds (the run record's), the process's wall time and its CPU (user + sys of the
  child and everything it started), each per second of video.

    nice -n 10 .venv/bin/python bench/convert_speed.py --serial --demos s0000_pick_place,s0001_pour
    nice -n 10 .venv/bin/python bench/convert_speed.py --cold

Default corpus: ``.cache/corpora/synth-v4-seed0`` (make demo's, 11 demos, 640×480, 65.3 s),
MediaPipe hands (the default backend).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
for k, v in {"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "PREFECT_LOGGING_LEVEL": "WARNING",
             "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "600"}.items():
    os.environ.setdefault(k, v)

CORPUS = REPO / ".cache" / "corpora" / "synth-v4-seed0"


def video_seconds(corpus: Path, demos: list[str]) -> float:
    total = 0.0
    for d in demos:
        meta = json.loads((corpus / d / "demo.json").read_text())
        from storage.video import probe_video

        view = sorted(meta["views"])[0]
        n, _ = probe_video(corpus / d / meta["views"][view]["video"])
        total += n / float(meta.get("fps", 30.0))
    return total


def serial(corpus: Path, demos: list[str], until: str, overrides: list[str], profile: str | None, top: int,
           out: Path | None, serial_views: bool = False) -> None:
    from schemas.config import build_config
    from storage.store import ArtifactStore
    from tasks.base import run_stage
    from tasks.registry import SCHEMAS, stages_until

    store_dir = out or Path(tempfile.mkdtemp(prefix="ht-cspeed-")) / "out"
    shutil.rmtree(store_dir, ignore_errors=True)
    store = ArtifactStore(str(store_dir))
    config = build_config({}, overrides)
    stages = stages_until(until)
    cpu, thr, wall = defaultdict(float), defaultdict(float), defaultdict(float)
    names = profile.split(",") if profile else []
    profs = {n: cProfile.Profile() for n in names}
    if names and serial_views:  # so cProfile (this thread only) sees the per-view work too
        import howtransfer.contact.pipeline as P
        import tasks.inputs as TI

        def one_by_one(fn, views):
            return {v: fn(v) for v in views}

        P.per_view = TI.per_view = one_by_one
    for demo in demos:
        done = {}
        for s in stages:
            c0, t0, w0 = time.process_time(), time.thread_time(), time.perf_counter()
            if s.name in profs:
                profs[s.name].enable()
            done[s.name] = run_stage(s, demo, corpus=corpus, store=store, config=config,
                                     upstream={i: done[i] for i in s.inputs}, schemas=SCHEMAS)
            if s.name in profs:
                profs[s.name].disable()
            cpu[s.name] += time.process_time() - c0
            thr[s.name] += time.thread_time() - t0
            wall[s.name] += time.perf_counter() - w0
            if not done[s.name].ok():
                print(f"{demo}/{s.name}: {done[s.name].status} {done[s.name].error}")
    vs = video_seconds(corpus, demos)
    print(f"serial, {len(demos)} demos, {vs:.1f} s of video, store {store_dir}")
    print(f"{'stage':18s} {'CPU s':>8s} {'thread s':>8s} {'wall s':>8s} {'CPU s / video s':>16s}")
    for s in stages:
        print(f"{s.name:18s} {cpu[s.name]:8.2f} {thr[s.name]:8.2f} {wall[s.name]:8.2f} {cpu[s.name] / vs:16.3f}")
    tot = sum(cpu.values())
    print(f"{'total':18s} {tot:8.2f} {sum(thr.values()):8.2f} {sum(wall.values()):8.2f} {tot / vs:16.3f}")
    for name, prof in profs.items():
        for key in ("cumulative", "tottime"):
            buf = io.StringIO()
            pstats.Stats(prof, stream=buf).sort_stats(key).print_stats(top)
            print(f"\n## {name}, by {key}\n" + buf.getvalue())


def _tree(root: int) -> list[tuple[int, str, float]]:
    """(pid, command line, user + sys CPU seconds) of ``root`` and its descendants (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    parent, info = {}, {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            st = (d / "stat").read_text()
            fields = st[st.rindex(")") + 2:].split()
            parent[int(d.name)] = int(fields[1])
            info[int(d.name)] = (float(fields[11]) + float(fields[12])) / tick
        except (OSError, ValueError):
            continue
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        if pid in info:
            try:
                cmdline = (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode()[:120]
            except OSError:
                cmdline = ""
            out.append((pid, cmdline, info[pid]))
        todo += [c for c, p in parent.items() if p == pid]
    return out


def _threads(pid: int) -> dict[int, tuple[str, float]]:
    """{tid: (thread name, user + sys CPU seconds)} of one process (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    try:
        tids = list((Path("/proc") / str(pid) / "task").iterdir())
    except OSError:
        return out
    for t in tids:
        try:
            st = (t / "stat").read_text()
            fields = st[st.rindex(")") + 2:].split()
            name = (t / "comm").read_text().strip()
            out[int(t.name)] = (name, (float(fields[11]) + float(fields[12])) / tick)
        except (OSError, ValueError):
            continue
    return out


def cold(corpus: Path, demos: list[str] | None, until: str, overrides: list[str], out: Path | None) -> None:
    out = out or Path(tempfile.mkdtemp(prefix="ht-cold-")) / "out"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "flows.cli", "convert", str(corpus), "--out", str(out), "--until", until, "--quiet"]
    if demos:
        cmd += ["--demos", ",".join(demos)]
    for o in overrides:
        cmd += ["--set", o]
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "osmesa"),
               PYOPENGL_PLATFORM=os.environ.get("PYOPENGL_PLATFORM", "osmesa"))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, env=env)
    seen: dict[int, tuple[str, float]] = {}  # pid -> (command, CPU seconds at the last sample)
    threads: dict[int, tuple[str, float]] = {}  # the convert process's threads: tid -> (name, CPU seconds)
    while proc.poll() is None:
        for pid, cmdline, cpu in _tree(proc.pid):
            seen[pid] = (cmdline, cpu)
        threads.update(_threads(proc.pid))
        time.sleep(0.5)
    wall = time.perf_counter() - w0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    user, sys_ = r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime
    runs = sorted((out / "runs").glob("*.json")) if (out / "runs").is_dir() else []
    rec = json.loads(runs[-1].read_text()) if runs else {}
    names = demos or sorted(rec.get("demos", {})) or sorted(p.name for p in corpus.iterdir() if (p / "demo.json").exists())
    vs = video_seconds(corpus, names)
    per_stage = defaultdict(float)
    for st in rec.get("demos", {}).values():
        for name, e in st.items():
            per_stage[name] += e.get("seconds") or 0.0
    flow = rec.get("seconds", float("nan"))
    print(f"cold convert --until {until}, {len(names)} demos, {vs:.1f} s of video, out {out}")
    print(f"flow run (record's seconds)  {flow:7.1f} s  {flow / vs:.3f} s / video s  ({vs / flow:.2f}× real time)")
    print(f"process wall                 {wall:7.1f} s  {wall / vs:.3f} s / video s")
    print(f"process CPU user + sys       {user + sys_:7.1f} s  {(user + sys_) / vs:.3f} s / video s "
          f"(user {user:.1f}, sys {sys_:.1f})")
    main = seen.get(proc.pid, ("", 0.0))[1]
    others = sum(c for pid, (_, c) in seen.items() if pid != proc.pid)
    print(f"  of which the convert process ≥ {main:.1f} s, its children (Prefect's server) ≥ {others:.1f} s "
          "(sampled every 0.5 s)")
    by_name = defaultdict(float)
    for name, c in threads.values():
        by_name[name] += c
    print("  the convert process's threads by name (CPU s at their last sample; threads that lived < 0.5 s are missing):")
    for name, c in sorted(by_name.items(), key=lambda kv: -kv[1])[:12]:
        print(f"    {name:24s} {c:7.1f}")
    print("stage wall seconds summed over the worker threads:")
    for name, s in sorted(per_stage.items(), key=lambda kv: -kv[1]):
        print(f"  {name:18s} {s:7.1f}")
    with open("/proc/loadavg") as f:
        print("load average at the end:", f.read().split()[:3])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--corpus", type=Path, default=CORPUS)
    ap.add_argument("--demos", help="comma-separated demo ids (default: all)")
    ap.add_argument("--until", default="contacts")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--serial", action="store_true")
    ap.add_argument("--cold", action="store_true")
    ap.add_argument("--profile", help="stages (comma-separated) to run under cProfile (with --serial)")
    ap.add_argument("--serial-views", action="store_true",
                    help="with --profile: run the contact stages' per-view threads one after another")
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    demos = a.demos.split(",") if a.demos else None
    if a.serial:
        all_demos = demos or sorted(p.name for p in a.corpus.iterdir() if (p / "demo.json").exists())
        serial(a.corpus, all_demos, a.until, a.overrides, a.profile, a.top, a.out if not a.cold else None,
               a.serial_views)
    if a.cold:
        cold(a.corpus, demos, a.until, a.overrides, a.out)


if __name__ == "__main__":
    main()
