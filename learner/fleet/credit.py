"""Insert credit: which actor incarnation may send which sequence numbers.

Transition k of an incarnation has sequence number k. The learner grants each
live incarnation a *limit*: it may send the transitions numbered below it. A
position, not a count, so that both sides agree whatever was lost or repeated:

* ``received`` is the highest position that arrived (``first_seq + n``); a batch
  lost in an outage leaves no gap in the credit accounts, nor in the data: the
  actor rewinds to its acknowledged position when the session comes back and
  sends the rest again (``actors/unacked.py``).
* An incarnation starts with an implicit ``initial_window`` (limit = window), so
  a joining actor sends its first batch without waiting for a round trip. In a
  new learner session (a resume) an actor starts an implicit window at its
  current position, which the learner learns from that first batch.
* Liveliness says who is live. Only live incarnations get credit, and only their
  unused credit counts against the rate limiter's insert cap, so a dead actor's
  grant is released. One that comes back (a stall or a network outage longer
  than the zenoh lease) is granted afresh from ``max(limit, received) + window``:
  it cannot be past its old limit, so it can always send again.
* Credit an incarnation holds and does not use is reclaimed: an account that has
  held a chunk or more unused for ``idle_s`` (no batch, no grant) stops counting
  against the insert cap, so live incarnations that never send (a hostile client's
  tokens, a stalled actor) cannot stop the others' grants. Its limit stands (an
  honest actor may still send up to it: the cap is overrun by at most one window
  per idle incarnation, and ``limiter.max_incarnations`` bounds those); once it
  sends again it counts again.
* Only incarnations admitted by their join get an account
  (:mod:`scenaug.learner.fleet.admission`); one forgotten there goes here too
  (:meth:`CreditLedger.forget`), reservation included: it can never send again.
* Every limit ever granted stays below a durable *reservation*, written ahead of
  the grant (:meth:`CreditLedger.take_reservations`). After a crash the resumed
  learner accepts an incarnation's first batch up to that reservation and
  nothing beyond it, so a client cannot jump an identity's sequence numbers far
  ahead and make every later honest batch a "duplicate".

    ledger = CreditLedger(initial_window=64, chunk=64)
    ledger.join(PublicIdentity("a0", tag))          # liveliness PUT
    ledger.bound(ident.public)                        # ingest: accept first_seq + n <= bound
    ledger.on_received(ident.public, first_seq, n)
    limits = ledger.grant(limiter)                    # {tag: limit} for Control.credit
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from scenaug.common.runs import PublicIdentity
from scenaug.learner.rate_limiter import RateLimiter

RESERVE_CHUNKS = 64
"""A reservation runs this many chunks ahead of the grants, so it is rewritten
about once per 64 grants of an identity, not on every one."""


@dataclass
class Account:
    """One incarnation's credit in this learner session."""

    limit: int
    """It may send sequence numbers below this."""
    received: int = 0
    """Highest position received (first_seq + n of the furthest batch)."""
    live: bool = False
    left: bool = False
    """Its token went at least once: a later join is a comeback."""
    synced: bool = True
    """False until this session knows the position (an incarnation from before a resume)."""
    last_grant: int = -1
    """When it was last topped up (a grant counter), for round-robin."""
    active_at: float = field(default_factory=time.monotonic)
    """When it last received a batch or a grant (time.monotonic()), for idle reclamation."""

    @property
    def unused(self) -> int:
        return max(0, self.limit - self.received)


@dataclass
class CreditLedger:
    initial_window: int = 64
    chunk: int = 64
    idle_s: float = 10.0
    """Unused credit held this long without a batch or a grant stops counting (limiter.idle_credit_s)."""
    accounts: dict[PublicIdentity, Account] = field(default_factory=dict)
    reserved: dict[PublicIdentity, int] = field(default_factory=dict)
    """Durable bound on every limit ever granted (see the module docstring)."""
    _grants: int = 0
    _reservations_changed: bool = False

    def _account(self, who: PublicIdentity) -> Account:
        acc = self.accounts.get(who)
        if acc is None:
            # Known from before a resume: its position is unknown until its first batch.
            acc = Account(limit=self.initial_window, synced=who not in self.reserved)
            self.accounts[who] = acc
        return acc

    def join(self, who: PublicIdentity) -> None:
        """Its liveliness token appeared: first contact, or back after a stall."""
        acc = self._account(who)
        if acc.left and not acc.live and acc.synced:
            # Back after an outage: batches sent into it may be lost, so grant from
            # the old limit, the furthest the actor can be, not from what arrived.
            acc.limit = max(acc.limit, acc.received) + self.initial_window
            self._reserve(who, acc.limit)
        acc.live = True

    def leave(self, who: PublicIdentity) -> None:
        """Its token went: no more grants, and its unused credit stops counting."""
        acc = self.accounts.get(who)
        if acc is not None:
            acc.live, acc.left = False, True

    def forget(self, who: PublicIdentity) -> None:
        """It can never send again (forgotten by admission): drop its account and reservation."""
        self.accounts.pop(who, None)
        if self.reserved.pop(who, None) is not None:
            self._reservations_changed = True

    def bound(self, who: PublicIdentity) -> int:
        """The furthest position a batch of ``who`` may reach (``first_seq + n``)."""
        acc = self.accounts.get(who)
        if acc is None or not acc.synced:
            return self.reserved.get(who, self.initial_window)
        return acc.limit

    def on_received(self, who: PublicIdentity, first_seq: int, n: int) -> None:
        acc = self._account(who)
        if not acc.synced:
            # Its first batch this session: the actor opened an implicit window at first_seq.
            acc.synced = True
            acc.limit = max(acc.limit, first_seq + self.initial_window, first_seq + n)
        acc.received = max(acc.received, first_seq + n)
        acc.active_at = time.monotonic()

    def _idle(self, acc: Account, now: float) -> bool:
        return acc.unused >= self.chunk and now - acc.active_at > self.idle_s

    def outstanding(self) -> int:
        """Credit live incarnations hold and have not used (counts against the insert cap),
        less what idle ones hold (reclaimed: see the module docstring)."""
        now = time.monotonic()
        return sum(a.unused for a in self.accounts.values() if a.live and a.synced and not self._idle(a, now))

    def grant(self, limiter: RateLimiter) -> dict[str, int]:
        """Top up live incarnations whose unused credit fell below one chunk, as far
        as the limiter's insert cap allows; return the limits for ``Control.credit``.

        Round-robin: the incarnation served longest ago goes first, so when the cap
        admits one chunk at a time a fast actor cannot take every chunk while a
        slower one waits.
        """
        cap = limiter.insert_cap()
        hungry = [w for w, a in self.accounts.items() if a.live and a.synced and a.unused < self.chunk]
        for who in sorted(hungry, key=lambda w: self.accounts[w].last_grant):
            if cap is not None and limiter.inserted + self.outstanding() + self.chunk > cap:
                break
            acc = self.accounts[who]
            acc.limit += self.chunk
            acc.active_at = time.monotonic()
            self._grants += 1
            acc.last_grant = self._grants
            self._reserve(who, acc.limit)
        return self.limits()

    def limits(self) -> dict[str, int]:
        """``{tag: limit}`` of the live incarnations whose position is known."""
        return {w.tag: a.limit for w, a in self.accounts.items() if a.live and a.synced}

    def _reserve(self, who: PublicIdentity, limit: int) -> None:
        if limit > self.reserved.get(who, 0):
            self.reserved[who] = limit + RESERVE_CHUNKS * self.chunk
            self._reservations_changed = True

    def take_reservations(self) -> list[tuple[str, str, int]] | None:
        """The reservations to make durable before the next grant is published, or
        None when unchanged; as ``[actor_id, tag, reserved]`` rows (no separators)."""
        if not self._reservations_changed:
            return None
        self._reservations_changed = False
        return [(w.actor_id, w.tag, r) for w, r in self.reserved.items()]

    def mark_reservations_changed(self) -> None:
        """The last :meth:`take_reservations` could not be made durable: offer them again."""
        self._reservations_changed = True

    def restore_reservations(self, rows: list[tuple[str, str, int]]) -> None:
        self.reserved = {PublicIdentity(str(a), str(t)): int(r) for a, t, r in rows}
