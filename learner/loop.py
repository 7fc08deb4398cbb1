"""The one training core: insert → update → publish → evaluate → checkpoint → summary.

Every trainer runs this loop; only what feeds it differs. The serial trainer
(deploy/train/serial.py) and ``--seeds K`` (deploy/train/multiseed.py) feed it a
local rollout of one run or of K stacked members; each is a :class:`Trainer`, a
thin shell that says how to act and store, how to update, how to evaluate and
what to print. The order, the update count (:class:`~scenaug.learner.schedule.UpdateSchedule`,
the one scheduler of updates per insert) and when to evaluate, checkpoint and
summarize live here, once::

    loop = TrainingLoop(trainer, keeper, cfg.train.eval_interval, cfg.train.checkpoint_interval)
    status = loop.run(stop)

which runs, until the trainer's budget is spent (``trainer.done()``) or ``stop``::

    inserts = trainer.collect()                      # act, store: one Insert per member
    due = [i.due() for i in inserts]                 # the schedule: updates these inserts make due
    trainer.update(due)                              # the algorithm's own update, due[k] times for member k
    trainer.publish()                                # the acting policy follows the learner
    every train.eval_interval env steps:       trainer.evaluate()
    every train.checkpoint_interval env steps: keeper.save()   (after a failed write: when the keeper says)
    trainer.tick(now)                                # progress line, viewer rates
    at the end: trainer.evaluate() unless the last step was scored, keeper.save(), trainer.finish()

The learner service (learner/service.py) is the third shell: its collect takes in
the actors' batches (ingest), its updates are what the rate limiter allows around
the same schedule (learner/rate_limiter.py), it publishes every
``runtime.publish_every_updates`` updates, and the evaluator's results are taken
every pass (with ``runtime.lockstep``: one batch per pass, exactly the updates it makes
due, then a publish, so that a 1-actor run is reproducible). A stop (SIGINT/SIGTERM) saves a checkpoint and returns INTERRUPTED; a run of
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
    """What a trainer gives the loop (the serial trainer, ``--seeds K``, the learner service):
    ``env_steps`` (of each member: they step together); ``done``: the budget is spent;
    ``collect`` acts one env step, or takes in what actors sent, and stores it (one Insert per member);
    ``update`` runs ``due[k]`` updates of member k; ``publish`` hands the acting side the learner's
    weights (and switches stages when due); ``evaluate`` scores and records the trained policies
    (eval.jsonl, best.pt; what it returns is the shell's); ``evaluated_now``: every member's last
    evaluation is of this env step; ``tick`` prints progress (``final``: where training ended);
    ``interrupted`` winds down a stopped run (before its checkpoint) and says how to resume;
    ``finish`` writes the run's summary (whatever the Status: the shell decides what it says)."""

    @property
    def env_steps(self) -> int: ...
    def done(self) -> bool: ...
    def collect(self) -> list[Insert]: ...
    def update(self, due: list[int]) -> None: ...
    def publish(self) -> None: ...
    def evaluate(self) -> object: ...
    def evaluated_now(self) -> bool: ...
    def tick(self, now: float, final: bool = False) -> None: ...
    def interrupted(self) -> None: ...
    def finish(self, status: Status) -> None: ...


class TrainingLoop:
    """Runs a :class:`Trainer` to its budget (see the module docstring).

    ``eval_every`` and ``checkpoint_every`` are in env steps (``train.eval_interval``,
    ``train.checkpoint_interval``); None (the learner service): evaluation results are
    taken every pass, and checkpoints follow the keeper's clock (``runtime.checkpoint_period_s``).
    """

    def __init__(
        self, trainer: Trainer, keeper: CheckpointKeeper, eval_every: int | None, checkpoint_every: int | None
    ) -> None:
        self.trainer, self.keeper, self.eval_every, self.checkpoint_every = trainer, keeper, eval_every, checkpoint_every

    def step(self) -> None:
        """One pass: collect, the updates it makes due, publish."""
        due = [insert.due() for insert in self.trainer.collect()]
        self.trainer.update(due)
        self.trainer.publish()

    def _checkpoint_due(self, before: int) -> bool:
        # After a failed write, retry when the keeper says (doubling delays), not every interval.
        if self.checkpoint_every is None or self.keeper.failing:
            return self.keeper.due()
        return crossed(before, self.trainer.env_steps, self.checkpoint_every)

    def run(self, stop: threading.Event | None = None) -> Status:
        stop = stop or threading.Event()
        trainer, keeper = self.trainer, self.keeper
        while not trainer.done() and not stop.is_set():
            before = trainer.env_steps
            self.step()
            if self.eval_every is None or crossed(before, trainer.env_steps, self.eval_every):
                trainer.evaluate()
            if self._checkpoint_due(before) and not keeper.save() and keeper.exhausted:
                log.error("stopping: %d consecutive checkpoint failures (runtime.max_checkpoint_failures)",
                          keeper.failures)  # fmt: skip
                trainer.finish(Status.FAILURE)
                return Status.FAILURE
            trainer.tick(time.monotonic())
        if stop.is_set():
            trainer.interrupted()
            keeper.save()
            trainer.finish(Status.INTERRUPTED)
            return Status.INTERRUPTED
        trainer.tick(time.monotonic(), final=True)
        if not trainer.evaluated_now():
            trainer.evaluate()
        keeper.save()
        trainer.finish(Status.SUCCESS)
        return Status.SUCCESS
