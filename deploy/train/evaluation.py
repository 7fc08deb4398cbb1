"""The serial trainer's evaluations: test tasks, validation suite, ``best.pt``, ``summary.json``.

At every evaluation the policy is scored on the test tasks (reported: ``paper8``
on a built-in map, else the training map's own, ``eval.suite``,
:func:`scenaug.common.maps.eval_suites.chosen_test_suite`) and on the validation suite of the
training map (:mod:`scenaug.actors.evaluation.validation`),
and ``best.pt`` is rewritten when the validation mean beats the best so far,
by the rule the learner service follows (:mod:`scenaug.learner.selection`).
The test tasks never choose::

    sel = SerialSelection(cfg, paths)
    sel.restore(evals)                          # a resumed run: its eval history
    report, validation, record = sel.evaluate(act, env_steps, updates, policy_version, algo.policy_weights)
    record = sel.record(report, validation, env_steps, ...)   # scores computed elsewhere (multi-seed)
    sel.log(evals, record)                      # eval.jsonl, eval.csv
    print(sel.finish(evals))                    # end of run: summary.json and its lines

An eval.jsonl record has the one schema (:func:`scenaug.learner.selection.eval_record`:
``env_steps``, ``updates``, ``policy_version``, the test ``mean`` and ``scores``,
``validation`` and ``validation_scores``) and adds ``suite`` (the test suite's name); per task key also the
``outcomes``, ``steps`` and ``path_m`` (metres driven; and the ``validation_``
ones), which a study's results table needs, ``wall_time`` (Unix seconds) and
``wall_s``: the seconds the run has trained when it was evaluated, counted from
the trainer's start and continued across a resume from the last record the
checkpoint kept (the time from that record to the checkpoint, less than one
``train.eval_interval``, is not counted twice, nor at all).

With ``train.snapshot_interval`` = I > 0, the first record at or past each
multiple of I also keeps its policy as ``snapshots/policy-<env_steps>.pt`` (the
best.pt format, ``scenaug eval`` loads it), so a study can score broad suites
at several points of training: record n is kept when
``env_steps_n // I > env_steps_{n-1} // I`` (env_steps_0 = 0).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from scenaug.actors.evaluation.paper_tasks import ActFn, EvalReport, evaluate
from scenaug.actors.evaluation.validation import validation_tasks
from scenaug.common.config.sections import Config
from scenaug.common.runs import RunPaths
from scenaug.common.maps.eval_suites import chosen_test_suite
from scenaug.learner.selection import (
    Selection, eval_points, eval_record, policy_checkpoint, record_number, save_policy_file, summary_lines,
)  # fmt: skip


Record = dict[str, object]


class SerialSelection(Selection):
    """Scores both suites, keeps ``best.pt`` on validation (:class:`~scenaug.learner.selection.Selection`),
    writes the run's summary."""

    def __init__(self, cfg: Config, paths: RunPaths) -> None:
        super().__init__(paths)
        self.cfg = cfg
        self.tasks = validation_tasks(cfg.env, cfg.validation)
        self.test = chosen_test_suite(cfg.env.map, cfg.eval.suite, cfg.env.robot_radius_m)
        """The test tasks (``eval.suite``); ``test.note`` is the line the trainer says at its start."""
        self.test_tasks = self.test.suite.tasks()
        self.last_env_steps = 0
        """Env steps of the last record (0 before any): where the next snapshot is due."""
        self.started_s = time.monotonic()
        self.wall_base_s = 0.0
        """Seconds trained before this process (a resumed run: its last record's ``wall_s``)."""

    def restore(self, records: Sequence[Mapping[str, object]]) -> None:
        """The best validation mean of a resumed run's history (best.pt already holds it)."""
        points = eval_points(records)
        self.best_validation = max((p.validation_mean for p in points), default=-float("inf"))
        self.last_env_steps = max((int(record_number(r, "env_steps")) for r in records), default=0)
        walls = [float(w) for r in records if isinstance(w := r.get("wall_s"), (int, float))]
        self.wall_base_s = walls[-1] if walls else 0.0
        self.started_s = time.monotonic()

    def evaluate(
        self,
        act: ActFn,
        env_steps: int,
        updates: int,
        policy_version: int,
        weights: Callable[[], Mapping[str, np.ndarray]],
    ) -> tuple[EvalReport, EvalReport, Record]:
        """Score ``act`` on the test tasks and the validation suite; save best.pt if it
        is the best on validation so far. ``weights`` gives the policy that acted."""
        report = evaluate(act, self.cfg.env, self.test_tasks)
        validation = evaluate(act, self.cfg.env, self.tasks)
        return report, validation, self.record(report, validation, env_steps, updates, policy_version, weights)

    def record(
        self,
        report: EvalReport,
        validation: EvalReport,
        env_steps: int,
        updates: int,
        policy_version: int,
        weights: Callable[[], Mapping[str, np.ndarray]],
    ) -> Record:
        """The eval.jsonl record of scores already computed (a multi-seed run scores
        every member in one batched pass); saves best.pt if validation is the best so far."""
        record = eval_record(
            env_steps=env_steps, updates=updates, policy_version=policy_version, mean=report.mean_score,
            scores=report.scores(), validation=validation.mean_score, validation_scores=validation.scores(),
            suite=self.test.suite.name, outcomes=report.outcomes(), steps=report.steps(),
            validation_outcomes=validation.outcomes(), validation_steps=validation.steps(),
            path_m=report.path_lengths(), validation_path_m=validation.path_lengths(), wall_time=time.time(),
            wall_s=round(self.wall_base_s + time.monotonic() - self.started_s, 3),
        )  # fmt: skip

        def policy_state() -> dict[str, object]:
            return policy_checkpoint(
                self.cfg, weights(), policy_version=policy_version, env_steps=env_steps,
                validation_scores=validation.scores(), test_scores=report.scores(), learner_updates=updates,
            )  # fmt: skip

        self.keep_best(validation.mean_score, policy_state)
        interval = self.cfg.train.snapshot_interval
        if interval > 0 and env_steps // interval > self.last_env_steps // interval:
            save_policy_file(self.paths.snapshot(env_steps), {**policy_state(), "wall_time": record["wall_time"]},
                             "snapshot")  # fmt: skip
        self.last_env_steps = env_steps
        return record

    def finish(self, records: Sequence[Mapping[str, object]]) -> str:
        """Write ``summary.json`` from the run's eval history; its console lines."""
        summary = self.write_summary(records)
        return "" if summary is None else summary_lines(summary)
