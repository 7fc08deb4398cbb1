"""Credit: position-based limits per incarnation, liveliness, rejoin after an outage, reservations."""

from __future__ import annotations

from scenaug.common.runs import PublicIdentity
from scenaug.learner.fleet.credit import CreditLedger
from scenaug.learner.rate_limiter import RateLimiter

A, B = PublicIdentity("a", "ta"), PublicIdentity("b", "tb")


def live_ledger(*who: PublicIdentity, window: int = 32) -> CreditLedger:
    ledger = CreditLedger(initial_window=window, chunk=window)
    for w in who:
        ledger.join(w)
    return ledger


def test_credit_no_deadlock_and_never_past_cap() -> None:
    """A learner waiting for data always leaves the fleet credit to send."""
    lim = RateLimiter(target_ratio=1.0, tolerance=100.0)
    ledger = live_ledger(A, B)
    lim.start()
    sent = {A: 0, B: 0}
    for _ in range(2000):
        limits = ledger.grant(lim)
        progressed = False
        for who in sent:  # actors send 16 at a time when credit allows
            if sent[who] + 16 <= limits[who.tag]:
                ledger.on_received(who, sent[who], 16)
                sent[who] += 16
                lim.record_inserts(16)
                progressed = True
        while lim.can_update():
            lim.record_update()
            progressed = True
        assert progressed, "deadlock: neither side could move"
        cap = lim.insert_cap()
        assert cap is not None and lim.inserted <= cap + 2 * 32
    assert abs(lim.actual_ratio() - 1.0) < 0.05
    assert abs(sent[A] - sent[B]) <= 32  # round-robin: no actor starves


def test_credit_round_robin_when_the_cap_admits_one_chunk_at_a_time() -> None:
    """A fast actor that spends its credit at once must not starve a second one
    (regression: ties on unused credit always favoured the first identity)."""
    lim = RateLimiter(target_ratio=1.0, tolerance=20.0)  # 2e - 1 = 39: room for one chunk of 32
    ledger = live_ledger(A, B)
    lim.start()
    for who in (A, B):
        ledger.on_received(who, 0, 32)
        lim.record_inserts(32)
    for _ in range(400):
        while lim.can_update():
            lim.record_update()
        limits = ledger.grant(lim)
        for who in (A, B):
            acc = ledger.accounts[who]
            unused = limits[who.tag] - acc.received
            if unused > 0:  # every actor spends all it has, as soon as it has it
                ledger.on_received(who, acc.received, unused)
                lim.record_inserts(unused)
    fast, slow = ledger.accounts[A].received, ledger.accounts[B].received
    assert slow > 0.4 * (fast + slow), (fast, slow)


def test_dead_incarnations_release_their_credit() -> None:
    """Credit held by a dead incarnation stops counting when its token goes; otherwise
    a few restarts use up the insert cap and training stops for good."""
    lim = RateLimiter(target_ratio=1.0, tolerance=100.0)
    ledger = CreditLedger(initial_window=32, chunk=32)
    lim.start()
    for incarnation in range(20):  # each incarnation dies holding granted, unused credit
        who = PublicIdentity("a", f"t{incarnation}")
        ledger.join(who)
        ledger.on_received(who, 0, 16)
        ledger.grant(lim)  # 16 + 32 unused
        ledger.leave(who)
    last = PublicIdentity("a", "t-last")
    ledger.join(last)
    assert ledger.outstanding() == 32  # only the live one's implicit window
    ledger.on_received(last, 0, 16)
    assert ledger.grant(lim) == {"t-last": 32 + 32}


def test_a_stalled_actor_that_rejoins_gets_credit_again() -> None:
    """Issue 8 item 1: a liveliness loss used to drop the identity's credit, and only a
    batch (which the actor could not send) re-added it: a deadlock for good."""
    lim = RateLimiter(target_ratio=1.0, tolerance=1000.0)
    lim.start()
    ledger = live_ledger(A)
    ledger.on_received(A, 0, 32)
    limit = ledger.grant(lim)[A.tag]
    ledger.on_received(A, 32, limit - 32)  # the actor spent every transition it was granted
    ledger.leave(A)  # the learner stalled past the lease
    assert ledger.limits() == {}
    ledger.join(A)  # ... and the actor came back with the same incarnation
    assert ledger.limits()[A.tag] >= limit + 32


def test_batches_lost_in_an_outage_do_not_wedge_the_credit() -> None:
    """The actor spent its limit, but the last two chunks were lost with the link:
    granting from what arrived would leave it still at its old limit."""
    lim = RateLimiter(target_ratio=1.0, tolerance=1000.0)
    lim.start()
    ledger = live_ledger(A)
    for _ in range(3):
        ledger.on_received(A, ledger.accounts[A].received, ledger.accounts[A].unused)
        ledger.grant(lim)
    actor_at = ledger.accounts[A].limit  # the actor sent all of it ...
    ledger.on_received(A, ledger.accounts[A].received, ledger.accounts[A].unused - 64)  # ... 64 lost
    ledger.leave(A)
    ledger.join(A)
    assert ledger.limits()[A.tag] >= actor_at + 32
    ledger.on_received(A, actor_at, 32)  # the next batch arrives: the gap is data, not credit
    assert ledger.accounts[A].received == actor_at + 32


def test_bound_is_the_grant_and_reservations_cover_every_grant() -> None:
    lim = RateLimiter(target_ratio=1.0, tolerance=1e6)
    lim.start()
    ledger = live_ledger(A)
    assert ledger.bound(A) == 32 and ledger.bound(B) == 32  # an unknown incarnation starts at 0
    reserved: dict[tuple[str, str], int] = {}
    for _ in range(200):
        ledger.on_received(A, ledger.accounts[A].received, ledger.accounts[A].unused)
        limits = ledger.grant(lim)
        rows = ledger.take_reservations()
        if rows is not None:
            reserved = {(a, t): r for a, t, r in rows}
        assert reserved[("a", "ta")] >= limits["ta"]
        assert ledger.bound(A) == limits["ta"]
    assert ledger.take_reservations() is None  # nothing new since the last take


def test_after_a_resume_the_first_batch_may_start_anywhere_below_the_reservation() -> None:
    old = live_ledger(A)
    lim = RateLimiter(target_ratio=1.0, tolerance=1e6)
    lim.start()
    old.on_received(A, 0, 32)
    old.grant(lim)
    rows = old.take_reservations()
    assert rows is not None
    new = CreditLedger(initial_window=32, chunk=32)
    new.restore_reservations(rows)
    new.join(A)
    assert new.limits() == {}  # position unknown: no grant until its first batch
    assert new.bound(A) == dict(((a, t), r) for a, t, r in rows)[("a", "ta")]
    new.on_received(A, 50, 16)  # data after the checkpoint was lost: the actor is at 50
    assert new.bound(A) == 50 + 32  # the actor's implicit window in this session
    assert new.grant(lim)["ta"] == 50 + 32 + 32


def test_a_full_disk_does_not_stop_the_grants(tmp_path, tmpfs) -> None:  # noqa: ANN001
    """Reservations that cannot be written are retried; the fleet keeps its credit."""
    from scenaug.common.config.sections import LimiterConfig
    from scenaug.common.wire.topics import Topics
    from scenaug.learner.fleet.admission import Admissions
    from scenaug.learner.fleet.roster import Fleet

    disk = tmpfs("64k")
    (disk / "filler").write_bytes(b"\0" * (64 * 1024 - 4096))  # what is left is too little for the rows
    admissions = Admissions(tmp_path / "keys.json", LimiterConfig(), "r")
    fleet = Fleet(CreditLedger(initial_window=32, chunk=32), disk / "credit_reserved.json", Topics("r"), None, admissions)
    lim = RateLimiter(target_ratio=1.0, tolerance=1e6)
    lim.start()
    who = [PublicIdentity(f"a{i}", f"{i:016x}") for i in range(400)]  # rows larger than the space left
    for w in who:
        fleet.credit.join(w)
        fleet.credit.on_received(w, 0, 16)
    credit = fleet.grants(lim, budget_spent=False)
    assert len(credit) == len(who) and all(v == 64 for v in credit.values())
    assert fleet.credit.take_reservations() is not None  # offered again for the next write
