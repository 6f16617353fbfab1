"""Where an export's third-party output (FFmpeg's encoder lines) goes: beside the runs it read
when that folder is ours to write, else the local temp folder (a bucket, a read-only store)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from flows.cli import export_log_path


def test_a_local_output_folder_keeps_the_exports_log_beside_the_runs(tmp_path):
    (tmp_path / "logs").mkdir()
    assert export_log_path(str(tmp_path), "X") == tmp_path / "logs" / "export-X.log"


TEMP = Path(tempfile.gettempdir()) / "howtransfer" / "logs"


def test_a_bucket_logs_to_the_temp_folder():
    assert export_log_path("s3://bucket/prefix", "X") == TEMP / "export-X.log"


def test_a_read_only_folder_logs_to_the_temp_folder(tmp_path, monkeypatch):
    tmp_path.chmod(0o555)
    if os.geteuid() == 0:  # root writes in any folder: the folder is read-only as far as os.access says
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == tmp_path and mode & os.W_OK else real(p, mode))
    try:
        assert export_log_path(str(tmp_path), "X") == TEMP / "export-X.log"
    finally:
        tmp_path.chmod(0o755)
