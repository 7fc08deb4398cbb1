"""When learner updates run, as a pure counter (no clocks, no transport).

Two modes (ScheduleConfig.mode):

* ``episode_end`` (the paper's Algorithm 1): no updates during an episode; at
  its end, T updates where T is the episode's step count (the policy then
  steps T / policy_delay times inside DelayedSAC).
* ``ratio``: ``updates_per_step`` updates per environment step. The ratio is
  held as an exact fraction (0.1 becomes 1/10, not the binary float; 1/3
  becomes 1/3), so a ratio of 0.1 gives exactly one update every 10 steps
  forever, with no drift.

No update is due while the replay holds fewer than ``min_replay`` transitions,
and steps taken then earn no credit (like SB3's learning_starts)::

    sched = UpdateSchedule(cfg.schedule, cfg.replay.min_size)
    n = sched.on_insert(count, episode_lengths, len(replay))   # after storing count transitions
    run n updates

(``on_insert`` is ``on_step`` per transition, then ``on_episode_end`` per
finished episode.) It is the one scheduler of updates per insert: the training
loop (learner/loop.py) asks it after every insert, and the learner service's
rate limiter (learner/rate_limiter.py) asks :meth:`owed` of the schedule
:meth:`for_learner` builds: ratio mode at ``limiter.target_ratio``, the limiter
adding only its tolerance band and the actors' credit around it.
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction
from typing import Any

from scenaug.common.config.sections import ScheduleConfig
from scenaug.common.errors import CheckpointError


class UpdateSchedule:
    """Counts updates due; ``state_dict`` makes a resumed run continue exactly."""

    def __init__(self, cfg: ScheduleConfig, min_replay: int) -> None:
        if min_replay < 0:
            raise ValueError(f"min_replay must be >= 0, got {min_replay}")
        self.mode = cfg.mode
        self.min_replay = min_replay
        # The simplest fraction within float precision: 0.1 -> 1/10, 1/3 -> 1/3
        # (the binary floats are 3602879701896397/2^55 and 6004799503160661/2^54).
        self.ratio = Fraction(cfg.updates_per_step).limit_denominator(1_000_000)
        self._credit = Fraction(0)
        self.steps = 0
        self.episodes = 0
        self.updates_due = 0
        """Total updates handed out so far."""

    @classmethod
    def for_learner(cls, target_ratio: float) -> UpdateSchedule:
        """The learner service's schedule: ``limiter.target_ratio`` updates per insert (ratio mode;
        the limiter starts crediting inserts once the warm-up is done and the replay is full enough)."""
        return cls(ScheduleConfig(mode="ratio", updates_per_step=target_ratio), 0)

    def owed(self, inserted: int, updates: int) -> Fraction:
        """Updates owed for ``inserted`` credited inserts when ``updates`` have run: r·inserted − updates
        (negative: ahead). ``on_step`` hands out exactly its increments, rounded down."""
        return self.ratio * inserted - updates

    def on_step(self, replay_size: int) -> int:
        """Updates due after one environment step (ratio mode; 0 otherwise)."""
        self.steps += 1
        if self.mode != "ratio" or replay_size < self.min_replay:
            return 0
        self._credit += self.ratio
        due = int(self._credit)  # floor, credit >= 0
        self._credit -= due
        self.updates_due += due
        return due

    def on_insert(self, count: int, episode_lengths: Sequence[int], replay_size: int) -> int:
        """Updates due after storing ``count`` transitions that finished episodes of
        ``episode_lengths`` steps, the replay then holding ``replay_size``."""
        due = sum(self.on_step(replay_size) for _ in range(count))
        return due + sum(self.on_episode_end(steps, replay_size) for steps in episode_lengths)

    def on_episode_end(self, episode_steps: int, replay_size: int) -> int:
        """Updates due at an episode's end: T in episode_end mode, else 0."""
        if episode_steps < 0:
            raise ValueError(f"episode_steps must be >= 0, got {episode_steps}")
        self.episodes += 1
        if self.mode != "episode_end" or replay_size < self.min_replay:
            return 0
        self.updates_due += episode_steps
        return episode_steps

    def state_dict(self) -> dict[str, Any]:
        """Plain ints (the credit as numerator and denominator)."""
        return {
            "mode": self.mode,
            "credit_num": self._credit.numerator,
            "credit_den": self._credit.denominator,
            "steps": self.steps,
            "episodes": self.episodes,
            "updates_due": self.updates_due,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["mode"] != self.mode:
            raise CheckpointError(f"schedule: checkpoint mode {state['mode']!r}, config has {self.mode!r}")
        self._credit = Fraction(int(state["credit_num"]), int(state["credit_den"]))
        self.steps = int(state["steps"])
        self.episodes = int(state["episodes"])
        self.updates_due = int(state["updates_due"])
