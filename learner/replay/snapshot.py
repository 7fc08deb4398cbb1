"""The serial trainers' replay on disk: a snapshot written beside each checkpoint.

The learner service keeps its replay in the replay log (:mod:`scenaug.learner.replay.log`),
appended as transitions arrive, because actors resend what it did not acknowledge. A serial
trainer (``scenaug train``, ``scenaug train --seeds K``) makes its own transitions and goes
back to its checkpoint's env step on ``--resume``, so what it needs is the replay *as it was
at that checkpoint*: with ``replay.persist`` (the default) each checkpoint is preceded by
``checkpoint.replay.pt`` (:attr:`~scenaug.common.runs.RunPaths.replay_snapshot`), written
like a checkpoint (atomic, pickle-free, SHA-256 digest checked on load, the one it replaces
kept as ``checkpoint.replay.prev.pt``: :mod:`scenaug.common.checkpoint`). Both files carry
one random token, so that a resume pairs the checkpoint it loaded (the newest, or the
previous one) with the replay written for it, never with a newer or older one::

    token = save_replay_snapshot(paths.replay_snapshot, [replay])     # before the checkpoint
    state["replay_snapshot"] = token; save_checkpoint(paths.checkpoint, state, keep_previous=True)
    problem = load_replay_snapshot(paths.replay_snapshot, state.get("replay_snapshot"), [replay])
    if problem: log.warning("%s", empty_replay_line(problem, cfg.replay.min_size))

A missing, damaged or unpaired snapshot never stops a resume: ``load_replay_snapshot``
returns one line saying why, the replay stays empty, and the run goes on (it refills
before it trains again), which the trainer says in one warning line.
"""

from __future__ import annotations

import secrets
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scenaug.common.config.sections import ReplayConfig
from scenaug.common.checkpoint import load_checkpoint, previous_path, save_checkpoint
from scenaug.common.errors import CheckpointError
from scenaug.learner.algorithm import Replay

SNAPSHOT_KIND = "scenaug-replay"
"""``checkpoint.replay.pt["kind"]``."""


def _as_tensors(state: dict[str, Any]) -> dict[str, Any]:
    """Top-level arrays as tensors sharing their memory: the replay's ``state_dict`` already
    copied its rows, and :func:`save_checkpoint` would copy an array once more."""
    return {k: torch.from_numpy(np.ascontiguousarray(v)) if isinstance(v, np.ndarray) else v for k, v in state.items()}


def save_replay_snapshot(path: Path, replays: Sequence[Replay]) -> str:
    """Write every replay (one per member; one for a single run) to ``path``; return the token
    the checkpoint written next must carry. OSError as :func:`save_checkpoint` raises it."""
    token = secrets.token_hex(8)
    members = [_as_tensors(r.state_dict()) for r in replays]
    save_checkpoint(path, {"kind": SNAPSHOT_KIND, "token": token, "members": members}, keep_previous=True)
    return token


def _candidate(path: Path, token: str, k: int) -> tuple[list[dict[str, Any]] | None, str]:
    """The members' states in ``path`` if it is the snapshot of ``token``, else why not."""
    if not path.is_file():
        return None, f"{path.name} missing"
    try:
        state = load_checkpoint(path)
    except CheckpointError as exc:
        return None, f"{path.name} {str(exc).removeprefix(f'checkpoint {path}: ')}"
    if state.get("kind") != SNAPSHOT_KIND or not isinstance(state.get("members"), list):
        return None, f"{path.name} is not a replay snapshot"
    if state.get("token") != token:
        return None, f"{path.name} was written for another checkpoint"
    if len(state["members"]) != k:
        return None, f"{path.name} holds {len(state['members'])} replays, this run has {k}"
    return state["members"], ""


def load_replay_snapshot(path: Path, token: object, replays: Sequence[Replay]) -> str | None:
    """Fill ``replays`` from the snapshot of the checkpoint whose token is ``token`` (``path``,
    else its previous copy); None when done, else one line saying why not (the replays are
    then left empty)."""
    if not isinstance(token, str):
        return f"{path.parent / 'checkpoint.pt'} names no replay snapshot (written without one)"
    reasons = []
    for candidate in (path, previous_path(path)):
        members, why = _candidate(candidate, token, len(replays))
        if members is None:
            reasons.append(why)
            continue
        try:
            for replay, member in zip(replays, members):
                replay.load_state_dict(member)
        except (CheckpointError, KeyError, TypeError, ValueError) as exc:
            for replay in replays:
                replay.clear()
            reasons.append(f"{candidate.name} does not fit this run's replay ({exc})")
            continue
        return None
    return f"replay snapshot in {path.parent}: " + "; ".join(reasons)


def empty_replay_line(problem: str, min_size: int) -> str:
    """The one warning a resume without its replay gives."""
    return (f"{problem}: resuming with an EMPTY replay (updates wait until it holds replay.min_size = "
            f"{min_size} transitions again)")  # fmt: skip


def snapshots(cfg: ReplayConfig) -> bool:
    """Whether a serial trainer writes the snapshot: ``replay.persist``, unless
    ``replay.save_with_checkpoint`` puts the replay in the checkpoint itself."""
    return cfg.persist and not cfg.save_with_checkpoint


def restore_replay(path: Path, cfg: ReplayConfig, token: object, replays: Sequence[Replay]) -> str | None:
    """A serial resume's replay when its checkpoint holds none: from the snapshot of ``token``.
    None when restored, else the one warning line to give (the replays stay empty)."""
    if not cfg.persist:
        return empty_replay_line("replay.persist is false, so this run saved no replay", cfg.min_size)
    problem = load_replay_snapshot(path, token, replays)
    return None if problem is None else empty_replay_line(problem, cfg.min_size)
