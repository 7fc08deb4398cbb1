"""Atomic, pickle-free checkpoints.

A checkpoint is a nested dict of tensors, numpy arrays, Python scalars,
strings, lists and tuples. Numpy arrays are stored as tensors (weights_only
loading refuses numpy's own reconstruction in current torch), so after loading
they come back as CPU tensors; ``np.asarray(t)`` gets the array again.

Writing goes to a temporary file in the same directory, which is flushed,
fsynced and renamed over the target (then the directory is fsynced), so a
crash mid-write leaves the previous checkpoint intact, never a torn file.
Loading uses ``torch.load(weights_only=True)``: nothing is unpickled.

Every checkpoint carries a SHA-256 digest of its payload (:data:`INTEGRITY_KEY`: every key,
type, scalar and tensor byte, in order, :func:`payload_digest`), computed before the write
and verified on every load, so that damage on disk (a flipped bit, bytes overwritten, a
torn copy) is a one-line :class:`CheckpointError` naming the file, never garbage weights
that load and train. A checkpoint written before digests (no such key) loads with one
warning line: it cannot be verified, and refusing it would strand every older run.

A run's ``checkpoint.pt`` is written with ``keep_previous``: the checkpoint it replaces
becomes ``checkpoint.prev.pt`` (a hard link renamed into place, so ``checkpoint.pt`` exists
at every moment), and :func:`load_resumable` falls back to it, with one line, when the
newest is damaged or missing; both damaged is one line naming both.

    save_checkpoint(run_dir / "learner.pt", {"sac": sac.state_dict(), "replay": replay.state_dict()})
    state = load_checkpoint(run_dir / "learner.pt")          # CheckpointError if damaged
    save_checkpoint(run_dir / "checkpoint.pt", state, keep_previous=True)
    state, path = load_resumable(run_dir / "checkpoint.pt")  # the newest good one of the two

A crash between the temp file and the rename is the one moment the atomicity is for, and
too short to hit by chance, so tests and ``bench/chaos.py`` land a SIGKILL there through
:data:`HOLD_ENV` (unset in normal runs: one environment lookup per checkpoint)::

    SCENAUG_HOLD_BEFORE_RENAME=/tmp/arm scenaug learner ...   # the process to be killed
    Path("/tmp/arm").write_text("checkpoint.pt")               # arm: hold the next checkpoint.pt write
    wait for /tmp/arm.held, then SIGKILL                        # it names the target and the temp file
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import pickle  # only for its exception type: nothing is ever unpickled
import signal
import struct
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scenaug.common.errors import CheckpointError
from scenaug.common.runs import atomic_write_text

if TYPE_CHECKING:
    import torch
# torch is imported where a checkpoint is written or read, not with this module: every command
# imports it, and one that stops at a bad flag or a missing run (a one-line error) then never
# pays torch's 2-3 s of start-up.

log = logging.getLogger(__name__)

HOLD_ENV = "SCENAUG_HOLD_BEFORE_RENAME"
"""Tests and benches only: a path ``ARM``. While the file ``ARM`` exists, the next checkpoint
write whose target is named in it (any target when it is empty) stops between its fsynced
temp file and the rename: it deletes ``ARM``, writes ``ARM.held`` (JSON: ``target``,
``temp``) and SIGSTOPs its own process, for the caller to SIGKILL it there (or SIGCONT it:
the write then completes)."""


def _to_storable(obj: Any, where: str) -> Any:
    import torch

    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj).copy())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: _to_storable(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_to_storable(v, f"{where}[{i}]") for i, v in enumerate(obj))
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise CheckpointError(f"checkpoint: {where} is a {type(obj).__name__}; only tensors, arrays and scalars are stored")


INTEGRITY_KEY = "integrity"
"""The checkpoint's own entry: ``{"sha256": hex digest of the rest, "scheme": DIGEST_SCHEME}``."""
DIGEST_SCHEME = 1
"""How :func:`payload_digest` walks a state: bump on any change of its encoding."""


def _digest_parts(obj: Any) -> Iterator[bytes | memoryview]:
    """A canonical byte stream of a storable state: a type tag, then the value (lengths framed,
    so that no two different states give the same stream)."""
    import torch

    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        yield b"T" + str(t.dtype).encode() + struct.pack("<I", t.dim()) + struct.pack(f"<{t.dim()}q", *t.shape)
        raw = t.reshape(-1).view(torch.uint8).numpy() if t.numel() else np.zeros(0, np.uint8)
        yield struct.pack("<Q", raw.nbytes)
        yield memoryview(np.ascontiguousarray(raw).data)
    elif isinstance(obj, dict):
        yield b"D" + struct.pack("<Q", len(obj))
        for key, value in obj.items():
            yield from _digest_parts(key)
            yield from _digest_parts(value)
    elif isinstance(obj, (list, tuple)):
        yield (b"L" if isinstance(obj, list) else b"U") + struct.pack("<Q", len(obj))
        for value in obj:
            yield from _digest_parts(value)
    else:  # None, bool, int, float, str (what _to_storable lets through); repr round-trips each
        text = repr(obj).encode()
        yield b"S" + type(obj).__name__.encode() + b":" + struct.pack("<Q", len(text)) + text


def payload_digest(state: dict[str, Any]) -> str:
    """SHA-256 of ``state`` (storable, without :data:`INTEGRITY_KEY`), as stored in a checkpoint."""
    h = hashlib.sha256()
    for part in _digest_parts({k: v for k, v in state.items() if k != INTEGRITY_KEY}):
        h.update(part)
    return h.hexdigest()


def previous_path(path: str | Path) -> Path:
    """Where ``keep_previous`` keeps the checkpoint that ``path`` replaced: ``checkpoint.prev.pt``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def save_checkpoint(path: str | Path, state: dict[str, Any], keep_previous: bool = False) -> None:
    """Write ``state`` to ``path`` atomically (temp file, fsync, rename), with its digest.
    ``keep_previous``: the file it replaces becomes :func:`previous_path` (the fallback)."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    storable = _to_storable({k: v for k, v in state.items() if k != INTEGRITY_KEY}, "state")
    storable[INTEGRITY_KEY] = {"sha256": payload_digest(storable), "scheme": DIGEST_SCHEME}
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(storable, f)
            f.flush()
            os.fsync(f.fileno())
        if HOLD_ENV in os.environ:
            _hold_before_rename(Path(os.environ[HOLD_ENV]), path, Path(tmp))
        if keep_previous and path.exists():
            _keep_as_previous(path)
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        cause = _os_error_in(exc)
        if cause is not None and cause is not exc:
            # torch reports a failed write (ENOSPC, EIO) as a RuntimeError about the
            # zip stream; callers that handle a failing disk expect the OSError.
            raise OSError(cause.errno, cause.strerror, str(path)) from exc
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _keep_as_previous(path: Path) -> None:
    """``path`` also becomes its :func:`previous_path`, atomically: a hard link under a temp name
    renamed over the old previous one (``path`` itself is never absent). A file system without
    hard links gets a copy (the same fsynced temp and rename)."""
    prev = previous_path(path)
    tmp = prev.with_name(f".{prev.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(path, tmp)
    except OSError:
        with open(path, "rb") as src, open(tmp, "wb") as dst:
            while block := src.read(1 << 20):
                dst.write(block)
            dst.flush()
            os.fsync(dst.fileno())
    os.replace(tmp, prev)


def _hold_before_rename(arm: Path, target: Path, tmp: Path) -> None:
    """See :data:`HOLD_ENV`: announce the held write, then stop this process."""
    try:
        wanted = arm.read_text().strip()
    except FileNotFoundError:
        return  # not armed
    if wanted and wanted != target.name:
        return
    arm.unlink()
    atomic_write_text(arm.with_name(arm.name + ".held"), json.dumps({"target": str(target), "temp": str(tmp)}))
    os.kill(os.getpid(), signal.SIGSTOP)


def _os_error_in(exc: BaseException) -> OSError | None:
    """The first OSError in ``exc``'s chain (itself, its cause or context), if any."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, OSError):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


TEMP_PATTERNS = (
    ".checkpoint.pt.*.tmp", ".best.pt.*.tmp", ".checkpoint.prev.pt.*.tmp",
    ".checkpoint.replay.pt.*.tmp", ".checkpoint.replay.prev.pt.*.tmp",
)  # fmt: skip
"""What :func:`save_checkpoint` leaves behind when its process dies mid-write."""


def remove_stale_temps(directory: str | Path, patterns: tuple[str, ...] = TEMP_PATTERNS) -> int:
    """Delete temporary files of interrupted checkpoint writes; return how many.

    Call it at start, before this process writes checkpoints: a temp file then
    belongs to a process that died (kill -9, power loss) and is never renamed,
    so without this it would take disk space forever."""
    removed = 0
    for pattern in patterns:
        for tmp in Path(directory).glob(pattern):
            try:
                tmp.unlink()
                removed += 1
            except FileNotFoundError:
                pass
    if removed:
        log.info("removed %d stale temporary checkpoint file(s) in %s", removed, directory)
    return removed


def load_checkpoint(path: str | Path, mmap: bool = False) -> dict[str, Any]:
    """Load a checkpoint with weights_only=True and verify its digest; CheckpointError names the
    path and the problem (missing, corrupt, damaged, or not a dict) in one line. ``mmap``: the
    tensors stay in the file's pages (they are read once, for the digest)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    import torch

    try:
        state = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as exc:  # torch raises RuntimeError, UnpicklingError, EOFError, ... for bad files
        if isinstance(exc, pickle.UnpicklingError):
            # torch's text suggests weights_only=False; we never unpickle arbitrary objects.
            detail = "it holds objects other than plain tensors and containers, or is not a torch file"
        else:
            detail = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"checkpoint {path}: corrupt or not a checkpoint ({detail})") from exc
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path}: expected a dict, found {type(state).__name__}")
    mark = state.pop(INTEGRITY_KEY, None)
    if mark is None:
        log.warning("checkpoint %s has no digest (written before checkpoints carried one): loaded unverified", path)
        return state
    if not isinstance(mark, dict) or mark.get("scheme") != DIGEST_SCHEME or not isinstance(mark.get("sha256"), str):
        raise CheckpointError(f"checkpoint {path}: its digest entry is damaged or of an unknown scheme")
    if payload_digest(state) != mark["sha256"]:
        raise CheckpointError(f"checkpoint {path}: damaged on disk (its SHA-256 digest does not match its contents)")
    return state


def load_resumable(path: str | Path, mmap: bool = False) -> tuple[dict[str, Any], Path]:
    """The state to resume from, and the file it came from: ``path``, or, when that is damaged
    or missing, its :func:`previous_path` (one warning line); CheckpointError naming both when
    neither loads."""
    path = Path(path)
    try:
        return load_checkpoint(path, mmap), path
    except CheckpointError as newest:
        prev = previous_path(path)
        if not prev.is_file():
            raise
        try:
            state = load_checkpoint(prev, mmap)
        except CheckpointError as older:
            raise CheckpointError(f"{newest}; and the previous one: {older}") from older
        log.warning("%s; resuming from the previous checkpoint %s instead", newest, prev)
        return state, prev
