"""Progress bars over demos and stages (rich, on stderr)."""

from __future__ import annotations

from collections import Counter
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn


@contextmanager
def progress_hook(n_demos: int, n_stages: int, *, enabled: bool = True):
    """Yield a hook(StageResult) that advances a demos bar and a stages bar."""
    progress = Progress(TextColumn("{task.description:8s}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        console=Console(stderr=True), disable=not enabled, transient=False)
    done: Counter[str] = Counter()
    with progress:
        demos = progress.add_task("demos", total=n_demos)
        stages = progress.add_task("stages", total=n_demos * n_stages)

        def hook(result) -> None:
            done[result.demo] += 1
            progress.advance(stages)
            if done[result.demo] == n_stages:
                progress.advance(demos)

        yield hook
