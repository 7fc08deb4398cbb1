"""`scenaug train --seeds K`: K independent runs (seeds S … S+K−1) stacked into one process.

A study of 5 seeds costs 5 processes of small updates, each paying its own
per-op overhead. Here the K runs share one process and nothing else: one
stacked learner (every network with a leading member axis, one fused update
for all members, :mod:`scenaug.learner.stacked.sac`), one replay array with a
member axis (each member samples from its own generator), and one batched env
of K × W worlds (W = ``runtime.worlds_per_actor``), each member's worlds,
agent and warm-up seeded from (S + k) exactly as a single run of seed S + k
seeds its own. The loop is the one training core (:class:`~scenaug.learner.loop.TrainingLoop`),
as for a single run; this class is its shell. Per env step::

    every member: act (its PID guide until its own warm-up.pid_episodes are done, else its policy)
    every member: store its W transitions in its replay slice
    the members out of warm-up: one stacked update each per transition (lockstep, deploy/train/members.py)
    every train.eval_interval steps: all trained members scored in one batched pass
        (the test tasks, eval.suite, and the validation suite); each member's best.pt on its own validation
    every train.checkpoint_interval steps: each member's checkpoint, then the run's

Each member writes ``runs/<run>/seed-<s>/`` in the single-run format
(:mod:`scenaug.deploy.train.members`); ``runs/<run>/checkpoint.pt`` holds all members at
one env step, and ``--resume runs/<run>`` restores all K.
"""

from __future__ import annotations

import logging
import sys
import threading
from typing import TextIO

import numpy as np

from scenaug.common.algorithms.sac.acting import SACAgent
from scenaug.actors.evaluation.paper_tasks import EvalReport
from scenaug.actors.evaluation.member_policies import evaluate_members
from scenaug.actors.member_rollout import MemberRollout, trainer_agent_seed, trainer_env_seed
from scenaug.actors.telemetry import ActorTelemetry, log_eval, log_validation
from scenaug.common.augment import ObsLayout, pinning_warning
from scenaug.common.config.sections import Config, to_dict
from scenaug.common.errors import CheckpointError
from scenaug.common.eval_gate import is_trained
from scenaug.common.lifecycle import Status
from scenaug.common.wire.columns import ACTION_DIM
from scenaug.common.runs import RunPaths
from scenaug.common.seeding import derive_seed
from scenaug.deploy.train.evaluation import log_record
from scenaug.deploy.train.members import (
    MULTISEED_KIND, Member, check_stackable, lockstep_config, open_member_monitor, write_members_file,
)  # fmt: skip
from scenaug.deploy.launch.progress import TrainerLine
from scenaug.deploy.train.state import read_trainer_state, trainer_state
from scenaug.common.checkpoint import load_resumable, remove_stale_temps, save_checkpoint
from scenaug.learner.keeper import CheckpointKeeper
from scenaug.learner.replay.snapshot import restore_replay, save_replay_snapshot, snapshots
from scenaug.learner.stacked.sac import make_stacked_sac
from scenaug.learner.replay.uniform import row_width
from scenaug.learner.stacked.replay import StackedReplay, check_replay_memory
from scenaug.learner.loop import Insert, TrainingLoop
from scenaug.learner.stage_change import StageTracker
from scenaug.learner.telemetry import log_learner
from scenaug.common.wire.vocabulary import Role

import torch

log = logging.getLogger("scenaug.train")


class MultiSeedTrainer:
    """K runs in one process; ``run`` returns a Status (see the module docstring)."""

    def __init__(
        self, cfg: Config, paths: RunPaths, seeds: list[int], resume: bool = False, out: TextIO = sys.stdout
    ) -> None:
        check_stackable(cfg)
        self.cfg, self.paths, self.seeds, self.out = lockstep_config(cfg), paths, seeds, out
        remove_stale_temps(paths.root)
        self.layout = ObsLayout.from_env(cfg.env)
        k = len(seeds)
        check_replay_memory(k, cfg.replay.capacity, row_width(self.layout.dim, ACTION_DIM))  # before any directory
        self.members = [Member.create(self.cfg, s, i, paths.root, open_member_monitor(self.cfg, s, paths.root))
                        for i, s in enumerate(seeds)]  # fmt: skip
        if (note := self.members[0].selection.test.note) is not None:  # every member is tested alike
            print(note, file=out, flush=True)
        self.learner = make_stacked_sac(self.layout, cfg.network, cfg.sac, [derive_seed(s, Role.LEARNER) for s in seeds])
        self.replay = StackedReplay(k, self.layout.dim, ACTION_DIM, cfg.replay.capacity,
                                    [derive_seed(s, "replay") for s in seeds])  # fmt: skip
        if resume:
            self._restore()
        else:
            write_members_file(paths.root, seeds)
        self.keeper = CheckpointKeeper(
            self.save, paths.checkpoint, cfg.runtime.checkpoint_period_s, cfg.runtime.max_checkpoint_failures
        )  # a full or read-only disk: one line per failed write, the last good checkpoint kept
        self.stages = StageTracker.for_config(self.cfg, self.env_steps, self.replay, self.members[0].monitor)
        self._build_rollout()
        self.line = TrainerLine(cfg.train.steps, out, self.env_steps)
        """The progress line and its ETA, from the members' lockstep env steps (deploy/launch/progress.py)."""
        self.loop = TrainingLoop(self, self.keeper, cfg.train.eval_interval, cfg.train.checkpoint_interval)

    @property
    def env_steps(self) -> int:
        """Env steps of each member (all step together)."""
        return self.members[0].env_steps

    def updates(self) -> list[int]:
        return [self.learner.updates(m.index) for m in self.members]

    # ---- pieces ------------------------------------------------------
    def _agent(self, member: Member) -> SACAgent:
        """Member's agent, seeded as a single run seeds its own; it acts with the
        stacked learner's current weights (views, no copy: always the latest)."""
        gen = torch.Generator().manual_seed(trainer_agent_seed(member.seed, member.episodes))
        return SACAgent(self.learner.member_policy(member.index), gen, self.layout, self.cfg.warmup)

    def _build_rollout(self) -> None:
        env_cfg = self.stages.current.env_config(self.cfg.env)
        agents = [self._agent(m) for m in self.members]
        env_seeds = [trainer_env_seed(m.seed, m.episodes) for m in self.members]
        worlds = self.cfg.runtime.worlds_per_actor
        if (warning := pinning_warning(self.cfg.augment, worlds, "worlds per run")) is not None:
            log.warning("%s", warning)
        self.rollout = MemberRollout(env_cfg, self.cfg.augment, agents, env_seeds, worlds)
        self.current_map = env_cfg.map
        self.telemetry = [ActorTelemetry(m.monitor, self.rollout.envs, scope=Role.ACTOR) for m in self.members]

    def _member_state(self, member: Member, with_replay: bool) -> dict[str, object]:
        k = member.index
        replay = self.replay.member_state_dict(k) if with_replay else None
        return trainer_state(
            algorithm=self.learner.member_state_dict(k), policy=self.learner.policy_weights(k),
            schedule=member.schedule.state_dict(), env_steps=member.env_steps, episodes=member.episodes,
            evals=member.evals, cfg=member.cfg, replay=replay,
        )  # fmt: skip

    def save(self) -> None:
        """Each member's checkpoint.pt (single-run format, without replay), then the
        run's: every member at this env step, with replay if ``replay.save_with_checkpoint``,
        else (``replay.persist``) after the run's replay snapshot, which it names
        (learner/replay/snapshot.py: one file, every member's replay)."""
        for m in self.members:
            save_checkpoint(m.paths.checkpoint, self._member_state(m, with_replay=False), keep_previous=True)
        with_replay = self.cfg.replay.save_with_checkpoint
        state: dict[str, object] = {
            "kind": MULTISEED_KIND, "config": to_dict(self.cfg), "seeds": list(self.seeds),
            "members": [self._member_state(m, with_replay) for m in self.members],
        }  # fmt: skip
        if snapshots(self.cfg.replay):
            state["replay_snapshot"] = save_replay_snapshot(self.paths.replay_snapshot, self.replay.members)
        save_checkpoint(self.paths.checkpoint, state, keep_previous=True)

    def _restore(self) -> None:
        state, where = load_resumable(self.paths.checkpoint)  # the previous one if the newest is damaged
        if state.get("kind") != MULTISEED_KIND:
            raise CheckpointError(f"{where}: not a multi-seed checkpoint")
        if [int(s) for s in state["seeds"]] != self.seeds:
            raise CheckpointError(f"{where}: holds seeds {list(state['seeds'])}, this run has {self.seeds}")
        in_checkpoint = True
        for m, member_state in zip(self.members, state["members"]):
            saved = read_trainer_state(member_state, f"{where} (member seed {m.seed})")
            self.learner.load_member_state_dict(m.index, saved.algorithm)
            m.schedule.load_state_dict(saved.schedule)
            m.env_steps, m.episodes, m.evals = saved.env_steps, saved.episodes, saved.evals
            if saved.replay is not None:
                self.replay.load_member_state_dict(m.index, saved.replay)
            in_checkpoint = in_checkpoint and saved.replay is not None
            m.selection.restore(m.evals)
        if not in_checkpoint:
            self.replay.clear()
            problem = restore_replay(self.paths.replay_snapshot, self.cfg.replay, state.get("replay_snapshot"),
                                     self.replay.members)  # fmt: skip
            if problem is not None:
                log.warning("%s", problem)
        log.info("resumed %d members at %d env steps, %s transitions in their replays", len(self.members),
                 self.env_steps, "/".join(str(self.replay.size(m.index)) for m in self.members))  # fmt: skip

    # ---- the loop's hooks (learner/loop.py) ----------------------------
    def train_step(self) -> None:
        """One env step of every member, then the updates it makes due (lockstep)."""
        self.loop.step()

    def collect(self) -> list[Insert]:
        warm = [m.warmup() for m in self.members]
        versions = [self.learner.policy_version(m.index) for m in self.members]
        steps = self.rollout.step(warm, versions)
        inserts = []
        for m, st, is_warm in zip(self.members, steps, warm):
            cols = st.columns
            self.replay.add_batch(m.index, cols.observation, cols.action, cols.reward, cols.next_observation,
                                  cols.terminal)  # fmt: skip
            m.env_steps += st.count
            for ep in st.finished:
                m.episodes += 1
                self.telemetry[m.index].episode(ep, m.env_steps, self.learner.updates(m.index))
            inserts.append(Insert(m.schedule, st.count, [ep.length for ep in st.finished],
                                  self.replay.size(m.index), is_warm))  # fmt: skip
        return inserts

    def update(self, due: list[int]) -> None:
        """``due[k]`` updates for member k: round r updates the members with more than r due."""
        counts = np.asarray(due, dtype=np.int64)
        size = self.cfg.sac.batch_size
        for r in range(int(counts.max(initial=0))):
            active = counts > r
            metrics = self.learner.update(self.replay.sample(size, active), active)
            for m, got in zip(self.members, metrics):
                if got is None:
                    continue
                m.last_metrics = got
                updates = self.learner.updates(m.index)
                if m.monitor.enabled and updates % 100 == 0:
                    log_learner(m.monitor, got, updates, scope=Role.LEARNER)
        self.telemetry[0].step(self.env_steps, self.learner.updates(0), self.rollout.obs)

    def publish(self) -> None:
        """The agents act with views of the stacked weights (always the latest): only a stage switch to make."""
        if self.stages.advance(self.env_steps, self.learner.updates(0)) is not None:
            self._build_rollout()

    def evaluate(self) -> None:
        """Score every trained member on both suites in one batched pass per suite."""
        trained = [m for m in self.members if is_trained(self.learner.updates(m.index))]
        if not trained:
            return
        agents = [self._agent(m) for m in trained]
        acts = [lambda obs, a=a: a.act(obs, deterministic=True) for a in agents]
        reports = evaluate_members(acts, self.cfg.env, trained[0].selection.test_tasks)
        validations = evaluate_members(acts, self.cfg.env, trained[0].selection.tasks)
        lines = []
        for m, report, validation in zip(trained, reports, validations):
            self._record(m, report, validation)
            lines.append(f"  seed {m.seed:>4d}: test {report.mean_score:+.3f}  validation {validation.mean_score:+.3f}"
                         f"  (best {m.selection.best_validation:+.3f})")  # fmt: skip
        mean = float(np.mean([r.mean_score for r in reports]))
        print(f"\neval at {self.env_steps} steps per member, {len(trained)} members (mean test {mean:+.3f}):\n"
              + "\n".join(lines), file=self.out, flush=True)  # fmt: skip

    def _record(self, m: Member, report: EvalReport, validation: EvalReport) -> None:
        k = m.index
        updates = self.learner.updates(k)
        record = m.selection.record(report, validation, m.env_steps, updates, self.learner.policy_version(k),
                                    lambda: self.learner.policy_weights(k))  # fmt: skip
        m.last_report = report
        log_record(m.paths, m.evals, record)
        if m.monitor.enabled:
            log_eval(m.monitor, updates, report)
            log_validation(m.monitor, updates, validation)

    def progress_line(self, steps_per_s: float) -> str:
        means = [m.last_report.mean_score for m in self.members if m.last_report is not None]
        ev = f"{np.mean(means):+.3f}" if means else "  -   "
        warm = sum(m.warmup() for m in self.members)
        phase = f"{warm} in warm-up" if warm else f"{min(self.updates())} upd"
        return (
            f"step {self.env_steps:>8d}/{self.cfg.train.steps} x {len(self.members)} seeds | "
            f"{steps_per_s * len(self.members):6.0f} member-steps/s | {self.line.progress.eta_text()} | ep {sum(m.episodes for m in self.members):>6d} | "
            f"succ {np.mean(self.rollout.success_rates()):4.0%} | eval {ev} | {phase} | {self.current_map}"
        )

    def done(self) -> bool:
        return self.env_steps >= self.cfg.train.steps

    def evaluated_now(self) -> bool:
        return all(m.evals and m.evals[-1]["env_steps"] == self.env_steps for m in self.members)

    def tick(self, now: float, final: bool = False) -> None:
        training = not all(m.warmup() for m in self.members)
        self.line.tick(now, self.env_steps, training, self.progress_line, final)

    def interrupted(self) -> None:
        print(f"\ninterrupted at {self.env_steps} steps; resume with --resume {self.paths.root}", file=self.out)

    def run(self, stop: threading.Event | None = None) -> Status:
        try:
            return self.loop.run(stop)
        finally:
            for m in self.members:
                m.monitor.close()

    def finish(self, status: Status) -> None:
        """Each member's summary.json, and one line per member plus their mean (a stopped run: nothing)."""
        if status == Status.INTERRUPTED:
            return
        finals = []
        for m in self.members:
            m.selection.finish(m.evals)
            if m.last_report is not None:
                finals.append(m.last_report.mean_score)
                print(f"seed {m.seed}: final test {m.last_report.mean_score:+.3f}, best validation "
                      f"{m.selection.best_validation:+.3f}; {m.paths.root}", file=self.out)  # fmt: skip
        if finals:
            spread = f" ± {np.std(finals, ddof=1):.3f} (sample s.d.)" if len(finals) > 1 else ""
            print(f"mean final test over {len(finals)} seeds: {np.mean(finals):+.3f}{spread}", file=self.out)
        print(f"\nrun {self.paths.run_id}: {len(self.members)} seeds x {self.env_steps} steps; "
              f"checkpoint {self.paths.checkpoint}", file=self.out, flush=True)  # fmt: skip
