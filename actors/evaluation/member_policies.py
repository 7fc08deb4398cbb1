"""Evaluation of K policies at once: every member's copy of every task in one env per map.

The multi-seed trainer scores K members at each evaluation. Run one by one,
that is K x tasks single-robot episodes, each scanning one pose per LiDAR call.
Here all K copies of a map's tasks share one :class:`BatchedNavEnv` (rho = 1,
the evaluation cap, augmentation off, each world started on its task as
:func:`~scenaug.actors.evaluation.paper_tasks.run_task` starts it), stepped until every copy
has ended, with one LiDAR call per step for every running copy::

    reports = evaluate_members([act_0, act_1, act_2], cfg.env)          # the 8 test tasks
    validation = evaluate_members(acts, cfg.env, validation_tasks(cfg.env, cfg.validation))
    reports[k] == evaluate(acts[k], cfg.env)                           # task by task, bit for bit

Member k's report equals ``evaluate(acts[k], env_cfg, tasks)``: same task order,
scores, outcomes, steps and trajectories. That holds because the env is exact
per world whatever else it holds, and because each act is called as
``evaluate`` calls it, on one observation (dim,) at a time: a policy applied
to a (n, dim) block rounds differently in its matrix products (about 1e-7 on
the actions, enough to change an outcome hundreds of steps later).
``exact=False`` makes one call per member per step on its running copies
instead (faster with many copies; not equal to ``evaluate``).
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Sequence

import numpy as np

from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.evaluation.paper_tasks import ActFn, EvalReport, EvaluationStopped, TaskResult, task_result
from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.maps.catalog import eval_tasks
from scenaug.common.maps.spec import Task
from scenaug.common.wire.vocabulary import Outcome


@dataclasses.dataclass(frozen=True)
class _Copy:
    """One member's run of one task: ``member``, and the task's position in the suite."""

    member: int
    position: int
    task: Task


def evaluate_members(
    acts: Sequence[ActFn],
    env_cfg: EnvConfig,
    tasks: Sequence[tuple[str, Task]] | None = None,
    stop: threading.Event | None = None,
    exact: bool = True,
) -> list[EvalReport]:
    """Member k's :class:`EvalReport` on ``tasks`` (the 8 paper tasks by default) for each
    deterministic ``acts[k]``; see the module docstring. ``stop`` is checked before every
    step, and a set stop raises EvaluationStopped (a partial report would be a wrong score)."""
    if not acts:
        raise ValueError("evaluate_members: no policies to evaluate")
    chosen = list(tasks) if tasks is not None else eval_tasks(env_cfg.robot_radius_m)
    results: list[list[TaskResult | None]] = [[None] * len(chosen) for _ in acts]
    for map_name in dict.fromkeys(name for name, _ in chosen):  # maps in order of first appearance
        copies = [
            _Copy(k, p, task) for k in range(len(acts)) for p, (name, task) in enumerate(chosen) if name == map_name
        ]
        for copy, result in zip(copies, _run_map(acts, env_cfg, map_name, copies, stop, exact)):
            results[copy.member][copy.position] = result
    return [EvalReport(tuple(r for r in member if r is not None)) for member in results]


def _run_map(
    acts: Sequence[ActFn],
    env_cfg: EnvConfig,
    map_name: str,
    copies: list[_Copy],
    stop: threading.Event | None,
    exact: bool,
) -> list[TaskResult]:
    """Every copy on ``map_name`` in one env until each has ended; results in ``copies`` order."""
    cfg = dataclasses.replace(env_cfg, map=map_name)
    envs = BatchedNavEnv(len(copies), cfg, AugmentConfig(enabled=False), evaluation=True)
    obs = envs.start_tasks([c.task for c in copies])
    paths = [[np.asarray(ep.pose[:2], dtype=np.float64)] for ep in envs.episodes]
    outcomes = [Outcome.RUNNING.value] * len(copies)
    running = np.arange(len(copies))
    while running.size:
        if stop is not None and stop.is_set():
            ended = sum(o != Outcome.RUNNING.value for o in outcomes)
            raise EvaluationStopped(f"stopped on {map_name} with {ended} of {len(copies)} task runs ended")
        actions = _actions(acts, [copies[i].member for i in running], obs, exact)
        obs, _reward, _terminated, _truncated, info = envs.step_worlds(running, actions)
        for j, i in enumerate(running):
            paths[i].append(np.asarray(envs.episodes[i].pose[:2], dtype=np.float64))
            if info["done"][j]:
                outcomes[i] = str(info["outcome"][j])
        still = ~info["done"]
        running, obs = running[still], obs[still]
    return [_result(cfg, map_name, c, outcome, path) for c, outcome, path in zip(copies, outcomes, paths)]


def _actions(acts: Sequence[ActFn], members: list[int], obs: np.ndarray, exact: bool) -> np.ndarray:
    """(n, 2) actions for the running copies' obs (n, dim); row j acted on by ``acts[members[j]]``."""
    if exact:  # one observation per call, as evaluate() calls it
        return np.stack([np.asarray(acts[k](obs[j])) for j, k in enumerate(members)])
    who = np.asarray(members)
    out: np.ndarray | None = None
    for k in dict.fromkeys(members):
        rows = np.flatnonzero(who == k)
        block = np.asarray(acts[k](obs[rows]))
        if out is None:
            out = np.empty((len(members), *block.shape[1:]), dtype=block.dtype)
        out[rows] = block
    assert out is not None  # members is not empty: running copies exist
    return out


def _result(cfg: EnvConfig, map_name: str, copy: _Copy, outcome: str, path: list[np.ndarray]) -> TaskResult:
    return task_result(cfg, map_name, copy.task, outcome, path)
