"""Run records: ``<out>/runs/<run_id>.json``, one per convert/rerun; ``status`` reads the latest."""

from __future__ import annotations

import os
import time
import uuid
from typing import Any

from howtransfer.errors import ArtifactError
from storage.store import RUN_PATH, ArtifactStore


def new_run_id() -> str:
    """Sortable by start time, unique across concurrent processes."""
    ns = time.time_ns()
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(ns / 1e9)) + f".{ns % 10**9 // 1000:06d}"
    return f"{stamp}-{os.getpid()}-{uuid.uuid4().hex[:6]}"


def write_run(store: ArtifactStore, record: dict[str, Any]) -> str:
    return store.write_json(RUN_PATH.format(run_id=record["run_id"]), record)


def list_runs(store: ArtifactStore) -> list[str]:
    """Run ids, oldest first."""
    return sorted(p.rsplit("/", 1)[-1][: -len(".json")] for p in store.glob("runs/*.json"))


def latest_run(store_or_url: ArtifactStore | str) -> dict[str, Any]:
    """The newest finished run record; raises ``artifact.no_run`` when there is none."""
    store = store_or_url if isinstance(store_or_url, ArtifactStore) else ArtifactStore(store_or_url)
    runs = list_runs(store)
    if not runs:
        raise ArtifactError("artifact.no_run", f"no run record under {store.url}/runs")
    finished = [r for r in runs if store.read_json(RUN_PATH.format(run_id=r)).get("finished")]
    return store.read_json(RUN_PATH.format(run_id=(finished or runs)[-1]))
