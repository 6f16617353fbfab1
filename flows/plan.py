"""A run planned before anything starts: when every (demo, stage) is already cached, the run is
recorded without Prefect (no flow, no temporary server: issue 15 item 1).

Planning walks the stage graph per demo in this process with ``run_stage(cached_only=True)``,
which resolves the same keys a flow run would (ingest hashes the raw input files) and reads
each artifact's footer. Any stage that is not a cache hit (missing, unreadable, a failed
input) means the run goes through the flow as usual. No Prefect import here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from schemas.config import PipelineConfig
from storage.corpus import list_demos
from storage.runs import mark_interrupted, new_run_id, started_record, write_run
from storage.store import ArtifactStore
from tasks.base import CACHED, Stage, StageResult, run_stage
from tasks.registry import SCHEMAS


def select_demos(corpus: Path, demos: list[str] | None) -> list[str]:
    """All demo folders of the corpus, or the named ones (a named demo that is absent is still
    listed, and fails at ingest with ``demo.missing_json``)."""
    return list(demos) if demos else list_demos(corpus)


def status_entry(r: StageResult) -> dict[str, Any]:
    """One (demo, stage) of a run record; "repaired" only when damaged artifacts were quarantined."""
    e = {"status": r.status, "key": r.key, "seconds": round(r.seconds, 4), "error": r.error, "note": r.note}
    if r.repaired:
        e["repaired"] = r.repaired
    return e


def run_record(*, run_id: str | None, command: str, corpus: str, until: str | None, stages: tuple[Stage, ...],
               config_json: dict[str, Any], seconds: float, demos: list[str],
               results: dict[tuple[str, str], StageResult]) -> dict[str, Any]:
    """The run record ``status`` reads (storage/runs.py), from every (demo, stage) result."""
    return {"run_id": run_id or new_run_id(), "command": command, "corpus": str(corpus), "until": until,
            "stages": [s.name for s in stages], "config": config_json, "finished": True, "seconds": seconds,
            "demos": {d: {s.name: status_entry(results[(d, s.name)]) for s in stages} for d in demos}}


def all_cached(corpus: Path, out: str, demos: list[str], stages: tuple[Stage, ...], config: PipelineConfig
               ) -> dict[tuple[str, str], StageResult] | None:
    """Every (demo, stage) result when all are cache hits, else None (stops at the first miss)."""
    store = ArtifactStore(out)
    results: dict[tuple[str, str], StageResult] = {}
    for demo in demos:
        for st in stages:
            r = run_stage(st, demo, corpus=Path(corpus), store=store, config=config,
                          upstream={u: results[(demo, u)] for u in st.inputs}, schemas=SCHEMAS, cached_only=True)
            if r.status != CACHED:
                return None
            results[(demo, st.name)] = r
    return results


def record_if_cached(corpus: Path, out: str, *, config: PipelineConfig, demos: list[str], stages: tuple[Stage, ...],
                     until: str | None, command: str, run_id: str | None,
                     on_result: Callable[[StageResult], None] | None = None) -> dict[str, Any] | None:
    """Write and return the run record of a run with nothing to compute, or None (run the flow);
    ``on_result`` (e.g. the progress bars) hears of every result of such a run."""
    t0 = time.perf_counter()
    results = all_cached(corpus, out, demos, stages, config)
    if results is None:
        return None
    for r in results.values():
        if on_result is not None:
            on_result(r)
    record = run_record(run_id=run_id, command=command, corpus=str(corpus), until=until, stages=stages,
                        config_json=config.model_dump(mode="json"), seconds=time.perf_counter() - t0,
                        demos=demos, results=results)
    mark_interrupted(ArtifactStore(out))
    write_run(ArtifactStore(out), record)
    return record


class RunProgress:
    """The record of a run under way: written when it starts and, at most every ``every_s``, as
    stages finish, so a killed run leaves a record of what had finished (storage/runs.py)."""

    def __init__(self, out: str, *, run_id: str, command: str, corpus: str, until: str | None,
                 stages: tuple[Stage, ...], config_json: dict[str, Any], every_s: float = 1.0):
        self.store = ArtifactStore(out)
        self.base = {"run_id": run_id, "command": command, "corpus": str(corpus), "until": until,
                     "stages": [s.name for s in stages], "config": config_json, "seconds": 0.0}
        self.every_s = every_s
        self.t0 = self.last = time.perf_counter()
        self.done: dict[str, dict[str, Any]] = {}
        mark_interrupted(self.store)
        self.write()

    def add(self, r: StageResult) -> None:
        self.done.setdefault(r.demo, {})[r.stage] = status_entry(r)
        if time.perf_counter() - self.last >= self.every_s:
            self.write()

    def write(self) -> None:
        self.last = time.perf_counter()
        write_run(self.store, started_record({**self.base, "seconds": self.last - self.t0, "demos": self.done}))
