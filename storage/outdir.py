"""The output folder, checked before a run starts (stdlib only, so the check is instant)."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

from howtransfer.errors import ConfigError


def is_local(url: str) -> bool:
    return "://" not in str(url) or str(url).startswith("file://")


def local_path(url: str) -> Path:
    return Path(str(url).removeprefix("file://"))


def check_out(url: str | os.PathLike) -> None:
    """Raise ``config.bad_out`` unless ``url`` is (or can become) a folder we can write in.

    A local path is probed by creating and removing a file in it (permission bits alone lie for
    root and for read-only mounts); a folder that does not exist yet is created. Remote URLs are
    checked by the store when it writes."""
    url = str(url)
    if not is_local(url):
        return
    path = local_path(url)
    if path.exists() and not path.is_dir():
        raise ConfigError("config.bad_out", f"--out {url} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write-probe-{uuid.uuid4().hex}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ConfigError("config.bad_out", f"--out {url} is not a folder we can write in: "
                          f"{exc.strerror or exc}") from exc
