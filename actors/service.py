"""`scenaug actor`: K simulated worlds streaming imagined transitions to the learner.

The loop, per step of all K worlds::

    weights.update()                     # newest policy, never blocking
    rollout.step(guide while warm-up)    # one vectorised LiDAR call
    sink.add(transitions, generation)    # actors/sink.py: buffer; per full batch,
                                         # wait for credit (pause, never drop), publish;
                                         # weights that arrive meanwhile load in the wait

With ``runtime.lockstep`` the actor first waits for the learner's first Control and the
version it names, and after each batch it sends waits until the learner says it took it
in (``Control.taken``) and it has loaded the version that follows (:meth:`ActorService._lockstep`):
what it acts with no longer depends on the processes' timing.

The actor samples its own rho every episode from its (P, M) (``augment.*``, set
per actor with ``--set``), or acts at rho = 1 always with ``augment.pinned`` (a mixed
fleet: ``scenaug launch`` sets it on the first round(pinned_fraction · N) actors; an
actor never reads ``pinned_fraction`` itself, since it knows no fleet size). Its random
streams derive from the run seed and the actor id, so the same (seed, id) replays the
same rho and start/goal streams.
A learner crash never kills an actor: zenoh reconnects by itself, transitions
are held while the learner is gone, credit restarts with the new learner, and
what the learner had not acknowledged as on disk is sent again (actors/unacked.py).

A staged run (SAC_PreT, :mod:`scenaug.common.stages`) is driven by the learner:
the actor waits for its first Control, acts on the stage it announces, and
rebuilds its worlds on the next stage's map when the announced stage changes
(episode ids go on; the worlds' seeds derive from (seed, actor id, stage)).
Transitions taken before it saw the switch are sent as usual: valid data.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from pathlib import Path


from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.config_client import ADMIT_WAIT_S, LearnerQueries, admit, join_run
from scenaug.actors.rollout import Rollout
from scenaug.actors.sink import NOTE_EVERY_S, TransitionSink
from scenaug.actors.telemetry import ActorTelemetry, controller_shares
from scenaug.actors.weights import ControlState, WeightClient
from scenaug.common.config.sections import Config
from scenaug.common.errors import ConfigError
from scenaug.common.lifecycle import Status
from scenaug.common.monitor.recording import Monitor
from scenaug.common.config.cli_options import add_run_arguments, add_transport_arguments
from scenaug.common.runs import Identity, config_fingerprint, new_incarnation, run_paths, write_text_safely
from scenaug.common.seeding import derive_seed
from scenaug.common.shell import RoleContext, run_role
from scenaug.common.stages import Stage, Stages, stage_seed
from scenaug.common.transport import Transport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.columns import ACTION_DIM
from scenaug.common.wire.messages import Stats
from scenaug.common.wire.topics import Topics
from scenaug.common.wire.vocabulary import Role

log = logging.getLogger("scenaug.actor")
STATS_PERIOD_S = 1.0


class ActorService:
    def __init__(
        self,
        cfg: Config,
        run_id: str,
        actor_id: str,
        transport: Transport,
        monitor: Monitor | None = None,
        summary_dir: Path = Path("."),
        admit_wait_s: float = ADMIT_WAIT_S,
    ) -> None:
        self.cfg, self.actor_id, self.transport, self.monitor = cfg, actor_id, transport, monitor
        self.admit_wait_s = admit_wait_s
        """How long a refusal that may pass (the id still alive) is asked again before giving up."""
        self.topics = Topics(run_id)
        self.topics.transitions(actor_id)  # validates the id early, with a clear error
        self.identity = Identity(actor_id, new_incarnation())
        self.incarnation = self.identity.incarnation
        self.fingerprint = config_fingerprint(cfg)
        seed = cfg.train.seed
        self.stages = Stages.from_config(cfg)
        self.stage = self.stages[0]
        """The stage this actor acts in (the learner's, once its Control has arrived)."""
        self.envs = self._make_envs(self.stage)
        self.env_steps_by_map: dict[str, int] = {}
        self.layout = self.envs.layout
        self.codec = Codec(self.layout.dim, ACTION_DIM, cfg.runtime.max_message_bytes)
        from scenaug.common.algorithms.interface import make_agent  # torch: once the shell has checked the flags and joined

        self.agent = make_agent(cfg, self.layout, derive_seed(seed, Role.ACTOR, actor_id, "policy"))
        self.rollout = Rollout(self.envs, self.agent)
        self.sink: TransitionSink | None = None
        """Made in :meth:`run`, once the ControlState it sends by exists."""
        self.rho_by_world: dict[str, list[float]] = {}
        self.weight_loads = 0
        """How many times new weights were loaded into the acting policy."""
        self.policy_version_seen: tuple[str, int] = ("", -1)
        """(learner generation, version) of the newest weights loaded."""
        self.telemetry = ActorTelemetry(monitor or Monitor.off(), self.envs)
        self._controller_steps_reported = self.rollout.controller_steps.copy()
        self.summary_dir = summary_dir

    def _make_envs(self, stage: Stage) -> BatchedNavEnv:
        seed = stage_seed(self.cfg.train.seed, stage, Role.ACTOR, self.actor_id)
        env_cfg = stage.env_config(self.cfg.env)
        return BatchedNavEnv(self.cfg.runtime.worlds_per_actor, env_cfg, self.cfg.augment, seed=seed)

    def _follow_stage(self, control: ControlState) -> bool:
        """Act on the learner's stage; False while a staged run has heard no Control yet
        (a late joiner must not send one stage's map into another)."""
        if not self.stages.staged:
            return True
        if control.control is None and not control.wait_for_control(timeout_s=0.2):
            return False
        if control.stage != self.stage.index:
            self._enter_stage(control.stage)
        return True

    def _enter_stage(self, index: int) -> None:
        try:
            stage = self.stages[index]
        except IndexError as err:
            raise ConfigError(f"actor {self.actor_id}: the learner announces {err}") from None
        log.info("actor %s: %s from env step %d", self.actor_id, self.stages.describe(stage), self.rollout.env_steps)
        self.stage, self.envs = stage, self._make_envs(stage)
        self.rollout.switch_envs(self.envs)
        self.telemetry = ActorTelemetry(self.monitor or Monitor.off(), self.envs)

    @property
    def sent(self) -> int:
        """Transitions published by this incarnation."""
        return self.sink.sent if self.sink is not None else 0

    @property
    def batches(self) -> int:
        """TransitionBatches published by this incarnation (the next one's batch_seq)."""
        return self.sink.batches if self.sink is not None else 0

    def run(self, stop: threading.Event) -> Status:
        t = self.topics
        initial_window = self.cfg.limiter.credit_batch
        with self.transport.liveliness_token(t.alive(Role.ACTOR, self.actor_id, self.identity.public.tag)):
            queries = LearnerQueries(self.transport, t, self.cfg.runtime.connect, stop)
            batch_key = admit(queries, self.codec, self.cfg, self.identity, self.admit_wait_s)  # the token first: admission needs it
            if batch_key is None:
                return Status.INTERRUPTED
            return self._run(stop, batch_key, initial_window)

    def _run(self, stop: threading.Event, batch_key: bytes, initial_window: int) -> Status:
        """The acting loop of an admitted incarnation (its token held by :meth:`run`)."""
        t = self.topics
        with (
            ControlState(self.transport, t, self.codec, self.identity, initial_window, self.fingerprint) as control,
            WeightClient(self.transport, t, self.codec, self.agent, on_arrival=control.wake) as weights,
        ):
            sink = self.sink = TransitionSink(
                self.transport, t, self.codec, control, self.identity, batch_key, self.fingerprint,
                self.cfg.runtime.transition_batch, stop, on_wait=lambda: self._publish_stats(weights, 0.0),
                unacked_max_rows=self.cfg.runtime.unacked_max_rows,
                while_waiting=lambda: self._load_weights(weights),
                after_send=(lambda: self._lockstep(weights, control, stop)) if self.cfg.runtime.lockstep else None,
            )
            log.info("actor %s (incarnation %s) started with %d world(s)%s", self.actor_id, self.incarnation, self.envs.k,
                     ", pinned at rho = 1 (augment.pinned)" if self.cfg.augment.pinned else "")
            if self.cfg.runtime.lockstep:
                self._lockstep(weights, control, stop)  # the first Control and the version it names
            next_stats = time.monotonic() + STATS_PERIOD_S
            last_t, last_steps = time.monotonic(), 0
            while not stop.is_set() and not control.stop:
                control.check()
                if not self._follow_stage(control):
                    continue
                self._load_weights(weights)
                if control.control is not None and control.control.policy_version > weights.version:
                    weights.query_latest(timeout_s=0.5)
                warmup = control.warmup or weights.version < 0
                steps = self.rollout.step(warmup, weights.version)
                sink.add(steps.columns, weights.generation)
                self.env_steps_by_map[self.stage.map] = self.env_steps_by_map.get(self.stage.map, 0) + steps.count
                for ep in steps.finished:
                    self.rho_by_world.setdefault(str(ep.world), []).append(ep.rho)
                    self.telemetry.episode(ep, self.rollout.env_steps, weights.learner_updates)
                self.telemetry.step(self.rollout.env_steps, weights.learner_updates, self.rollout.obs)
                now = time.monotonic()
                if now >= next_stats:
                    rate = (self.rollout.env_steps - last_steps) / max(1e-6, now - last_t)
                    last_t, last_steps = now, self.rollout.env_steps
                    self._publish_stats(weights, rate)
                    next_stats = now + STATS_PERIOD_S
            sink.close()  # Ctrl-C / SIGTERM: hand over what was collected if the learner takes it soon
            self._publish_stats(weights, 0.0, leaving=True)  # the goodbye: the learner logs a leave, not a loss
        status = Status.INTERRUPTED if stop.is_set() else Status.SUCCESS
        self._write_summary()
        log.info(
            "actor %s done: %d env steps, %d episodes, sent %d transitions in %d batches (incarnation %s)",
            self.actor_id, self.rollout.env_steps, self.rollout.episodes, self.sent, self.batches, self.incarnation,
        )
        return status

    def _lockstep(self, weights: WeightClient, control: ControlState, stop: threading.Event) -> None:
        """``runtime.lockstep``: wait until the learner has taken in everything sent and this
        policy holds the version it says follows (or stop, or a config mismatch)."""
        position, t0 = control.position, time.monotonic()
        next_note = t0 + NOTE_EVERY_S
        while not stop.is_set() and not control.stop and control.mismatch is None:
            version = control.wait_for_taken(position, timeout_s=0.2)
            self._load_weights(weights)
            if version is not None:
                if weights.version >= version:
                    return
                weights.query_latest(timeout_s=0.5)  # a missed broadcast (at most once a second)
                control.wait_for_wake(timeout_s=0.2)  # the weights' arrival wakes it
            if time.monotonic() >= next_note:
                log.info("lockstep: waiting %.0fs for the learner to take transitions below %d (%s; policy v%d)",
                         time.monotonic() - t0, position, control.describe(), weights.version)  # fmt: skip
                next_note = time.monotonic() + NOTE_EVERY_S

    def _load_weights(self, weights: WeightClient) -> None:
        """Newer weights into the acting policy, between steps or while waiting for credit
        (the transitions held were acted already and keep their policy_version)."""
        if weights.update():
            self.weight_loads += 1
            self.policy_version_seen = (weights.generation, weights.version)

    def _write_summary(self) -> bool:
        """runs/<run>/actors/<id>-<incarnation>.json: what this incarnation did,
        including its rho stream, so that runs can be audited and replayed.

        A failed write is logged, not raised: it must not turn a requested stop
        (exit 0) into a failure that a supervisor would restart in a loop."""
        path = self.summary_dir / f"{self.actor_id}-{self.incarnation}.json"
        return write_text_safely(path, json.dumps({
            "actor_id": self.actor_id,
            "incarnation": self.incarnation,
            "sent": self.sent,
            "resent": self.sink.resent if self.sink is not None else 0,
            "acked": self.sink.control.acked if self.sink is not None else 0,
            "batches": self.batches,
            "env_steps": self.rollout.env_steps,
            "episodes": self.rollout.episodes,
            "weight_loads": self.weight_loads,
            "policy_generation": self.policy_version_seen[0],
            "policy_version": self.policy_version_seen[1],
            "rho_by_world": self.rho_by_world,
            "stage": self.stage.index,
            "env_steps_by_map": self.env_steps_by_map,
        }), "the actor summary")

    def _publish_stats(self, weights: WeightClient, steps_per_s: float, leaving: bool = False) -> None:
        """``leaving``: the last Stats of a normal stop, sent just before the token goes
        (``actor/leaving``: the learner then logs ``left``, not ``gone``: learner/fleet/roster.py)."""
        metrics: dict[str, float | int | str | bool] = {
            "actor/env_steps": self.rollout.env_steps,
            "actor/episodes": self.rollout.episodes,
            "actor/steps_per_s": steps_per_s,
            "actor/success_rate": self.rollout.success_rate(),
            "actor/sent": self.sent,
            "actor/incarnation": self.incarnation,
            "actor/policy_version": weights.version,
            "actor/stage": self.stage.index,
            "actor/policy_version_seen_at": weights.seen_at,
            "actor/credit_wait_s": self.sink.credit_wait_s if self.sink is not None else 0.0,
            "actor/pending": self.sink.pending if self.sink is not None else 0,
            "actor/unacked": self.sink.unacked.rows if self.sink is not None else 0,
            "actor/resent": self.sink.resent if self.sink is not None else 0,
        }
        if leaving:
            metrics["actor/leaving"] = 1
        steps = self.rollout.controller_steps.copy()
        metrics.update(controller_shares(steps - self._controller_steps_reported))  # who acted this period
        self._controller_steps_reported = steps
        stats = Stats(role=Role.ACTOR, sender_id=self.actor_id, metrics=metrics)
        self.transport.publish(self.topics.stats(Role.ACTOR, self.actor_id), self.codec.encode(stats))
        self.telemetry.stats(metrics, self.rollout.env_steps, weights.learner_updates)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    add_transport_arguments(parser)
    parser.add_argument("--actor-id", required=True, help="this actor's id (part of every random stream)")
    parser.add_argument("--worlds", type=int, default=None, help="worlds stepped in this process (runtime.worlds_per_actor)")


def run(args: argparse.Namespace) -> int:
    def body(ctx: RoleContext) -> Status:
        log.info("actor %s for run %s: connecting to %s", args.actor_id, ctx.paths.run_id, ctx.cfg.runtime.connect)
        cfg = join_run(ctx, args, Role.ACTOR, args.actor_id)  # the learner's config, or its own checked
        if cfg is None:
            return Status.INTERRUPTED
        timeout = getattr(args, "connect_timeout", None)
        wait_s = ADMIT_WAIT_S if timeout is None else min(ADMIT_WAIT_S, float(timeout))  # --connect-timeout bounds it too
        service = ActorService(cfg, ctx.paths.run_id, args.actor_id, ctx.network, ctx.monitor, ctx.paths.root / "actors",
                               wait_s)  # fmt: skip
        return service.run(ctx.stop)

    return run_role(
        args, Role.ACTOR, args.actor_id, body,
        paths=lambda cfg: run_paths(cfg.train, joining=Role.ACTOR).ensure(),  # it writes its summary there
        transport="client",
    )  # fmt: skip
