"""The replay log: every transition the learner accepted, on disk, so that a kill -9 loses none.

Layout of ``runs/<run>/replay/``::

    index.json             format, log id, row width, chunk size, the identity table, what the
                           last commit made durable (rows, per-identity positions), the last clear
    chunk-000000.npy       a sealed chunk: exactly chunk_rows records, a plain .npy file
    chunk-000001.npy       (``np.load(path, mmap_mode="r")`` reads one)
    chunk-000002.npy.part  the open chunk: the same .npy header, records appended

Global row g is record ``g % chunk_rows`` of chunk ``g // chunk_rows``; the record (a
replay row, its identity's index in the table, flags, sequence number, CRC32) and the chunk
files are :mod:`scenaug.learner.replay_chunks`.

Durability, in order:

* :meth:`ReplayLog.append` writes whole records at their offset (``os.pwrite``; in the page
  cache, so they survive a killed process at once). A new identity enters the table
  (index.json, fsynced) before any record of it is written.
* :meth:`ReplayLog.commit` (every ``fsync_period_s``, :meth:`tick`) fsyncs the open chunk,
  then rewrites index.json (temp, fsync, rename, directory fsync) with the rows and the
  per-identity positions now durable: what the learner acknowledges to the actors.
* A full chunk is sealed: fsync, rename ``.part`` to ``.npy``, directory fsync.
* A write that fails (a full disk) keeps its records queued in memory, in order, and
  retries them on the next append or tick; nothing is committed while any is queued, so
  acknowledgements stop and the actors keep (and, after a restart, resend) what is not on disk.

After a crash, :meth:`ReplayLog.open` keeps the open chunk's records up to the first torn
one (a short record, a CRC mismatch, an unknown identity), cuts the rest off with one log
line and fsyncs what it kept. A sealed chunk was fsynced before its rename: it is whole.

Disk is bounded: a sealed chunk is deleted once all its rows are older than the newest
``capacity`` rows (or the last :meth:`clear`) and than the last checkpoint's position
(:meth:`protect_from`), so the log holds fewer than ``capacity + chunk_rows`` rows, plus
those accepted since the last checkpoint when more than ``capacity`` arrive between two.

    log = ReplayLog.open(run / "replay", row_width=72, chunk_rows=16384, capacity=500_000)
    log.append(ident, first_seq, rows, flags)   # per accepted batch
    durable = log.tick()                        # {Identity: next seq on disk} when it committed
    for first_row, records in log.records(start): ...   # on resume
    log.close()
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import shutil
import time
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from scenaug.common.errors import CheckpointError
from scenaug.common.runs import Identity, atomic_write_text, describe_os_error
from scenaug.learner.replay_chunks import (
    FORMAT, INDEX, Records, chunk_files, chunk_name, fsync_dir, keep_whole_records, npy_header, record_crc, record_dtype,
)  # fmt: skip

log = logging.getLogger("scenaug.learner")


class ReplayLog:
    """An append-only, chunked, fsynced log of accepted transitions (see the module docstring)."""

    def __init__(
        self, directory: Path, row_width: int, chunk_rows: int, capacity: int,
        fsync_period_s: float = 1.0, clock: Callable[[], float] = time.monotonic,
    ) -> None:  # fmt: skip
        """Use :meth:`open`, which creates the files or reads them back."""
        self.directory, self.row_width, self.chunk_rows = directory, row_width, chunk_rows
        self.capacity, self.fsync_period_s, self._clock = capacity, fsync_period_s, clock
        self.dtype = record_dtype(row_width)
        self._header = npy_header(self.dtype, chunk_rows)
        self.log_id = secrets.token_hex(4)
        self.identities: list[Identity] = []
        self._index_of: dict[Identity, int] = {}
        self._table_durable = 0
        """How many identities index.json holds on disk."""
        self.end = 0
        """Global rows written (the next row's position)."""
        self.committed = 0
        """Rows durable at the last commit."""
        self.cleared_at = 0
        """Rows before this were dropped from replay by a clear (a stage switch)."""
        self.first_chunk = 0
        self.positions: dict[Identity, int] = {}
        """Per identity, the sequence number after its last written row."""
        self.durable: dict[Identity, int] = {}
        """``positions`` as of the last commit: what is on disk for sure."""
        self.fsyncs = 0
        """Data fsyncs (commits and seals), for the cadence's tests and stats."""
        self.error: OSError | None = None
        """The last failed write, while records are queued."""
        self._protect = 0
        self._queue: deque[Records] = deque()
        self._last_commit = clock()
        self._fd = -1
        self._part = 0
        """The open chunk's number."""
        self._index_stale = False
        """index.json lags a clear that could not be written at once."""

    # ---- opening -------------------------------------------------------
    @classmethod
    def open(
        cls, directory: Path, row_width: int, chunk_rows: int, capacity: int,
        fsync_period_s: float = 1.0, clock: Callable[[], float] = time.monotonic,
    ) -> ReplayLog:  # fmt: skip
        """The log in ``directory``: read back (torn tail cut off) or, if there is none, created."""
        index_path = directory / INDEX
        if not index_path.exists():
            made = cls(directory, row_width, chunk_rows, capacity, fsync_period_s, clock)
            cls.remove(directory)  # without its index, nothing in it can be read back
            directory.mkdir(parents=True, exist_ok=True)
            made._write_index()
            made._open_part(0, new=True)
            return made
        try:
            index = json.loads(index_path.read_text())
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"replay log {index_path}: unreadable ({exc})") from exc
        if index.get("format") != FORMAT or index.get("row_width") != row_width:
            raise CheckpointError(
                f"replay log {index_path}: format {index.get('format')}, rows of {index.get('row_width')} values; "
                f"this learner writes format {FORMAT}, rows of {row_width}"
            )
        made = cls(directory, row_width, int(index["chunk_rows"]), capacity, fsync_period_s, clock)
        made._load_index(index)
        made._reopen_chunks()
        return made

    @staticmethod
    def remove(directory: Path) -> None:
        """Delete a log (one that belongs to no checkpoint being resumed)."""
        shutil.rmtree(directory, ignore_errors=True)

    def _load_index(self, index: dict[str, Any]) -> None:
        self.log_id, self.cleared_at = str(index["log_id"]), int(index["cleared_at"])
        self.identities = [Identity(str(a), str(i)) for a, i in index["identities"]]
        self._index_of = {ident: k for k, ident in enumerate(self.identities)}
        self._table_durable = len(self.identities)
        self.committed = int(index["committed"])
        self.durable = {self.identities[int(k)]: int(p) for k, p in index["positions"]}

    def _reopen_chunks(self) -> None:
        sealed_bytes = len(self._header) + self.chunk_rows * self.dtype.itemsize
        self.first_chunk, last, has_part = chunk_files(self.directory, sealed_bytes)
        path = self.directory / chunk_name(last, sealed=False)
        kept = keep_whole_records(path, self._header, self.dtype, len(self.identities)) if has_part else None
        self._open_part(last, new=kept is None)
        self.end = last * self.chunk_rows + (kept or 0)
        self.positions = dict(self.durable)
        for _, records in self.records(max(self.committed, self.first_row)):
            self._note_written(records)
        os.fsync(self._fd)  # what was read back (maybe only in the page cache) is now on disk
        self.fsyncs += 1
        if self.end < self.committed:
            log.warning("replay log %s ends at row %d, before its last commit at %d", self.directory, self.end, self.committed)
        self.committed = self.end
        self.durable = dict(self.positions)

    # ---- writing -------------------------------------------------------
    @property
    def queued(self) -> int:
        """Records waiting for a write that failed (a full disk) to be retried."""
        return sum(len(r) for r in self._queue)

    def append(self, ident: Identity, first_seq: int, rows: np.ndarray, flags: np.ndarray) -> None:
        """Add ``rows`` (N replay rows) of ``ident``, numbered ``first_seq`` on. Never raises
        OSError: a failed write is queued and retried (see :attr:`error`, :attr:`queued`)."""
        if ident not in self._index_of:
            self._index_of[ident] = len(self.identities)
            self.identities.append(ident)
        records = np.zeros(len(rows), dtype=self.dtype)
        records["row"], records["ident"], records["flags"] = rows, self._index_of[ident], flags
        records["seq"] = first_seq + np.arange(len(rows))
        records["crc"] = record_crc(records)
        self._queue.append(records)
        self._write_queued()

    def _write_queued(self) -> None:
        try:
            if self._table_durable < len(self.identities):
                self._write_index()  # an identity is on disk before any record of it
            if self._fd < 0:  # opening the next chunk failed: again
                self._open_part(self._part, new=True)
            if self.end == (self._part + 1) * self.chunk_rows:  # a seal that failed: again
                self._seal()
            while self._queue:
                records = self._queue[0]
                n = min(len(records), (self._part + 1) * self.chunk_rows - self.end)
                offset = len(self._header) + (self.end - self._part * self.chunk_rows) * self.dtype.itemsize
                self._pwrite(self._fd, records[:n].tobytes(), offset)
                self.end += n
                self._note_written(records[:n])
                if n == len(records):
                    self._queue.popleft()
                else:
                    self._queue[0] = records[n:]
                if self.end == (self._part + 1) * self.chunk_rows:
                    self._seal()
        except OSError as exc:
            if self.error is None:
                log.error("replay log %s: write failed: %s; %d records held in memory, retried; "
                          "no acknowledgement until they are written", self.directory, describe_os_error(exc),
                          self.queued)  # fmt: skip
            self.error = exc
            return
        if self.error is not None:
            log.warning("replay log %s written again", self.directory)
        self.error = None

    @staticmethod
    def _pwrite(fd: int, data: bytes, offset: int) -> None:
        view = memoryview(data)
        while view:
            done = os.pwrite(fd, view, offset)
            view, offset = view[done:], offset + done

    def _note_written(self, records: Records) -> None:
        idents, seqs = records["ident"], records["seq"]
        if len(records) and idents[0] == idents[-1] and (idents == idents[0]).all():  # one batch: one identity
            self.positions[self.identities[int(idents[0])]] = int(seqs[-1]) + 1
        elif len(records):
            for k in np.unique(idents):
                self.positions[self.identities[int(k)]] = int(seqs[idents == k][-1]) + 1

    def tick(self) -> dict[Identity, int] | None:
        """Retry queued writes; commit once ``fsync_period_s`` has passed since the last
        commit with rows written since. Returns the durable positions when it committed."""
        if self._queue:
            self._write_queued()
        if self._queue or self.end == self.committed or self._clock() - self._last_commit < self.fsync_period_s:
            return None
        try:
            return self.commit()
        except OSError as exc:
            log.error("replay log %s: commit failed: %s; retried", self.directory, describe_os_error(exc))
            self._last_commit = self._clock()
            return None

    def commit(self) -> dict[Identity, int]:
        """Make everything written durable now; OSError if a write is still queued or fsync fails."""
        self._write_queued()
        if self.error is not None:
            raise OSError(self.error.errno, f"replay log: {self.queued} records not written", str(self.directory))
        if self.end == self.committed and not self._index_stale:
            return dict(self.durable)  # nothing new since the last commit
        positions = dict(self.positions)
        os.fsync(self._fd)
        self.fsyncs += 1
        self.committed, self.durable = self.end, positions
        self._write_index()
        self._last_commit = self._clock()
        return positions

    def clear(self) -> None:
        """Rows so far leave the replay (a stage switch): a resume rebuilds from here on.
        Never raises OSError: if index.json cannot be written now, the next commit writes it."""
        self.cleared_at = self.end
        try:
            self._write_index()
        except OSError as exc:
            self._index_stale = True
            log.warning("replay log %s: the clear goes with the next commit: %s", self.directory, describe_os_error(exc))
        self._drop_old_chunks()

    def protect_from(self, row: int) -> None:
        """A checkpoint counts the rows before ``row``: those after it are kept whatever the capacity."""
        self._protect = row
        self._drop_old_chunks()

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    # ---- files -------------------------------------------------------
    def _open_part(self, chunk: int, new: bool) -> None:
        self.close()
        self._part = chunk
        path = self.directory / chunk_name(chunk, sealed=False)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | (os.O_TRUNC if new else 0), 0o644)
        if new:
            try:
                self._pwrite(fd, self._header, 0)
            except OSError:
                os.close(fd)  # retried whole (fd -1): never records after a missing header
                raise
        self._fd = fd

    def _seal(self) -> None:
        os.fsync(self._fd)
        self.fsyncs += 1
        part = self.directory / chunk_name(self._part, sealed=False)
        if part.exists():  # not yet renamed by a seal that failed after it
            os.replace(part, self.directory / chunk_name(self._part, sealed=True))
        fsync_dir(self.directory)
        self._open_part(self._part + 1, new=True)
        self._drop_old_chunks()

    def _drop_old_chunks(self) -> None:
        keep_from = min(max(self.cleared_at, self.end - self.capacity), self._protect)
        while self.first_chunk < self._part and (self.first_chunk + 1) * self.chunk_rows <= keep_from:
            path = self.directory / chunk_name(self.first_chunk, sealed=True)
            try:
                path.unlink(missing_ok=True)
            except OSError as exc:
                log.warning("replay log: could not delete %s: %s; retried", path, describe_os_error(exc))
                return
            self.first_chunk += 1

    def _write_index(self) -> None:
        table = list(self.identities)
        index = {
            "format": FORMAT, "log_id": self.log_id, "row_width": self.row_width, "chunk_rows": self.chunk_rows,
            "identities": [list(ident) for ident in table], "committed": self.committed,
            "positions": [[self._index_of[ident], p] for ident, p in self.durable.items()],
            "cleared_at": self.cleared_at,
        }  # fmt: skip
        atomic_write_text(self.directory / INDEX, json.dumps(index), fsync=True)
        fsync_dir(self.directory)
        self._table_durable, self._index_stale = len(table), False

    # ---- reading -------------------------------------------------------
    @property
    def first_row(self) -> int:
        """The oldest row still on disk."""
        return self.first_chunk * self.chunk_rows

    def records(self, start: int = 0) -> Iterator[tuple[int, Records]]:
        """(global row of the first, records) per chunk, for the rows from ``start`` on that are on disk."""
        for chunk in range(max(self.first_chunk, start // self.chunk_rows), self._part + 1):
            base = chunk * self.chunk_rows
            n = min(self.chunk_rows, self.end - base)
            lo = max(0, start - base)
            if n <= lo:
                continue
            path = self.directory / chunk_name(chunk, sealed=chunk < self._part)
            mapped = np.memmap(path, dtype=self.dtype, mode="r", offset=len(self._header), shape=(n,))
            yield base + lo, mapped[lo:]
