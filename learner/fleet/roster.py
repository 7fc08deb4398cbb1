"""The learner's view of its fleet: who is live, and the credit each incarnation holds.

Liveliness callbacks run on transport threads; the credit ledger belongs to the
main loop. So a join or leave is logged at once and queued, and the loop applies
the queue (:meth:`Fleet.apply_events`) before it grants credit. Only incarnations
admitted by their join (:mod:`scenaug.learner.fleet.admission`) get credit: a token alone
gets nothing, and an admission that follows its token opens the account then. Grants become
durable reservations on disk before any actor can see them (see
:mod:`scenaug.learner.fleet.credit`), so a resumed learner can still check sequence numbers.

    fleet = Fleet(CreditLedger(64, 64), paths.credit_reservations, topics, monitor, admissions)
    transport.watch_liveliness(topics.all_alive("actor"), fleet.on_token(True), fleet.on_token(False))
    forgotten = fleet.apply_events()           # main loop; ingest.forget(each)
    credit = fleet.grants(limiter, budget_spent=False)  # -> Control.credit
    Ingest(..., on_position=fleet.credit.on_received)   # every batch within credit, duplicates too
    transport.subscribe(topics.all_stats, fleet.hearing(on_stats))  # heartbeats (learner/fleet/silence.py)
    fleet.said_goodbye(who)                    # its last Stats say it is leaving (``actor/leaving``)

An actor that stops normally says so in its last Stats before its token goes; its leave
is then logged as ``actor b-0 left`` (info). A token that goes without that goodbye is an
actor that vanished (killed, crashed, its link cut): ``actor b-0 gone`` (a warning). zenoh
delivers the token's end before the Stats sent just ahead of it (a few ms apart, in either
order), so a leave without a goodbye waits :data:`GOODBYE_WAIT_S` in the main loop before
it is called a vanishing.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from scenaug.common.errors import CheckpointError, ConfigError
from scenaug.common.monitor.blueprint import show_fleet
from scenaug.common.monitor.recording import Monitor
from scenaug.common.runs import PublicIdentity, atomic_write_text, describe_os_error
from scenaug.common.transport import Callback
from scenaug.common.wire.topics import Topics
from scenaug.common.wire.vocabulary import Role
from scenaug.learner.fleet.admission import Admissions
from scenaug.learner.fleet.credit import CreditLedger
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.fleet.silence import SilenceWatch

log = logging.getLogger("scenaug.learner")

GOODBYE_WAIT_S = 0.5
"""How long a token's end waits for its actor's goodbye before it is logged as a vanishing
(the goodbye arrived at most 8 ms after the token's end in 100 clean leaves on loopback)."""


class Fleet:
    """Actor incarnations known by liveliness, the evaluator's presence, and the credit."""

    def __init__(
        self, credit: CreditLedger, reservations: Path, topics: Topics, monitor: Monitor | None, admissions: Admissions
    ) -> None:
        self.credit, self.reservations, self.topics, self.monitor = credit, reservations, topics, monitor
        self.admissions = admissions
        self.alive: set[PublicIdentity] = set()
        self.evaluator_alive = threading.Event()
        self.silence = SilenceWatch()
        """Its token appearing and its stats heartbeat are an actor's signs of life: its gaps go in the log."""
        self._lock = threading.Lock()
        self._events: deque[tuple[PublicIdentity, bool]] = deque()
        self._reservations_failing = False
        self._bad_token_noted = False
        self._leaving: set[PublicIdentity] = set()
        """Live incarnations whose goodbye arrived before their token's end."""
        self._vanishing: dict[PublicIdentity, float] = {}
        """Incarnations whose token ended with no goodbye yet, and when (monotonic)."""

    # ---- transport threads -------------------------------------------
    def on_token(self, joined: bool) -> Callable[[str], None]:
        """A liveliness callback for ``alive/actor/<id>/<tag>`` appearing or going."""

        def on_key(key: str) -> None:
            try:
                who = PublicIdentity(*self.topics.parse_alive(key)[1:])
            except ConfigError as err:  # an over-long or malformed id or tag: it never gets credit
                if not self._bad_token_noted:
                    log.warning("ignored liveliness token: %s (said once)", err)
                self._bad_token_noted = True
                return
            self._event(who, joined)

        return on_key

    def _event(self, who: PublicIdentity, joined: bool) -> None:
        self.admissions.on_token(who, joined)
        with self._lock:
            (self.alive.add if joined else self.alive.discard)(who)
            self._events.append((who, joined))
            n = len(self.alive)
        if joined:
            log.info("actor %s joined (%d alive)", who.actor_id, n)
            if self.admissions.has_actor(who.actor_id):  # only admitted ids are watched: tokens cost nothing
                self.silence.heard(who.actor_id)
            self._tell(f"actor {who.actor_id} joined", "info")
            return
        with self._lock:
            said = who in self._leaving
            self._leaving.discard(who)
            if not said:
                self._vanishing[who] = time.monotonic()  # a vanishing unless its goodbye follows soon
        if said:
            self._left(who, n)

    def said_goodbye(self, who: PublicIdentity) -> None:
        """``who`` said in its last Stats that it is leaving (any thread). Only a live or
        just-ended incarnation is noted, so stats alone cannot grow this set."""
        with self._lock:
            ended = self._vanishing.pop(who, None) is not None
            if not ended and who in self.alive:
                self._leaving.add(who)
            n = len(self.alive)
        if ended:
            self._left(who, n)

    def _left(self, who: PublicIdentity, n: int) -> None:
        log.info("actor %s left (%d alive)", who.actor_id, n)
        self._tell(f"actor {who.actor_id} left", "info")

    def _note_vanished(self) -> None:
        """Warn of each token that ended :data:`GOODBYE_WAIT_S` ago with no goodbye (main loop)."""
        now = time.monotonic()
        with self._lock:
            gone = [who for who, at in self._vanishing.items() if now - at >= GOODBYE_WAIT_S]
            for who in gone:
                del self._vanishing[who]
            n = len(self.alive)
        for who in gone:
            log.warning("actor %s gone (%d alive) without leaving: killed, crashed or cut off", who.actor_id, n)
            self._tell(f"actor {who.actor_id} gone", "warning")

    def _tell(self, text: str, level: str) -> None:
        if self.monitor is not None:
            self.monitor.text(text, level)

    def hearing(self, on_stats: Callback) -> Callback:
        """``on_stats``, after noting that an actor's stats key was heard from (its heartbeat)."""

        def heard(key: str, payload: bytes) -> None:
            try:
                role, sender_id = self.topics.parse_stats(key)
            except ConfigError:
                role = sender_id = ""
            if role == Role.ACTOR and self.admissions.has_actor(sender_id):
                self.silence.heard(sender_id)
            on_stats(key, payload)

        return heard

    def actor_ids(self) -> set[str]:
        with self._lock:
            return {w.actor_id for w in self.alive}

    @property
    def actors_alive(self) -> int:
        with self._lock:
            return len(self.alive)

    # ---- the main loop -------------------------------------------------
    def apply_events(self) -> list[PublicIdentity]:
        """Apply queued joins, leaves and admissions to the credit; tell the monitor who is
        live; return the incarnations admission forgot (their credit is gone already)."""
        self.silence.tick()
        self._note_vanished()
        with self._lock:
            events, self._events = list(self._events), deque()
            alive = set(self.alive)
        admitted, forgotten = self.admissions.take_changes()
        for who in forgotten:
            self.credit.forget(who)
            if not self.admissions.has_actor(who.actor_id):
                self.silence.forget(who.actor_id)
        for who, joined in events:
            if not joined:
                self.credit.leave(who)
            elif self.admissions.is_admitted(who):  # a comeback; a first token waits for its admission
                self.credit.join(who)
        for who in admitted:
            self.silence.heard(who.actor_id)
            if who in alive:
                self.credit.join(who)
        if events and self.monitor is not None:
            show_fleet(self.monitor, sorted(self.actor_ids()))
        return forgotten

    def grants(self, limiter: RateLimiter, budget_spent: bool) -> dict[str, int]:
        """``Control.credit``: topped up unless the budget is spent (then actors pause)."""
        credit = self.credit.limits() if budget_spent else self.credit.grant(limiter)
        rows = self.credit.take_reservations()
        if rows is not None:  # durable before any actor can use the new limits
            self._write_reservations(rows)
        return credit

    def _write_reservations(self, rows: list[tuple[str, str, int]]) -> None:
        """A full disk must not stop the fleet: keep granting, retry the write on the next
        grant, and say once that a resume before it succeeds may refuse batches beyond
        the last reservation written (each runs 64 chunks ahead, so only a long outage)."""
        try:
            atomic_write_text(self.reservations, json.dumps(rows), fsync=True)
        except OSError as exc:
            self.credit.mark_reservations_changed()
            if not self._reservations_failing:
                log.error("credit reservations %s not written: %s; retrying", self.reservations, describe_os_error(exc))
            self._reservations_failing = True
            return
        if self._reservations_failing:
            log.warning("credit reservations %s written again", self.reservations)
        self._reservations_failing = False

    def restore(self) -> None:
        """Take over the keys and reservations of the crashed session (on ``--resume``); an
        incarnation without a key there can never send again, so its reservation goes."""
        self.admissions.restore()
        try:
            rows = json.loads(self.reservations.read_text())
            self.credit.restore_reservations([(str(a), str(t), int(r)) for a, t, r in rows])
        except FileNotFoundError:
            return
        except (OSError, ValueError, TypeError) as exc:
            raise CheckpointError(f"{self.reservations}: unreadable ({exc})") from exc
        for who in set(self.credit.reserved) - self.admissions.admitted():
            self.credit.forget(who)
