"""The serial trainer of `scenaug train` (env, replay and learner in one process; the command is deploy/train/cli.py).

It wires the same pieces the distributed runtime uses, unchanged: the batched
env and :class:`Rollout` (actors/), the PID guide, :class:`ReplayBuffer`,
:class:`Algorithm` (delayed SAC, SAC-v2 or DDPG_SG) with its agent, and :func:`evaluate`. That makes it the debugging path and
the baseline that distributed runs are measured against. The loop is the one
training core (:class:`~scenaug.learner.loop.TrainingLoop`); this class is its
shell: how to act and store, update, evaluate and report. Algorithm 1 of the
paper, per env step::

    a = PID(s) for the first warmup.pid_episodes episodes, else a ~ pi(.|s_i)
    store (s_i, a_i, r_i, s'_i, d_i)
    run the updates the schedule asks for (T at episode end, or a ratio)
    every train.eval_interval steps: score the test tasks (eval.suite: the 8 tasks, or the
        training map's own) and the validation suite deterministically; best.pt when validation improves (deploy/train/evaluation.py)
    every train.checkpoint_interval steps: atomic checkpoint; a failed write (full or
        read-only disk) is one error line, the last good checkpoint is kept and the write
        retried (learner/keeper.py); runtime.max_checkpoint_failures > 0 stops cleanly

SAC_PreT (:mod:`scenaug.common.stages`): env steps ``0 .. pretrain.steps - 1``
run on ``pretrain.map``, the rest on ``env.map``; one world, so the switch
falls exactly at ``pretrain.steps``. The same networks, optimisers and counters
go on; the replay is kept or emptied per ``pretrain.keep_replay``
(:class:`~scenaug.learner.stage_change.StageTracker`).
"""

from __future__ import annotations

import logging
import sys
import threading
from typing import TextIO


from scenaug.common.algorithms.interface import make_agent
from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.member_rollout import trainer_agent_seed, trainer_env_seed
from scenaug.actors.evaluation.paper_tasks import EvalReport
from scenaug.actors.rollout import Rollout
from scenaug.actors.telemetry import ActorTelemetry, log_eval, log_validation
from scenaug.common.augment import ObsLayout, pinned_worlds, pinning_warning
from scenaug.common.config.sections import Config
from scenaug.common.eval_gate import WARMUP_NOTICE, is_trained
from scenaug.common.lifecycle import Status
from scenaug.common.monitor.recording import Monitor
from scenaug.common.runs import RunPaths
from scenaug.common.seeding import derive_seed
from scenaug.common.wire.vocabulary import Role
from scenaug.deploy.launch.monitoring import TrainerRates, report_summary_table
from scenaug.deploy.launch.progress import TrainerLine
from scenaug.deploy.train.evaluation import SerialSelection
from scenaug.deploy.train.state import read_trainer_state, trainer_state
from scenaug.common.checkpoint import load_resumable, remove_stale_temps, save_checkpoint
from scenaug.learner.keeper import CheckpointKeeper
from scenaug.learner.replay.snapshot import restore_replay, save_replay_snapshot, snapshots
from scenaug.learner.algorithm import batch_size, make_algorithm, make_replay, train_on
from scenaug.learner.loop import Insert, TrainingLoop
from scenaug.learner.schedule import UpdateSchedule
from scenaug.learner.stage_change import StageTracker
from scenaug.learner.telemetry import log_learner

log = logging.getLogger("scenaug.train")


class SerialTrainer:
    """Everything in one process; ``run`` returns a Status."""

    def __init__(
        self,
        cfg: Config,
        paths: RunPaths,
        resume: bool = False,
        monitor: Monitor | None = None,
        out: TextIO = sys.stdout,
    ) -> None:
        self.cfg, self.paths, self.monitor, self.out = cfg, paths.for_writer(resume), monitor, out
        remove_stale_temps(paths.root)
        self.layout = ObsLayout.from_env(cfg.env)
        seed = cfg.train.seed
        self.algo = make_algorithm(cfg, self.layout, derive_seed(seed, Role.LEARNER))
        self.replay = make_replay(cfg, self.layout, seed)
        self.schedule = UpdateSchedule(cfg.schedule, cfg.replay.min_size)
        self.env_steps = 0
        self.episodes = 0
        self.evals: list[dict[str, object]] = []
        self.last_report: EvalReport | None = None
        self.last_metrics: dict[str, float] = {}
        self._warmup_notice_said = False
        self._observed: dict[str, float] = {}
        self.selection = SerialSelection(cfg, self.paths)
        if self.selection.test.note:  # a run on the user's own map is tested there: say so
            print(self.selection.test.note, file=self.out, flush=True)
        self.keeper = CheckpointKeeper(
            self.save, self.paths.checkpoint, cfg.runtime.checkpoint_period_s, cfg.runtime.max_checkpoint_failures
        )
        if resume:
            self._restore()
            self.selection.restore(self.evals)
        # After the restore: the stage follows from the counters (mid stage, or at the boundary).
        self.stages = StageTracker.for_config(cfg, self.env_steps, self.replay, monitor)
        self._build_rollout()
        self.line = TrainerLine(cfg.train.steps, out, self.env_steps)
        """The progress line and its ETA, measured from training steps (deploy/launch/progress.py)."""
        self.rates = TrainerRates()
        self.loop = TrainingLoop(self, self.keeper, cfg.train.eval_interval, cfg.train.checkpoint_interval)

    # ---- pieces ------------------------------------------------------
    def _build_rollout(self) -> None:
        env_cfg = self.stages.current.env_config(self.cfg.env)
        # Seeded by the episode count, so a resumed run replays what a fresh
        # run from the same counters would have done.
        worlds = self.cfg.runtime.worlds_per_actor
        if (warning := pinning_warning(self.cfg.augment, worlds, "worlds per run")) is not None:
            log.warning("%s", warning)
        envs = BatchedNavEnv(
            worlds, env_cfg, self.cfg.augment, seed=trainer_env_seed(self.cfg.train.seed, self.episodes),
            pinned=pinned_worlds(self.cfg.augment, worlds),  # a mixed fleet: the first worlds at rho = 1
        )  # fmt: skip
        # The agent acts as an actor's would: built from the config, loaded with
        # the learner's weights whenever the policy version moves (_sync_agent).
        self.agent = make_agent(self.cfg, self.layout, trainer_agent_seed(self.cfg.train.seed, self.episodes))
        self._agent_version = -1
        self._sync_agent()
        self.rollout = Rollout(envs, self.agent)
        self.current_map = env_cfg.map
        self.telemetry = ActorTelemetry(self.monitor or Monitor.off(), envs, scope=Role.ACTOR)

    def _state(self, replay_snapshot: str | None = None) -> dict[str, object]:
        replay = self.replay.state_dict() if self.cfg.replay.save_with_checkpoint else None
        return trainer_state(
            algorithm=self.algo.state_dict(), policy=self.algo.policy_weights(), schedule=self.schedule.state_dict(),
            env_steps=self.env_steps, episodes=self.episodes, evals=self.evals, cfg=self.cfg, replay=replay,
            replay_snapshot=replay_snapshot,
        )  # fmt: skip

    def save(self) -> None:
        """The replay snapshot first, then the checkpoint that names it (learner/replay/snapshot.py):
        a failed checkpoint write leaves the previous checkpoint paired with the previous snapshot."""
        token = save_replay_snapshot(self.paths.replay_snapshot, [self.replay]) if snapshots(self.cfg.replay) else None
        save_checkpoint(self.paths.checkpoint, self._state(token), keep_previous=True)

    def _restore(self) -> None:
        saved = read_trainer_state(*load_resumable(self.paths.checkpoint))  # the previous one if the newest is damaged
        self.algo.load_state_dict(saved.algorithm)
        self.schedule.load_state_dict(saved.schedule)
        self.env_steps, self.episodes, self.evals = saved.env_steps, saved.episodes, saved.evals
        if saved.replay is not None:
            self.replay.load_state_dict(saved.replay)
        elif (problem := restore_replay(self.paths.replay_snapshot, self.cfg.replay, saved.replay_snapshot,
                                        [self.replay])) is not None:  # fmt: skip
            log.warning("%s", problem)
        log.info("resumed at %d env steps, %d updates, %d transitions in the replay", self.env_steps,
                 self.algo.updates, len(self.replay))  # fmt: skip

    def _sync_agent(self) -> None:
        if self._agent_version != self.algo.policy_version:
            self.agent.load_weights(self.algo.policy_weights())
            self._agent_version = self.algo.policy_version

    # ---- the loop's hooks (learner/loop.py) ----------------------------
    def warmup(self) -> bool:
        return self.episodes < self.cfg.warmup.pid_episodes

    def collect(self) -> list[Insert]:
        warm = self.warmup()
        tr = self.rollout.step(warm, policy_version=self.algo.policy_version)
        cols = tr.columns
        self.replay.add_batch(cols.observation, cols.action, cols.reward, cols.next_observation, cols.terminal)
        self._observed = self.algo.observe(cols, Role.TRAINER)
        self.env_steps += tr.count
        for ep in tr.finished:
            self.episodes += 1
            self.telemetry.episode(ep, self.env_steps, self.algo.updates)
        # Credit per transition: with W worlds a step is W transitions (UTD as in the distributed runtime).
        return [Insert(self.schedule, tr.count, [ep.length for ep in tr.finished], len(self.replay), warm)]

    def update(self, due: list[int]) -> None:
        size = batch_size(self.cfg)
        for _ in range(due[0]):
            self.last_metrics = train_on(self.algo, self.replay, size)
        if self._observed:
            self.last_metrics = {**self.last_metrics, **self._observed}
        self.telemetry.step(self.env_steps, self.algo.updates, self.rollout.obs)
        if due[0] and self.monitor is not None and self.algo.updates % 100 < due[0]:
            log_learner(self.monitor, self.last_metrics, self.algo.updates, scope=Role.LEARNER)

    def publish(self) -> None:
        if self.stages.advance(self.env_steps, self.algo.updates) is not None:
            self._build_rollout()  # what a resume at this step builds, so both go on identically
        self._sync_agent()

    def evaluate(self) -> EvalReport | None:
        """Score both suites and record them, unless no update has trained the policy yet
        (common/eval_gate.py): then say so, once, and record nothing."""
        if not is_trained(self.algo.updates):
            if not self._warmup_notice_said:
                print(f"\n{WARMUP_NOTICE} (at {self.env_steps} steps)", file=self.out, flush=True)
                self._warmup_notice_said = True
            return None
        self._sync_agent()
        report, validation, record = self.selection.evaluate(
            lambda obs: self.agent.act(obs, deterministic=True),
            self.env_steps, self.algo.updates, self.algo.policy_version, self.algo.policy_weights,
        )  # fmt: skip
        self.last_report = report
        self.selection.log(self.evals, record)
        print(f"\neval at {self.env_steps} steps ({self.algo.updates} updates):\n{report.table()}\n"
              f"validation mean {validation.mean_score:.3f} ({len(validation.results)} tasks, best "
              f"{self.selection.best_validation:.3f})", file=self.out, flush=True)  # fmt: skip
        if self.monitor is not None:
            log_eval(self.monitor, self.algo.updates, report)
            log_validation(self.monitor, self.algo.updates, validation)
        return report

    def done(self) -> bool:
        return self.env_steps >= self.cfg.train.steps

    def evaluated_now(self) -> bool:
        return bool(self.evals) and self.evals[-1]["env_steps"] == self.env_steps

    def progress_line(self, steps_per_s: float) -> str:
        ev = f"{self.last_report.mean_score:+.3f}" if self.last_report else "  -   "
        phase = "warm-up" if self.warmup() else f"{self.algo.updates} upd"
        return (
            f"step {self.env_steps:>8d}/{self.cfg.train.steps} | {steps_per_s:6.0f} steps/s | "
            f"{self.line.progress.eta_text()} | ep {self.episodes:>5d} | succ {self.rollout.success_rate():4.0%} | eval {ev} | {phase} | {self.current_map}"
        )

    def tick(self, now: float, final: bool = False) -> None:
        if not final:
            self.rates.tick(self.monitor, self.telemetry, self.env_steps, self.algo.updates, len(self.replay), now)
        self.line.tick(now, self.env_steps, not self.warmup(), self.progress_line, final)

    def interrupted(self) -> None:
        print(f"\ninterrupted at {self.env_steps} steps; resume with --resume {self.paths.root}", file=self.out)

    def finish(self, status: Status) -> None:
        """summary.json and its lines; after a finished run, the final table first (a stopped run: nothing)."""
        if status == Status.INTERRUPTED:
            return
        if status == Status.FAILURE:  # runtime.max_checkpoint_failures: stopped, summary written
            print(self.selection.finish(self.evals), file=self.out)
            return
        if self.last_report is not None:
            title = f"final evaluation ({self.env_steps} steps, {self.algo.updates} updates):"
            print("\n" + report_summary_table(self.last_report, self.cfg, title), file=self.out)
            print(self.selection.finish(self.evals), file=self.out)
        print(f"\nrun {self.paths.run_id}: {self.env_steps} steps, {self.episodes} episodes, "
              f"{self.algo.updates} updates; checkpoint {self.paths.checkpoint}", file=self.out)

    def run(self, stop: threading.Event | None = None) -> Status:
        return self.loop.run(stop)
