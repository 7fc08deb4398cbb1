"""`scenaug learner`: the delayed-SAC learner as a zenoh service.

One loop, one thread for learning (transport callbacks only hand over bytes)::

    while not stopping:
        drain transitions  -> Ingest (validate, exactly-once, replay)
        updates the limiter allows -> DelayedSAC.update
        every K updates    -> publish PolicyWeights (and keep them for policy/latest)
        every tick         -> Control (warm-up flag, credit, stop), Stats
        every period       -> atomic checkpoint

The learner is the zenoh router by default (``--listen``); with ``--connect``
it joins an external router instead. It never crashes on input: every payload
is validated by the codec and a rejection is only counted.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from scenaug.common.augment import ObsLayout
from scenaug.common.config import Config, config_fingerprint, to_dict
from scenaug.common.errors import CheckpointError, SchemaError
from scenaug.common.lifecycle import Status, install_stop_handlers
from scenaug.common.messages import Codec, Control, EvalResult, Stats
from scenaug.common.blueprint import send_blueprint
from scenaug.common.maps import map_names
from scenaug.common.monitor import Monitor
from scenaug.common.runargs import add_run_arguments, add_transport_arguments, config_from_args
from scenaug.common.runs import (
    Identity,
    PublicIdentity,
    RunPaths,
    atomic_write_text,
    describe_os_error,
    run_paths,
    write_text_safely,
)
from scenaug.common.seeding import derive_seed
from scenaug.common.topics import Topics
from scenaug.common.transport import Transport
from scenaug.learner.accepted_mark import AcceptedMark, read_accepted_mark, resume_loss
from scenaug.learner.checkpoint import load_checkpoint, remove_stale_temps, save_checkpoint
from scenaug.learner.ingest import Ingest
from scenaug.learner.credit import CreditLedger
from scenaug.learner.keeper import CheckpointKeeper
from scenaug.learner.publisher import WeightPublisher
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.replay import ReplayBuffer
from scenaug.learner.sac import make_sac
from scenaug.learner.telemetry import log_learner

log = logging.getLogger("scenaug.learner")

CONTROL_PERIOD_S = 0.05
STATS_PERIOD_S = 1.0
MAX_UPDATES_PER_TICK = 16
MAX_MESSAGES_PER_TICK = 64


@dataclass
class Fleet:
    """Actor incarnations known by liveliness: joins and leaves are logged with times,
    and queued for the main loop, which owns the credit ledger."""

    alive: set[PublicIdentity] = field(default_factory=set)
    joined: int = 0
    left: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)
    events: deque[tuple[PublicIdentity, bool]] = field(default_factory=deque)
    """(who, joined) in arrival order, drained by the main loop."""

    def on_join(self, who: PublicIdentity) -> None:
        with self.lock:
            self.alive.add(who)
            self.joined += 1
            self.events.append((who, True))
        log.info("actor %s joined (%d alive)", who.actor_id, len(self.alive))

    def on_leave(self, who: PublicIdentity) -> None:
        with self.lock:
            self.alive.discard(who)
            self.left += 1
            self.events.append((who, False))
        log.warning("actor %s gone (%d alive)", who.actor_id, len(self.alive))

    def actor_ids(self) -> set[str]:
        with self.lock:
            return {w.actor_id for w in self.alive}


class LearnerService:
    """The learner's state and loop; transport and monitor are injected."""

    def __init__(
        self, cfg: Config, paths: RunPaths, transport: Transport, resume: bool, monitor: Monitor | None = None
    ) -> None:
        self.cfg, self.paths, self.transport = cfg, paths.ensure(), transport
        self.monitor = monitor
        self.topics = Topics(paths.run_id)
        self.layout = ObsLayout.from_env(cfg.env)
        self.codec = Codec(self.layout.dim, 2, cfg.runtime.max_message_bytes)
        self.fingerprint = config_fingerprint(cfg)
        seed = cfg.train.seed
        self.sac = make_sac(self.layout, cfg.network, cfg.sac, derive_seed(seed, "learner"))
        self.replay = ReplayBuffer(self.layout.dim, 2, cfg.replay.capacity, derive_seed(seed, "replay"))
        self.credit = CreditLedger(initial_window=cfg.limiter.credit_batch, chunk=cfg.limiter.credit_batch)
        self.ingest = Ingest(
            self.replay, self.codec, self.fingerprint, self.credit.bound, augmenting=cfg.augment.enabled
        )
        self.limiter = RateLimiter.from_config(cfg.limiter)
        self.fleet = Fleet()
        self.generation = secrets.token_hex(4)
        self.session = secrets.token_hex(4)
        self.publisher = self._make_publisher()
        self.best_score = -float("inf")
        self._evals: deque[EvalResult] = deque()
        self._final_eval_seen = threading.Event()
        self.evaluator_alive = threading.Event()
        self._metrics: dict[str, float] = {}
        self._latency_seen: dict[str, int] = {}
        self.broadcast_latency_s: deque[float] = deque(maxlen=256)
        self.keeper = CheckpointKeeper(
            self.save, paths.checkpoint, cfg.runtime.checkpoint_period_s, cfg.runtime.max_checkpoint_failures
        )
        if resume:
            self._restore()

    # ---- checkpoints -------------------------------------------------
    def _state(self) -> dict[str, object]:
        state: dict[str, object] = {
            "kind": "scenaug-learner",
            "sac": self.sac.state_dict(),
            "limiter": self.limiter.state_dict(),
            "ingest": self.ingest.state_dict(),
            "generation": self.generation,
            "policy_version": self.policy_version,
            "best_score": self.best_score,
            "config": to_dict(self.cfg),
        }
        if self.cfg.replay.save_with_checkpoint:
            state["replay"] = self.replay.state_dict()
        return state

    def save(self, path: Path | None = None) -> None:
        save_checkpoint(path or self.paths.checkpoint, self._state())

    def _restore(self) -> None:
        state = load_checkpoint(self.paths.checkpoint)
        if state.get("kind") != "scenaug-learner":
            raise CheckpointError(f"{self.paths.checkpoint}: not a learner checkpoint")
        self.sac.load_state_dict(state["sac"])
        self.limiter.load_state_dict(state["limiter"])
        self.ingest.load_state_dict(state["ingest"])
        self.credit.restore_reservations(self._read_reservations())
        if "replay" in state:
            self.replay.load_state_dict(state["replay"])
        if len(self.replay) < self.cfg.replay.min_size:
            # No replay in the checkpoint: refill before training, with inserts unthrottled,
            # else the limiter's insert cap (tolerance) can stop the actors short of min_size.
            self.limiter.pause()
        self.generation = str(state["generation"])
        self.publisher = self._make_publisher()
        self.publisher.resume_from(int(state["policy_version"]))
        self.best_score = float(state["best_score"])
        loss = resume_loss(
            read_accepted_mark(self.paths.accepted_mark), self.generation, self.ingest.inserted,
            "replay" in state, self.paths.accepted_mark,
        )
        (log.warning if loss else log.info)(
            "resumed %s: %d updates, %d transitions, policy v%d, generation %s%s",
            self.paths.checkpoint, self.sac.updates, self.ingest.inserted, self.policy_version, self.generation,
            f"; {loss}" if loss else "",
        )

    # ---- publishing --------------------------------------------------
    def _make_publisher(self) -> WeightPublisher:
        return WeightPublisher(
            self.transport, self.topics, self.codec, self.paths.version_mark, self.generation, self.session
        )

    @property
    def policy_version(self) -> int:
        return self.publisher.version

    def publish_weights(self) -> None:
        self.publisher.publish(self.sac.policy_weights(), self.sac.updates)

    def warmup(self) -> bool:
        return self.ingest.episodes_done < self.cfg.warmup.pid_episodes

    def _control(self, stop: bool) -> None:
        budget = self.cfg.train.steps
        if budget > 0 and self.ingest.inserted >= budget:
            credit = self.credit.limits()  # budget spent: no new credit, actors pause
        else:
            credit = self.credit.grant(self.limiter)
        self._persist_reservations()  # durable before any actor can use the new limits
        msg = Control(
            learner_generation=self.generation,
            learner_session=self.session,
            policy_version=self.policy_version,
            warmup=self.warmup(),
            stop=stop,
            config_fingerprint=self.fingerprint,
            credit=credit,
        )
        self.transport.publish(self.topics.control, self.codec.encode(msg))

    def _persist_reservations(self) -> None:
        rows = self.credit.take_reservations()
        if rows is not None:
            atomic_write_text(self.paths.credit_reservations, json.dumps(rows), fsync=True)

    def _read_reservations(self) -> list[tuple[str, str, int]]:
        """The credit reservations of the crashed session (see learner/credit.py)."""
        try:
            rows = json.loads(self.paths.credit_reservations.read_text())
            return [(str(a), str(t), int(r)) for a, t, r in rows]
        except FileNotFoundError:
            return []
        except (OSError, ValueError, TypeError) as exc:
            raise CheckpointError(f"{self.paths.credit_reservations}: unreadable ({exc})") from exc

    def _apply_fleet_events(self) -> None:
        """Liveliness changes, handed over from transport threads, applied to the credit."""
        with self.fleet.lock:
            events, self.fleet.events = list(self.fleet.events), deque()
        for who, joined in events:
            (self.credit.join if joined else self.credit.leave)(who)

    def _on_eval(self, _key: str, payload: bytes) -> None:
        try:
            result = self.codec.decode(payload, EvalResult)
        except SchemaError as err:
            self.ingest.rejections.record("eval", err)
            return
        self._evals.append(result)
        if result.policy_version == self.policy_version and result.learner_generation == self.generation:
            self._final_eval_seen.set()

    def _on_stats(self, key: str, payload: bytes) -> None:
        try:
            stats = self.codec.decode(payload, Stats)
        except SchemaError as err:
            self.ingest.rejections.record(self.topics.sender(key), err)
            return
        seen = stats.metrics.get("actor/policy_version_seen_at")
        version = stats.metrics.get("actor/policy_version")
        if not (isinstance(seen, float) and isinstance(version, int)):
            return
        if self._latency_seen.get(stats.sender_id) == version:
            return  # one sample per (actor, version), not one per stats message
        self._latency_seen[stats.sender_id] = version
        published = self.publisher.published_at(version)
        if published is not None:
            self.broadcast_latency_s.append(max(0.0, seen - published))

    def _handle_evals(self) -> None:
        while self._evals:
            result = self._evals.popleft()
            line = json.dumps({
                "policy_version": result.policy_version,
                "learner_updates": result.learner_updates,
                "mean_score": result.mean_score,
                "scores": dict(zip(result.task_names, map(float, result.scores))),
            })
            try:
                with self.paths.eval_log.open("a") as f:
                    f.write(line + "\n")
            except OSError as exc:
                log.error("could not append to %s: %s", self.paths.eval_log, describe_os_error(exc))
            if result.learner_generation == self.generation and result.mean_score > self.best_score:
                self._save_best(result)

    def _save_best(self, result: EvalResult) -> None:
        """best.pt holds the policy that earned the score, not the learner's state
        by the time the result arrived (many updates later)."""
        tensors = self.publisher.tensors_of(result.policy_version)
        if tensors is None:
            log.warning("weights of policy v%d are no longer held; best.pt not updated", result.policy_version)
            return
        try:
            self._write_best(result, tensors)
        except OSError as exc:  # a full disk costs best.pt, not the run
            log.error("best checkpoint %s failed: %s", self.paths.best_checkpoint, describe_os_error(exc))
            return
        self.best_score = result.mean_score
        log.info("new best mean score %.3f at policy v%d: %s", result.mean_score, result.policy_version,
                 self.paths.best_checkpoint)

    def _write_best(self, result: EvalResult, tensors: dict[str, np.ndarray]) -> None:
        save_checkpoint(self.paths.best_checkpoint, {
            "kind": "scenaug-policy",
            "policy": {k: np.array(v) for k, v in tensors.items()},
            "policy_version": result.policy_version,
            "learner_updates": result.learner_updates,
            "learner_generation": result.learner_generation,
            "mean_score": result.mean_score,
            "scores": dict(zip(result.task_names, map(float, result.scores))),
            "config": to_dict(self.cfg),
        })

    def stats(self) -> dict[str, float | int | str]:
        lag = self.ingest.policy_lag
        out: dict[str, float | int | str] = {
            "learner/updates": self.sac.updates,
            "learner/inserted": self.ingest.inserted,
            "learner/episodes": self.ingest.episodes_done,
            "learner/replay_size": len(self.replay),
            "learner/utd_ratio": self.limiter.actual_ratio(),
            "learner/utd_target": self.limiter.target_ratio,
            "learner/utd_offset_inserts": self.limiter.offset_inserts,
            "learner/utd_tolerance": self.limiter.tolerance,
            "learner/limiter_blocked_s": self.limiter.learner_blocked_s,
            "learner/policy_version": self.policy_version,
            "learner/actors_alive": len(self.fleet.alive),
            "learner/warmup": int(self.warmup()),
            "learner/rejected": self.ingest.rejections.total,
            "learner/duplicates": self.ingest.duplicates,
            "learner/generation": self.generation,
            "learner/best_score": self.best_score if np.isfinite(self.best_score) else -1.0,
            **self.keeper.stats(),
        }
        for reason, n in self.ingest.rejections.by_reason().items():
            out[f"learner/rejected/{reason}"] = n
        for ident, n in self.ingest.accepted_by_identity().items():
            out[f"learner/accepted/{ident}"] = n
        if lag:
            out["learner/policy_lag_mean"] = float(np.mean(lag))
            out["learner/policy_lag_min"] = int(np.min(lag))
            out["learner/policy_lag_max"] = int(np.max(lag))
        if self.broadcast_latency_s:
            out["learner/broadcast_latency_ms_p50"] = float(np.median(self.broadcast_latency_s) * 1e3)
        for k, v in self._metrics.items():
            if math.isfinite(v):
                out[k] = float(v)
            else:  # a diverged loss must show, not break the stats message
                out["learner/nonfinite_metrics"] = int(out.get("learner/nonfinite_metrics", 0)) + 1
        return out

    # ---- the loop ----------------------------------------------------
    def run(self, stop: threading.Event) -> Status:
        t = self.topics
        budget = self.cfg.train.steps
        with (
            self.transport.subscribe(t.all_transitions, capacity=1024) as sub,
            self.transport.subscribe(t.eval, self._on_eval),
            self.transport.subscribe(t.all_stats, self._on_stats),
            self.transport.declare_queryable(t.policy_latest, self.publisher.answer_latest),
            self.transport.liveliness_token(t.alive("learner", "learner", self.session)),
            self.transport.watch_liveliness(
                t.all_alive("evaluator"), lambda _k: self.evaluator_alive.set(), lambda _k: self.evaluator_alive.clear()
            ),
            self.transport.watch_liveliness(
                t.all_alive("actor"),
                lambda k: self._fleet_event(PublicIdentity(*t.parse_alive(k)[1:]), joined=True),
                lambda k: self._fleet_event(PublicIdentity(*t.parse_alive(k)[1:]), joined=False),
            ),
        ):
            self._sub = sub
            self._blueprint_actors: tuple[str, ...] = ()
            self.publish_weights()
            next_control = next_stats = 0.0
            accepted_mark = AcceptedMark(self.paths.accepted_mark, self.generation)
            last_stats_t, last_updates, last_inserted = time.monotonic(), self.sac.updates, self.ingest.inserted
            status = Status.SUCCESS
            while not stop.is_set():
                self._drain(sub, block=not self.limiter.can_update())
                accepted_mark.update(self.ingest.inserted, len(self.replay))
                if not self.limiter.started and not self.warmup() and len(self.replay) >= max(1, self.cfg.replay.min_size):
                    self.limiter.start()
                    log.info("warm-up done after %d episodes: training starts", self.ingest.episodes_done)
                    if self.monitor is not None:
                        self.monitor.text(f"warm-up done after {self.ingest.episodes_done} episodes", "info")
                self._train()
                now = time.monotonic()
                budget_reached = budget > 0 and self.ingest.inserted >= budget
                done = budget_reached and (self.limiter.caught_up() or not self.limiter.started)
                if now >= next_control or done:
                    self._control(stop=done)
                    next_control = now + CONTROL_PERIOD_S
                if now >= next_stats:
                    dt = max(1e-6, now - last_stats_t)
                    stats = self.stats()
                    stats["learner/updates_per_s"] = (self.sac.updates - last_updates) / dt
                    stats["learner/ingest_per_s"] = (self.ingest.inserted - last_inserted) / dt
                    last_stats_t, last_updates, last_inserted = now, self.sac.updates, self.ingest.inserted
                    self.transport.publish(
                        t.stats("learner", "learner"),
                        self.codec.encode(Stats(role="learner", sender_id="learner", metrics=stats)),
                    )
                    if self.monitor is not None:
                        log_learner(self.monitor, stats, self.sac.updates, self.ingest.policy_lag)
                    self.ingest.policy_lag.clear()
                    next_stats = now + STATS_PERIOD_S
                self._handle_evals()
                self._apply_fleet_events()
                self._refresh_blueprint()
                if self.keeper.due() and not self.keeper.save() and self.keeper.exhausted:
                    log.error("stopping: %d consecutive checkpoint failures (runtime.max_checkpoint_failures)",
                              self.keeper.failures)
                    status = Status.FAILURE
                    break
                if done:
                    log.info("budget of %d transitions reached: stopping the fleet", budget)
                    # Stop the actors, take in what they had in flight, train on it too
                    # (the ratio holds to the end), then have the final weights scored.
                    self._control(stop=True)
                    self._drain_until_quiet()
                    while self.limiter.started and not self.limiter.caught_up() and not stop.is_set():
                        self._train(limit=int(self.limiter.owed()))
                    self._await_final_eval(stop)
                    break
            else:
                status = Status.INTERRUPTED
            self._control(stop=True)
            self._drain_until_quiet()
            self._handle_evals()
            self.keeper.save()
            self.write_summary()
            log.info(
                "learner done: %d updates, %d transitions, %d episodes, %d rejected",
                self.sac.updates, self.ingest.inserted, self.ingest.episodes_done, self.ingest.rejections.total,
            )
            return status

    def _fleet_event(self, who: PublicIdentity, joined: bool) -> None:
        (self.fleet.on_join if joined else self.fleet.on_leave)(who)
        if self.monitor is not None:
            self.monitor.text(f"actor {who.actor_id} {'joined' if joined else 'gone'}", "info" if joined else "warning")

    def _refresh_blueprint(self) -> None:
        """(Re)send the viewer layout when the set of actors changes."""
        if self.monitor is None or not self.monitor.enabled:
            return
        actors = tuple(sorted(self.fleet.actor_ids() | set(self._blueprint_actors)))
        if actors != self._blueprint_actors or not hasattr(self, "_blueprint_sent"):
            send_blueprint(self.monitor, map_names(), list(actors))
            self._blueprint_actors = actors
            self._blueprint_sent = True

    def _await_final_eval(self, stop: threading.Event, timeout_s: float = 180.0) -> None:
        """Keep the router up until the evaluator has scored the final weights
        (the launcher prints that table), unless no evaluator is present."""
        if self.policy_version < 0:
            return
        self._final_eval_seen.clear()
        self.publish_weights()  # the final weights, whatever K divides
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not stop.is_set() and self.evaluator_alive.is_set():
            self._control(stop=True)
            self._drain(self._sub, block=False)
            if self._final_eval_seen.wait(timeout=0.2):
                break
        self._handle_evals()

    def _drain_until_quiet(self, quiet_s: float = 0.3, limit_s: float = 3.0) -> None:
        """After stop: take in what actors sent before they saw it (nothing sent is lost)."""
        deadline = time.monotonic() + limit_s
        last = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - last < quiet_s:
            before = self.ingest.inserted + self.ingest.rejections.total
            self._drain(self._sub, block=True)
            if self.ingest.inserted + self.ingest.rejections.total != before:
                last = time.monotonic()

    def write_summary(self) -> None:
        """runs/<run>/learner_summary.json: the final counters, for people and tests."""
        summary = {k: v for k, v in self.stats().items() if not k.startswith("loss")}
        summary["learner/accepted_by_identity"] = self.ingest.accepted_by_identity()
        summary["learner/gaps"] = {str(ident): s.gaps for ident, s in self.ingest.identities.items()}
        summary["learner/rejections"] = {f"{s}|{r}": n for (s, r), n in self.ingest.rejections.counts.items()}
        write_text_safely(self.paths.root / "learner_summary.json", json.dumps(summary, indent=1, sort_keys=True),
                          "the learner summary")

    def _drain(self, sub: object, block: bool) -> None:
        for i in range(MAX_MESSAGES_PER_TICK):
            item = sub.recv(timeout_s=0.005 if (block and i == 0) else 0.0)  # type: ignore[attr-defined]
            if item is None:
                return
            try:
                sender = self.topics.actor_from_transitions_key(item.key)
            except ValueError:
                sender = self.topics.sender(item.key)
            batch = self.ingest.accept(sender, item.payload, self.policy_version)
            if batch is not None:
                self.limiter.record_inserts(batch.count)
                who = Identity(batch.actor_id, batch.incarnation).public
                self.credit.on_received(who, batch.first_seq, batch.count)

    def _train(self, limit: int = MAX_UPDATES_PER_TICK) -> None:
        n = min(self.limiter.updates_allowed(), MAX_UPDATES_PER_TICK, limit)
        batch_size = self.cfg.sac.batch_size
        for _ in range(n):
            metrics = self.sac.update(self.replay.sample(batch_size))
            self.limiter.record_update()
            if self.sac.updates % self.cfg.runtime.publish_every_updates == 0:
                self.publish_weights()
        if n:
            self._metrics = metrics


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    add_transport_arguments(parser, listen=True)
    parser.add_argument("--steps", type=int, default=None, help="transition budget (train.steps)")
    parser.add_argument("--resume", action="store_true", help="continue from runs/<run>/checkpoint.pt")


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    paths = run_paths(cfg.train, resume=args.resume).ensure()  # one error line if it cannot be written
    removed = remove_stale_temps(paths.root)
    if removed:
        log.info("removed %d stale temporary checkpoint file(s) in %s", removed, paths.root)
    stop = install_stop_handlers()
    torch.set_num_threads(1)
    from scenaug.common.transport.zenoh import ZenohTransport

    mode = "client" if args.connect else "router"
    log.info("learner for run %s (%s, %s)", paths.run_id, mode, cfg.runtime.connect if args.connect else cfg.runtime.listen)
    monitor = Monitor.open(cfg.monitor, paths.run_id, paths.root, "learner", "learner")
    try:
        with ZenohTransport.from_runtime(cfg.runtime, mode, args.zenoh) as transport:
            service = LearnerService(cfg, paths, transport, args.resume, monitor)
            return int(service.run(stop))
    finally:
        monitor.close()
