"""SilenceWatch (learner/fleet/silence.py): gaps said once while they last and once when they end,
the learner's own stalls told apart; on a clock the test moves."""

from __future__ import annotations

import logging

import pytest

from scenaug.learner.fleet.silence import SilenceWatch


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def lines(caplog: pytest.LogCaptureFixture) -> list[str]:
    out = [r.getMessage() for r in caplog.records]
    caplog.clear()
    return out


def test_a_silent_actor_is_warned_of_once_and_its_return_gives_the_gap(caplog: pytest.LogCaptureFixture) -> None:
    clock = Clock()
    watch = SilenceWatch(silent_after_s=8.0, clock=clock)
    with caplog.at_level(logging.INFO, logger="scenaug.learner"):
        for _ in range(20):  # heard every second, the loop ticking: nothing to say
            watch.heard("a0")
            watch.heard("a1")
            clock.now += 1.0
            assert watch.tick() == []
        last = clock.now - 1.0
        while clock.now - last < 10.5:  # a0 goes quiet; a1 and the loop go on
            watch.heard("a1")
            watch.tick()
            clock.now += 0.5
        assert lines(caplog) == ["actor a0 silent for 8.0 s"]  # once, at the threshold
        assert watch.heard("a0") == pytest.approx(10.5)
        assert watch.heard("a1") is None
    assert lines(caplog) == ["actor a0 silent for 10.5 s, back"]


def test_a_gap_shorter_than_the_threshold_says_nothing(caplog: pytest.LogCaptureFixture) -> None:
    clock = Clock()
    watch = SilenceWatch(silent_after_s=8.0, clock=clock)
    with caplog.at_level(logging.INFO, logger="scenaug.learner"):
        watch.heard("a0")
        for _ in range(15):  # 7.5 s: a credit wait's heartbeat is 5 s apart
            clock.now += 0.5
            watch.tick()
        assert watch.heard("a0") is None
    assert lines(caplog) == []


@pytest.mark.parametrize("tick_first", [True, False])
def test_the_learners_own_stall_is_named_not_blamed_on_the_actors(
    caplog: pytest.LogCaptureFixture, tick_first: bool
) -> None:
    """SIGSTOP: nothing runs for 30 s; afterwards the main loop may tick before or after
    the transport threads deliver the actors' first stats."""
    clock = Clock()
    watch = SilenceWatch(silent_after_s=8.0, clock=clock)
    with caplog.at_level(logging.INFO, logger="scenaug.learner"):
        watch.heard("a0")
        clock.now += 0.5
        watch.tick()
        clock.now += 30.0
        if tick_first:
            assert watch.tick() == []  # the stall explains a0's silence: no warning about a0
        assert watch.heard("a0") == pytest.approx(30.5)
        watch.tick()
    said = lines(caplog)
    assert "the learner's loop did not run for 30.0 s" in said
    assert "actor a0 silent for 30.5 s, back (this learner was stalled for 30.0 s of it)" in said
    assert not [s for s in said if s == "actor a0 silent for 30.5 s"]
