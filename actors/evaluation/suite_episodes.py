"""Batched evaluation of one policy on a suite: every episode runs at once, one policy call per step.

A suite holds hundreds of episodes on many maps (``env1-50`` … ``generated-100``).
Run one by one, each step scans one pose and calls the policy on one
observation. Here each map's episodes share one :class:`BatchedNavEnv`
(rho = 1, the evaluation cap, augmentation off, each world started on its
task as :func:`~scenaug.actors.evaluation.paper_tasks.run_task` starts it); at every step
the running worlds of *all* maps are stepped together: one policy call on
their stacked observations (n, dim), then one LiDAR call per map::

    suite = load_suite("env2-50")
    report = evaluate_suite(lambda obs: agent.act(obs, deterministic=True), cfg.env, suite)
    report.mean_score, report.success_rate, report.mean_spl, report.by_family()

Episode i of the report is suite episode i: its map, task, family and
optimal length. The worlds are exact per world whatever else an env holds,
so the episodes equal sequential ``run_task`` calls as far as the actions do.
A network applied to an (n, dim) block rounds its matrix products differently
from one applied to a single row (about 1e-7 on the actions; see
:mod:`scenaug.actors.evaluation.member_policies`), which can change an outcome hundreds
of steps later: with ``exact=True`` the policy is called on one observation
at a time, as ``run_task`` calls it, and the report equals the sequential one
bit for bit (slower). ``batch`` caps the episodes running at once (memory);
the suite is then run in consecutive chunks of that many episodes.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Sequence

import numpy as np

from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.evaluation.paper_tasks import ActFn, EvalReport, EvaluationStopped, TaskResult, task_result
from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.maps.eval_suites import Suite, SuiteEpisode
from scenaug.common.wire.vocabulary import Outcome

DEFAULT_BATCH = 512
"""Episodes running at once by default: every shipped suite together fits."""


class _MapGroup:
    """One map's episodes of a chunk in one env: ``members[j]`` is the chunk position of world j."""

    def __init__(self, env_cfg: EnvConfig, map_name: str, episodes: list[tuple[int, SuiteEpisode]]) -> None:
        self.cfg = dataclasses.replace(env_cfg, map=map_name)
        self.map_name = map_name
        self.members = [pos for pos, _ in episodes]
        self.episodes = [ep for _, ep in episodes]
        self.envs = BatchedNavEnv(len(episodes), self.cfg, AugmentConfig(enabled=False), evaluation=True)
        self.obs = self.envs.start_tasks([ep.task for ep in self.episodes])
        self.running = np.arange(len(episodes))
        self.paths = [[np.asarray(e.pose[:2], dtype=np.float64)] for e in self.envs.episodes]
        self.outcomes = [Outcome.RUNNING.value] * len(episodes)

    def step(self, actions: np.ndarray) -> None:
        """Step the running worlds with ``actions`` (n_running, 2); drop the ones that ended."""
        obs, _reward, _terminated, _truncated, info = self.envs.step_worlds(self.running, actions)
        for j, i in enumerate(self.running):
            self.paths[i].append(np.asarray(self.envs.episodes[i].pose[:2], dtype=np.float64))
            if info["done"][j]:
                self.outcomes[i] = str(info["outcome"][j])
        still = ~info["done"]
        self.running, self.obs = self.running[still], obs[still]

    def results(self) -> list[TaskResult]:
        return [
            task_result(self.cfg, self.map_name, ep.task, outcome, path, ep.optimal_length_m, ep.family)
            for ep, outcome, path in zip(self.episodes, self.outcomes, self.paths)
        ]


def evaluate_suite(
    act: ActFn,
    env_cfg: EnvConfig,
    suite: Suite | Sequence[SuiteEpisode],
    batch: int = DEFAULT_BATCH,
    exact: bool = False,
    stop: threading.Event | None = None,
    on_progress: Callable[[int], None] | None = None,
) -> EvalReport:
    """The deterministic policy ``act``'s report on every episode of ``suite``, in suite order;
    see the module docstring. ``stop`` is checked before every step, and a set stop raises
    EvaluationStopped (a partial report would be a wrong score). ``on_progress`` is called with
    the number of episodes finished so far after every step (a suite can take minutes)."""
    episodes = list(suite.episodes if isinstance(suite, Suite) else suite)
    if batch < 1:
        raise ValueError(f"evaluate_suite: batch must be >= 1, got {batch}")
    results: list[TaskResult] = []
    for first in range(0, len(episodes), batch):
        chunk_progress = None if on_progress is None else (lambda n, done=first: on_progress(done + n))
        results.extend(_run_chunk(act, env_cfg, episodes[first : first + batch], exact, stop, chunk_progress))
    return EvalReport(tuple(results))


def _run_chunk(
    act: ActFn, env_cfg: EnvConfig, episodes: list[SuiteEpisode], exact: bool, stop: threading.Event | None,
    on_progress: Callable[[int], None] | None = None,
) -> list[TaskResult]:
    by_map: dict[str, list[tuple[int, SuiteEpisode]]] = {}
    for pos, ep in enumerate(episodes):
        by_map.setdefault(ep.map_name, []).append((pos, ep))
    groups = [_MapGroup(env_cfg, name, eps) for name, eps in by_map.items()]
    while any(g.running.size for g in groups):
        if stop is not None and stop.is_set():
            raise EvaluationStopped(f"stopped with {sum(g.running.size for g in groups)} of {len(episodes)} episodes running")
        live = [g for g in groups if g.running.size]
        obs = np.concatenate([g.obs for g in live])
        actions = np.stack([np.asarray(act(o)) for o in obs]) if exact else np.asarray(act(obs))
        offset = 0
        for g in live:
            n = g.running.size
            g.step(actions[offset : offset + n])
            offset += n
        if on_progress is not None:
            on_progress(len(episodes) - sum(g.running.size for g in groups))
    ordered: list[TaskResult | None] = [None] * len(episodes)
    for g in groups:
        for pos, result in zip(g.members, g.results()):
            ordered[pos] = result
    return [r for r in ordered if r is not None]
