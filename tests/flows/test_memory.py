"""A run's memory does not grow with the demos done: what a stage frees goes back to the OS
(flows/memory.py; the stage task calls both functions, docs/RESULTS.md "Session 9")."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

STAGE = """
import sys, threading
import numpy as np, psutil
from flows.memory import give_back_freed, map_large_blocks

mode = sys.argv[1]
big = np.ones(4_000_000)  # 32 MB, freed: glibc raises its mmap threshold past the arrays below
del big
if mode == "map":
    assert map_large_blocks()
keep = []

def stage():  # as a stage in a worker thread: arrays of varying size, small objects kept between them
    arrays = [np.ones(200_000 + 997 * i % 50_000) for i in range(400) if not keep.append(bytes(64))]
    del arrays

t = threading.Thread(target=stage)
t.start()
t.join()
if mode == "trim":
    assert give_back_freed()
print(psutil.Process().memory_info().rss)
"""


def _rss_after_stage(mode: str) -> int:
    res = subprocess.run([sys.executable, "-c", STAGE, mode], cwd=REPO, capture_output=True, text=True,
                         env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr[-2000:]
    return int(res.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_memory_a_stage_freed_is_returned_to_the_os():
    kept = _rss_after_stage("none")  # ~700 MB of freed arrays stay with the process
    assert _rss_after_stage("trim") < kept - 300 * 2**20
    assert _rss_after_stage("map") < kept - 300 * 2**20


WORKER = """
import os, sys
import flows.memory as M

if sys.argv[1] == "flow":
    M.flow_runs_here()  # the thread runner: the flow trims per demo, its stage tasks do not
print([M.after_stage(3) for _ in range(7)], M.after_stage(0))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_a_worker_process_trims_itself_once_per_demos_worth_of_stages_and_the_flows_process_never():
    def trims(where: str) -> str:
        res = subprocess.run([sys.executable, "-c", WORKER, where], cwd=REPO, capture_output=True, text=True,
                             env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
        assert res.returncode == 0, res.stderr[-2000:]
        return res.stdout.strip()

    assert trims("worker") == "[False, False, True, False, False, True, False] False"
    assert trims("flow") == "[False, False, False, False, False, False, False] False"
