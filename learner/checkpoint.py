"""Atomic, pickle-free checkpoints.

A checkpoint is a nested dict of tensors, numpy arrays, Python scalars,
strings, lists and tuples. Numpy arrays are stored as tensors (weights_only
loading refuses numpy's own reconstruction in current torch), so after loading
they come back as CPU tensors; ``np.asarray(t)`` gets the array again.

Writing goes to a temporary file in the same directory, which is flushed,
fsynced and renamed over the target (then the directory is fsynced), so a
crash mid-write leaves the previous checkpoint intact, never a torn file.
Loading uses ``torch.load(weights_only=True)``: nothing is unpickled.

    save_checkpoint(run_dir / "learner.pt", {"sac": sac.state_dict(), "replay": replay.state_dict()})
    state = load_checkpoint(run_dir / "learner.pt")

A crash between the temp file and the rename is the one moment the atomicity is for, and
too short to hit by chance, so tests and ``bench/chaos.py`` land a SIGKILL there through
:data:`HOLD_ENV` (unset in normal runs: one environment lookup per checkpoint)::

    SCENAUG_HOLD_BEFORE_RENAME=/tmp/arm scenaug learner ...   # the process to be killed
    Path("/tmp/arm").write_text("checkpoint.pt")               # arm: hold the next checkpoint.pt write
    wait for /tmp/arm.held, then SIGKILL                        # it names the target and the temp file
"""

from __future__ import annotations

import json
import logging
import os
import pickle  # only for its exception type: nothing is ever unpickled
import signal
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scenaug.common.errors import CheckpointError
from scenaug.common.runs import atomic_write_text

log = logging.getLogger(__name__)

HOLD_ENV = "SCENAUG_HOLD_BEFORE_RENAME"
"""Tests and benches only: a path ``ARM``. While the file ``ARM`` exists, the next checkpoint
write whose target is named in it (any target when it is empty) stops between its fsynced
temp file and the rename: it deletes ``ARM``, writes ``ARM.held`` (JSON: ``target``,
``temp``) and SIGSTOPs its own process, for the caller to SIGKILL it there (or SIGCONT it:
the write then completes)."""


def _to_storable(obj: Any, where: str) -> Any:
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


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` atomically (temp file, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    storable = _to_storable(state, "state")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(storable, f)
            f.flush()
            os.fsync(f.fileno())
        if HOLD_ENV in os.environ:
            _hold_before_rename(Path(os.environ[HOLD_ENV]), path, Path(tmp))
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


TEMP_PATTERNS = (".checkpoint.pt.*.tmp", ".best.pt.*.tmp")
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


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint with weights_only=True; CheckpointError names the path
    and the problem (missing, corrupt, or not a dict) in one line."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, UnpicklingError, EOFError, ... for bad files
        if isinstance(exc, pickle.UnpicklingError):
            # torch's text suggests weights_only=False; we never unpickle arbitrary objects.
            detail = "it holds objects other than plain tensors and containers, or is not a torch file"
        else:
            detail = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"checkpoint {path}: corrupt or not a checkpoint ({detail})") from exc
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path}: expected a dict, found {type(state).__name__}")
    return state
