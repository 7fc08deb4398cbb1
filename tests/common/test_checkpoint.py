"""Checkpoints (common/checkpoint.py): atomic, pickle-free, digest-verified, the previous kept."""

from __future__ import annotations

import json
import logging
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.common.errors import CheckpointError
from scenaug.common.checkpoint import (
    HOLD_ENV, load_checkpoint, load_resumable, payload_digest, previous_path, save_checkpoint,
)  # fmt: skip


def test_missing_and_corrupt_files_name_the_path(tmp_path: Path) -> None:
    missing = tmp_path / "nope.pt"
    with pytest.raises(CheckpointError, match=f"checkpoint {missing}: no such file"):
        load_checkpoint(missing)
    path = tmp_path / "c.pt"
    save_checkpoint(path, {"x": torch.ones(1000)})
    path.write_bytes(path.read_bytes()[:200])  # truncated
    with pytest.raises(CheckpointError, match="corrupt") as info:
        load_checkpoint(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    path.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(path)


def test_pickled_objects_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    with pytest.raises(CheckpointError, match="object"):
        save_checkpoint(path, {"x": object()})
    torch.save({"x": Path("/")}, path)  # pickles a non-allowlisted class
    with pytest.raises(CheckpointError, match="corrupt or not a checkpoint"):
        load_checkpoint(path)


def test_failed_write_keeps_the_old_checkpoint(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "c.pt"
    save_checkpoint(path, {"v": 1})

    def boom(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(path, {"v": 2})
    monkeypatch.undo()
    assert load_checkpoint(path) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["c.pt"]


def test_the_hold_leaves_writes_alone_unless_armed_for_their_target(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    arm, path = tmp_path / "arm", tmp_path / "checkpoint.pt"
    monkeypatch.setenv(HOLD_ENV, str(arm))
    save_checkpoint(path, {"v": 1})  # set but not armed
    arm.write_text("best.pt")
    save_checkpoint(path, {"v": 2})  # armed for another target
    assert load_checkpoint(path) == {"v": 2} and arm.read_text() == "best.pt"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm", "checkpoint.pt"]


def test_an_armed_hold_stops_the_writer_between_the_temp_file_and_the_rename(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A forked writer stops itself (waitpid sees it stopped: no polling) with the new state
    complete in its temp file and the old one in place; SIGCONT lets the rename happen."""
    arm, path = tmp_path / "arm", tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"v": 1})
    monkeypatch.setenv(HOLD_ENV, str(arm))
    arm.write_text("checkpoint.pt")
    pid = os.fork()
    if pid == 0:  # the writer
        code = 1
        try:
            save_checkpoint(path, {"v": 2})
            code = 0
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, os.WUNTRACED)
    assert os.WIFSTOPPED(status), f"the writer did not stop (status {status})"  # else it has ended, reaped
    try:
        temp = Path(json.loads((tmp_path / "arm.held").read_text())["temp"])
        assert load_checkpoint(path) == {"v": 1} and load_checkpoint(temp) == {"v": 2} and not arm.exists()
    finally:
        os.kill(pid, signal.SIGCONT)
        _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
    assert load_checkpoint(path) == {"v": 2} and not temp.exists()


def _damage(path: Path, n: int = 64, seed: int = 0) -> None:
    """``n`` random bytes written over the middle of ``path`` (what the disk probe did)."""
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + n] = np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))


def test_64_random_bytes_in_the_middle_are_caught_by_the_digest_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"weights": torch.linspace(-1, 1, 50_000), "steps": 7})
    assert load_checkpoint(path)["steps"] == 7  # the digest is not part of what a load returns
    _damage(path)
    with pytest.raises(CheckpointError, match="damaged on disk") as info:  # it used to load: finite garbage
        load_checkpoint(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_the_previous_checkpoint_is_kept_and_taken_with_one_line_when_the_newest_is_damaged(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "checkpoint.pt"
    for v in (1, 2, 3):
        save_checkpoint(path, {"v": v, "w": torch.full((20_000,), float(v))}, keep_previous=True)
    prev = previous_path(path)
    assert prev.name == "checkpoint.prev.pt" and load_checkpoint(prev)["v"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.prev.pt", "checkpoint.pt"]  # no temp left
    assert load_resumable(path)[0]["v"] == 3
    _damage(path)
    with caplog.at_level(logging.WARNING):
        state, where = load_resumable(path)
    assert (state["v"], where) == (2, prev)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "damaged on disk" in lines[0] and f"resuming from the previous checkpoint {prev}" in lines[0]
    _damage(prev)
    with pytest.raises(CheckpointError, match="and the previous one") as info:
        load_resumable(path)
    assert str(path) in str(info.value) and str(prev) in str(info.value) and "\n" not in str(info.value)


def test_a_checkpoint_without_a_digest_loads_with_one_warning(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "old.pt"
    torch.save({"v": 1, "w": torch.ones(3)}, path)  # what the code before digests wrote
    with caplog.at_level(logging.WARNING):
        state = load_checkpoint(path)
    assert state["v"] == 1
    assert [r.getMessage() for r in caplog.records] == [
        f"checkpoint {path} has no digest (written before checkpoints carried one): loaded unverified"
    ]


def test_the_digest_covers_keys_types_and_every_tensor_byte() -> None:
    base = {"a": torch.zeros(4), "b": [1, 2.0, "x", None, (True,)], 3: {"n": np.int64(5)}}
    digest = payload_digest(base)
    assert payload_digest({**base, "a": torch.zeros(4, dtype=torch.float64)}) != digest  # dtype
    assert payload_digest({**base, "a": torch.zeros(2, 2)}) != digest  # shape
    bumped = torch.zeros(4)
    bumped[3] = 1e-45  # one bit of one value
    assert payload_digest({**base, "a": bumped}) != digest
    assert payload_digest({**base, "b": [1, 2, "x", None, (True,)]}) != digest  # 2.0 is not 2
    assert payload_digest({**base, "b": [1, 2.0, "x", None, [True]]}) != digest  # a tuple is not a list
