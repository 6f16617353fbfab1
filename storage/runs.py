"""Run records: ``<out>/runs/<run_id>.json``, one per convert/rerun; ``status`` reads the latest.

A run's record is written when it starts (``"finished": false``, the process id and host) and
again as stages finish; a killed run's record stays unfinished, and :func:`run_state` calls it
``interrupted`` once its process is gone (the next run marks it so on disk).
"""

from __future__ import annotations

import os
import socket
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


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists on this host (one we may not signal counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_state(record: dict[str, Any]) -> str:
    """finished, running (its process is alive, or on another host: cannot tell) or interrupted."""
    if record.get("finished"):
        return "finished"
    if record.get("status") == "interrupted":
        return "interrupted"
    pid, host = record.get("pid"), record.get("host")
    if pid is None or (host is not None and host != socket.gethostname()):
        return "running"
    return "running" if pid_alive(int(pid)) else "interrupted"


def unfinished_runs(store: ArtifactStore) -> list[dict[str, Any]]:
    """Records newer than the latest finished run that did not finish, oldest first, each with its state."""
    out = []
    for rid in reversed(list_runs(store)):
        rec = store.read_json(RUN_PATH.format(run_id=rid))
        if rec.get("finished"):
            break
        out.append({**rec, "status": run_state(rec)})
    return out[::-1]


def mark_interrupted(store: ArtifactStore) -> list[str]:
    """Rewrite the records of runs whose process is gone as ``"status": "interrupted"``; their ids."""
    done = []
    for rec in unfinished_runs(store):
        if rec["status"] == "interrupted":
            write_run(store, rec)
            done.append(rec["run_id"])
    return done


def started_record(base: dict[str, Any]) -> dict[str, Any]:
    """``base`` as the record of a run under way in this process."""
    return {**base, "finished": False, "status": "running", "pid": os.getpid(), "host": socket.gethostname()}
