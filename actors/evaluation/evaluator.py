"""`scenaug evaluator`: scores the learner's latest weights on the run's test tasks
(``eval.suite``: the 8 fixed tasks on a built-in map, else the training map's own,
:func:`scenaug.common.maps.eval_suites.chosen_test_suite`) and on the validation suite
(:mod:`scenaug.actors.evaluation.validation`).

It follows the weights like an actor does and runs :func:`evaluate` (the
deterministic policy tanh(mu), rho = 1, T_max steps) whenever the learner has
taken in ``train.eval_interval`` more transitions (env steps) since the last
evaluation, plus once
more on the learner's final weights when the run stops; never weights that no
update has trained (the PID warm-up: :mod:`scenaug.common.eval_gate`). Each result is
published on ``eval`` (the learner keeps the best checkpoint by validation score),
printed as a table, and logged to the monitor.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time

import numpy as np

from scenaug.actors.config_client import join_run
from scenaug.actors.evaluation.paper_tasks import EvalReport, EvaluationStopped, evaluate
from scenaug.actors.telemetry import log_eval, log_validation
from scenaug.actors.evaluation.validation import validation_tasks
from scenaug.actors.weights import ControlState, WeightClient
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config
from scenaug.common.eval_gate import WARMUP_NOTICE, is_trained
from scenaug.common.lifecycle import Status
from scenaug.common.monitor.recording import Monitor
from scenaug.common.config.cli_options import add_run_arguments, add_transport_arguments
from scenaug.common.maps.eval_suites import chosen_test_suite
from scenaug.common.runs import (
    Identity,
    RunPaths,
    config_fingerprint,
    new_incarnation,
    run_paths,
)
from scenaug.common.seeding import derive_seed
from scenaug.common.shell import RoleContext, run_role
from scenaug.common.transport import Transport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.columns import ACTION_DIM
from scenaug.common.wire.messages import EvalResult
from scenaug.common.wire.topics import Topics
from scenaug.common.wire.vocabulary import Role

log = logging.getLogger("scenaug.evaluator")
FINAL_WEIGHTS_WAIT_S = 60.0
"""After the learner says stop, how long to wait for the final weights it announces
(a learner that dies in between must not keep the evaluator forever)."""


def report_message(
    report: EvalReport, validation: EvalReport, version: int, generation: str, updates: int, env_steps: int
) -> EvalResult:
    """The wire message of one evaluation: the test tasks' report and the validation suite's."""
    return EvalResult(
        policy_version=version,
        learner_generation=generation or "none",
        learner_updates=updates,
        env_steps=env_steps,
        task_names=tuple(r.key for r in report.results),
        scores=np.array([r.score for r in report.results], dtype=np.float64),
        mean_score=report.mean_score,
        success_rate=np.array([1.0 if r.success else 0.0 for r in report.results], dtype=np.float64),
        mean_steps=np.array([float(r.steps) for r in report.results], dtype=np.float64),
        outcomes=tuple(r.outcome for r in report.results),
        trajectories={r.key: r.trajectory.astype(np.float32) for r in report.results},
        validation_names=tuple(r.key for r in validation.results),
        validation_scores=np.array([r.score for r in validation.results], dtype=np.float64),
        validation_mean=validation.mean_score,
    )


class EvaluatorService:
    def __init__(self, cfg: Config, run_id: str, transport: Transport, monitor: Monitor | None = None) -> None:
        self.cfg, self.transport, self.monitor = cfg, transport, monitor
        self.topics = Topics(run_id)
        self.layout = ObsLayout.from_env(cfg.env)
        self.codec = Codec(self.layout.dim, ACTION_DIM, cfg.runtime.max_message_bytes)
        from scenaug.common.algorithms.interface import make_agent  # torch: once the shell has checked the flags and joined

        self.agent = make_agent(cfg, self.layout, derive_seed(cfg.train.seed, Role.EVALUATOR))
        self.evaluated: list[EvalResult] = []
        self.validation = validation_tasks(cfg.env, cfg.validation)
        test = chosen_test_suite(cfg.env.map, cfg.eval.suite, cfg.env.robot_radius_m)
        self.tests = test.suite.tasks()
        """The test tasks (``eval.suite``: by default the training map's, :func:`chosen_test_suite`)."""
        if test.note is not None:
            log.info("%s", test.note)
        self._warmup_notice_said = False

    def evaluate_now(self, weights: WeightClient, stop: threading.Event | None = None) -> EvalResult | None:
        """Score the current weights on the test tasks and the validation suite and
        publish the result; None when ``stop`` cut the evaluation short."""
        t0 = time.monotonic()
        log.info("evaluating policy v%d: %d test and %d validation tasks", weights.version, len(self.tests), len(self.validation))
        act = lambda obs: self.agent.act(obs, deterministic=True)  # noqa: E731
        try:
            report = evaluate(act, self.cfg.env, self.tests, stop=stop)
            validation = evaluate(act, self.cfg.env, self.validation, stop=stop)
        except EvaluationStopped as cut:
            log.info("evaluation of policy v%d cut short by the stop (%s): nothing published", weights.version, cut)
            return None
        msg = report_message(
            report, validation, weights.version, weights.generation, weights.learner_updates, weights.env_steps
        )
        self.transport.publish(self.topics.eval, self.codec.encode(msg))
        self.evaluated.append(msg)
        print(
            f"eval at {weights.env_steps} env steps, {weights.learner_updates} updates (policy v{weights.version}, "
            f"{time.monotonic() - t0:.1f}s):\n{report.table()}\n"
            f"validation ({len(validation.results)} tasks on {self.cfg.env.map}): mean {validation.mean_score:.3f}, "
            f"success {validation.success_rate:.0%}",
            flush=True,
        )
        if self.monitor is not None:
            log_eval(self.monitor, weights.learner_updates, report)
            log_validation(self.monitor, weights.learner_updates, validation)
        return msg

    def worth_scoring(self, weights: WeightClient, fresh: bool) -> bool:
        """Score these weights? Only published ones not scored yet (``fresh``) that an
        update has trained (common/eval_gate.py); a skip for warm-up is said once."""
        if weights.version < 0 or not fresh:
            return False
        if is_trained(weights.learner_updates):
            return True
        if not self._warmup_notice_said:
            print(f"{WARMUP_NOTICE} (policy v{weights.version} at {weights.env_steps} env steps)", flush=True)
            self._warmup_notice_said = True
        return False

    def run(self, stop: threading.Event) -> Status:
        t = self.topics
        interval = self.cfg.train.eval_interval
        me = Identity(Role.EVALUATOR, new_incarnation())
        with (
            self.transport.liveliness_token(t.alive(Role.EVALUATOR, me.actor_id, me.public.tag)),
            ControlState(self.transport, t, self.codec, me, 0, config_fingerprint(self.cfg)) as control,
            WeightClient(self.transport, t, self.codec, self.agent) as weights,
        ):
            next_at = interval
            last_version: tuple[str, str, int] | None = None
            stop_seen = 0.0
            while not stop.is_set():
                with control.changed:
                    control.changed.wait(timeout=0.2)
                control.check()  # scores of another config's policy would mislead
                weights.update()
                if control.control is not None and control.control.policy_version > weights.version:
                    weights.query_latest(timeout_s=0.5)
                    weights.update()
                current = (weights.generation, weights.session, weights.version)
                if control.stop:
                    stop_seen = stop_seen or time.monotonic()
                    final = control.control is not None and control.control.final
                    behind = control.control is not None and control.control.policy_version > weights.version
                    if (behind or not final) and time.monotonic() - stop_seen < FINAL_WEIGHTS_WAIT_S:
                        continue  # the learner trains on what was in flight, then publishes its final policy
                    if self.worth_scoring(weights, fresh=current != last_version):
                        self.evaluate_now(weights, stop)
                    break
                if weights.env_steps >= next_at and self.worth_scoring(weights, fresh=current != last_version):
                    self.evaluate_now(weights, stop)
                    last_version = current
                    next_at = (weights.env_steps // interval + 1) * interval
        return Status.INTERRUPTED if stop.is_set() else Status.SUCCESS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    add_transport_arguments(parser)


def _evaluator_paths(cfg: Config) -> RunPaths:
    paths = run_paths(cfg.train, joining=Role.EVALUATOR)
    return paths.ensure() if cfg.monitor.rerun == "save" else paths  # its recording is all it writes


def run(args: argparse.Namespace) -> int:
    def body(ctx: RoleContext) -> Status:
        cfg = join_run(ctx, args, Role.EVALUATOR, Role.EVALUATOR)  # the learner's config, or its own checked
        return Status.INTERRUPTED if cfg is None else EvaluatorService(cfg, ctx.paths.run_id, ctx.network, ctx.monitor).run(ctx.stop)

    return run_role(args, Role.EVALUATOR, Role.EVALUATOR, body, paths=_evaluator_paths, transport="client")
