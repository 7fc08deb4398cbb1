"""The one training core: insert → update → publish → evaluate → checkpoint → summary.

Every trainer runs this loop; only what feeds it differs. The serial trainer
(deploy/train/serial.py) and ``--seeds K`` (deploy/train/multiseed.py) feed it a
local rollout of one run or of K stacked members; each is a :class:`Trainer`, a
thin shell that says how to act and store, how to update, how to evaluate and
what to print. The order, the update count (:class:`~scenaug.learner.schedule.UpdateSchedule`,
the one scheduler of updates per insert) and when to evaluate, checkpoint and
summarize live here, once::

    loop = TrainingLoop(trainer, cfg.train, keeper)
    status = loop.run(stop)

which runs, until ``train.steps`` env steps or ``stop``::

    inserts = trainer.collect()                      # act, store: one Insert per member
    due = [i.due() for i in inserts]                 # the schedule: updates these inserts make due
    trainer.update(due)                              # the algorithm's own update, due[k] times for member k
    trainer.publish()                                # the acting policy follows the learner
    every train.eval_interval env steps:       trainer.evaluate()
    every train.checkpoint_interval env steps: keeper.save()   (after a failed write: when the keeper says)
    trainer.tick(now)                                # progress line, viewer rates
    at the end: trainer.evaluate() unless the last step was scored, keeper.save(), trainer.finish()

A stop (SIGINT/SIGTERM) saves a checkpoint and returns INTERRUPTED; a run of
``runtime.max_checkpoint_failures`` failed writes writes its summary and returns FAILURE.
The final evaluation goes before the final save, so the checkpoint's eval history
matches eval.jsonl, and resuming a finished run evaluates nothing twice.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from typing import NamedTuple, Protocol

from scenaug.common.config.sections import TrainConfig
from scenaug.common.lifecycle import Status
from scenaug.learner.keeper import CheckpointKeeper
from scenaug.learner.schedule import UpdateSchedule

log = logging.getLogger("scenaug.train")


def crossed(before: int, after: int, interval: int) -> bool:
    """Whether a step from ``before`` to ``after`` env steps passed a multiple of
    ``interval`` (with W worlds a step adds W, so ``after % interval`` can skip it)."""
    return after // interval > before // interval


class Insert(NamedTuple):
    """What one member stored in one collect: the schedule's input."""

    schedule: UpdateSchedule
    transitions: int
    """How many were stored."""
    episode_lengths: Sequence[int]
    """The steps of each episode these transitions finished."""
    replay_size: int
    """The member's replay size after storing them."""
    warm: bool
    """Collected in the PID warm-up: no update is owed for it."""

    def due(self) -> int:
        """Updates these inserts make due (none in the warm-up)."""
        return 0 if self.warm else self.schedule.on_insert(self.transitions, self.episode_lengths, self.replay_size)


class Trainer(Protocol):
    """What a trainer gives the loop (the serial trainer, ``--seeds K``)."""

    @property
    def env_steps(self) -> int:
        """Env steps so far (of each member: members step together)."""
        ...

    def collect(self) -> list[Insert]:
        """Act one env step and store its transitions; one Insert per member."""
        ...

    def update(self, due: list[int]) -> None:
        """Run ``due[k]`` updates of member k."""
        ...

    def publish(self) -> None:
        """Hand the acting side the learner's weights (and switch stages when due)."""
        ...

    def evaluate(self) -> object:
        """Score the trained policies; record them (eval.jsonl, best.pt). What it returns is the shell's."""
        ...

    def evaluated_now(self) -> bool:
        """Whether every member's last evaluation is of the current env step."""
        ...

    def tick(self, now: float, final: bool = False) -> None:
        """Progress line and rates (``final``: the line where training ended)."""
        ...

    def interrupted(self) -> None:
        """Say where a stopped run stands and how to resume it."""
        ...

    def finish(self, status: Status) -> None:
        """The run's summary (summary.json, console lines) at the end of the run."""
        ...


class TrainingLoop:
    """Runs a :class:`Trainer` to its budget (see the module docstring)."""

    def __init__(self, trainer: Trainer, cfg: TrainConfig, keeper: CheckpointKeeper) -> None:
        self.trainer, self.cfg, self.keeper = trainer, cfg, keeper

    def step(self) -> None:
        """One env step: collect, the updates it makes due, publish."""
        due = [insert.due() for insert in self.trainer.collect()]
        self.trainer.update(due)
        self.trainer.publish()

    def run(self, stop: threading.Event | None = None) -> Status:
        stop = stop or threading.Event()
        trainer, cfg, keeper = self.trainer, self.cfg, self.keeper
        while trainer.env_steps < cfg.steps and not stop.is_set():
            before = trainer.env_steps
            self.step()
            if crossed(before, trainer.env_steps, cfg.eval_interval):
                trainer.evaluate()
            # After a failed write, retry when the keeper says (doubling delays), not every interval.
            due = keeper.due() if keeper.failing else crossed(before, trainer.env_steps, cfg.checkpoint_interval)
            if due and not keeper.save() and keeper.exhausted:
                log.error("stopping: %d consecutive checkpoint failures (runtime.max_checkpoint_failures)",
                          keeper.failures)  # fmt: skip
                trainer.finish(Status.FAILURE)
                return Status.FAILURE
            trainer.tick(time.monotonic())
        if stop.is_set():
            keeper.save()
            trainer.interrupted()
            return Status.INTERRUPTED
        trainer.tick(time.monotonic(), final=True)
        if not trainer.evaluated_now():
            trainer.evaluate()
        keeper.save()
        trainer.finish(Status.SUCCESS)
        return Status.SUCCESS
