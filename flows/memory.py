"""Give the memory a stage freed back to the OS, so a run's RSS does not grow with the demos done
(issue 15 item 7; measured in docs/RESULTS.md, "Session 9").

A stage allocates and frees hundreds of MB of numpy arrays (decoded frames, masks, point sets)
whose sizes change from demo to demo. glibc's malloc serves every block below its mmap threshold
from its heap arenas, and raises that threshold by itself, up to 32 MiB, once a large mapped
block is freed; what is freed in an arena stays with the process. Over a corpus the live data
stayed at ~100 MB at every demo boundary (tracemalloc, ``mallinfo2``) while the free-but-kept
bytes and so the RSS grew by 4-6 MB per demo. Two calls keep it flat, both no-ops off glibc:

- :func:`map_large_blocks`: a fixed mmap threshold, so blocks of ``LARGE_BLOCK`` bytes and more
  are mapped and unmapped on their own instead of fragmenting the arenas. The stage task sets it
  in whatever process runs the stage (the CLI with the thread runner, a pool or dask worker).
- :func:`give_back_freed`: ``malloc_trim(0)``, which returns the free pages inside the arenas.
  The flow calls it when a demo's last stage is in (with the thread runner the stages ran in
  its process). Once per demo, not per stage: pages given back are faulted in again by the next
  allocation, and trimming after every stage cost ~17 % more CPU in the benchmark (220 vs 188 CPU-s).
- :func:`after_stage`: the same in a worker process of the process or dask runner, where the
  stages free their memory but the flow never runs: each worker trims itself after every
  ``every`` stages it ran (the flow passes its stages per demo, so a worker trims about once per
  demo's worth of work). In the flow's own process (:func:`flow_runs_here`) it does nothing.

A ``MALLOC_MMAP_THRESHOLD_`` set in the environment is the user's choice and is left alone.
"""

from __future__ import annotations

import ctypes
import functools
import os
import sys

LARGE_BLOCK = 1 << 20  # bytes: a 640x480 RGB frame (0.9 MB) still comes from the arenas, its float masks do not
_M_MMAP_THRESHOLD = -3  # mallopt parameter number (malloc.h)


@functools.cache
def _glibc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        lib = ctypes.CDLL("libc.so.6")
    except OSError:
        return None
    return lib if hasattr(lib, "malloc_trim") and hasattr(lib, "mallopt") else None  # musl has neither


def map_large_blocks(threshold: int = LARGE_BLOCK) -> bool:
    """Serve blocks of ``threshold`` bytes and more by their own mappings; True when it took effect."""
    lib = _glibc()
    if lib is None or "MALLOC_MMAP_THRESHOLD_" in os.environ:
        return False
    return lib.mallopt(_M_MMAP_THRESHOLD, int(threshold)) == 1


def give_back_freed() -> bool:
    """Return the free pages malloc keeps to the OS; True when some were returned."""
    lib = _glibc()
    return bool(lib is not None and lib.malloc_trim(0))


_FLOW_PID: int | None = None  # the process whose flow trims once per demo (stages run there: thread runner)
_stages_run = 0  # stages this worker process ran since it last trimmed


def flow_runs_here() -> None:
    """Mark this process as the flow's: it trims when a demo is done, so :func:`after_stage` in
    it (the thread runner's stage tasks) leaves trimming to the flow."""
    global _FLOW_PID
    _FLOW_PID = os.getpid()


def after_stage(every: int) -> bool:
    """Called by the stage task when a stage is done. In a worker process (not the flow's), give
    freed memory back every ``every`` stages run here; True when it trimmed."""
    global _stages_run
    if every <= 0 or _FLOW_PID == os.getpid():
        return False
    _stages_run += 1  # a dask worker with several threads may lose a count: a trim comes a stage later
    if _stages_run < every:
        return False
    _stages_run = 0
    give_back_freed()
    return True
