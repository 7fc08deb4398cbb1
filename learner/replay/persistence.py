"""What the learner keeps of its replay on disk, what it acknowledges, and what a resume reads back.

With ``replay.persist`` (the default) every transition the learner stores also goes to the
replay log (:mod:`scenaug.learner.replay.log`). Each actor is acknowledged, per identity,
the sequence position that is on disk (``Control.acked``), and keeps every transition
after it to resend to a restarted learner (``actors/unacked.py``); the learner stores each
(identity, sequence number) once (:mod:`scenaug.learner.fleet.ingest`). On ``--resume`` the log,
not the checkpoint, says what was stored:

1. the log must be the checkpoint's (its id is in the checkpoint, ``state["replay_log"]``);
   any other log in the run directory is deleted, with one line, and a new one started;
2. the replay is rebuilt from the newest ``replay.capacity`` rows since the last clear
   (a stage switch), oldest first: the ring's order, the next insert overwrites the oldest;
3. the rows after the checkpoint's position are counted in as if ingested again (per
   identity: next sequence number, accepted, gaps; inserted and episode counts; the rate
   limiter's inserts). The algorithm's state stays the checkpoint's: its updates since
   are made again, and DDPG_SG's switch does not see those episodes a second time;
4. the rows after the checkpoint's position are kept whatever the capacity, until the
   next checkpoint moves it (and those after the previous checkpoint's, kept as
   ``checkpoint.prev.pt`` to fall back to: common/checkpoint.py);
5. a record the log found damaged on disk (:attr:`ReplayLog.lost`) is in neither the replay
   nor the counts: counted as lost against its identity (``Ingest.count_lost``: no longer
   accepted, a gap), once: the checkpoint lists the rows it has already taken off
   (``state["replay_log"]["lost"]``), so a second resume does not take them off again.
   Then ``inserted`` = the rows the log holds, and accepted + gaps = next sequence number
   per identity, as if those rows had never arrived.

Without ``persist`` what is accepted is acknowledged at once (a crash loses it, as before),
so actors never wait on acknowledgements.

    persist = ReplayPersistence(cfg.replay, paths.replay_log, obs_dim, act_dim)
    ingest = Ingest(..., on_stored=persist.on_stored)
    persist.open(resume_state)                        # None for a fresh run
    restored = persist.catch_up(state, ingest, replay, limiter)   # --resume, after the checkpoint's
    persist.tick()                                    # every loop tick: fsync + acks when due
    Control(..., acked=persist.acked(credit))         # the live tags' positions on disk
    state["replay_log"] = persist.checkpoint_state()  # commits first (OSError: no checkpoint now)
    persist.saved(state)                              # once that checkpoint is written
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from scenaug.common.config.sections import ReplayConfig
from scenaug.common.runs import Identity
from scenaug.common.wire.messages import TransitionBatch
from scenaug.learner.algorithm import Replay
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.replay.uniform import pack_rows, row_checks, row_slices, row_width
from scenaug.learner.replay.chunks import INDEX, JOURNAL, TERMINAL, TRUNCATED
from scenaug.learner.replay.log import ReplayLog

log = logging.getLogger("scenaug.learner")


class Restored(NamedTuple):
    """What a resume took from the replay log."""

    from_log: bool
    """The log was the checkpoint's (else there was none, or it was replaced)."""
    rebuilt: int
    """Rows put back into the replay."""
    after_checkpoint: int
    """Rows accepted after the checkpoint, counted in from the log."""
    lost: int = 0
    """Rows found damaged on disk and counted as lost now (not those an earlier resume counted)."""


def _log_id_on_disk(directory: Path) -> str | None:
    """The id of the log in ``directory``: its index's, else its journal's first line's."""
    for name in (INDEX, JOURNAL):
        try:
            with open(directory / name) as f:
                return str(json.loads(f.readline())["log_id"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return None


class ReplayPersistence:
    """The learner's replay log and its acknowledgements (see the module docstring)."""

    def __init__(
        self, cfg: ReplayConfig, directory: Path, obs_dim: int, act_dim: int,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:  # fmt: skip
        self.cfg, self.directory, self.obs_dim, self.act_dim, self._clock = cfg, directory, obs_dim, act_dim, clock
        self.log: ReplayLog | None = None
        self._acked: dict[Identity, int] = {}
        self._identity_of: dict[str, Identity] = {}
        """Incarnation tag -> identity, for the acknowledgements keyed by tag."""
        self._saved_rows: int | None = None
        """The position of the last checkpoint written or resumed (the next one's previous)."""

    # ---- start -----------------------------------------------------------
    def open(self, state: Mapping[str, Any] | None) -> None:
        """Open the log of the checkpoint ``state`` (None: a fresh run), or start a new one."""
        if not self.cfg.persist:
            return
        mark = state.get("replay_log") if state is not None else None
        on_disk = _log_id_on_disk(self.directory)
        if (on_disk is not None and (mark is None or mark["id"] != on_disk)) or (
            on_disk is None and state is None and self.directory.is_dir() and any(self.directory.iterdir())
        ):  # fmt: skip
            whose = "this fresh run" if state is None else f"the checkpoint being resumed (its log: {mark and mark['id']})"
            log.warning("replay log %s (log %s) is not %s's: deleted, a new one starts", self.directory, on_disk, whose)
            ReplayLog.remove(self.directory)
        width = row_width(self.obs_dim, self.act_dim)
        cfg = self.cfg
        self.log = ReplayLog.open(
            self.directory, width, cfg.chunk_rows, cfg.capacity, cfg.fsync_period_s, self._clock,
            check_rows=row_checks(self.obs_dim, self.act_dim),
        )  # fmt: skip
        for ident, position in self.log.durable.items():
            self._ack(ident, position)

    def catch_up(self, state: Mapping[str, Any], ingest: Ingest, replay: Replay, limiter: RateLimiter) -> Restored:
        """On resume, after the checkpoint's counters are restored: the replay and the rows since."""
        mark = state.get("replay_log")
        if self.log is None or mark is None or mark["id"] != self.log.log_id:
            return Restored(False, 0, 0)
        ck_rows = int(mark["rows"])
        rebuilt = self._rebuild(replay)
        after = self._count_in(ck_rows, ingest, limiter)
        lost = self._count_lost(ck_rows, {int(r) for r in mark.get("lost", [])}, ingest)
        self.log.protect_from(ck_rows)
        self._saved_rows = ck_rows
        log.info(
            "replay rebuilt from the replay log %s: %d transitions (rows %d-%d); %d accepted after the checkpoint counted in%s",
            self.directory, rebuilt, self.log.end - rebuilt, self.log.end, after,
            f"; {lost} damaged on disk counted as lost" if lost else "",
        )  # fmt: skip
        return Restored(True, rebuilt, after, lost)

    def _rebuild(self, replay: Replay) -> int:
        assert self.log is not None
        start = max(self.log.cleared_at, self.log.end - self.cfg.capacity)
        obs, act, rew, next_obs, done = row_slices(self.obs_dim, self.act_dim)
        rebuilt = 0
        for _, records in self.log.records(start):
            rows = np.asarray(records["row"])
            replay.add_batch(rows[:, obs], rows[:, act], rows[:, rew], rows[:, next_obs], rows[:, done])
            rebuilt += len(rows)
        return rebuilt

    def _count_in(self, ck_rows: int, ingest: Ingest, limiter: RateLimiter) -> int:
        """The rows after the checkpoint, counted as if ingested again; a damaged one among them
        is counted at its place (the identity's next sequence number moves past it) and then
        as lost (:meth:`_count_lost`)."""
        assert self.log is not None
        if ck_rows < self.log.first_row:
            log.warning("replay log %s: rows %d-%d after the checkpoint are gone", self.directory, ck_rows, self.log.first_row)
        lost: dict[int, dict[Identity, list[int]]] = {}
        for r in self.log.lost:
            if r.row >= ck_rows and r.ident is not None:
                lost.setdefault(r.row // self.log.chunk_rows, {}).setdefault(r.ident, []).append(r.seq)
        counted = 0
        for first, records in self.log.records(ck_rows):
            idents, seqs, ended = records["ident"], np.asarray(records["seq"]), records["flags"] != 0
            damaged = lost.pop(first // self.log.chunk_rows, {})
            for k in np.unique(idents):
                ident, mine = self.log.identities[int(k)], idents == k
                ingest.count_stored(ident, np.sort(np.concatenate([seqs[mine], damaged.pop(ident, [])])), int(ended[mine].sum()))
            for ident, their in damaged.items():  # a chunk's damaged rows of an identity with no good row there
                ingest.count_stored(ident, np.asarray(sorted(their), dtype=np.int64), 0)
            counted += len(records)
        for damaged in lost.values():  # chunks left with no good row at all
            for ident, their in damaged.items():
                ingest.count_stored(ident, np.asarray(sorted(their), dtype=np.int64), 0)
        limiter.record_inserts(counted)
        return counted

    def _count_lost(self, ck_rows: int, counted_before: set[int], ingest: Ingest) -> int:
        """Take the damaged rows off what the counters hold: those after the checkpoint (just
        counted in) and those before it that the checkpoint counted (not in ``counted_before``:
        taken off by an earlier resume already)."""
        assert self.log is not None
        per_identity: dict[Identity, int] = {}
        for r in self.log.lost:
            if r.ident is not None and (r.row >= ck_rows or r.row not in counted_before):
                per_identity[r.ident] = per_identity.get(r.ident, 0) + 1
        for ident, n in per_identity.items():
            ingest.count_lost(ident, n)
        return sum(per_identity.values())

    # ---- the loop --------------------------------------------------------
    def on_stored(self, ident: Identity, batch: TransitionBatch) -> None:
        """Ingest's hook: ``batch`` (its rows not stored before) is now in the replay."""
        if self.log is None:
            self._ack(ident, batch.first_seq + batch.count)
            return
        rows = pack_rows(batch.observation, batch.action, batch.reward, batch.next_observation, batch.terminal)
        flags = np.where(batch.terminal, TERMINAL, 0) | np.where(batch.truncated, TRUNCATED, 0)
        self.log.append(ident, batch.first_seq, rows, flags.astype(np.uint32))

    def tick(self) -> None:
        """Commit (fsync) when ``replay.fsync_period_s`` has passed; what is durable is acknowledged."""
        if self.log is not None and (durable := self.log.tick()) is not None:
            for ident, position in durable.items():
                self._ack(ident, position)

    def _ack(self, ident: Identity, position: int) -> None:
        if ident not in self._acked:
            self._identity_of[ident.public.tag] = ident
        self._acked[ident] = position

    def acked(self, tags: Iterable[str]) -> dict[str, int]:
        """``Control.acked``: per tag, the position below which that incarnation's transitions are kept."""
        out = {}
        for tag in tags:
            ident = self._identity_of.get(tag)
            if ident is not None:
                out[tag] = self._acked[ident]
        return out

    def on_clear(self) -> None:
        """The replay was emptied (a stage switch): a resume rebuilds it from here on."""
        if self.log is not None:
            self.log.clear()

    # ---- checkpoints -------------------------------------------------------
    def checkpoint_state(self) -> dict[str, object] | None:
        """The log's id and position for a checkpoint, after a commit: every row the checkpoint
        counts is then on disk. OSError when the log cannot be committed (no checkpoint now)."""
        if self.log is None:
            return None
        for ident, position in self.log.commit().items():
            self._ack(ident, position)
        lost = sorted(r.row for r in self.log.lost if r.row >= self.log.first_row)  # its counters exclude them
        return {"id": self.log.log_id, "rows": self.log.end, "lost": lost}

    def saved(self, state: Mapping[str, Any]) -> None:
        """``state`` is on disk as the checkpoint: the rows before the previous checkpoint's
        position may now go (that one is kept to fall back to, and counts from there)."""
        mark = state.get("replay_log")
        if self.log is not None and mark is not None:
            rows = int(mark["rows"])
            self.log.protect_from(rows if self._saved_rows is None else min(rows, self._saved_rows))
            self._saved_rows = rows

    def stats(self) -> dict[str, int]:
        if self.log is None:
            return {}
        return {
            "learner/replay_log_rows": self.log.end - self.log.first_row,
            "learner/replay_log_unsynced": self.log.end - self.log.committed,
            "learner/replay_log_queued": self.log.queued,
            "learner/replay_log_fsyncs": self.log.fsyncs,
            "learner/replay_log_lost": len(self.log.lost),
        }

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
