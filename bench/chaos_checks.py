"""bench/chaos.py's invariants, read from what a run leaves on disk and says in its stats.

* **exactly once**: per actor identity (actor id, incarnation), the sequence numbers the
  learner's replay log holds are 0..n-1, each once, with n >= what the actor reported sent
  (:func:`stored_by_identity` reads a copy of the log taken while the learner is SIGSTOPped,
  so the copy is one moment's state and the live files are never touched);
* **never backwards**: :class:`Monotone` keeps the high-water mark of each counter and
  names every value that fell below it;
* **checkpoints**: :func:`checkpoint_view` loads ``checkpoint.pt`` / ``best.pt`` with
  :func:`scenaug.common.checkpoint.load_checkpoint` (a torn file does not load), and
  :func:`stale_temps` lists temporary files of interrupted writes.

    stored = stored_by_identity(replay_dir, learner_pid)      # {"a0:<inc>": [0, 1, ...]}
    problems = exactly_once(stored, {"a0:<inc>": 412})
    ck = checkpoint_view(root / "checkpoint.pt")              # CheckpointView or None
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

from scenaug.common.errors import CheckpointError
from scenaug.common.checkpoint import TEMP_PATTERNS, load_checkpoint
from scenaug.learner.replay.chunks import INDEX
from scenaug.learner.replay.log import ReplayLog


# ---- exactly once ------------------------------------------------------------
def read_log(replay: Path) -> dict[str, list[int]]:
    """Every sequence number the replay log in ``replay`` holds, per identity, in log order."""
    width = int(json.loads((replay / INDEX).read_text())["row_width"])
    log = ReplayLog.open(replay, width, chunk_rows=1, capacity=1 << 40)  # the chunk size is the log's own
    out: dict[str, list[int]] = {str(ident): [] for ident in log.identities}
    try:
        for _, records in log.records(0):
            for k, seq in zip(records["ident"].tolist(), records["seq"].tolist()):
                out[str(log.identities[k])].append(int(seq))
    finally:
        log.close()
    return out


def stored_by_identity(replay: Path, learner_pid: int | None) -> dict[str, list[int]]:
    """:func:`read_log` of a copy of ``replay``, taken with the learner (if running) stopped:
    no write is half done while stopped, and the live log is never opened by the bench."""
    with tempfile.TemporaryDirectory(prefix="chaos-log-") as tmp:
        copy = Path(tmp) / "replay"
        if learner_pid is not None:
            os.kill(learner_pid, signal.SIGSTOP)
        try:
            shutil.copytree(replay, copy)
        finally:
            if learner_pid is not None:
                os.kill(learner_pid, signal.SIGCONT)
        return read_log(copy)


class Tally(NamedTuple):
    """One round's exactly-once figures over every identity checked."""

    identities: int
    sent: int
    """Sum over identities of what they reported sent (a lower bound for the live ones)."""
    stored: int
    duplicates: int
    gaps: int
    short: int
    """Transitions reported sent that the log does not hold."""

    @property
    def ok(self) -> bool:
        return self.duplicates == 0 and self.gaps == 0 and self.short == 0


def exactly_once(stored: Mapping[str, list[int]], sent: Mapping[str, int]) -> tuple[Tally, list[str]]:
    """Compare the log with what each identity reported sent; the problems, one line each.

    For identity i with sequence numbers S_i in the log and n_i reported sent:
    duplicates = |S_i| as a list - |S_i| as a set; gaps = max(S_i) + 1 - |S_i| (holes);
    short = n_i - |{s in S_i : s < n_i}| (sent, not stored)."""
    problems: list[str] = []
    totals = [0, 0, 0, 0, 0]
    for ident, n_sent in sent.items():
        seqs = stored.get(ident, [])
        unique = set(seqs)
        dup, gap = len(seqs) - len(unique), (max(unique) + 1 - len(unique)) if unique else 0
        short = n_sent - sum(1 for s in unique if s < n_sent)
        for k, v in enumerate((n_sent, len(unique), dup, gap, short)):
            totals[k] += v
        if dup or gap or short:
            problems.append(f"{ident}: sent {n_sent}, stored {len(unique)} ({dup} twice, {gap} holes, {short} not stored)")
    return Tally(len(sent), *totals), problems


# ---- never backwards ---------------------------------------------------------
class Monotone:
    """High-water marks of named counters; :meth:`see` returns a line for each step back."""

    def __init__(self) -> None:
        self.high: dict[str, float] = {}

    def see(self, name: str, value: float | None, where: str) -> list[str]:
        if value is None:
            return []
        prev = self.high.get(name)
        if prev is not None and value < prev:
            return [f"{name} went back from {prev:g} to {value:g} ({where})"]
        self.high[name] = value
        return []

    def see_all(self, values: Mapping[str, float | None], where: str) -> list[str]:
        return [line for name, v in values.items() for line in self.see(name, v, where)]


def series_backwards(samples: Iterable[Mapping[str, Any]], keys: tuple[str, ...], where: str) -> list[str]:
    """Every step back of ``keys`` along a series of stats messages, in arrival order."""
    marks = Monotone()
    out: list[str] = []
    for m in samples:
        out += marks.see_all({k: (float(m[k]) if k in m else None) for k in keys}, where)
    return out


# ---- checkpoints -------------------------------------------------------------
class CheckpointView(NamedTuple):
    """What the invariants read of a checkpoint file that loaded."""

    digest: str
    updates: int | None
    inserted: int | None
    policy_version: int | None
    validation_mean: float | None


def digest(path: Path) -> str:
    return hashlib.blake2b(path.read_bytes(), digest_size=8).hexdigest()


def checkpoint_view(path: Path) -> CheckpointView | None:
    """``path`` loaded (None when there is no such file); CheckpointError when it does not load."""
    if not path.exists():
        return None
    state = load_checkpoint(path)
    algo, ingest = state.get("algorithm"), state.get("ingest")
    updates = algo.get("updates") if isinstance(algo, dict) else state.get("learner_updates")
    return CheckpointView(
        digest(path),
        int(updates) if updates is not None else None,
        int(ingest["inserted"]) if isinstance(ingest, dict) else None,
        int(state["policy_version"]) if "policy_version" in state else None,
        float(state["validation_mean"]) if "validation_mean" in state else None,
    )


def load_problems(root: Path) -> tuple[dict[str, CheckpointView | None], list[str]]:
    """checkpoint.pt and best.pt, loaded; a line for each that does not."""
    views: dict[str, CheckpointView | None] = {}
    problems: list[str] = []
    for name in ("checkpoint.pt", "best.pt"):
        try:
            views[name] = checkpoint_view(root / name)
        except CheckpointError as err:
            views[name] = None
            problems.append(f"{name} does not load: {err}")
    return views, problems


def stale_temps(root: Path) -> list[Path]:
    """Temporary files of checkpoint writes in ``root`` (see ``TEMP_PATTERNS``)."""
    return sorted(p for pattern in TEMP_PATTERNS for p in root.glob(pattern))


def mark_value(path: Path) -> int | None:
    """The first number in a one-line mark file (``policy_version``, ``accepted``)."""
    try:
        return int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def jsonl(path: Path) -> list[dict[str, Any]]:
    """The records of a JSON-lines file (``eval.jsonl``); none while it is missing."""
    try:
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except FileNotFoundError:
        return []
