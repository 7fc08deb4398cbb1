"""Who may send transitions: a join admits one actor incarnation and hands it its batch key.

An incarnation costs nothing to mint (a random tag), so the learner takes rows only from one
that

* **joined**: an actor, holding its liveliness token, asks ``config/join/actor/<id>`` with
  its incarnation tag (a ConfigJoin with ``tag``); the learner admits it and answers with a
  fresh random key. Every batch carries the HMAC of its whole content under that key
  (:meth:`~scenaug.common.wire.messages.TransitionBatch.authenticator`), so whoever reads
  ``transitions/*`` learns the incarnation but cannot make a batch the learner accepts
  (rejected as ``forged``). A query's reply goes to the querier only;
* **is live**: its token ``alive/actor/<id>/<tag>`` is held. An admission needs the token
  first, and batches are taken while it lives and for :data:`LEAVE_GRACE_S` after it goes
  (what was in flight when the actor stopped); otherwise they are rejected (``identity``).

Bounds, so that neither identities nor the state kept for them are free:

* one live incarnation per actor id: a second process started with an id that is alive is
  refused with one line naming the id, marked ``retry``: an actor that crashed and restarts
  while the zenoh lease has not yet ended its old token waits until it has (the actor side
  retries for :data:`~scenaug.actors.config_client.ADMIT_WAIT_S`). Admitting a new incarnation
  of an id forgets the id's older ones (none of them is live);
* at most ``limiter.max_incarnations`` admitted at once: when full, the one gone longest is
  forgotten, and a join is refused (``retry``) only if all are live;
* an incarnation whose token has been gone ``limiter.forget_after_s`` is forgotten: the fleet
  drops its credit account and reservation and ingest its exactly-once state (its counts stay
  in the totals). It can never send again, so nothing exactly-once needs is lost;
* no join is admitted once the run's budget is spent.

Keys are made durable in ``incarnation_keys.json`` (mode 600, fsync) before the verdict that
carries one is sent, so a resumed learner verifies the batches of the incarnations that joined
the crashed one, which keep sending without joining again (tests/integration/test_admission.py).

    admissions = Admissions(paths.incarnation_keys, cfg.limiter, run_id)
    verdict = admissions.admit("a0", tag)   # join thread: Admitted(key) or Refused(text, retry)
    admissions.on_token(who, joined)        # liveliness thread
    admissions.key_for(who)                 # ingest: the key, or None (not admitted, not live)
    admissions.take_changes()               # main loop: (newly admitted, forgotten)
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from scenaug.common.config.sections import LimiterConfig
from scenaug.common.errors import CheckpointError
from scenaug.common.runs import PublicIdentity, atomic_write_text, describe_os_error
from scenaug.common.wire.messages import MAC_KEY_BYTES

log = logging.getLogger("scenaug.learner")
LEAVE_GRACE_S = 2.0
"""Batches of an incarnation are still taken this long after its token went: those it sent
before it stopped may be drained after the leave (the liveliness event overtakes them)."""


RESUME_GRACE_S = 10.0
"""After a resume, the incarnations of the crashed session are taken as live this long before
their tokens are seen (the liveliness watch replays them at start; the learner's start-up may
have spent the grace of a leave before its loop drains the first batch)."""


class Admitted(NamedTuple):
    key: bytes


class Refused(NamedTuple):
    text: str
    retry: bool
    """Refused for now (the id is alive, the token not yet seen, the learner full): ask again."""
    quiet: bool = False
    """Not worth a log line (the token not yet seen: the next ask passes)."""


@dataclass
class Admission:
    key: bytes
    live: bool
    left_at: float | None = None
    """time.monotonic() when its token went (None while live; ahead of now for a resumed one, see restore)."""


class Admissions:
    """The admitted incarnations and their keys; every method is thread-safe."""

    def __init__(self, path: Path, limiter: LimiterConfig, run_id: str) -> None:
        self.path, self.run_id = path, run_id
        self.max_incarnations, self.forget_after_s = limiter.max_incarnations, limiter.forget_after_s
        self.budget_spent = False
        """Set by the main loop: no join is admitted any more."""
        self._admitted: dict[PublicIdentity, Admission] = {}
        self._tokens: set[PublicIdentity] = set()
        """Live actor tokens, admitted or not (bounded by the tokens that exist)."""
        self._new: list[PublicIdentity] = []
        self._forgotten: list[PublicIdentity] = []
        self._lock = threading.Lock()

    # ---- the join (a transport thread) --------------------------------
    def admit(self, actor_id: str, tag: str) -> Admitted | Refused:
        """Admit incarnation ``tag`` of ``actor_id`` with a fresh key, or say why not."""
        who = PublicIdentity(actor_id, tag)
        with self._lock:
            refusal = self._refusal(who)
            if refusal is not None:
                return refusal
            for other in [w for w in self._admitted if w.actor_id == actor_id]:
                self._forget(other)  # not live (else refused above): the id is this incarnation's now
            if len(self._admitted) >= self.max_incarnations:
                self._forget(min(self._gone(), key=lambda w: self._admitted[w].left_at or 0.0))
            key = secrets.token_bytes(MAC_KEY_BYTES)
            self._admitted[who] = Admission(key, live=True)
            try:
                self._write()
            except OSError as exc:
                del self._admitted[who]
                return Refused(f"the learner cannot record its key in {self.path}: {describe_os_error(exc)}", True)
            self._new.append(who)
            n = len(self._admitted)
        log.info("actor %s admitted (incarnation tag %s; %d admitted)", actor_id, tag, n)
        return Admitted(key)

    def _refusal(self, who: PublicIdentity) -> Refused | None:
        if self.budget_spent:
            return Refused("the run's budget (train.steps) is spent: the learner admits no more actors", False)
        if who in self._admitted:
            return Refused(f"incarnation tag {who.tag} has joined already (each process joins once)", False)
        alive = [w.tag for w, a in self._admitted.items() if w.actor_id == who.actor_id and a.live]
        if alive:
            return Refused(
                f"actor id {who.actor_id!r} is already alive in run {self.run_id} (incarnation tag {alive[0]}): "
                "start this actor with another --actor-id", True,
            )  # fmt: skip
        if who not in self._tokens:
            return Refused(f"no liveliness token of incarnation tag {who.tag} seen yet", True, quiet=True)
        if len(self._admitted) >= self.max_incarnations and not self._gone():
            return Refused(
                f"the learner admits at most {self.max_incarnations} live actor incarnations "
                "(limiter.max_incarnations)", True,
            )  # fmt: skip
        return None

    def _gone(self) -> list[PublicIdentity]:
        return [w for w, a in self._admitted.items() if not a.live]

    def _forget(self, who: PublicIdentity) -> None:
        del self._admitted[who]
        self._forgotten.append(who)

    def _write(self) -> None:
        rows = [[w.actor_id, w.tag, a.key.hex()] for w, a in self._admitted.items()]
        atomic_write_text(self.path, json.dumps(rows), fsync=True, mode=0o600)

    # ---- liveliness (a transport thread) --------------------------------
    def on_token(self, who: PublicIdentity, joined: bool) -> None:
        with self._lock:
            (self._tokens.add if joined else self._tokens.discard)(who)
            admission = self._admitted.get(who)
            if admission is not None:
                admission.live, admission.left_at = joined, None if joined else time.monotonic()

    # ---- the main loop ---------------------------------------------------
    def key_for(self, who: PublicIdentity) -> bytes | None:
        """Its key if it is admitted and live (or went less than LEAVE_GRACE_S ago), else None."""
        with self._lock:
            admission = self._admitted.get(who)
            if admission is None:
                return None
            if admission.live or (admission.left_at is not None and time.monotonic() - admission.left_at <= LEAVE_GRACE_S):
                return admission.key
            return None

    def is_admitted(self, who: PublicIdentity) -> bool:
        with self._lock:
            return who in self._admitted

    def has_actor(self, actor_id: str) -> bool:
        """Whether an incarnation of ``actor_id`` is admitted (its heartbeats are watched then)."""
        with self._lock:
            return any(w.actor_id == actor_id for w in self._admitted)

    def admitted(self) -> set[PublicIdentity]:
        with self._lock:
            return set(self._admitted)

    def take_changes(self) -> tuple[list[PublicIdentity], list[PublicIdentity]]:
        """(admitted, forgotten) since the last call; forgets who has been gone forget_after_s."""
        now = time.monotonic()
        with self._lock:
            stale = [w for w, a in self._admitted.items() if a.left_at is not None and now - a.left_at > self.forget_after_s]
            for who in stale:
                self._forget(who)
            if stale:
                try:
                    self._write()
                except OSError as exc:  # the next admission writes them; a resume may know a few more
                    log.warning("incarnation keys %s not rewritten: %s", self.path, describe_os_error(exc))
            new, self._new = self._new, []
            forgotten, self._forgotten = self._forgotten, []
        return new, forgotten

    def restore(self) -> None:
        """Take over the keys of the crashed session (on ``--resume``): their batches are taken
        for RESUME_GRACE_S, then only once their tokens are seen (they do not block a restart
        of their id meanwhile: only a live token does)."""
        until = time.monotonic() + RESUME_GRACE_S - LEAVE_GRACE_S
        try:
            rows = json.loads(self.path.read_text())
            restored = {
                PublicIdentity(str(a), str(t)): Admission(bytes.fromhex(str(k)), live=False, left_at=until)
                for a, t, k in rows
            }
        except FileNotFoundError:
            return
        except (OSError, ValueError, TypeError) as exc:
            raise CheckpointError(f"{self.path}: unreadable ({exc})") from exc
        with self._lock:
            for who, admission in restored.items():
                if who in self._tokens:
                    admission.live, admission.left_at = True, None
            self._admitted = restored
        if restored:
            os.chmod(self.path, 0o600)
