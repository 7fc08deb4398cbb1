"""Evaluation on the 8 fixed tasks (2 per map, Env1-Env4), §V-A of the paper.

Each task is run once with the deterministic policy tanh(mu), rho = 1 and the
evaluation step cap T_max, and scored S = 1 - 2 T_s / T_max on success, -1
otherwise. The serial trainer and the evaluator service both call
:func:`evaluate`, so their numbers are comparable.

    report = evaluate(lambda obs: policy.act(obs, deterministic=True), cfg.env)
    print(report.table())
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from scenaug.common.augment import score
from scenaug.common.wire.vocabulary import Outcome
from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.maps.catalog import eval_tasks
from scenaug.common.maps.spec import Task

ActFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class TaskResult:
    """One evaluation episode and its metrics: S (``score``), ``success``, ``outcome``,
    SPL (``spl``) and ``time_s``.

    SPL_i = success_i · l*_i / max(l_i, l*_i), with l*_i the shortest feasible path
    length (``optimal_length_m``, NaN when unknown, then SPL is NaN) and l_i the
    driven path length Σ_t |p_{t+1} - p_t| over the trajectory."""

    map_name: str
    task_name: str
    score: float
    outcome: str
    steps: int
    trajectory: np.ndarray = field(repr=False, compare=False)
    """(T + 1, 2) robot positions, start included."""
    optimal_length_m: float = field(default=math.nan, compare=False)
    """The task's shortest feasible path length (an input, like the trajectory not compared)."""
    control_period_s: float = field(default=math.nan, compare=False)
    """Seconds per step (``env.control_period_s``): time_s = steps · control_period_s."""
    family: str = ""
    """The suite's family of worlds (the map's name on the shipped maps); "" outside a suite."""

    @property
    def key(self) -> str:
        """Unique over all maps (built-in task names already carry their map)."""
        return self.task_name if "/" in self.task_name else f"{self.map_name}/{self.task_name}"

    @property
    def success(self) -> bool:
        return self.outcome == Outcome.REACHED.value

    @property
    def path_length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.trajectory, axis=0), axis=1).sum())

    @property
    def spl(self) -> float:
        if not math.isfinite(self.optimal_length_m):
            return math.nan
        return self.optimal_length_m / max(self.path_length_m, self.optimal_length_m) if self.success else 0.0

    @property
    def time_s(self) -> float:
        return self.steps * self.control_period_s


def task_result(
    cfg: EnvConfig, map_name: str, task: Task, outcome: str, path: Sequence[np.ndarray],
    optimal_length_m: float = math.nan, family: str = "",
) -> TaskResult:
    """The result of an ended episode of ``task`` whose robot went through ``path`` (T + 1 positions)."""
    steps = len(path) - 1
    return TaskResult(
        map_name=map_name,
        task_name=task.name,
        score=score(outcome == Outcome.REACHED.value, steps, cfg.eval_max_steps),
        outcome=outcome,
        steps=steps,
        trajectory=np.stack(path),
        optimal_length_m=optimal_length_m,
        control_period_s=cfg.control_period_s,
        family=family,
    )


@dataclass(frozen=True)
class EvalReport:
    results: tuple[TaskResult, ...]

    @property
    def mean_score(self) -> float:
        return float(np.mean([r.score for r in self.results])) if self.results else -1.0

    @property
    def success_rate(self) -> float:
        return float(np.mean([r.success for r in self.results])) if self.results else 0.0

    @property
    def mean_spl(self) -> float:
        """Mean SPL over the episodes whose optimal length is known (NaN if none is)."""
        known = [r.spl for r in self.results if math.isfinite(r.spl)]
        return float(np.mean(known)) if known else math.nan

    def share(self, outcome: Outcome) -> float:
        """Fraction of the episodes that ended with ``outcome``."""
        return float(np.mean([r.outcome == outcome.value for r in self.results])) if self.results else 0.0

    def by_family(self) -> dict[str, EvalReport]:
        """One report per family, in order of first appearance."""
        families = dict.fromkeys(r.family for r in self.results)
        return {f: EvalReport(tuple(r for r in self.results if r.family == f)) for f in families}

    def scores(self) -> dict[str, float]:
        return {r.key: r.score for r in self.results}

    def outcomes(self) -> dict[str, str]:
        """Task key -> outcome (reached, collided, timeout): a -1 score does not say which."""
        return {r.key: r.outcome for r in self.results}

    def steps(self) -> dict[str, int]:
        return {r.key: r.steps for r in self.results}

    def path_lengths(self) -> dict[str, float]:
        """Task key -> metres driven: with the task's shortest path, SPL of a stored record."""
        return {r.key: round(r.path_length_m, 4) for r in self.results}

    def table(self) -> str:
        """A fixed-width table: one row per task, then the mean."""
        rows = [f"{'task':<18} {'score':>7} {'outcome':<9} {'steps':>5}"]
        for r in self.results:
            rows.append(f"{r.key:<18} {r.score:>7.3f} {r.outcome:<9} {r.steps:>5d}")
        rows.append(f"{'mean':<18} {self.mean_score:>7.3f} success {self.success_rate:.0%}")
        return "\n".join(rows)


def run_task(
    act: ActFn, env_cfg: EnvConfig, map_name: str, task: Task, optimal_length_m: float = math.nan, family: str = ""
) -> TaskResult:
    """One deterministic evaluation episode of ``task`` on ``map_name``."""
    from scenaug.actors.world.env import NavEnv  # local: keeps `import evaluate` cheap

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
    return task_result(cfg, map_name, task, outcome, path, optimal_length_m, family)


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
