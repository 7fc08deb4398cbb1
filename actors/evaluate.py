"""Evaluation on the 8 fixed tasks (2 per map, Env1-Env4), §V-A of the paper.

Each task is run once with the deterministic policy tanh(mu), rho = 1 and the
evaluation step cap T_max, and scored S = 1 - 2 T_s / T_max on success, -1
otherwise. The serial trainer and the evaluator service both call
:func:`evaluate`, so their numbers are comparable.

    report = evaluate(lambda obs: policy.act(obs, deterministic=True), cfg.env)
    print(report.table())
"""

from __future__ import annotations

import threading

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from scenaug.common.augment import score
from scenaug.common.wire.vocabulary import Outcome
from scenaug.common.config import AugmentConfig, EnvConfig
from scenaug.common.maps import Task, eval_tasks

ActFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class TaskResult:
    map_name: str
    task_name: str
    score: float
    outcome: str
    steps: int
    trajectory: np.ndarray = field(repr=False, compare=False)
    """(T + 1, 2) robot positions, start included."""

    @property
    def key(self) -> str:
        """Unique over all maps (built-in task names already carry their map)."""
        return self.task_name if "/" in self.task_name else f"{self.map_name}/{self.task_name}"

    @property
    def success(self) -> bool:
        return self.outcome == Outcome.REACHED.value


@dataclass(frozen=True)
class EvalReport:
    results: tuple[TaskResult, ...]

    @property
    def mean_score(self) -> float:
        return float(np.mean([r.score for r in self.results])) if self.results else -1.0

    @property
    def success_rate(self) -> float:
        return float(np.mean([r.success for r in self.results])) if self.results else 0.0

    def scores(self) -> dict[str, float]:
        return {r.key: r.score for r in self.results}

    def outcomes(self) -> dict[str, str]:
        """Task key -> outcome (reached, collision, timeout): a -1 score does not say which."""
        return {r.key: r.outcome for r in self.results}

    def steps(self) -> dict[str, int]:
        return {r.key: r.steps for r in self.results}

    def table(self) -> str:
        """A fixed-width table: one row per task, then the mean."""
        rows = [f"{'task':<18} {'score':>7} {'outcome':<9} {'steps':>5}"]
        for r in self.results:
            rows.append(f"{r.key:<18} {r.score:>7.3f} {r.outcome:<9} {r.steps:>5d}")
        rows.append(f"{'mean':<18} {self.mean_score:>7.3f} success {self.success_rate:.0%}")
        return "\n".join(rows)


def run_task(act: ActFn, env_cfg: EnvConfig, map_name: str, task: Task) -> TaskResult:
    """One deterministic evaluation episode of ``task`` on ``map_name``."""
    from scenaug.actors.env import NavEnv  # local: keeps `import evaluate` cheap

    cfg = dataclasses.replace(env_cfg, map=map_name)
    env = NavEnv(cfg, AugmentConfig(enabled=False), evaluation=True)
    obs, info = env.reset(seed=0, options={"task": task, "rho": 1.0})
    path = [np.asarray(env.pose[:2], dtype=np.float64)]
    steps = 0
    outcome = Outcome.RUNNING.value
    while True:
        obs, _reward, terminated, truncated, info = env.step(act(obs))
        steps += 1
        path.append(np.asarray(env.pose[:2], dtype=np.float64))
        if terminated or truncated:
            outcome = str(info["outcome"])
            break
    env.close()
    success = outcome == Outcome.REACHED.value
    return TaskResult(
        map_name=map_name,
        task_name=task.name,
        score=score(success, steps, cfg.eval_max_steps),
        outcome=outcome,
        steps=steps,
        trajectory=np.stack(path),
    )


class EvaluationStopped(Exception):
    """``stop`` was set between two tasks: the evaluation was cut short and scores nothing."""


def evaluate(
    act: ActFn,
    env_cfg: EnvConfig,
    tasks: Sequence[tuple[str, Task]] | None = None,
    stop: threading.Event | None = None,
) -> EvalReport:
    """Run every task (the 8 paper tasks by default) and collect the scores.

    With ``stop``, the event is checked before each task, so that a process
    asked to stop does so within one episode instead of after the whole suite
    (raises EvaluationStopped; a partial report would be a wrong score)."""
    chosen = list(tasks) if tasks is not None else eval_tasks(env_cfg.robot_radius_m)
    results: list[TaskResult] = []
    for map_name, task in chosen:
        if stop is not None and stop.is_set():
            raise EvaluationStopped(f"stopped after {len(results)} of {len(chosen)} tasks")
        results.append(run_task(act, env_cfg, map_name, task))
    return EvalReport(tuple(results))
