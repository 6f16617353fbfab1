"""Corpus conversion and stage reruns as one Prefect flow.

Each (demo, stage) is a task, submitted as soon as that demo's own inputs of the stage have
finished (:class:`Pipeline`; issue 15 item 7): a slow demo holds up only its own downstream
stages, never another demo's. At most ``max_in_flight`` tasks (the runner's workers) are
submitted at a time, earlier demos first, so demos finish end to end and what the flow holds
does not grow with the corpus. A stage gets its upstream results as plain values, so every
runner (threads, processes, dask) can ship them, and a failed stage blocks only that demo's
downstream stages. The artifact store, not Prefect's result cache, decides what is stale
(tasks use ``NO_CACHE``).
"""

from __future__ import annotations

import contextlib
import functools
import heapq
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from prefect import flow, task
from prefect.cache_policies import NO_CACHE
from prefect.futures import as_completed

from flows.memory import after_stage, flow_runs_here, give_back_freed, map_large_blocks
from flows.plan import RunProgress, record_if_cached, run_record, select_demos, status_entry  # noqa: F401 - old homes
from flows.progress import hooked, notify
from flows.summary import demo_failed, summarize  # noqa: F401 - their old home; plain dicts, no Prefect
from schemas.config import PipelineConfig
from storage.runs import new_run_id, write_run
from storage.store import ArtifactStore
from tasks.base import FAILED, Stage, StageResult, run_stage
from tasks.registry import SCHEMAS, STAGE_BY_NAME, STAGES, downstream_of, get_stage, stages_until


def _stage_task_fn(stage_name: str, demo_id: str, corpus: str, out: str, config_json: dict,
                   upstream: dict[str, StageResult], force: bool, trim_every: int = 0) -> StageResult:
    stage = get_stage(stage_name)
    config = PipelineConfig.model_validate(config_json)
    map_large_blocks()  # in the process that runs the stage: memory stays flat in the demos (flows/memory.py)
    try:
        return run_stage(stage, demo_id, corpus=Path(corpus), store=ArtifactStore(out), config=config,
                         upstream=upstream, schemas=SCHEMAS, force=force, graph=STAGE_BY_NAME)
    finally:
        after_stage(trim_every)  # a process or dask worker trims itself about once per demo's stages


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


def dask_threads(address: str, timeout_s: float = 20.0) -> int:
    """The worker threads of the dask cluster at ``address`` (how many tasks to keep under way);
    a scheduler that cannot be reached is ``config.bad_dask_address`` (exit 2), before Prefect starts."""
    from distributed import Client

    try:
        with Client(address, timeout=timeout_s, set_as_default=False) as client:
            return max(1, sum(client.nthreads().values()))
    except (OSError, TimeoutError) as exc:
        from howtransfer.errors import ConfigError

        raise ConfigError("config.bad_dask_address", f"--dask-address {address}: no dask scheduler answers there "
                          f"({type(exc).__name__}: {exc})") from exc


def _die_with_parent() -> None:  # runs in the child between fork and exec
    import ctypes
    import signal

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def start_server_that_dies_with_us() -> str | None:
    """Start Prefect's temporary server now, from the main thread, so that the kernel kills it
    when this process dies (Linux PR_SET_PDEATHSIG; a ``kill -9`` of a convert otherwise leaves a
    ~240 MB orphan); returns its API URL. Nothing to do (None) with ``PREFECT_API_URL`` set, off
    Linux or off the main thread (the signal follows the thread that started the server)."""
    from prefect.settings import PREFECT_API_URL, PREFECT_SERVER_EPHEMERAL_ENABLED

    if (PREFECT_API_URL.value() or not PREFECT_SERVER_EPHEMERAL_ENABLED.value() or not sys.platform.startswith("linux")
            or threading.current_thread() is not threading.main_thread()):
        return None
    from prefect.server.api.server import SubprocessASGIServer

    server = SubprocessASGIServer()  # the instance Prefect's client uses when it finds no API URL
    if server.running:
        return server.api_url
    real = subprocess.Popen
    subprocess.Popen = functools.partial(real, preexec_fn=_die_with_parent)  # Prefect's start() makes one Popen
    try:
        server.start()
    finally:
        subprocess.Popen = real
    return server.api_url


def _tasks_see(api_url: str | None, runner: str):
    """Settings under which the flow runs: tasks in other processes (process pool, dask workers)
    get the flow's settings shipped with them, so they must carry the temporary server's URL, or
    each worker would start a temporary server of its own."""
    if api_url is None or runner == "thread":
        return contextlib.nullcontext()
    from prefect.settings import PREFECT_API_URL, temporary_settings

    return temporary_settings({PREFECT_API_URL: api_url})


class Pipeline:
    """Which (demo, stage) may start next: per-demo dependencies, not one wave per stage.

    A stage of a demo is *ready* when that demo's results of all its inputs are in (a failed
    input still makes it ready: run_stage returns it ``blocked`` at once). Ready work is handed
    out earliest demo first, then earliest stage, so the first demos finish end to end while
    later ones start only as workers free up. Pure bookkeeping, no Prefect."""

    def __init__(self, demos: list[str], stages: tuple[Stage, ...]):
        self.demos, self.stages = list(dict.fromkeys(demos)), tuple(stages)  # a demo named twice runs once
        names = {s.name for s in self.stages}
        self._deps = {s.name: tuple(i for i in s.inputs if i in names) for s in self.stages}
        self._order = {s.name: i for i, s in enumerate(self.stages)}
        self._index = {d: i for i, d in enumerate(self.demos)}
        self.results: dict[tuple[str, str], StageResult] = {}
        self._waiting = {(d, s.name) for d in self.demos for s in self.stages}
        self._ready: list[tuple[int, int, str, str]] = []  # heap of (demo index, stage index, demo, stage)
        for di, d in enumerate(self.demos):
            for s in self.stages:
                if not self._deps[s.name]:
                    self._push(di, d, s.name)

    def _push(self, di: int, demo: str, stage: str) -> None:
        self._waiting.discard((demo, stage))
        heapq.heappush(self._ready, (di, self._order[stage], demo, stage))

    def pop(self) -> tuple[str, str] | None:
        """The next (demo, stage) to submit, or None when nothing is ready now."""
        if not self._ready:
            return None
        _, _, demo, stage = heapq.heappop(self._ready)
        return demo, stage

    def upstream(self, demo: str, stage: str) -> dict[str, StageResult]:
        return {u: self.results[(demo, u)] for u in self._deps[stage]}

    def done(self, result: StageResult) -> None:
        """Record one result and make ready whatever of its demo now has all its inputs."""
        self.results[(result.demo, result.stage)] = result
        di = self._index[result.demo]
        for s in self.stages:
            if ((result.demo, s.name) in self._waiting and result.stage in self._deps[s.name]
                    and all((result.demo, u) in self.results for u in self._deps[s.name])):
                self._push(di, result.demo, s.name)

    def demo_finished(self, demo: str) -> bool:
        """Every stage of ``demo`` has its result."""
        return all((demo, s.name) in self.results for s in self.stages)

    def finished(self) -> bool:
        return len(self.results) == len(self.demos) * len(self.stages)


def run_pipeline(pipe: Pipeline, submit: Callable[[str, str, dict[str, StageResult]], Any],
                 first_done: Callable[[list[Any]], Any], result_of: Callable[[Any, str, str], StageResult],
                 max_in_flight: int, on_result: Callable[[StageResult], None] = lambda r: None) -> None:
    """Drive ``pipe`` to the end: keep up to ``max_in_flight`` submissions under way, and on
    each completion (``first_done(futures)``) record its result and submit what became ready."""
    in_flight: dict[Any, tuple[str, str]] = {}
    while not pipe.finished():
        while len(in_flight) < max(1, max_in_flight) and (nxt := pipe.pop()) is not None:
            demo, stage = nxt
            in_flight[submit(demo, stage, pipe.upstream(demo, stage))] = nxt
        if not in_flight:
            raise RuntimeError("pipeline stalled: nothing under way and nothing ready")  # a bug in Pipeline
        fut = first_done(list(in_flight))
        demo, stage = in_flight.pop(fut)
        res = result_of(fut, demo, stage)
        pipe.done(res)
        on_result(res)


def _first_done(futures: list[Any]) -> Any:
    return next(iter(as_completed(futures)))


def _result_of(fut: Any, demo: str, stage: str) -> StageResult:
    """The task's StageResult; a task that raised (run_stage never does for bad input: a worker
    that died, a result that could not be shipped) fails only this (demo, stage)."""
    try:
        return fut.result()
    except Exception as exc:  # noqa: BLE001 - isolate the demo, keep the corpus going
        return StageResult(demo, stage, FAILED, error={"code": "internal.task_crashed",
                                                       "message": f"{type(exc).__name__}: {exc}"})


@flow(name="howtransfer-convert", validate_parameters=False, log_prints=False)
def convert_flow(corpus: str, out: str, demos: list[str], until: str | None, config_json: dict[str, Any],
                 force_stage: str | None = None, run_id: str | None = None, command: str = "convert",
                 max_in_flight: int = 2) -> dict[str, Any]:
    """Run the stage graph (up to ``until``) for ``demos``, each demo's stages as soon as their
    inputs are done, at most ``max_in_flight`` tasks at a time; writes and returns the run record."""
    t0 = time.perf_counter()
    stages = stages_until(until)
    forced = downstream_of(force_stage) if force_stage else set()  # rerun X: X and everything that reads it
    pipe = Pipeline(demos, stages)
    flow_runs_here()  # stages run in this process (thread runner) are trimmed per demo below

    def submit(demo: str, stage: str, upstream: dict[str, StageResult]):
        return STAGE_TASKS[stage].submit(stage, demo, corpus, out, config_json, upstream, stage in forced, len(stages))

    def on_result(res: StageResult) -> None:
        notify(res)
        if pipe.demo_finished(res.demo):  # with the thread runner the stages ran here (flows/memory.py)
            give_back_freed()

    run_pipeline(pipe, submit, _first_done, _result_of, max_in_flight, on_result=on_result)
    record = run_record(run_id=run_id, command=command, corpus=corpus, until=until, stages=stages,
                        config_json=config_json, seconds=time.perf_counter() - t0, demos=demos,
                        results=pipe.results)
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
    in_flight = max(workers, dask_threads(dask_address)) if runner == "dask" and dask_address else workers
    run_id = run_id or new_run_id()
    config_json = config.model_dump(mode="json")
    progress = RunProgress(out, run_id=run_id, command=command, corpus=str(corpus), until=until,
                           stages=stages_until(until), config_json=config_json)  # before Prefect starts
    f = convert_flow.with_options(task_runner=tr, flow_run_name=f"{command}-{run_id}")
    api_url = start_server_that_dies_with_us()
    with hooked(progress.add), _tasks_see(api_url, runner):
        return f(str(corpus), out, chosen, until, config_json, force_stage, run_id, command, in_flight)


@flow(name="howtransfer-scheduled-convert", validate_parameters=False, log_prints=False)
def scheduled_convert(corpus: str, out: str, config_json: dict[str, Any] | None = None, until: str | None = None,
                      export: dict[str, Any] | None = None) -> dict[str, Any]:
    """The scheduled job: list the corpus *now* (it grows), then convert; cache hits make the
    unchanged demos nearly free. Served by ``howtransfer serve`` with a cron schedule, or
    deployed from ``prefect.yaml`` with ``prefect deploy``. ``config_json``: a config mapping
    (``howtransfer config`` prints the keys; missing ones take the paper defaults). With
    ``export`` ({"dataset": DIR, "repo_id": …, "image_size": [W, H]}) the run ends by exporting
    the verified episodes as a LeRobot dataset (flows/export.py): an unchanged corpus leaves the
    dataset as it is, a grown one replaces it with a new complete dataset; the export's exit code
    (0 written or unchanged, 1 nothing verified) is the summary's ``export`` entry."""
    from schemas.config import build_config

    config_json = build_config(config_json).model_dump(mode="json")  # the run record keeps every key
    demos = select_demos(Path(corpus), None)
    summary = convert_flow(corpus, out, demos, until, config_json, None, new_run_id(), "scheduled")
    if export and until is None:
        from flows import export as X

        summary = {**summary, "export": X.export("lerobot", out, dataset=Path(export["dataset"]),
                                                 repo_id=export.get("repo_id", "local/howtransfer"),
                                                 image_size=tuple(export.get("image_size", (256, 192))))}
    return summary
