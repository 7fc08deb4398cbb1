"""The Reverb-style limiter keeps U ≈ r·(I - I_0) within its tolerance band."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from scenaug.common.config.sections import ScheduleConfig
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.schedule import UpdateSchedule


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


@settings(max_examples=40, deadline=None)
@given(ratio=st.sampled_from([0.1, 0.25, 1 / 3, 1.0, 2.5]), batches=st.lists(st.integers(1, 64), min_size=1, max_size=80))
def test_lockstep_runs_exactly_what_the_schedule_hands_out_per_insert(ratio: float, batches: list[int]) -> None:
    """runtime.lockstep: after each batch the learner runs ``updates_due()``, no band, no cap;
    that is, batch by batch, what the one schedule's ``on_insert`` makes due for it."""
    lim = RateLimiter(target_ratio=ratio, tolerance=500.0)
    assert lim.updates_due() == 0  # before start (warm-up): nothing owed
    lim.record_inserts(100)
    lim.start()
    schedule = UpdateSchedule(ScheduleConfig(mode="ratio", updates_per_step=ratio), 0)
    for n in batches:
        lim.record_inserts(n)
        due = lim.updates_due()
        assert due == schedule.on_insert(n, [], 0)
        lim.record_update(due)
        assert lim.updates_due() == 0 and lim.caught_up()
