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

A record is one replay row (the layout of :func:`scenaug.learner.replay.row_slices`), the
index of its identity in the log's table, flags (:data:`TERMINAL`, :data:`TRUNCATED`), its
sequence number and a CRC32 of the bytes before the CRC. :mod:`scenaug.learner.replay_log`
writes and reads them.
"""

from __future__ import annotations

import io
import logging
import os
import re
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from scenaug.common.errors import CheckpointError

log = logging.getLogger("scenaug.learner")

FORMAT = 1
"""index.json's ``format``: bump on any change of the record layout."""
TERMINAL, TRUNCATED = 1, 2
"""Record flags: the transition ended its episode in a terminal state / by a timeout."""
INDEX = "index.json"
_CHUNK = re.compile(r"^chunk-(\d{6,})\.npy(\.part)?$")
Records = npt.NDArray[np.void]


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


def keep_whole_records(path: Path, header: bytes, dtype: np.dtype[np.void], identities: int) -> int | None:
    """How many whole records the open chunk ``path`` holds, after cutting off (one log line)
    whatever follows the first torn one: a short record, a CRC mismatch, an identity index
    outside the table of ``identities``. None: its header is torn (the chunk starts again)."""
    data = path.read_bytes()
    head = len(header)
    if data[:head] != header:
        if not header.startswith(data[:head]):
            raise CheckpointError(f"replay log {path}: not a chunk of this log (its header differs)")
        log.warning("replay log %s: torn header (%d bytes) after a crash; the chunk starts again", path, len(data))
        return None
    size = dtype.itemsize
    whole = (len(data) - head) // size
    records = np.frombuffer(data, dtype=dtype, count=whole, offset=head)
    bad = (record_crc(records) != records["crc"]) | (records["ident"] < 0) | (records["ident"] >= identities)
    kept = int(np.argmax(bad)) if bad.any() else whole
    if head + kept * size != len(data):
        log.warning(
            "replay log %s: %d bytes after its last whole record (%d records) cut off: a write torn by a crash",
            path, len(data) - head - kept * size, kept,
        )  # fmt: skip
        os.truncate(path, head + kept * size)
    return kept
