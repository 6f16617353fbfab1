"""The output folder, checked before a run starts (stdlib only for a local folder, so the check
is instant; a remote URL is probed through fsspec), and the corpus, which must be local."""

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
    root and for read-only mounts); a folder that does not exist yet is created. A remote URL
    (``s3://bucket/prefix``) is probed the same way through fsspec: an unknown protocol, a
    missing bucket, missing credentials or an unreachable endpoint fail here, before anything
    starts."""
    url = str(url)
    if not is_local(url):
        _check_remote_out(url)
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


def _check_remote_out(url: str) -> None:
    try:
        import fsspec

        fs, root = fsspec.core.url_to_fs(url, use_listings_cache=False)
        probe = f"{root.rstrip('/')}/.write-probe-{uuid.uuid4().hex}"
        fs.pipe_file(probe, b"")
        fs.rm_file(probe)
    except Exception as exc:  # noqa: BLE001 - ImportError (no s3fs), ValueError (protocol), botocore, OSError
        hint = " (for s3:// set AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY and, off AWS, AWS_ENDPOINT_URL)" \
            if url.startswith("s3://") else ""
        raise ConfigError("config.bad_out", f"--out {url} is not a location we can write in: "
                          f"{type(exc).__name__}: {exc}{hint}") from exc


def check_corpus(text: str | os.PathLike) -> Path:
    """The corpus folder as a local path; a URL is ``config.bad_corpus`` (exit 2): stages decode
    videos and frame folders from a filesystem path, so the corpus must be local, or on a
    shared filesystem mounted at the same path on every dask worker."""
    text = str(text)
    if "://" in text and not text.startswith("file://"):
        raise ConfigError("config.bad_corpus", f"corpus {text} is a URL: the corpus must be a local folder "
                          "(with --runner dask, one that every worker sees at the same path, e.g. a shared mount); "
                          "only --out may be a URL (s3://bucket/prefix)")
    return Path(text.removeprefix("file://"))
