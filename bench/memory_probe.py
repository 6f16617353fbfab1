"""What a convert holds per demo done (issue 15 item 7): convert() in this process with a progress hook
that, at each demo whose last stage is in, prints psutil RSS, pyarrow's pool, glibc's ``mallinfo2``
(heap / mmap / in use / free-but-kept, MB) and thread count; ``--trace N`` adds tracemalloc (N frames)
and its growth from 25 % of the demos to the end, ``--types`` the growth in live objects per type.
``--trim`` (malloc_trim after every stage), ``--mmap BYTES`` and ``--arenas N`` (mallopt) try
allocator settings on top of what the flow does.

Usage: ``PYTHONPATH=. .venv/bin/python bench/memory_probe.py [--corpus DIR] [--until STAGE] [--demos N]``
(default: /tmp/contact_bench/corpus up to object_capsule, precomputed hands, 2 threads).
"""
import argparse
import collections
import ctypes
import gc
import json
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import psutil

ap = argparse.ArgumentParser()
ap.add_argument("--corpus", default="/tmp/contact_bench/corpus")
ap.add_argument("--until", default="object_capsule")
ap.add_argument("--demos", type=int, default=0)
ap.add_argument("--trace", type=int, default=0, help="tracemalloc frames (0 off)")
ap.add_argument("--trim", action="store_true")
ap.add_argument("--mmap", type=int, default=0)
ap.add_argument("--arenas", type=int, default=0)
ap.add_argument("--types", action="store_true")
a = ap.parse_args()

import pyarrow as pa  # noqa: E402

from flows import convert as conv  # noqa: E402
from flows.progress import hooked  # noqa: E402
from schemas.config import load_config  # noqa: E402
from storage.corpus import list_demos  # noqa: E402
from tasks.registry import stages_until  # noqa: E402

if a.trace:
    tracemalloc.start(a.trace)
libc = ctypes.CDLL("libc.so.6")


class MI2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                              "fsmblks", "uordblks", "fordblks", "keepcost")]


libc.mallinfo2.restype = MI2
if a.mmap:
    assert libc.mallopt(-3, a.mmap) == 1
if a.arenas:
    assert libc.mallopt(-8, a.arenas) == 1

proc = psutil.Process()
corpus = Path(a.corpus)
demos = list_demos(corpus)
if a.demos:
    demos = demos[: a.demos]
n_st = len(stages_until(a.until))
config = load_config(None, ["hands_2d.backend=precomputed"])
done = collections.Counter()
rows = []
snaps = {}
types0 = None
t0 = time.perf_counter()


def type_counts():
    return collections.Counter(repr(type(o)) for o in gc.get_objects())


def hook(r):
    global types0
    done[r.demo] += 1
    if a.trim:
        libc.malloc_trim(0)
    if done[r.demo] != n_st:
        return
    k = sum(1 for v in done.values() if v == n_st)
    row = {"k": k, "t": round(time.perf_counter() - t0, 1), "rss": round(proc.memory_info().rss / 2**20),
           "pa_alloc": round(pa.total_allocated_bytes() / 2**20, 1),
           "pa_max": round(pa.default_memory_pool().max_memory() / 2**20)}
    mi = libc.mallinfo2()
    row.update(heap=round(mi.arena / 2**20), mmap=round(mi.hblkhd / 2**20), used=round(mi.uordblks / 2**20),
               free=round(mi.fordblks / 2**20), threads=proc.num_threads())
    if a.trace:
        row["traced"] = round(tracemalloc.get_traced_memory()[0] / 2**20, 1)
    rows.append(row)
    print(json.dumps(row), file=sys.stderr, flush=True)
    if a.trace and (k == max(1, len(demos) // 4) or k == len(demos)):
        gc.collect()
        snaps[k] = tracemalloc.take_snapshot()
    if a.types and k == max(1, len(demos) // 4):
        gc.collect()
        types0 = type_counts()


out = tempfile.mkdtemp(prefix="ops3-probe-")
with hooked(hook):
    conv.convert(corpus, out, config=config, demos=demos, until=a.until, workers=2, plan=False)
print("pool", pa.default_memory_pool().backend_name, file=sys.stderr)
if a.types and types0 is not None:
    gc.collect()
    t1 = type_counts()
    diff = [(n, t1[n] - types0.get(n, 0)) for n in t1]
    diff.sort(key=lambda x: -x[1])
    print("type growth 25%->end:", diff[:30], file=sys.stderr)
if len(snaps) == 2:
    k0, k1 = sorted(snaps)
    fstats = snaps[k1].compare_to(snaps[k0], "filename")
    print(f"traced total diff {sum(s.size_diff for s in fstats)/2**10:.1f} KB over {k1-k0} demos", file=sys.stderr)
    for s in fstats[:12]:
        print(f"  {s.size_diff/2**10:9.1f} KB {s.count_diff:7d} {s.traceback[0].filename}", file=sys.stderr)
    stats = snaps[k1].compare_to(snaps[k0], "traceback" if a.trace > 1 else "lineno")
    print(f"tracemalloc growth demos {k0}->{k1}:", file=sys.stderr)
    for s in stats[:25]:
        print(f"{s.size_diff/2**20:8.2f} MB {s.count_diff:7d}", file=sys.stderr)
        for line in s.traceback.format()[-2 * a.trace:]:
            print("     ", line, file=sys.stderr)
print(json.dumps(rows))
import shutil  # noqa: E402

shutil.rmtree(out, ignore_errors=True)
