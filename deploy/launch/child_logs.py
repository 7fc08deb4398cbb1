"""The lines of a child's log that say why it failed, for the launcher's console.

Children write to ``runs/<run>/logs/<child>.log``, which keeps growing across
restarts and resumed launches; so the supervisor notes the file's size at each
start and only what that start wrote is read::

    offset = log_path.stat().st_size          # before the child starts
    ...                                       # the child fails
    for line in error_lines(log_path, offset):
        print(f"  learner | {line}")

A role's one-line errors (``scenaug learner: error: ...``), its ``logging``
ERROR lines and a traceback's last line all contain "error" (or "Exception",
"Traceback"): those are shown when present, else the last lines of the output.
"""

from __future__ import annotations

import re
from pathlib import Path

TAIL_BYTES = 64 * 1024
"""Read at most this much from the end: a traceback's end is in it, a long log is not read whole."""
MAX_LINES = 4
MAX_CHARS = 600
"""Long lines are cut (a zenoh error names its source files; the cause comes first)."""
_ERRORISH = re.compile(r"error|exception|traceback|fatal|critical", re.IGNORECASE)


def read_since(path: Path, offset: int, limit: int = TAIL_BYTES) -> list[str]:
    """The non-empty lines written to ``path`` after byte ``offset`` (its last ``limit`` bytes at most)."""
    try:
        with path.open("rb") as f:
            end = f.seek(0, 2)
            start = max(offset, end - limit)
            f.seek(start)
            text = f.read().decode(errors="replace")
    except OSError:
        return []
    lines = text.splitlines()
    if start > offset and lines:
        lines = lines[1:]  # the first line was cut by the limit
    return [ln.rstrip() for ln in lines if ln.strip()]


def error_lines(path: Path, offset: int = 0, max_lines: int = MAX_LINES) -> list[str]:
    """The last lines that say "error" (or exception, traceback, fatal) written after ``offset``,
    else the last lines of that output: what a person needs before opening the log."""
    lines = read_since(path, offset)
    picked = [ln for ln in lines if _ERRORISH.search(ln)] or lines
    return [_cut(ln) for ln in picked[-max_lines:]]


def _cut(line: str) -> str:
    return line if len(line) <= MAX_CHARS else line[: MAX_CHARS - 3] + "..."
