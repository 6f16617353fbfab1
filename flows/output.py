"""Where the CLI's output goes: results on stdout, our messages on stderr, everything else in a log.

A run (convert, rerun, demo) sends whatever third-party code writes to stderr — Prefect's
"Error flushing events" and exit-time ``CancelledError`` tracebacks, MediaPipe/LiteRT INFO lines
written by C++ straight to file descriptor 2, Python warnings — to ``<out>/logs/<run_id>.log``
by pointing fd 2 at that file. Our own messages (progress bars, one-line errors) keep the
terminal through :func:`user_err`. Tables are printed at least 100 columns wide (rich's default
off a terminal is 80) with the row names never cut.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

TABLE_WIDTH = 100
_USER_ERR: TextIO | None = None  # the terminal's stderr while fd 2 points at a log


def user_err() -> TextIO:
    """The stream for our own messages: the terminal's stderr, also while fd 2 goes to a log."""
    return _USER_ERR if _USER_ERR is not None else sys.stderr


@contextmanager
def third_party_to_log(log_path: Path, *, keep: bool):
    """Send fd 2 (and ``sys.stderr``) to ``log_path``; our messages still reach the terminal.

    ``keep``: leave it so until the process ends, so that what Prefect prints while the
    interpreter shuts down lands in the log too (the CLI process); otherwise restore on exit
    (``main(argv)`` called in-process, e.g. by tests)."""
    global _USER_ERR
    log_path.parent.mkdir(parents=True, exist_ok=True)
    old = sys.stderr
    old.flush()
    saved = os.dup(2)
    try:
        uses_fd2 = old.fileno() == 2
    except (AttributeError, OSError, ValueError):  # e.g. pytest's in-memory capture
        uses_fd2 = False
    user = os.fdopen(os.dup(saved), "w", buffering=1, encoding="utf-8", errors="replace") if uses_fd2 else old
    log_fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(log_fd, 2)
    os.close(log_fd)
    sys.stderr = open(2, "w", buffering=1, encoding="utf-8", errors="backslashreplace", closefd=False)  # noqa: SIM115
    _USER_ERR = user
    try:
        yield log_path
    finally:
        if not keep:
            sys.stderr.flush()
            os.dup2(saved, 2)
            sys.stderr = old
            _USER_ERR = None
            if user is not old:
                user.close()
        os.close(saved)


def table_width(stream: TextIO) -> int:
    """``COLUMNS`` when set, else the terminal's width on a terminal, else 100; never under 100."""
    if os.environ.get("COLUMNS", "").isdigit():
        return max(int(os.environ["COLUMNS"]), TABLE_WIDTH)
    try:
        if stream.isatty():
            return max(os.get_terminal_size(stream.fileno()).columns, TABLE_WIDTH)
    except (AttributeError, OSError, ValueError):
        pass
    return TABLE_WIDTH


def console(stream: TextIO | None = None):
    """A rich console on ``stream`` (default stdout), as wide as :func:`table_width`."""
    from rich.console import Console

    stream = stream if stream is not None else sys.stdout
    return Console(file=stream, width=table_width(stream), soft_wrap=False)


@contextmanager
def native_stderr_to_log(log_path: Path, *, keep: bool = False):
    """For a bench script: what C/C++ libraries write to fd 2 (MediaPipe/LiteRT INFO lines) goes
    to ``log_path``; Python's ``sys.stderr`` (argparse errors, warnings, tracebacks) stays the
    terminal. ``keep``: until the process ends (a bench that runs flows in-process: Prefect's
    temporary server logs to fd 2 while it shuts down, as in the CLI)."""
    with third_party_to_log(log_path, keep=keep):
        sys.stderr = user_err()
        yield log_path

