"""The Reverb-style limiter keeps U ≈ r·(I - I_0) within its tolerance band."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from scenaug.learner.rate_limiter import CreditLedger, RateLimiter


def test_unlimited_before_start_then_enforced() -> None:
    lim = RateLimiter(target_ratio=1.0, tolerance=10.0)
    assert lim.insert_cap() is None and not lim.can_update() and lim.updates_allowed() == 0
    lim.record_inserts(1000)
    lim.start()
    assert lim.offset_inserts == 1000
    assert lim.updates_allowed() == 10  # only the tolerance: the warm-up backlog is not owed
    lim.record_update(10)
    assert not lim.can_update()
    assert lim.insert_cap() == 1000 + 20


@settings(max_examples=60, deadline=None)
@given(
    ratio=st.sampled_from([0.25, 0.5, 1.0, 2.0, 4.0]),
    tolerance=st.integers(min_value=40, max_value=400),
    plan=st.lists(st.tuples(st.booleans(), st.integers(1, 64)), min_size=1, max_size=300),
)
def test_band_holds_whatever_side_runs_ahead(ratio: float, tolerance: int, plan: list[tuple[bool, int]]) -> None:
    lim = RateLimiter(target_ratio=ratio, tolerance=float(tolerance))
    lim.start()
    for learner_turn, n in plan:
        if learner_turn:
            for _ in range(n):
                if not lim.can_update():
                    break
                lim.record_update()
        else:
            cap = lim.insert_cap()
            assert cap is not None
            lim.record_inserts(max(0, min(n, cap - lim.inserted)))
        owed = ratio * (lim.inserted - lim.offset_inserts) - lim.updates
        assert -tolerance - 1e-9 <= owed <= tolerance + ratio + 1e-9


def test_credit_no_deadlock_and_never_past_cap() -> None:
    """A learner waiting for data always leaves the fleet credit to send."""
    lim = RateLimiter(target_ratio=1.0, tolerance=100.0)
    ledger = CreditLedger(initial_window=32, chunk=32)
    for ident in ("a:1", "b:1"):
        ledger.on_received(ident, 0)
    lim.start()
    sent = {"a:1": 0, "b:1": 0}
    for _ in range(2000):
        grants = ledger.grant(lim)
        progressed = False
        for ident in sent:  # actors send 16 at a time when credit allows
            if sent[ident] + 16 <= grants[ident]:
                sent[ident] += 16
                ledger.on_received(ident, 16)
                lim.record_inserts(16)
                progressed = True
        while lim.can_update():
            lim.record_update()
            progressed = True
        assert progressed, "deadlock: neither side could move"
        cap = lim.insert_cap()
        assert cap is not None and lim.inserted <= cap + 2 * 32
    assert abs(lim.actual_ratio() - 1.0) < 0.05
    assert abs(sent["a:1"] - sent["b:1"]) <= 32  # round-robin: no actor starves


def test_state_round_trip() -> None:
    lim = RateLimiter(target_ratio=0.5, tolerance=7.0)
    lim.record_inserts(50)
    lim.start()
    lim.record_inserts(30)
    lim.record_update(4)
    other = RateLimiter(target_ratio=0.5, tolerance=7.0)
    other.load_state_dict(lim.state_dict())
    assert other.state_dict() == lim.state_dict()
    assert other.updates_allowed() == lim.updates_allowed()


def test_credit_round_robin_when_the_cap_admits_one_chunk_at_a_time() -> None:
    """A fast actor that spends its credit at once must not starve a second one
    (regression: ties on unused credit always favoured the first identity)."""
    lim = RateLimiter(target_ratio=1.0, tolerance=20.0)  # 2e - 1 = 39: room for one chunk of 32
    ledger = CreditLedger(initial_window=32, chunk=32)
    lim.start()
    for ident in ("fast:1", "slow:1"):
        ledger.on_received(ident, 32)
        lim.record_inserts(32)
    for _ in range(400):
        while lim.can_update():
            lim.record_update()
        grants = ledger.grant(lim)
        for ident in ("fast:1", "slow:1"):
            unused = grants[ident] - ledger.received[ident]
            if unused > 0:  # every actor spends all it has, as soon as it has it
                ledger.on_received(ident, unused)
                lim.record_inserts(unused)
    fast, slow = ledger.received["fast:1"], ledger.received["slow:1"]
    assert slow > 0.4 * (fast + slow), (fast, slow)


def test_restarted_actors_do_not_leak_credit() -> None:
    """Credit held by a dead incarnation is released when its successor appears;
    otherwise a few restarts use up the insert cap and training stops for good."""
    lim = RateLimiter(target_ratio=1.0, tolerance=100.0)
    ledger = CreditLedger(initial_window=32, chunk=32)
    lim.start()
    ledger.on_received("a:0", 0)
    for incarnation in range(1, 20):  # each incarnation dies holding granted, unused credit
        ledger.grant(lim)
        ledger.on_received(f"a:{incarnation}", 0)
    assert list(ledger.granted) == ["a:19"]
    ledger.on_received("b:0", 0)
    ledger.forget_actor("b")
    assert "b:0" not in ledger.granted
    grants = ledger.grant(lim)
    assert grants["a:19"] - ledger.received["a:19"] >= 32
