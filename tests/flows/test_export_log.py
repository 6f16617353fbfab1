"""Where an export's third-party output (FFmpeg's encoder lines) goes: beside the runs it read
when that folder is ours to write, else the local temp folder (a bucket, a read-only store)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

from flows.cli import export_log_path


def test_a_local_output_folder_keeps_the_exports_log_beside_the_runs(tmp_path):
    (tmp_path / "logs").mkdir()
    assert export_log_path(str(tmp_path), "X") == tmp_path / "logs" / "export-X.log"


TEMP = Path(tempfile.gettempdir()) / "howtransfer" / "logs"


def test_a_bucket_logs_to_the_temp_folder():
    assert export_log_path("s3://bucket/prefix", "X") == TEMP / "export-X.log"


def test_a_read_only_folder_logs_to_the_temp_folder(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes in a read-only folder")
    tmp_path.chmod(0o555)
    try:
        assert export_log_path(str(tmp_path), "X") == TEMP / "export-X.log"
    finally:
        tmp_path.chmod(0o755)
