"""Progress bars over demos and stages (rich, on the terminal's stderr: flows.output.user_err)."""

from __future__ import annotations

from collections import Counter
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from flows.output import user_err

_HOOKS: list = []  # callables(StageResult); the flow runs in the CLI's process


def notify(result) -> None:
    """Tell every registered progress hook that one (demo, stage) finished."""
    for hook in list(_HOOKS):
        hook(result)


@contextmanager
def hooked(hook):
    """``hook(StageResult)`` hears of every result while the block runs."""
    _HOOKS.append(hook)
    try:
        yield hook
    finally:
        _HOOKS.remove(hook)


@contextmanager
def progress_hook(n_demos: int, n_stages: int, *, enabled: bool = True):
    """Yield a hook(StageResult) that advances a demos bar and a stages bar."""
    progress = Progress(TextColumn("{task.description:8s}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        console=Console(file=user_err()), disable=not enabled, transient=False,
                        redirect_stdout=False, redirect_stderr=False)
    done: Counter[str] = Counter()
    with progress:
        demos = progress.add_task("demos", total=n_demos)
        stages = progress.add_task("stages", total=n_demos * n_stages)

        def hook(result) -> None:
            done[result.demo] += 1
            progress.advance(stages)
            if done[result.demo] == n_stages:
                progress.advance(demos)

        _HOOKS.append(hook)
        try:
            yield hook
        finally:
            _HOOKS.remove(hook)
