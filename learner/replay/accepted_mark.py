"""A durable count of what the learner has accepted, so a crash's loss can be told.

A checkpoint records ``ingest.inserted`` only every ``runtime.checkpoint_period_s``;
without the replay log (``replay.persist = false``) what was accepted after it dies
with a SIGKILLed learner (the resumed learner counts it as gaps); with it, the mark
checks that the log gave everything back. This one-line file,
``runs/<run>/accepted`` = ``<inserted> <replay size> <generation>``, is rewritten
(temp + rename, no fsync: it survives a killed process, not a power loss)
whenever the learner loop has accepted more, so that ``--resume`` can say how
many transitions the crash lost. The number is as of the last rewrite: the few
transitions accepted between it and the kill are not counted (a lower bound).

    mark = AcceptedMark(paths.accepted_mark, generation)
    mark.update(ingest.inserted, len(replay))       # each loop tick; cheap when unchanged
    previous = read_accepted_mark(paths.accepted_mark)
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from scenaug.common.runs import atomic_write_text, describe_os_error

log = logging.getLogger("scenaug.learner")


@dataclass(frozen=True)
class AcceptedRecord:
    inserted: int
    replay_size: int
    generation: str


def read_accepted_mark(path: Path) -> AcceptedRecord | None:
    """The last record, or None when the file is missing or unreadable."""
    try:
        inserted, replay_size, generation = path.read_text().split()
        return AcceptedRecord(int(inserted), int(replay_size), generation)
    except (OSError, ValueError):
        return None


class AcceptedMark:
    """Rewrites the mark when the accepted count changes; a failing disk is logged once."""

    def __init__(self, path: Path, generation: str) -> None:
        self.path, self.generation = path, generation
        self._written = -1
        self._warned = False

    def update(self, inserted: int, replay_size: int) -> None:
        if inserted == self._written:
            return
        try:
            atomic_write_text(self.path, f"{inserted} {replay_size} {self.generation}\n")
        except OSError as exc:
            if not self._warned:
                log.warning("could not record the accepted count in %s: %s", self.path, describe_os_error(exc))
                self._warned = True
            return
        self._written = inserted


def resume_loss(
    record: AcceptedRecord | None, generation: str, inserted: int, replay_restored: bool, mark_path: Path,
    from_log: bool = False, lost: int = 0, persist: bool = False,
) -> str:
    """The part of the resume log line that says what the crash lost, honestly ("" for nothing).

    ``inserted``: what the resumed learner counts, the checkpoint's transitions plus, with
    ``from_log``, those its replay log holds after them, less ``lost``, the rows the log found
    damaged on disk (learner/replay/persistence.py). ``persist``: the config keeps a replay log."""
    parts = []
    if record is None or record.generation != generation:
        if not from_log:
            parts.append(f"transitions accepted after the last checkpoint, if any, are lost (no record in {mark_path})")
    elif from_log and record.inserted > inserted:
        missing = record.inserted - inserted
        damaged = min(lost, missing)
        parts.append(
            f"{missing} transitions accepted before the crash are not in the replay log: "
            + (f"{damaged} damaged on disk (lost, counted as gaps, not resent); " if damaged else "")
            + f"{missing - damaged} never made durable (a torn tail, never acknowledged: their actors resend them)"
        )  # fmt: skip
    elif not from_log:
        parts.append(f"{max(0, record.inserted - inserted)} transitions accepted after the last checkpoint are lost")
    if not replay_restored:
        size = f"of {record.replay_size} transitions " if record is not None and record.generation == generation else ""
        why = ("its replay log was not the checkpoint's (see the replay log's line above)" if persist
               else "set replay.persist=true to keep it")  # fmt: skip
        parts.append(f"the replay {size}was not restored ({why})")
    return "; ".join(parts)
