"""The replay log (learner/replay/log.py, replay_chunks.py): real files in a temporary run directory.

What a crash leaves (a torn last chunk) is made the way a crash makes it: by cutting or
overwriting the bytes of the file the log wrote, then opening the log again.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.errors import CheckpointError
from scenaug.common.runs import Identity
from scenaug.learner.replay.chunks import chunk_name
from scenaug.learner.replay.log import ReplayLog

WIDTH = 6
A, B = Identity("a0", "inc-a"), Identity("a1", "inc-b")


def rows(first: int, n: int) -> np.ndarray:
    """n replay rows whose values say which row they are (row k holds k + 0.5 everywhere)."""
    return np.repeat(np.arange(first, first + n, dtype=np.float32)[:, None] + 0.5, WIDTH, axis=1)


def open_log(directory: Path, chunk_rows: int = 8, capacity: int = 1000, **kw: object) -> ReplayLog:
    return ReplayLog.open(directory, WIDTH, chunk_rows, capacity, **kw)  # type: ignore[arg-type]


def fill(log: ReplayLog, batches: list[tuple[Identity, int, int]]) -> None:
    """Append (identity, first_seq, n) batches; the rows' values are their global row numbers."""
    for ident, first, n in batches:
        log.append(ident, first, rows(log.end, n), np.zeros(n, np.uint32))


def read_back(log: ReplayLog, start: int = 0) -> tuple[list[float], list[tuple[int, int]]]:
    """(row values, (identity index, seq)) of every record from ``start`` on, in log order."""
    values: list[float] = []
    keys: list[tuple[int, int]] = []
    for _, records in log.records(start):
        values += records["row"][:, 0].tolist()
        keys += list(zip(records["ident"].tolist(), records["seq"].tolist()))
    return values, keys


def test_rows_and_identities_survive_a_restart_across_sealed_chunks(tmp_path: Path) -> None:
    log = open_log(tmp_path / "replay")
    fill(log, [(A, 0, 5), (B, 0, 7), (A, 5, 6)])  # 18 rows: chunks 0 and 1 sealed, 2 open
    assert log.commit() == {A: 11, B: 7}
    log.close()
    sealed = np.load(tmp_path / "replay" / chunk_name(1, sealed=True), mmap_mode="r")  # a plain .npy file
    assert sealed.shape == (8,) and sealed["row"][:, 0].tolist() == [k + 0.5 for k in range(8, 16)]

    again = open_log(tmp_path / "replay")
    assert (again.end, again.committed, again.identities) == (18, 18, [A, B])
    assert again.durable == again.positions == {A: 11, B: 7}
    values, keys = read_back(again)
    assert values == [k + 0.5 for k in range(18)]
    assert keys == [(0, s) for s in range(5)] + [(1, s) for s in range(7)] + [(0, s) for s in range(5, 11)]
    fill(again, [(B, 7, 3)])  # appends go on after what was read back
    assert read_back(again, 18)[1] == [(1, 7), (1, 8), (1, 9)]


def test_a_torn_last_chunk_is_cut_at_its_last_whole_record(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    log = open_log(tmp_path / "replay", chunk_rows=16)
    fill(log, [(A, 0, 4), (A, 4, 4)])
    log.close()
    part = tmp_path / "replay" / chunk_name(0, sealed=False)
    size = log.dtype.itemsize
    with open(part, "r+b") as f:  # a crash: record 6 half overwritten, and half of a 9th record written
        f.seek(len(log._header) + 6 * size + 10)
        f.write(b"\xff" * 20)
        f.seek(0, os.SEEK_END)
        f.write(b"\x01" * (size // 2))
    with caplog.at_level(logging.WARNING, logger="scenaug.learner"):
        again = open_log(tmp_path / "replay", chunk_rows=16)
    assert any("cut off: a write torn by a crash" in r.getMessage() and "(6 records)" in r.getMessage()
               for r in caplog.records)  # fmt: skip
    assert again.end == 6 and again.positions == {A: 6}
    assert part.stat().st_size == len(log._header) + 6 * size
    fill(again, [(A, 6, 2)])  # the resent rows land where the torn ones were
    again.close()
    assert read_back(open_log(tmp_path / "replay", chunk_rows=16))[1] == [(0, s) for s in range(8)]


def test_a_chunk_torn_in_its_header_starts_again_and_a_foreign_one_is_refused(tmp_path: Path) -> None:
    log = open_log(tmp_path / "replay")
    fill(log, [(A, 0, 8)])  # chunk 0 sealed; chunk 1 opened with its header only
    log.close()
    part = tmp_path / "replay" / chunk_name(1, sealed=False)
    os.truncate(part, 7)
    again = open_log(tmp_path / "replay")
    assert again.end == 8 and part.stat().st_size == len(log._header)
    again.close()
    part.write_bytes(b"not a chunk of this log at all" * 10)
    with pytest.raises(CheckpointError, match="not a chunk of this log"):
        open_log(tmp_path / "replay")


def test_capacity_bounds_the_chunks_kept_once_a_checkpoint_counts_them(tmp_path: Path) -> None:
    log = open_log(tmp_path / "replay", chunk_rows=8, capacity=20)
    fill(log, [(A, 8 * k, 8) for k in range(12)])  # 96 rows, 12 chunks
    files = sorted(p.name for p in (tmp_path / "replay").glob("chunk-*"))
    assert len(files) == 13  # before any checkpoint, nothing is deleted: rows since the last one are needed
    log.protect_from(log.end)  # a checkpoint counts all 96
    kept = read_back(log)[0]
    assert 20 <= len(kept) < 20 + 8  # capacity <= rows on disk < capacity + chunk_rows
    assert kept == [k + 0.5 for k in range(96 - len(kept), 96)]  # the newest ones
    assert log.first_row == 96 - len(kept)
    log.clear()  # a stage switch empties the replay: the log keeps nothing it would rebuild from
    fill(log, [(A, 96, 8)])
    assert read_back(log)[0] == [k + 0.5 for k in range(96, 104)]


def test_fsync_cadence_commits_once_per_period_and_only_new_rows(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    now = [0.0]
    log = open_log(tmp_path / "replay", chunk_rows=10_000, fsync_period_s=1.0, clock=lambda: now[0])
    calls: list[int] = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append(fd), real_fsync(fd))[1])
    acks = []
    for step in range(40):  # 10 s of a batch every 0.25 s, then 2 s with nothing new
        now[0] = step * 0.25
        if step < 32:
            fill(log, [(A, 4 * step, 4)])
        if (durable := log.tick()) is not None:
            acks.append((now[0], durable[A]))
    assert [t for t, _ in acks] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]  # none once nothing is new
    assert [p for _, p in acks] == [4 * min(4 * k + 1, 32) for k in range(1, 9)]  # everything written by then
    assert calls.count(log._fd) == 8 == log.fsyncs  # one data fsync per commit


def test_another_row_width_is_refused_with_one_line(tmp_path: Path) -> None:
    open_log(tmp_path / "replay").close()
    with pytest.raises(CheckpointError, match="rows of 6 values; this learner writes format 2, rows of 9"):
        ReplayLog.open(tmp_path / "replay", 9, 8, 1000)


def test_a_full_disk_holds_the_rows_in_order_acknowledges_nothing_and_writes_them_once_there_is_room(
    tmpfs: Callable[[str], Path], caplog: pytest.LogCaptureFixture
) -> None:
    disk = tmpfs("256k")
    log = open_log(disk / "replay", chunk_rows=100_000)
    fill(log, [(A, 0, 8)])
    assert log.commit() == {A: 8}
    filler = disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
    try:
        with pytest.raises(OSError, match="No space left"):  # take every block left
            while True:
                os.write(fd, b"\0" * 4096)
    finally:
        os.close(fd)
    with caplog.at_level(logging.ERROR, logger="scenaug.learner"):
        for k in range(1, 40):  # 39 batches of 8 rows: more than the page's worth that fit
            fill(log, [(A, 8 * k, 8)])
    assert log.error is not None and log.queued > 0
    assert any("write failed: No space left on device" in r.getMessage() for r in caplog.records)
    with pytest.raises(OSError, match="records not written"):
        log.commit()
    assert log.durable == {A: 8}  # nothing more is acknowledged while rows are held
    filler.unlink()
    assert log.commit() == {A: 320} and log.error is None and log.queued == 0
    log.close()
    assert read_back(open_log(disk / "replay", chunk_rows=100_000))[1] == [(0, s) for s in range(320)]


def _record_offset(log: ReplayLog, record: int) -> int:
    return len(log._header) + record * log.dtype.itemsize


def test_a_flipped_byte_in_an_acknowledged_record_costs_that_record_alone(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    log = open_log(tmp_path / "replay", chunk_rows=64)
    fill(log, [(A, 0, 10), (B, 0, 10), (A, 10, 10)])
    assert log.commit() == {A: 20, B: 10}  # all 30 acknowledged: no actor holds them any more
    fill(log, [(B, 10, 4)])  # and 4 never committed
    log.close()
    part = tmp_path / "replay" / chunk_name(0, sealed=False)
    with open(part, "r+b") as f:  # one byte of record 5's row
        f.seek(_record_offset(log, 5) + 3)
        byte = f.read(1)
        f.seek(-1, os.SEEK_CUR)
        f.write(bytes([byte[0] ^ 0x10]))
    with caplog.at_level(logging.WARNING, logger="scenaug.learner"):
        again = open_log(tmp_path / "replay", chunk_rows=64)
    values, keys = read_back(again)
    assert len(values) == 33 and 5.5 not in values  # the other 33 rows, the 4 unsynced ones too
    assert keys == [(0, s) for s in range(10) if s != 5] + [(1, s) for s in range(10)] + [(0, s) for s in range(10, 20)] + [
        (1, s) for s in range(10, 14)
    ]
    assert [(r.row, r.ident, r.seq, r.what, r.acknowledged) for r in again.lost] == [(5, A, 5, "checksum mismatch", True)]
    assert again.positions == {A: 20, B: 14} and again.end == 34
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "record 5 (row 5, a0:inc-a seq 5): checksum mismatch" in lines[0]
    assert "acknowledged, so the actors will not resend them" in lines[0] and "page cache" not in lines[0]


@pytest.mark.parametrize("checksummed", [False, True], ids=["raw", "crc-recomputed"])
def test_nan_huge_and_infinite_values_in_a_sealed_chunk_are_dropped_and_named(tmp_path: Path, checksummed: bool) -> None:
    """NaN, 1e30 (in an action: beyond what ingest accepts) and -inf in three records of a
    sealed chunk: with their checksums left as they were, or recomputed to match."""
    check = __import__("scenaug.learner.replay.uniform", fromlist=["row_checks"]).row_checks(2, 1)  # width 2*2+1+2 = 7
    log = ReplayLog.open(tmp_path / "replay", 7, 8, 1000, check_rows=check)
    for first in (0, 4, 8):
        good = np.full((4, 7), 0.5, np.float32)
        good[:, 6] = 0.0  # done
        log.append(A, first, good, np.zeros(4, np.uint32))
    log.commit()
    log.close()
    sealed = tmp_path / "replay" / chunk_name(0, sealed=True)
    records = np.load(sealed, mmap_mode="r+")
    for k, col, value in ((1, 0, np.nan), (3, 2, 1e30), (6, 3, -np.inf)):  # obs, action, reward
        records["row"][k, col] = value
    if checksummed:
        records["crc"] = __import__("scenaug.learner.replay.chunks", fromlist=["record_crc"]).record_crc(records)
    records.flush()
    del records
    again = ReplayLog.open(tmp_path / "replay", 7, 8, 1000, check_rows=check)
    got = [r for _, recs in again.records(0) for r in recs["row"].tolist()]
    assert len(got) == 9 and np.isfinite(got).all() and np.abs(np.asarray(got)[:, 2]).max() <= 1
    whats = [r.what for r in again.lost]
    if checksummed:
        assert whats == ["a NaN or infinite value", "an action outside [-1, 1]", "a NaN or infinite value"]
    else:
        assert whats == ["checksum mismatch"] * 3
    assert [(r.row, r.ident, r.seq) for r in again.lost] == [(1, A, 1), (3, A, 3), (6, A, 6)]


def test_a_deleted_index_is_rebuilt_from_the_journal_and_the_chunks_losing_no_row(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    log = open_log(tmp_path / "replay")
    fill(log, [(A, 0, 5), (B, 0, 7)])
    log.clear()  # a stage switch at row 12: a resume rebuilds from there
    fill(log, [(A, 5, 6)])  # 18 rows: chunks 0 and 1 sealed, 2 open
    log.commit()
    log_id = log.log_id
    log.close()
    (tmp_path / "replay" / "index.json").unlink()
    with caplog.at_level(logging.WARNING, logger="scenaug.learner"):
        again = open_log(tmp_path / "replay")
    assert any("index.json was missing; rebuilt from identities.jsonl and the chunks (18 rows, 2 identities, "
               "nothing deleted)" in r.getMessage() for r in caplog.records)  # fmt: skip
    assert (again.log_id, again.end, again.identities, again.cleared_at) == (log_id, 18, [A, B], 12)
    assert again.positions == {A: 11, B: 7} and (tmp_path / "replay" / "index.json").exists()
    assert read_back(again)[1] == [(0, s) for s in range(5)] + [(1, s) for s in range(7)] + [(0, s) for s in range(5, 11)]


def test_without_index_and_journal_the_log_is_refused_in_one_line_and_kept(tmp_path: Path) -> None:
    log = open_log(tmp_path / "replay")
    fill(log, [(A, 0, 12)])
    log.close()
    (tmp_path / "replay" / "index.json").unlink()
    (tmp_path / "replay" / "identities.jsonl").unlink()
    with pytest.raises(CheckpointError, match="index.json is missing and so is identities.jsonl") as info:
        open_log(tmp_path / "replay")
    assert "nothing was deleted" in str(info.value) and "\n" not in str(info.value)
    assert sorted(p.name for p in (tmp_path / "replay").iterdir()) == ["chunk-000000.npy", "chunk-000001.npy.part"]


def test_a_format_1_log_is_migrated_on_open(tmp_path: Path) -> None:
    import json

    log = open_log(tmp_path / "replay")
    fill(log, [(A, 0, 3), (B, 0, 2)])
    log.commit()
    log.close()
    index_path = tmp_path / "replay" / "index.json"
    index = json.loads(index_path.read_text())
    index_path.write_text(json.dumps({**index, "format": 1}))  # what the code before the journal wrote
    (tmp_path / "replay" / "identities.jsonl").unlink()
    again = open_log(tmp_path / "replay")
    again.close()
    assert json.loads(index_path.read_text())["format"] == 2
    index_path.unlink()  # and now an index lost is rebuilt
    assert open_log(tmp_path / "replay").identities == [A, B]
