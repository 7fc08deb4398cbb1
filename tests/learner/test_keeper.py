"""A failing disk must not kill the learner (learner/keeper.py, learner/checkpoint.py).

The keeper is driven by an injected writer and clock (root ignores permission
bits, so a read-only directory proves nothing here); save_checkpoint itself
is run against a real full tmpfs where the test may mount one.
"""

from __future__ import annotations

import errno
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.checkpoint import load_checkpoint, remove_stale_temps, save_checkpoint
from scenaug.learner.keeper import CheckpointKeeper


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Disk:
    """A writer that fails while ``full`` is set, as save_checkpoint does on ENOSPC."""

    def __init__(self) -> None:
        self.full = False
        self.written = 0

    def write(self) -> None:
        if self.full:
            raise OSError(errno.ENOSPC, "No space left on device", "/run/checkpoint.pt")
        self.written += 1


def test_failures_are_logged_flagged_retried_with_backoff_and_cleared(caplog: pytest.LogCaptureFixture) -> None:
    clock, disk = Clock(), Disk()
    keeper = CheckpointKeeper(disk.write, Path("/run/checkpoint.pt"), period_s=60.0, first_retry_s=2.0, clock=clock)
    assert not keeper.due() and keeper.stats() == {"learner/checkpoint_failing": 0, "learner/checkpoint_failures": 0}
    disk.full = True
    delays = []
    for _ in range(7):
        clock.t = keeper.next_at
        assert keeper.due()
        with caplog.at_level(logging.ERROR, "scenaug.learner"):
            assert keeper.save() is False
        delays.append(keeper.next_at - clock.t)
    assert delays == [2.0, 4.0, 8.0, 16.0, 32.0, 60.0, 60.0]  # doubling, capped at the period
    assert keeper.stats() == {"learner/checkpoint_failing": 1, "learner/checkpoint_failures": 7}
    line = caplog.records[-1].getMessage()
    assert "/run/checkpoint.pt" in line and "errno 28" in line and "ENOSPC" in line
    assert not keeper.exhausted  # max_failures = 0: never asks to stop
    disk.full = False
    clock.t = keeper.next_at
    assert keeper.save() is True and disk.written == 1
    assert keeper.next_at == clock.t + 60.0
    assert keeper.stats() == {"learner/checkpoint_failing": 0, "learner/checkpoint_failures": 7}


def test_max_failures_asks_to_stop_after_that_many_in_a_row() -> None:
    clock, disk = Clock(), Disk()
    keeper = CheckpointKeeper(disk.write, Path("ck.pt"), period_s=0.5, max_failures=2, clock=clock)
    disk.full = True
    assert not keeper.save() and not keeper.exhausted
    assert keeper.retry_delay_s() == 0.5  # the first retry never waits longer than the period
    assert not keeper.save() and keeper.exhausted


def test_other_errors_are_bugs_and_propagate() -> None:
    def broken() -> None:
        raise TypeError("a bug")

    with pytest.raises(TypeError):
        CheckpointKeeper(broken, Path("ck.pt"), period_s=1.0).save()


def test_stale_temp_files_are_removed_and_counted(tmp_path: Path) -> None:
    stale = [tmp_path / ".checkpoint.pt.k2j4.tmp", tmp_path / ".best.pt.x9z.tmp"]
    keep = [tmp_path / "checkpoint.pt", tmp_path / "notes.tmp", tmp_path / ".checkpoint.pt.x"]
    for p in stale + keep:
        p.write_bytes(b"x")
    assert remove_stale_temps(tmp_path) == 2
    assert not any(p.exists() for p in stale) and all(p.exists() for p in keep)
    assert remove_stale_temps(tmp_path) == 0


@pytest.fixture
def tiny_tmpfs(tmpfs: Callable[[str], Path]) -> Path:
    """A 1 MiB tmpfs (root only; skipped where mount is not permitted)."""
    return tmpfs("1m")


def test_full_disk_raises_oserror_keeps_the_last_checkpoint_and_no_temp(tiny_tmpfs: Path) -> None:
    path = tiny_tmpfs / "checkpoint.pt"
    save_checkpoint(path, {"a": np.arange(10)})
    with pytest.raises(OSError) as info:  # torch's own error is a RuntimeError about the zip stream
        save_checkpoint(path, {"a": np.zeros(400_000, np.float32)})
    assert info.value.errno == errno.ENOSPC and str(path) in str(info.value)
    assert np.array_equal(np.asarray(load_checkpoint(path)["a"]), np.arange(10))
    assert sorted(p.name for p in tiny_tmpfs.iterdir()) == ["checkpoint.pt"]
