"""The run directory (common/runs.py): checked writable at start; end-of-run
records that fail to write are logged, never raised."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

from scenaug.common.errors import RunDirError
from scenaug.common.runs import RunPaths, write_text_safely


def test_ensure_creates_the_run_and_leaves_no_probe(tmp_path: Path) -> None:
    paths = RunPaths(tmp_path, "r").ensure()
    assert paths.root.is_dir() and list(paths.root.iterdir()) == []


def test_ensure_under_a_regular_file_is_one_error_line(tmp_path: Path) -> None:
    blocker = tmp_path / "runs"
    blocker.write_text("not a directory")
    with pytest.raises(RunDirError) as info:
        RunPaths(blocker, "r").ensure()
    msg = str(info.value)
    assert "\n" not in msg and str(blocker / "r") in msg and "cannot create" in msg and "errno" in msg


def test_a_failed_summary_write_is_logged_not_raised(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    (tmp_path / "actors").write_text("a file where the folder should be")
    target = tmp_path / "actors" / "a-1.json"
    with caplog.at_level(logging.ERROR):
        assert write_text_safely(target, "{}", "the actor summary") is False
    assert f"could not write the actor summary {target}" in caplog.text
    good = tmp_path / "ok.json"
    assert write_text_safely(good, json.dumps({"a": 1}), "a summary") is True
    assert json.loads(good.read_text()) == {"a": 1} and sorted(p.name for p in tmp_path.iterdir()) == ["actors", "ok.json"]
