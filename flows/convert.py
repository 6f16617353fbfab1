"""Corpus conversion and stage reruns as one Prefect flow.

Each stage is a task mapped over the demos (one wave per stage); a stage gets its upstream
results as plain values, so every runner (threads, processes, dask) can ship them, and a
failed demo blocks only its own downstream stages. The artifact store, not
Prefect's result cache, decides what is stale (tasks use ``NO_CACHE``).
"""

from __future__ import annotations

import functools
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from prefect import flow, task
from prefect.cache_policies import NO_CACHE
from prefect.futures import as_completed

from flows.plan import RunProgress, record_if_cached, run_record, select_demos, status_entry  # noqa: F401 - old homes
from flows.progress import hooked, notify
from flows.summary import demo_failed, summarize  # noqa: F401 - their old home; plain dicts, no Prefect
from schemas.config import PipelineConfig
from storage.runs import new_run_id, write_run
from storage.store import ArtifactStore
from tasks.base import StageResult, run_stage
from tasks.registry import SCHEMAS, STAGE_BY_NAME, STAGES, downstream_of, get_stage, stages_until


def _stage_task_fn(stage_name: str, demo_id: str, corpus: str, out: str, config_json: dict,
                   upstream: dict[str, StageResult], force: bool) -> StageResult:
    stage = get_stage(stage_name)
    config = PipelineConfig.model_validate(config_json)
    return run_stage(stage, demo_id, corpus=Path(corpus), store=ArtifactStore(out), config=config,
                     upstream=upstream, schemas=SCHEMAS, force=force, graph=STAGE_BY_NAME)


STAGE_TASKS = {
    s.name: task(_stage_task_fn, name=s.name, cache_policy=NO_CACHE, task_run_name=f"{s.name}[{{demo_id}}]")
    for s in STAGES
}


def make_task_runner(runner: str, *, workers: int = 2, dask_address: str | None = None):
    """thread (default), process, or dask (a local ``distributed`` cluster, or ``dask_address``)."""
    if runner == "thread":
        from prefect.task_runners import ThreadPoolTaskRunner

        return ThreadPoolTaskRunner(max_workers=workers)
    if runner == "process":
        from prefect.task_runners import ProcessPoolTaskRunner

        return ProcessPoolTaskRunner(max_workers=workers)
    if runner == "dask":
        from prefect_dask import DaskTaskRunner

        if dask_address:
            return DaskTaskRunner(address=dask_address)
        return DaskTaskRunner(cluster_kwargs={"n_workers": workers, "threads_per_worker": 1, "processes": True,
                                              "dashboard_address": None})
    from howtransfer.errors import ConfigError

    raise ConfigError("config.bad_runner", f"unknown runner {runner!r}; use thread, process or dask")


def _die_with_parent() -> None:  # runs in the child between fork and exec
    import ctypes
    import signal

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def start_server_that_dies_with_us() -> None:
    """Start Prefect's temporary server now, from the main thread, so that the kernel kills it
    when this process dies (Linux PR_SET_PDEATHSIG; a ``kill -9`` of a convert otherwise leaves a
    ~240 MB orphan). Nothing to do with ``PREFECT_API_URL`` set, off Linux or off the main thread
    (the signal follows the thread that started the server)."""
    from prefect.settings import PREFECT_API_URL, PREFECT_SERVER_EPHEMERAL_ENABLED

    if (PREFECT_API_URL.value() or not PREFECT_SERVER_EPHEMERAL_ENABLED.value() or not sys.platform.startswith("linux")
            or threading.current_thread() is not threading.main_thread()):
        return
    from prefect.server.api.server import SubprocessASGIServer

    server = SubprocessASGIServer()  # the instance Prefect's client uses when it finds no API URL
    if server.running:
        return
    real = subprocess.Popen
    subprocess.Popen = functools.partial(real, preexec_fn=_die_with_parent)  # Prefect's start() makes one Popen
    try:
        server.start()
    finally:
        subprocess.Popen = real


@flow(name="howtransfer-convert", validate_parameters=False, log_prints=False)
def convert_flow(corpus: str, out: str, demos: list[str], until: str | None, config_json: dict[str, Any],
                 force_stage: str | None = None, run_id: str | None = None, command: str = "convert"
                 ) -> dict[str, Any]:
    """Run the stage graph (up to ``until``) for ``demos``; writes and returns the run record."""
    t0 = time.perf_counter()
    stages = stages_until(until)
    forced = downstream_of(force_stage) if force_stage else set()  # rerun X: X and everything that reads it
    results: dict[tuple[str, str], StageResult] = {}
    for st in stages:  # one wave per stage, mapped over demos; upstream results are plain values
        futures = [STAGE_TASKS[st.name].submit(st.name, demo, corpus, out, config_json,
                                               {u: results[(demo, u)] for u in st.inputs}, st.name in forced)
                   for demo in demos]
        for fut in as_completed(futures):
            res: StageResult = fut.result()
            results[(res.demo, res.stage)] = res
            notify(res)
    record = run_record(run_id=run_id, command=command, corpus=corpus, until=until, stages=stages,
                        config_json=config_json, seconds=time.perf_counter() - t0, demos=demos, results=results)
    write_run(ArtifactStore(out), record)
    return record


def convert(corpus: Path, out: str, *, config: PipelineConfig, demos: list[str] | None = None,
            until: str | None = None, runner: str = "thread", workers: int = 2, dask_address: str | None = None,
            force_stage: str | None = None, command: str = "convert", run_id: str | None = None,
            plan: bool = True) -> dict[str, Any]:
    """Convert a corpus (or rerun one stage) and return the run record. ``plan``: first check
    whether everything is cached, and then record the run without a flow (flows/plan.py)."""
    chosen = select_demos(corpus, demos)
    if plan and force_stage is None:
        record = record_if_cached(corpus, out, config=config, demos=chosen, stages=stages_until(until), until=until,
                                  command=command, run_id=run_id)
        if record is not None:
            return record
    tr = make_task_runner(runner, workers=workers, dask_address=dask_address)
    run_id = run_id or new_run_id()
    config_json = config.model_dump(mode="json")
    progress = RunProgress(out, run_id=run_id, command=command, corpus=str(corpus), until=until,
                           stages=stages_until(until), config_json=config_json)  # before Prefect starts
    f = convert_flow.with_options(task_runner=tr, flow_run_name=f"{command}-{run_id}")
    start_server_that_dies_with_us()
    with hooked(progress.add):
        return f(str(corpus), out, chosen, until, config_json, force_stage, run_id, command)


@flow(name="howtransfer-scheduled-convert", validate_parameters=False, log_prints=False)
def scheduled_convert(corpus: str, out: str, config_json: dict[str, Any], until: str | None = None,
                      export: dict[str, Any] | None = None) -> dict[str, Any]:
    """The scheduled job: list the corpus *now* (it grows), then convert; cache hits make the
    unchanged demos nearly free. Served by ``howtransfer serve`` with a cron schedule. With
    ``export`` ({"dataset": DIR, "repo_id": …, "image_size": [W, H]}) the run ends by exporting
    the verified episodes as a LeRobot dataset (flows/export.py): an unchanged corpus leaves the
    dataset as it is, a grown one replaces it with a new complete dataset; the export's exit code
    (0 written or unchanged, 1 nothing verified) is the summary's ``export`` entry."""
    demos = select_demos(Path(corpus), None)
    summary = convert_flow(corpus, out, demos, until, config_json, None, new_run_id(), "scheduled")
    if export and until is None:
        from flows import export as X

        summary = {**summary, "export": X.export("lerobot", out, dataset=Path(export["dataset"]),
                                                 repo_id=export.get("repo_id", "local/howtransfer"),
                                                 image_size=tuple(export.get("image_size", (256, 192))))}
    return summary
