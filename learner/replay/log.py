"""The replay log: every transition the learner accepted, on disk, so that a kill -9 loses none.

Layout of ``runs/<run>/replay/``::

    index.json             format, log id, row width, chunk size, the identity table, what the
                           last commit made durable (rows, per-identity positions), the last clear
    identities.jsonl       append-only: the log id and shape, each new identity, each clear
                           (what index.json cannot be rebuilt without)
    chunk-000000.npy       a sealed chunk: exactly chunk_rows records, a plain .npy file
    chunk-000001.npy       (``np.load(path, mmap_mode="r")`` reads one)
    chunk-000002.npy.part  the open chunk: the same .npy header, records appended

Global row g is record ``g % chunk_rows`` of chunk ``g // chunk_rows``; the record (a
replay row, its identity's index in the table, flags, sequence number, CRC32) and the chunk
files are :mod:`scenaug.learner.replay.chunks`.

Durability, in order:

* :meth:`ReplayLog.append` writes whole records at their offset (``os.pwrite``; in the page
  cache, so they survive a killed process at once). A new identity enters the table
  (identities.jsonl and index.json, fsynced) before any record of it is written.
* :meth:`ReplayLog.commit` (every ``fsync_period_s``, :meth:`tick`) fsyncs the open chunk,
  then rewrites index.json (temp, fsync, rename, directory fsync) with the rows and the
  per-identity positions now durable: what the learner acknowledges to the actors.
* A full chunk is sealed: fsync, rename ``.part`` to ``.npy``, directory fsync.
* A write that fails (a full disk) keeps its records queued in memory, in order, and
  retries them on the next append or tick; nothing is committed while any is queued, so
  acknowledgements stop and the actors keep (and, after a restart, resend) what is not on disk.

:meth:`ReplayLog.open` checks every record on disk, sealed chunks included (its CRC, its
identity, its values as ingest checks them: :func:`~scenaug.learner.replay.chunks.scan_chunk`):

* after the last commit (rows no actor was acknowledged): the first bad or short record is
  a write torn by a crash; it and the rest of the open chunk are cut off with one line and
  the actors resend them, as they resend everything unacknowledged;
* before it (fsynced, acknowledged: no actor will resend them): a bad record is damage on
  disk. It is skipped, never read into the replay; the records after it are kept (records
  have a fixed size, so nothing after a damaged one is lost with it). It is named in one
  line per chunk and kept in :attr:`ReplayLog.lost` with the identity and sequence number
  it held (told by its neighbours when its own fields are in doubt), so that the learner
  counts it as lost against that identity (learner/replay/persistence.py).

A missing index.json is rebuilt from identities.jsonl and the chunks (one line); with
neither, the log is refused with one line and nothing is deleted.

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
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from scenaug.common.errors import CheckpointError
from scenaug.common.runs import Identity, atomic_write_text, describe_os_error
from scenaug.learner.replay.chunks import (
    FORMAT, INDEX, JOURNAL, Journal, Records, RowCheck, Scan, append_journal, chunk_files, chunk_name, fsync_dir,
    journal_header, npy_header, read_journal, record_crc, record_dtype, scan_chunk,
)  # fmt: skip

log = logging.getLogger("scenaug.learner")

SHOWN = 3
"""Damaged records named in a chunk's line (the rest are counted)."""


class LostRecord(NamedTuple):
    """A record damaged on disk, skipped on open."""

    row: int
    """Its global row."""
    ident: Identity | None
    """The identity it held; None when that cannot be told."""
    seq: int
    """Its sequence number (-1 when the identity cannot be told)."""
    what: str
    """What is wrong with it."""
    acknowledged: bool
    """It was before the last commit: its actor was told it is stored and will not resend it."""


class ReplayLog:
    """An append-only, chunked, fsynced log of accepted transitions (see the module docstring)."""

    def __init__(
        self, directory: Path, row_width: int, chunk_rows: int, capacity: int,
        fsync_period_s: float = 1.0, clock: Callable[[], float] = time.monotonic, check_rows: RowCheck | None = None,
    ) -> None:  # fmt: skip
        """Use :meth:`open`, which creates the files or reads them back."""
        self.directory, self.row_width, self.chunk_rows = directory, row_width, chunk_rows
        self.capacity, self.fsync_period_s, self._clock = capacity, fsync_period_s, clock
        self.check_rows = check_rows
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
        self._journal = (0, 0)
        """(identities, cleared_at) identities.jsonl holds on disk."""
        self.lost: list[LostRecord] = []
        """Records found damaged on disk when the log was opened, skipped (see the module docstring)."""
        self._skip: dict[int, npt.NDArray[np.intp]] = {}
        """Per chunk, the records (within it) that are skipped."""

    # ---- opening -------------------------------------------------------
    @classmethod
    def open(
        cls, directory: Path, row_width: int, chunk_rows: int, capacity: int,
        fsync_period_s: float = 1.0, clock: Callable[[], float] = time.monotonic, check_rows: RowCheck | None = None,
    ) -> ReplayLog:  # fmt: skip
        """The log in ``directory``: read back (every record checked, a torn tail cut off,
        damaged records skipped), rebuilt when only its index is gone, or, if there is none, created.
        ``check_rows``: ingest's rules for a row's values (learner/replay/uniform.py ``row_checks``)."""
        args = (fsync_period_s, clock, check_rows)
        index_path = directory / INDEX
        if not index_path.exists():
            journal = read_journal(directory)
            if journal is None and not _holds_chunks(directory):
                made = cls(directory, row_width, chunk_rows, capacity, *args)
                cls.remove(directory)  # nothing in it to read back (a crash before the first write)
                directory.mkdir(parents=True, exist_ok=True)
                made._start_journal()
                made._write_index()
                made._open_part(0, new=True)
                return made
            return cls._rebuilt(directory, journal, row_width, capacity, *args)
        try:
            index = json.loads(index_path.read_text())
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"replay log {index_path}: unreadable ({exc})") from exc
        _check_shape(index_path, index.get("format"), index.get("row_width"), row_width, migrates=True)
        made = cls(directory, row_width, int(index["chunk_rows"]), capacity, *args)
        made._load_index(index)
        made._sync_journal(read_journal(directory), migrated=index.get("format") == 1)
        made._reopen_chunks(made.committed)
        if index.get("format") != FORMAT:
            made._write_index()
        return made

    @classmethod
    def _rebuilt(
        cls, directory: Path, journal: Journal | None, row_width: int, capacity: int,
        fsync_period_s: float, clock: Callable[[], float], check_rows: RowCheck | None,
    ) -> ReplayLog:  # fmt: skip
        """index.json is gone: the table and the clears from the journal, the rest from the chunks."""
        if journal is None:
            raise CheckpointError(
                f"replay log {directory}: {INDEX} is missing and so is {JOURNAL}, so the identities of its records "
                f"cannot be told; nothing was deleted: move {directory} aside to resume without it"
            )
        head = journal.header
        _check_shape(directory / JOURNAL, head.get("format"), head.get("row_width"), row_width, migrates=False)
        made = cls(directory, row_width, int(head["chunk_rows"]), capacity, fsync_period_s, clock, check_rows)
        made.log_id, made.cleared_at = str(head["log_id"]), journal.cleared_at
        made.identities = [Identity(a, i) for a, i in journal.identities]
        made._index_of = {ident: k for k, ident in enumerate(made.identities)}
        made._table_durable = 0
        made._journal = (len(made.identities), made.cleared_at)
        made._reopen_chunks(None)  # no commit known: every whole record counts as fsynced
        made._write_index()
        log.warning(
            "replay log %s: %s was missing; rebuilt from %s and the chunks (%d rows, %d identities, nothing deleted)",
            directory, INDEX, JOURNAL, made.end - made.first_row, len(made.identities),
        )  # fmt: skip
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

    def _sync_journal(self, journal: Journal | None, migrated: bool) -> None:
        """identities.jsonl as the index says (index.json is the newer of the two): written
        whole when it is missing or disagrees (a format-1 log gets its first one here)."""
        table = [tuple(ident) for ident in self.identities]
        if (
            journal is not None and journal.header.get("log_id") == self.log_id and journal.header.get("format") == FORMAT
            and table[: len(journal.identities)] == journal.identities
        ):  # fmt: skip
            self._journal = (len(journal.identities), journal.cleared_at)
            self._catch_up_journal()
            return
        lines = [journal_header(self.log_id, self.row_width, self.chunk_rows)]
        lines += [{"identity": list(ident)} for ident in table] + [{"cleared_at": self.cleared_at}]
        atomic_write_text(self.directory / JOURNAL, "".join(json.dumps(e) + "\n" for e in lines), fsync=True)
        fsync_dir(self.directory)
        self._journal = (len(table), self.cleared_at)
        if migrated:
            log.info("replay log %s: format 1 migrated to %d (%s written from %s)", self.directory, FORMAT, JOURNAL, INDEX)

    def _start_journal(self) -> None:
        """identities.jsonl with its header alone (a new log)."""
        header = journal_header(self.log_id, self.row_width, self.chunk_rows)
        atomic_write_text(self.directory / JOURNAL, json.dumps(header) + "\n", fsync=True)

    def _catch_up_journal(self) -> None:
        """Append what identities.jsonl lacks (new identities, the last clear): before index.json."""
        known, cleared = self._journal
        entries: list[dict[str, Any]] = [{"identity": list(ident)} for ident in self.identities[known:]]
        if cleared != self.cleared_at:
            entries.append({"cleared_at": self.cleared_at})
        if entries:
            append_journal(self.directory, entries)
            self._journal = (len(self.identities), self.cleared_at)

    def _reopen_chunks(self, committed: int | None) -> None:
        """Check every record (see the module docstring); ``committed`` None: not known (a rebuilt index)."""
        sealed_bytes = len(self._header) + self.chunk_rows * self.dtype.itemsize
        self.first_chunk, last, has_part = chunk_files(self.directory, sealed_bytes)
        scans: dict[int, Scan] = {}
        for chunk in range(self.first_chunk, last):
            scans[chunk] = scan_chunk(self.directory / chunk_name(chunk, sealed=True), self._header, self.dtype,
                                      len(self.identities), self.check_rows, self.chunk_rows, sealed=True)  # fmt: skip
        kept = None
        if has_part:
            durable = None if committed is None else max(0, committed - last * self.chunk_rows)
            scans[last] = scan_chunk(self.directory / chunk_name(last, sealed=False), self._header, self.dtype,
                                     len(self.identities), self.check_rows, durable)  # fmt: skip
            kept = scans[last].kept
        self._open_part(last, new=kept is None)
        self.end = last * self.chunk_rows + (kept or 0)
        acked = self.end if committed is None else committed
        for chunk, scan in scans.items():
            if scan.bad:
                self._skip[chunk] = np.array([k for k, _ in scan.bad], dtype=np.intp)
                self._note_lost(chunk, scan.bad, acked)
        self.positions = dict(self.durable)
        for _, records in self.records(max(self.committed, self.first_row)):
            self._note_written(records)
        for lost in self.lost:  # a lost row's actor is past it: its position too
            if lost.ident is not None and lost.row >= self.committed:
                self.positions[lost.ident] = max(self.positions.get(lost.ident, 0), lost.seq + 1)
        os.fsync(self._fd)  # what was read back (maybe only in the page cache) is now on disk
        self.fsyncs += 1
        if committed is not None and self.end < committed:
            log.warning("replay log %s ends at row %d, before its last commit at %d", self.directory, self.end, committed)
        self.committed = self.end
        self.durable = dict(self.positions)

    def _note_lost(self, chunk: int, bad: list[tuple[int, str]], acked: int) -> None:
        """Who each damaged record of ``chunk`` belonged to, into :attr:`lost`; one line for the chunk."""
        path = self.directory / chunk_name(chunk, sealed=chunk < self._part)
        base = chunk * self.chunk_rows
        n = min(self.chunk_rows, self.end - base)
        records = np.memmap(path, dtype=self.dtype, mode="r", offset=len(self._header), shape=(n,))
        skip = np.zeros(n, bool)
        skip[[k for k, _ in bad]] = True
        found = [LostRecord(base + k, *self._whose(records, skip, k, what), what, base + k < acked)
                 for k, what in bad]  # fmt: skip
        self.lost += found
        named = "; ".join(
            f"record {lost.row - base} (row {lost.row}, {lost.ident if lost.ident else 'identity unknown'}"
            f"{f' seq {lost.seq}' if lost.ident else ''}): {lost.what}" for lost in found[:SHOWN]
        )  # fmt: skip
        more = f"; and {len(found) - SHOWN} more" if len(found) > SHOWN else ""
        acknowledged = sum(lost.acknowledged for lost in found)
        told = (
            "acknowledged, so the actors will not resend them" if acknowledged == len(found)
            else f"{acknowledged} of them acknowledged; the others are past a resend too (the rows after them are kept)"
        )  # fmt: skip
        log.error(
            "replay log %s: %d record(s) damaged on disk, skipped (not in the replay): %s%s; counted as lost "
            "against their identities; %s", path, len(found), named, more, told,
        )  # fmt: skip

    def _whose(self, records: Records, skip: npt.NDArray[np.bool_], k: int, what: str) -> tuple[Identity | None, int]:
        """(identity, seq) damaged record ``k`` held. Its own fields when its checksum holds (its
        values are what is wrong); else told by its neighbours: the good records around its run
        of damaged ones, of one identity whose sequence numbers leave exactly that run's room,
        or one neighbour of its own (plausible) identity whose sequence number it continues."""
        ident, seq = int(records["ident"][k]), int(records["seq"][k])
        own_ok = 0 <= ident < len(self.identities) and seq >= 0
        if what != "checksum mismatch":
            return (self.identities[ident], seq) if own_ok else (None, -1)
        lo, hi = k, k
        while lo > 0 and skip[lo - 1]:
            lo -= 1
        while hi + 1 < len(skip) and skip[hi + 1]:
            hi += 1
        before = (int(records["ident"][lo - 1]), int(records["seq"][lo - 1])) if lo > 0 else None
        after = (int(records["ident"][hi + 1]), int(records["seq"][hi + 1])) if hi + 1 < len(skip) else None
        if before and after and before[0] == after[0] and after[1] - before[1] == hi - lo + 2:
            return self.identities[before[0]], before[1] + (k - lo + 1)
        if own_ok and before and before[0] == ident and seq == before[1] + (k - lo + 1):
            return self.identities[ident], seq
        if own_ok and after and after[0] == ident and seq == after[1] - (hi + 1 - k):
            return self.identities[ident], seq
        return None, -1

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
        self._catch_up_journal()  # the journal first: a lost index is rebuilt from it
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
        """(global row of the first, records) per chunk, for the rows from ``start`` on that are on disk,
        less the damaged ones (:attr:`lost`)."""
        for chunk in range(max(self.first_chunk, start // self.chunk_rows), self._part + 1):
            base = chunk * self.chunk_rows
            n = min(self.chunk_rows, self.end - base)
            lo = max(0, start - base)
            if n <= lo:
                continue
            path = self.directory / chunk_name(chunk, sealed=chunk < self._part)
            mapped = np.memmap(path, dtype=self.dtype, mode="r", offset=len(self._header), shape=(n,))
            if chunk in self._skip:  # damaged records (see lost) never leave the log
                keep = np.ones(n, bool)
                keep[self._skip[chunk][self._skip[chunk] < n]] = False
                yield base + lo, mapped[lo:][keep[lo:]]
            else:
                yield base + lo, mapped[lo:]


def _holds_chunks(directory: Path) -> bool:
    return directory.is_dir() and any(directory.glob("chunk-*"))


def _check_shape(where: Path, fmt: object, width: object, row_width: int, migrates: bool) -> None:
    """CheckpointError (one line) unless the log is of this format (or format 1, which an
    index migrates) and of rows of ``row_width``."""
    if (fmt == FORMAT or (migrates and fmt == 1)) and width == row_width:
        return
    raise CheckpointError(
        f"replay log {where}: format {fmt}, rows of {width} values; this learner writes format {FORMAT}, rows of {row_width}"
    )
