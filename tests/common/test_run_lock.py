"""The run lock and the clean-up of a failed start, on real files in one process
(a flock conflicts between two open files of one process as between two processes)."""

from __future__ import annotations

from pathlib import Path

import pytest

from scenaug.common.run_lock import LOCK_NAME, RunInUse, RunLock
from scenaug.common.runs import RunPaths
from scenaug.common.shell import remove_failed_start


def test_the_lock_file_goes_on_a_clean_exit_and_still_keeps_out_a_second_writer(tmp_path: Path) -> None:
    with RunLock(tmp_path, "learner"):
        assert (tmp_path / LOCK_NAME).is_file()
        with pytest.raises(RunInUse, match="learner pid"):
            RunLock(tmp_path, "trainer").__enter__()
    assert not (tmp_path / LOCK_NAME).exists()
    with RunLock(tmp_path, "trainer"):  # the next writer takes the directory at once
        with pytest.raises(RunInUse, match="trainer pid"):
            RunLock(tmp_path, "learner").__enter__()
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_failed_start_removes_only_the_directory_it_made_with_only_start_files(tmp_path: Path) -> None:
    made = RunPaths(tmp_path / "runs", "fresh").ensure()
    assert made.created
    (made.root / "config.toml").write_text("")
    (made.root / "logs").mkdir()
    assert remove_failed_start(made) and not made.root.exists()

    existing = RunPaths(tmp_path / "runs", "fresh").ensure()
    again = RunPaths(tmp_path / "runs", "fresh").ensure()  # a second start on a directory that is there
    assert not again.created and not remove_failed_start(again) and again.root.is_dir()

    (existing.root / "checkpoint.pt").write_text("")  # the run wrote something: never removed
    assert not remove_failed_start(existing) and (existing.root / "checkpoint.pt").is_file()


def test_a_failed_start_keeps_a_directory_that_a_live_writer_took_meanwhile(tmp_path: Path) -> None:
    """An actor made runs/<run>/ on the learner's host, the learner then took it; the actor's
    refused start must not remove the live run's config.toml and lock."""
    made = RunPaths(tmp_path / "runs", "shared").ensure()
    with RunLock(made.root, "learner"):
        (made.root / "config.toml").write_text("")
        assert not remove_failed_start(made)
        assert (made.root / "config.toml").is_file() and (made.root / LOCK_NAME).is_file()
