"""`scenaug learner`: the delayed-SAC learner as a zenoh service.

One loop, one thread for learning (transport callbacks only hand over bytes):
the one training core (:class:`~scenaug.learner.loop.TrainingLoop`), fed by ingest;
this class is its shell. The fleet (liveliness, identities, credit) is
:mod:`scenaug.learner.fleet.roster`, evaluations and ``best.pt`` are
:mod:`scenaug.learner.evaluations`; the hooks tie them to ingest, the limiter and SAC::

    while not stopping:
        collect: drain transitions -> Ingest (validate, exactly-once, replay)
        update: what the limiter allows -> train_on: sample, Algorithm.update, priorities back
                every K updates -> publish PolicyWeights (and keep them for policy/latest)
        evaluate: the evaluator's results -> eval.jsonl, best.pt
        every period -> atomic checkpoint
        tick: Control (warm-up flag, stage, credit, stop), Stats

With ``runtime.lockstep`` a pass takes in at most one batch and runs exactly the updates
it makes due (:meth:`RateLimiter.updates_due`, no band, no cap), then publishes and sends a
Control at once whose ``taken`` and ``policy_version`` tell the actor which version follows
that batch: a 1-actor run no longer depends on who ran ahead.

The learner is the zenoh router (``--listen``), or a client of one (``--connect``).
Nothing it receives can end it: a bad payload is a counted rejection.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, to_dict
from scenaug.common.errors import CheckpointError, SchemaError
from scenaug.common.eval_gate import is_trained
from scenaug.common.lifecycle import Status
from scenaug.common.monitor.recording import Monitor
from scenaug.common.runs import PublicIdentity, RunPaths, config_fingerprint, incarnation_tag
from scenaug.common.seeding import derive_seed
from scenaug.common.transport import Subscription, Transport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.columns import ACTION_DIM
from scenaug.common.wire.messages import Control, Stats
from scenaug.common.wire.topics import Topics
from scenaug.common.wire.vocabulary import Role
from scenaug.learner.replay.accepted_mark import AcceptedMark, read_accepted_mark, resume_loss
from scenaug.learner.fleet.admission import Admissions
from scenaug.learner.algorithm import batch_size, make_algorithm, make_replay, train_on
from scenaug.common.checkpoint import load_resumable, save_checkpoint
from scenaug.learner.fleet.config_server import ConfigServer
from scenaug.learner.fleet.credit import CreditLedger
from scenaug.learner.evaluations import Evaluations
from scenaug.learner.fleet.roster import Fleet
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.keeper import CheckpointKeeper
from scenaug.learner.loop import Insert, TrainingLoop
from scenaug.learner.replay.persistence import ReplayPersistence
from scenaug.learner.fleet.publisher import WeightPublisher
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.summary import learner_stats, write_learner_summary
from scenaug.learner.stage_change import StageTracker
from scenaug.learner.telemetry import log_learner, tabulate_fleet_stats

log = logging.getLogger("scenaug.learner")
CONTROL_PERIOD_S = 0.05
STATS_PERIOD_S = 1.0
MAX_UPDATES_PER_TICK = 16
MAX_MESSAGES_PER_TICK = 64


class LoopGuard:
    """Runs a step of the loop that works on what the learner received (stats built from
    identities, the fleet's view, evaluation results, each batch taken in).

    A failure there is an input no check foresaw, or a bug; it must not end the learner,
    whose ScenaugError would exit 2 ("bad config") and be restarted by nobody. So each
    step's failure is logged once, in one line, while it lasts, and the loop goes on::

        guard = LoopGuard()
        guard.run("stats", publish_stats)   # False if it failed (logged once per failing spell)
    """

    def __init__(self) -> None:
        self._failing: set[str] = set()

    def run(self, step: str, action: Callable[[], object]) -> bool:
        try:
            action()
        except Exception as err:  # the top of one step of the worker loop: see the class docstring
            if step not in self._failing:
                self._failing.add(step)
                text = " ".join(str(err).split())[:300]
                log.error("%s failed (%s: %s); the learner goes on, skipping it while it fails", step,
                          type(err).__name__, text)  # fmt: skip
            return False
        if step in self._failing:
            self._failing.discard(step)
            log.info("%s works again", step)
        return True


class LearnerService:
    """The learner's state and loop; transport and monitor are injected."""

    def __init__(
        self, cfg: Config, paths: RunPaths, transport: Transport, resume: bool, monitor: Monitor | None = None
    ) -> None:
        self.cfg, self.paths, self.transport, self.monitor = cfg, paths.ensure(), transport, monitor
        self.topics = Topics(paths.run_id)
        self.layout = ObsLayout.from_env(cfg.env)
        self.codec = Codec(self.layout.dim, ACTION_DIM, cfg.runtime.max_message_bytes)
        self.fingerprint = config_fingerprint(cfg)
        seed = cfg.train.seed
        self.algo = make_algorithm(cfg, self.layout, derive_seed(seed, Role.LEARNER))
        self.replay = make_replay(cfg, self.layout, seed)
        credit = CreditLedger(cfg.limiter.credit_batch, cfg.limiter.credit_batch, cfg.limiter.idle_credit_s)
        self.admissions = Admissions(paths.incarnation_keys, cfg.limiter, paths.run_id)
        self.fleet = Fleet(credit, paths.credit_reservations, self.topics, monitor, self.admissions)
        self.persist = ReplayPersistence(cfg.replay, paths.replay_log, self.layout.dim, ACTION_DIM)
        self.ingest = Ingest(self.replay, self.codec, self.fingerprint, credit.bound, self.admissions.key_for,
                             augmenting=cfg.augment.enabled, on_position=credit.on_received,
                             on_stored=self.persist.on_stored)  # fmt: skip
        self.limiter = RateLimiter.from_config(cfg.limiter)
        self.config_server = ConfigServer(cfg, self.topics, self.codec, self.ingest.rejections, self.admissions.admit)
        state = self._load_resume_state() if resume else None
        self.persist.open(state)
        self.generation = str(state["generation"]) if state else secrets.token_hex(4)
        self.session = secrets.token_hex(4)
        self.publisher = WeightPublisher(
            transport, self.topics, self.codec, paths.version_mark, self.generation, self.session
        )
        self.evals = Evaluations(cfg, paths, self.codec, self.publisher, self.ingest.rejections)
        self.metrics: dict[str, float] = {}
        self.keeper = CheckpointKeeper(
            self.save, paths.checkpoint, cfg.runtime.checkpoint_period_s, cfg.runtime.max_checkpoint_failures
        )
        if state is not None:
            self._restore(state)
        self.stages = StageTracker.for_config(cfg, self.ingest.inserted, self.replay, monitor, self._replay_cleared)
        self.guard = LoopGuard()
        self.lockstep = cfg.runtime.lockstep
        self._taken: dict[str, int] = {}
        """runtime.lockstep: each incarnation tag's position taken in (Control.taken)."""
        self._took = False
        """runtime.lockstep: this pass took in a batch (its updates are due, its Control goes now)."""

    def _replay_cleared(self) -> None:
        self.limiter.pause()
        self.persist.on_clear()

    # ---- checkpoints -------------------------------------------------
    def _state(self) -> dict[str, object]:
        state: dict[str, object] = {
            "kind": "scenaug-learner",
            "algorithm": self.algo.state_dict(),
            "policy": self.algo.policy_weights(),
            "limiter": self.limiter.state_dict(),
            "ingest": self.ingest.state_dict(),
            "generation": self.generation,
            "policy_version": self.policy_version,
            **self.evals.state_dict(),
            "config": to_dict(self.cfg),
            "replay_log": self.persist.checkpoint_state(),  # commits the log: it holds what this counts
        }
        if self.cfg.replay.save_with_checkpoint:
            state["replay"] = self.replay.state_dict()
        return state

    def save(self, path: Path | None = None) -> None:
        state = self._state()
        save_checkpoint(path or self.paths.checkpoint, state, keep_previous=path is None)
        self.persist.saved(state)

    def _load_resume_state(self) -> dict[str, Any]:
        state, where = load_resumable(self.paths.checkpoint)  # the previous one if the newest is damaged
        if state.get("kind") != "scenaug-learner":
            raise CheckpointError(f"{where}: not a learner checkpoint")
        return state

    def _restore(self, state: dict[str, Any]) -> None:
        self.algo.load_state_dict(state["algorithm"])
        self.limiter.load_state_dict(state["limiter"])
        self.ingest.load_state_dict(state["ingest"])
        self.fleet.restore()
        restored = self.persist.catch_up(state, self.ingest, self.replay, self.limiter)
        if "replay" in state and not restored.from_log:
            self.replay.load_state_dict(state["replay"])
        admitted = self.admissions.admitted()
        for who in {ident.public for ident in self.ingest.identities} - admitted:
            self.ingest.forget(who)  # no key: it can never send again
        if len(self.replay) < self.cfg.replay.min_size:
            # No replay in the checkpoint: refill before training, with inserts unthrottled,
            # else the limiter's insert cap (tolerance) can stop the actors short of min_size.
            self.limiter.pause()
        self.publisher.resume_from(int(state["policy_version"]))
        self.evals.load_state_dict(state)
        loss = resume_loss(
            read_accepted_mark(self.paths.accepted_mark), self.generation, self.ingest.inserted,
            "replay" in state or restored.from_log, self.paths.accepted_mark, restored.from_log,
            restored.lost, self.cfg.replay.persist,
        )  # fmt: skip
        (log.warning if loss else log.info)(
            "resumed %s: %d updates, %d transitions, policy v%d, generation %s%s",
            self.paths.checkpoint, self.algo.updates, self.ingest.inserted, self.policy_version, self.generation,
            f"; {loss}" if loss else "",
        )  # fmt: skip

    # ---- what the learner says ---------------------------------------
    @property
    def policy_version(self) -> int:
        return self.publisher.version

    def publish_weights(self) -> None:
        self.publisher.publish(self.algo.policy_weights(), self.algo.updates, self.ingest.inserted)

    def warmup(self) -> bool:
        return self.ingest.episodes_done < self.cfg.warmup.pid_episodes

    def _budget_spent(self) -> bool:
        return 0 < self.cfg.train.steps <= self.ingest.inserted

    def _apply_fleet_events(self) -> None:
        """Joins and leaves from the transport threads; what is forgotten leaves ingest's state too."""
        for who in self.fleet.apply_events():
            self.ingest.forget(who)

    def _control(self, stop: bool, final: bool = False) -> None:
        self.admissions.budget_spent = spent = self._budget_spent()
        credit = self.fleet.grants(self.limiter, budget_spent=spent)
        msg = Control(
            learner_generation=self.generation, learner_session=self.session, policy_version=self.policy_version,
            warmup=self.warmup(), stop=stop, final=final, config_fingerprint=self.fingerprint,
            stage=self.stages.current.index, credit=credit, acked=self.persist.acked(credit),
            taken=dict(self._taken),
        )  # fmt: skip
        self.transport.publish(self.topics.control, self.codec.encode(msg))

    def _on_stats(self, key: str, payload: bytes) -> None:
        """Actors' stats carry when they loaded a version: the broadcast latency."""
        try:
            stats = self.codec.decode(payload, Stats)
        except SchemaError as err:
            self.ingest.rejections.record(self.topics.sender(key), err)
            return
        incarnation = stats.metrics.get("actor/incarnation")
        if stats.role == Role.ACTOR and stats.metrics.get("actor/leaving") == 1 and isinstance(incarnation, str):
            self.fleet.said_goodbye(PublicIdentity(stats.sender_id, incarnation_tag(incarnation)))
        latency = self.publisher.note_stats(stats)
        if self.monitor is not None:
            tabulate_fleet_stats(self.monitor, stats)
            if latency:
                self.monitor.scalars(latency, learner_step=self.algo.updates)

    def _publish_stats(self, dt: float, updates: int, inserted: int) -> None:
        stats = learner_stats(self)
        stats["learner/updates_per_s"] = (self.algo.updates - updates) / dt
        stats["learner/ingest_per_s"] = (self.ingest.inserted - inserted) / dt
        msg = Stats(role=Role.LEARNER, sender_id=Role.LEARNER, metrics=stats)
        self.transport.publish(self.topics.stats(Role.LEARNER, Role.LEARNER), self.codec.encode(msg))
        if self.monitor is not None:
            log_learner(self.monitor, stats, self.algo.updates, self.ingest.policy_lag)
        self.ingest.policy_lag.clear()

    # ---- the loop (learner/loop.py), and its hooks ----------------------
    def run(self, stop: threading.Event) -> Status:
        t = self.topics
        with (
            self.transport.subscribe(t.all_transitions, capacity=1024) as sub,
            self.transport.subscribe(t.eval, self.evals.on_eval),
            self.transport.subscribe(t.all_stats, self.fleet.hearing(self._on_stats)),
            self.transport.declare_queryable(t.policy_latest, self.publisher.answer_latest),
            self.config_server.serve(self.transport),
            self.transport.liveliness_token(t.alive(Role.LEARNER, Role.LEARNER, self.session)),
            self.transport.watch_liveliness(
                t.all_alive(Role.EVALUATOR),
                lambda _k: self.fleet.evaluator_alive.set(),
                lambda _k: self.fleet.evaluator_alive.clear(),
            ),
            self.transport.watch_liveliness(t.all_alive(Role.ACTOR), self.fleet.on_token(True), self.fleet.on_token(False)),
        ):
            self._sub, self._stop = sub, stop
            self._accepted_mark = AcceptedMark(self.paths.accepted_mark, self.generation)
            self._next_control = self._next_stats = 0.0
            self._last = (time.monotonic(), self.algo.updates, self.ingest.inserted)
            self.publish_weights()
            return TrainingLoop(self, self.keeper, eval_every=None, checkpoint_every=None).run(stop)

    @property
    def env_steps(self) -> int:
        return self.ingest.inserted

    def done(self) -> bool:
        return self._budget_spent() and (self.limiter.caught_up() or not self.limiter.started)

    def collect(self) -> list[Insert]:
        """Take in what the actors sent (ingest: validated, exactly once, into replay); in lockstep one batch."""
        self._took = False
        if self.lockstep:
            self._drain(self._sub, block=True, limit=1)
        else:
            self._drain(self._sub, block=not self.limiter.can_update())
        self.stages.advance(self.ingest.inserted, self.algo.updates)  # a switch empties replay if so configured
        self._accepted_mark.update(self.ingest.inserted, len(self.replay))
        self.persist.tick()  # fsync the replay log when due: what it holds is acknowledged
        self._maybe_start_training()
        return []  # the limiter says how many updates: the band around the one schedule (learner/rate_limiter.py)

    def update(self, due: list[int]) -> None:
        if not self.lockstep:
            self._train()
        elif self._took and self._run_updates(self.limiter.updates_due(), publish_every=None):
            self.publish_weights()  # the version that follows this batch (Control.taken says so)

    def publish(self) -> None:
        """Nothing more: ``_train`` publishes every ``runtime.publish_every_updates`` updates."""

    def evaluate(self) -> None:
        """The evaluator's results that came in: eval.jsonl, best.pt, summary.json."""
        self.guard.run("evaluation results", self.evals.handle)

    def evaluated_now(self) -> bool:
        return False  # the final results are taken at the end (tick(final=True) waits for them)

    def tick(self, now: float, final: bool = False) -> None:
        """Say what the learner knows: Control (warm-up, stage, credit, stop) and Stats, on their periods."""
        if final:  # the budget is spent
            self._finish_budget(self._stop)
            self._wind_down()
            return
        done = self.done()
        if now >= self._next_control or done or (self.lockstep and self._took):  # lockstep: say what it took now
            self.guard.run("control", lambda: self._control(stop=done))
            self._next_control = now + CONTROL_PERIOD_S
        if now >= self._next_stats:
            dt, prev = max(1e-6, now - self._last[0]), self._last
            self.guard.run("learner stats", lambda: self._publish_stats(dt, prev[1], prev[2]))
            self._last = (now, self.algo.updates, self.ingest.inserted)
            self._next_stats = now + STATS_PERIOD_S
        self.guard.run("fleet events", self._apply_fleet_events)

    def _wind_down(self) -> None:
        """Tell the fleet this is the end, take in what it had in flight and the last results."""
        self._control(stop=True, final=True)
        self._drain_until_quiet()
        self.evals.handle()

    def interrupted(self) -> None:
        self._wind_down()

    def finish(self, status: Status) -> None:
        if status == Status.FAILURE:
            self._wind_down()
            self.keeper.save()
        self.persist.close()
        write_learner_summary(self)
        log.info(
            "learner done: %d updates, %d transitions, %d episodes, %d rejected",
            self.algo.updates, self.ingest.inserted, self.ingest.episodes_done, self.ingest.rejections.total,
        )  # fmt: skip

    def _maybe_start_training(self) -> None:
        if self.limiter.started or self.warmup() or len(self.replay) < max(1, self.cfg.replay.min_size):
            return
        self.limiter.start()
        log.info("warm-up done after %d episodes: training starts", self.ingest.episodes_done)
        if self.monitor is not None:
            self.monitor.text(f"warm-up done after {self.ingest.episodes_done} episodes", "info")

    def _finish_budget(self, stop: threading.Event) -> None:
        """Stop the actors, take in what they had in flight, train on it too (the
        ratio holds to the end), then have the final weights scored."""
        log.info("budget of %d transitions reached: stopping the fleet", self.cfg.train.steps)
        self._control(stop=True)
        self._drain_until_quiet()
        while self.limiter.started and not self.limiter.caught_up() and not stop.is_set():
            self._train(limit=int(self.limiter.owed()))
        self._await_final_eval(stop)

    def _await_final_eval(self, stop: threading.Event, timeout_s: float = 180.0) -> None:
        """Keep the router up until the evaluator has scored the final weights
        (the launcher prints that table), unless no evaluator is present."""
        if self.policy_version < 0 or not is_trained(self.algo.updates):  # nothing the evaluator scores
            return
        self.evals.final_seen.clear()
        self.publish_weights()  # the final weights, whatever K divides
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not stop.is_set() and self.fleet.evaluator_alive.is_set():
            self._control(stop=True, final=True)
            self._drain(self._sub, block=False)
            if self.evals.final_seen.wait(timeout=0.2):
                break
        self.evals.handle()

    def _drain_until_quiet(self, quiet_s: float = 0.3, limit_s: float = 3.0) -> None:
        """After stop: take in what actors sent before they saw it (nothing sent is lost)."""
        deadline = time.monotonic() + limit_s
        last = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - last < quiet_s:
            before = self.ingest.inserted + self.ingest.rejections.total
            self._drain(self._sub, block=True)
            if self.ingest.inserted + self.ingest.rejections.total != before:
                last = time.monotonic()

    def _drain(self, sub: Subscription, block: bool, limit: int = MAX_MESSAGES_PER_TICK) -> None:
        for i in range(limit):
            item = sub.recv(timeout_s=0.005 if (block and i == 0) else 0.0)
            if item is None:
                return
            try:
                sender = self.topics.actor_from_transitions_key(item.key)
            except ValueError:
                sender = self.topics.sender(item.key)
            self.guard.run("taking in transitions", lambda: self._take(sender, item.payload))

    def _take(self, sender: str, payload: bytes) -> None:
        batch = self.ingest.accept(sender, payload, self.policy_version)
        if batch is not None:
            self._took = True
            if self.lockstep:
                self._taken[incarnation_tag(batch.incarnation)] = batch.first_seq + batch.count
            self.limiter.record_inserts(batch.count)
            self.metrics.update(self.algo.observe(batch.columns(), f"{batch.actor_id}/{batch.incarnation}"))

    def _train(self, limit: int = MAX_UPDATES_PER_TICK) -> None:
        n = min(self.limiter.updates_allowed(), MAX_UPDATES_PER_TICK, limit)
        self._run_updates(n, self.cfg.runtime.publish_every_updates)

    def _run_updates(self, n: int, publish_every: int | None) -> int:
        """``n`` updates, publishing every ``publish_every`` (None: the caller publishes); returns ``n``."""
        size = batch_size(self.cfg)
        for _ in range(n):
            metrics = train_on(self.algo, self.replay, size)
            self.limiter.record_update()
            if publish_every is not None and self.algo.updates % publish_every == 0:
                self.publish_weights()
        if n:
            self.metrics.update(metrics)
        return n
