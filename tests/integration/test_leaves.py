"""A normal stop is no alarm: an actor that leaves says goodbye, one that vanishes is warned of.

Before: every actor's end was ``WARNING actor b-0 gone`` in the learner's log, a Ctrl-C'd
actor's as well as a killed one's, so the warning that matters (an actor lost) read like
the noise of every normal stop.
"""

from __future__ import annotations

import signal
from pathlib import Path

from .conftest import Processes, free_port, loopback, wait_for

SETTINGS = ["--seed", "3", "--set", "replay.min_size=100000"]
"""A learner that only takes in (no training): its log is about the fleet."""


def _lines(text: str, needle: str) -> list[str]:
    return [ln for ln in text.splitlines() if needle in ln]


def test_a_stopped_actor_left_and_a_killed_one_is_gone(tmp_path: Path) -> None:
    ep, run = loopback(free_port()), ["--run-id", "leaves", "--run-dir", str(tmp_path / "runs")]
    with Processes() as procs:
        learner = procs.start("learner", ["learner", "--listen", ep, "--steps", "10000000", *run, *SETTINGS], tmp_path)
        stopped = procs.start("b-0", ["actor", "--connect", ep, "--actor-id", "b-0", *run], tmp_path)
        killed = procs.start("b-1", ["actor", "--connect", ep, "--actor-id", "b-1", *run], tmp_path)
        for actor in ("b-0", "b-1"):
            wait_for(lambda a=actor: _lines(learner.output(), f"actor {a} joined"), 120, f"{actor} to join")
        wait_for(lambda: "started with" in stopped.output() and "started with" in killed.output(), 120, "both acting")

        stopped.send(signal.SIGINT)
        assert stopped.wait(30) == 130, stopped.output()[-2000:]
        left = wait_for(lambda: _lines(learner.output(), "actor b-0 left"), 30, "the learner to log b-0's leave")
        assert " INFO " in left[0], left

        killed.send(signal.SIGKILL)
        gone = wait_for(lambda: _lines(learner.output(), "actor b-1 gone"), 30, "the learner to warn of b-1")
        assert " WARNING " in gone[0] and "without leaving" in gone[0], gone
        assert not _lines(learner.output(), "actor b-0 gone"), learner.output()[-3000:]  # no alarm for the stop
        assert not _lines(learner.output(), "actor b-1 left")
        assert learner.running()
