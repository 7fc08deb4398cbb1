"""The replay log's files: one record format, chunk names, and reading a chunk back after a crash.

A chunk is a ``.npy`` file of one structured array of ``chunk_rows`` records; the open
chunk (``.npy.part``) has the same header and fewer records so far, and is renamed to
``.npy`` once full, so that ``np.load(path, mmap_mode="r")`` reads any sealed chunk as is::

    >>> dtype = record_dtype(row_width=3)
    >>> dtype.names, dtype.itemsize
    (('row', 'ident', 'flags', 'seq', 'crc'), 32)
    >>> records = np.zeros(2, dtype)
    >>> records["crc"] = record_crc(records)
    >>> bool((record_crc(records) == records["crc"]).all())
    True

A record is one replay row (the layout of :func:`scenaug.learner.replay.uniform.row_slices`), the
index of its identity in the log's table, flags (:data:`TERMINAL`, :data:`TRUNCATED`), its
sequence number and a CRC32 of the bytes before the CRC. :mod:`scenaug.learner.replay.log`
writes and reads them.

Records have a fixed size at fixed offsets, so one damaged record never hides the ones
after it: :func:`scan_chunk` checks every record of a chunk (its CRC, its identity index,
its values as ingest checks them) and says which are bad and why.
"""

from __future__ import annotations

import io
import json
import logging
import os
import re
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from scenaug.common.errors import CheckpointError

log = logging.getLogger("scenaug.learner")

FORMAT = 2
"""index.json's ``format``: bump on any change of the record layout or the files.
2: the identity table and the clears are also in :data:`JOURNAL` (so a lost index.json
can be rebuilt). A format-1 log is migrated on open (its journal written from its index)."""
JOURNAL = "identities.jsonl"
"""Append-only, fsynced before any record needs it: a header line (format, log id, row width,
chunk rows), then ``{"identity": [actor, incarnation]}`` per new identity, in table order,
and ``{"cleared_at": row}`` per clear."""
TERMINAL, TRUNCATED = 1, 2
"""Record flags: the transition ended its episode in a terminal state / by a timeout."""
INDEX = "index.json"
_CHUNK = re.compile(r"^chunk-(\d{6,})\.npy(\.part)?$")
Records = npt.NDArray[np.void]
RowCheck = Callable[[npt.NDArray[np.float32]], list[tuple[npt.NDArray[np.bool_], str]]]
"""Replay rows -> (rows that fail, what is wrong) per rule ingest applies (learner/replay/uniform.py)."""


def record_dtype(row_width: int) -> np.dtype[np.void]:
    """One record: the replay row, then identity index, flags, sequence number, CRC32."""
    fields = [("row", "<f4", (row_width,)), ("ident", "<i4"), ("flags", "<u4"), ("seq", "<i8"), ("crc", "<u4")]
    return np.dtype(fields)


def record_crc(records: Records) -> npt.NDArray[np.uint32]:
    """CRC32 of each record's bytes before its ``crc`` field (the last 4 bytes)."""
    size = records.dtype.itemsize
    raw = memoryview(np.ascontiguousarray(records).tobytes())
    return np.array([zlib.crc32(raw[i * size : (i + 1) * size - 4]) for i in range(len(records))], dtype=np.uint32)


def chunk_name(chunk: int, sealed: bool) -> str:
    return f"chunk-{chunk:06d}.npy" + ("" if sealed else ".part")


def npy_header(dtype: np.dtype[Any], rows: int) -> bytes:
    """The .npy header of a chunk of ``rows`` records (the same for the open chunk)."""
    buf = io.BytesIO()
    header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": (rows,)}
    np.lib.format.write_array_header_1_0(buf, header)
    return buf.getvalue()


def fsync_dir(directory: Path) -> None:
    """Make renames and new names in ``directory`` durable."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def chunk_files(directory: Path, sealed_bytes: int) -> tuple[int, int, bool]:
    """(first sealed chunk, the open chunk, whether its .part exists), checked: sealed chunks
    follow on, each of ``sealed_bytes``, and at most one open chunk after them.

    No .part (a crash between a seal and the next chunk's creation): the open chunk is
    the one after the last sealed."""
    sealed: list[int] = []
    parts: list[int] = []
    for path in directory.iterdir():
        if m := _CHUNK.match(path.name):
            (parts if m.group(2) else sealed).append(int(m.group(1)))
    sealed.sort()
    last = parts[0] if len(parts) == 1 else (sealed[-1] + 1 if sealed else 0)
    if len(parts) > 1 or (sealed and (sealed != list(range(sealed[0], sealed[-1] + 1)) or sealed[-1] >= last)):
        raise CheckpointError(f"replay log {directory}: chunks {sealed} sealed and {sorted(parts)} open do not follow on")
    for chunk in sealed:
        path = directory / chunk_name(chunk, sealed=True)
        if path.stat().st_size != sealed_bytes:
            raise CheckpointError(f"replay log {path}: {path.stat().st_size} bytes, a sealed chunk has {sealed_bytes}")
    return (sealed[0] if sealed else last), last, bool(parts)


class Scan(NamedTuple):
    """What :func:`scan_chunk` found in one chunk."""

    kept: int | None
    """Records the chunk holds from now on (a torn tail cut off); None: its header is torn."""
    bad: list[tuple[int, str]]
    """(record, what is wrong), ascending, for the bad records among those kept: each is skipped."""


def record_problems(
    records: Records, identities: int, check_rows: RowCheck | None
) -> list[tuple[npt.NDArray[np.bool_], str]]:
    """Per rule, (the records that break it, what is wrong): checksum first, then what the
    checksum cannot see (a record written with bad values, or damaged and checksummed again)."""
    out = [(record_crc(records) != records["crc"], "checksum mismatch")]
    out.append(((records["ident"] < 0) | (records["ident"] >= identities), "identity index outside the table"))
    out.append((records["seq"] < 0, "negative sequence number"))
    flags = records["flags"]
    out.append((((flags & TERMINAL) != 0) & ((flags & TRUNCATED) != 0) | (flags > (TERMINAL | TRUNCATED)), "bad flags"))
    if check_rows is not None:
        out += check_rows(np.asarray(records["row"]))
    return out


def scan_chunk(
    path: Path, header: bytes, dtype: np.dtype[np.void], identities: int, check_rows: RowCheck | None,
    durable: int | None, sealed: bool = False,
) -> Scan:  # fmt: skip
    """Check every record of chunk ``path``. The first ``durable`` records (all: None) were
    fsynced: a bad one there is damage on disk, skipped. After them (the open chunk's records
    no commit made durable) the first bad or short record is a write torn by a crash: it and
    everything after it are cut off (one log line; its actors resend them, unacknowledged).
    With ``durable`` None only a trailing run of bad records is taken for a torn write. A
    ``sealed`` chunk's size was checked: a damaged header there costs no record (one line)."""
    data = path.read_bytes()
    head = len(header)
    if data[:head] != header and sealed:
        log.error("replay log %s: its .npy header is damaged; its records are read at their offsets all the same", path)
    elif data[:head] != header:
        if not header.startswith(data[:head]):
            raise CheckpointError(f"replay log {path}: not a chunk of this log (its header differs)")
        log.warning("replay log %s: torn header (%d bytes) after a crash; the chunk starts again", path, len(data))
        return Scan(None, [])
    size = dtype.itemsize
    whole = (len(data) - head) // size
    records = np.frombuffer(data, dtype=dtype, count=whole, offset=head)
    problems = record_problems(records, identities, check_rows)
    bad = np.zeros(whole, bool)
    for mask, _ in problems:
        bad |= mask
    if durable is None:
        good = np.flatnonzero(~bad)
        cut = int(good[-1]) + 1 if len(good) else 0  # a trailing bad run: torn
    else:
        tail = np.flatnonzero(bad[durable:])
        cut = durable + int(tail[0]) if len(tail) else whole
        cut = min(cut, whole)
    if head + cut * size != len(data):
        log.warning(
            "replay log %s: %d bytes after its last whole record (%d records) cut off: a write torn by a crash, "
            "never acknowledged (the actors resend those rows)", path, len(data) - head - cut * size, cut,
        )  # fmt: skip
        os.truncate(path, head + cut * size)
    found = []
    for k in np.flatnonzero(bad[:cut]).tolist():
        found.append((k, next(what for mask, what in problems if mask[k])))
    return Scan(cut, found)


class Journal(NamedTuple):
    """What :data:`JOURNAL` holds: enough, with the chunks, to rebuild index.json."""

    header: dict[str, Any]
    identities: list[tuple[str, str]]
    cleared_at: int


def journal_header(log_id: str, row_width: int, chunk_rows: int) -> dict[str, Any]:
    return {"format": FORMAT, "log_id": log_id, "row_width": row_width, "chunk_rows": chunk_rows}


def read_journal(directory: Path) -> Journal | None:
    """The journal, or None when it is missing or its header unreadable. A last line cut short
    (a crash mid-append, before its fsync returned: no record needed it yet) is ignored; a bad
    line before the last is a CheckpointError (the table after it could not be trusted)."""
    path = directory / JOURNAL
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    try:
        header = json.loads(lines[0]) if lines else None
    except ValueError:
        return None
    if not isinstance(header, dict) or "log_id" not in header:
        return None
    identities: list[tuple[str, str]] = []
    cleared_at = 0
    for n, line in enumerate(lines[1:], start=2):
        try:
            entry = json.loads(line)
            if "identity" in entry:
                actor, incarnation = entry["identity"]
                identities.append((str(actor), str(incarnation)))
            else:
                cleared_at = int(entry["cleared_at"])
        except (ValueError, KeyError, TypeError) as exc:
            if n == len(lines):
                break
            raise CheckpointError(f"replay log {path}: line {n} unreadable ({exc})") from exc
    return Journal(header, identities, cleared_at)


def append_journal(directory: Path, entries: list[dict[str, Any]]) -> None:
    """Append ``entries`` (one JSON line each) and fsync: durable before any record needs them."""
    with open(directory / JOURNAL, "a") as f:
        f.write("".join(json.dumps(e) + "\n" for e in entries))
        f.flush()
        os.fsync(f.fileno())
