"""What the training side does when a run moves to its next stage (SAC_PreT).

The stage is a function of the env steps taken (:meth:`Stages.at
<scenaug.common.stages.Stages.at>`), so nothing about it needs saving: a
resumed trainer or learner recomputes it from its restored counters, in either
stage and exactly at the boundary. :class:`StageTracker` remembers the stage it
last saw and, when the counters cross into the next one, makes the switch one
event: one log line, one rerun text entry at ``learner/log`` and a
``learner/stage`` scalar, and, if ``pretrain.keep_replay`` is false, an emptied
replay. Networks, optimisers and counters are never touched: the same agent
goes on training.

    tracker = StageTracker.for_config(cfg, env_steps, replay, monitor)
    ...                                       # after every insert
    if tracker.advance(env_steps, learner_step) is not None:
        rebuild the env on tracker.current.map  # the serial trainer; actors follow Control
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Protocol

from scenaug.common.config.sections import Config
from scenaug.common.monitor.recording import Monitor
from scenaug.common.stages import Stage, Stages
from scenaug.common.wire.vocabulary import Role

log = logging.getLogger("scenaug.stages")



class ClearableReplay(Protocol):
    """What a stage switch uses of a replay (a single run's, or a multi-seed run's stacked one)."""

    def __len__(self) -> int: ...
    def clear(self) -> None: ...


STAGE_METRIC = "learner/stage"
"""The current stage's index, as a learner metric (stats, rerun, the run's CSV)."""


class StageTracker:
    """The current stage of a training loop, and the switch to the next one."""

    def __init__(
        self,
        stages: Stages,
        env_steps: int,
        replay: ClearableReplay,
        monitor: Monitor | None = None,
        on_clear: Callable[[], None] | None = None,
    ) -> None:
        """:param env_steps: the counters' env steps now (0, or a resumed run's).
        :param on_clear: called after the replay is emptied (the learner pauses its
            rate limiter there, as after a resume without replay, until the replay
            holds ``replay.min_size`` again)."""
        self.stages, self.replay, self.monitor, self.on_clear = stages, replay, monitor, on_clear
        self.current: Stage = stages.at(env_steps)
        self.switches = 0
        """Switches this process made (not those before a resume)."""
        self.switched_at = -1
        """Env steps at this process's last switch (-1: none yet)."""

    @classmethod
    def for_config(
        cls, cfg: Config, env_steps: int, replay: ClearableReplay, monitor: Monitor | None = None,
        on_clear: Callable[[], None] | None = None,
    ) -> StageTracker:
        """The tracker of ``cfg``'s stages (:meth:`Stages.from_config`)."""
        return cls(Stages.from_config(cfg), env_steps, replay, monitor, on_clear)

    def stats(self) -> dict[str, int]:
        """The stage as a learner stat (plotted, and in the run's summary)."""
        return {STAGE_METRIC: self.current.index}

    def advance(self, env_steps: int, learner_step: int) -> Stage | None:
        """Move to the stage of ``env_steps``; returns the new stage on a switch, else None."""
        stage = self.stages.at(env_steps)
        if stage.index <= self.current.index:
            return None
        old, self.current = self.current, stage
        self.switches += 1
        self.switched_at = env_steps
        dropped = 0
        if not self.stages.keep_replay:
            dropped = len(self.replay)
            self.replay.clear()
            if self.on_clear is not None:
                self.on_clear()
        self._announce(old, stage, env_steps, learner_step, dropped)
        return stage

    def _announce(self, old: Stage, new: Stage, env_steps: int, learner_step: int, dropped: int) -> None:
        if self.stages.keep_replay:
            replay = f"replay kept ({len(self.replay)} transitions)"
        else:
            replay = f"replay emptied ({dropped} transitions of {old.map} dropped; training resumes at replay.min_size)"
        line = (
            f"{self.stages.describe(new)} at {env_steps} env steps ({learner_step} updates): "
            f"{old.name} on {old.map} done, training on {new.map}; {replay}"
        )
        log.info("%s", line)
        if self.monitor is not None:
            self.monitor.text(line, "info", scope=Role.LEARNER)
            self.monitor.scalars({STAGE_METRIC: float(new.index)}, learner_step=learner_step, scope=Role.LEARNER)
