"""What actors, the evaluator and the serial trainer show in rerun.

A thin translation from acting objects (batched env, episode summaries,
evaluation reports) to :class:`~scenaug.common.monitor.recording.Monitor` calls, so the
loops stay free of logging detail and cost nothing when monitoring is off.
Stats keep the names they were computed with: every numeric ``actor/...`` value
goes to ``<name>/<actor id>`` (e.g. ``actor/steps_per_s/actor-0``, the rule of
:mod:`scenaug.common.monitor.recording`), so a new stat needs no table entry.
The world view follows world 0 of an actor and is subsampled by
``monitor.world_view_every_steps`` (and at most a few per second, see
:meth:`Monitor.world_view_due`).

Call sequence (an actor loop; the serial trainer passes ``scope="actor"``)::

    tel = ActorTelemetry(monitor, envs)          # logs the map, static
    steps = rollout.step(...)
    for ep in steps.finished:
        tel.episode(ep, rollout.env_steps, learner_updates)
    tel.step(rollout.env_steps, learner_updates, rollout.obs)   # ~1 us unless a view is due
    tel.stats(metrics, rollout.env_steps, learner_updates)      # once per stats period
    log_eval(monitor, learner_updates, report)                  # evaluator
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.evaluation.paper_tasks import EvalReport
from scenaug.actors.rollout import EpisodeSummary
from scenaug.common.augment import simulated_radius
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import MapSpec
from scenaug.common.monitor.recording import Monitor, Scope
from scenaug.common.wire.vocabulary import Controller, Outcome, Role

NAMESPACE = "actor/"
"""An actor's metrics, and only those, start with this."""


def controller_shares(steps: np.ndarray) -> dict[str, float]:
    """``actor/controller/<label>``: the share of ``steps`` (env steps per
    :class:`Controller` over a stats period) each controller took; all 0 for an empty period.

    >>> controller_shares(np.array([3, 1, 0]))
    {'actor/controller/policy': 0.75, 'actor/controller/pid': 0.25, 'actor/controller/oa': 0.0}
    """
    total = int(steps.sum())
    return {f"{NAMESPACE}controller/{c.label}": float(steps[c]) / total if total else 0.0 for c in Controller}


def log_map(monitor: Monitor, spec: MapSpec) -> None:
    """The map's outlines, bounds and task starts/goals at ``maps/<map>/`` (static; sent once per process).

    An imported map's rectangles touch, so it is drawn by its walls (the union's boundary,
    open two-point strips) rather than by every rectangle's outline."""
    tasks = {t.name: (t.start_xy, t.goal_xy) for t in spec.tasks}
    if spec.walls:
        walls = [((x0, y0), (x1, y1)) for x0, y0, x1, y1 in spec.walls]
        monitor.log_map(spec.name, walls, bounds=spec.bounds, tasks=tasks, closed=False)
    else:
        monitor.log_map(spec.name, spec.obstacles, bounds=spec.bounds, tasks=tasks)


class ActorTelemetry:
    """Episodes, throughput and the live world view of one actor (or the trainer)."""

    def __init__(self, monitor: Monitor, envs: BatchedNavEnv, scope: Scope | None = None) -> None:
        self.monitor, self.envs, self.scope = monitor, envs, scope
        # World 0's positions in its current episode, starting with the start pose when
        # the env is already reset (Rollout resets it on construction).
        self._trail: list[tuple[float, float]] = [(ep.pose[0], ep.pose[1]) for ep in envs.episodes[:1]]
        lidar = envs.world.lidar
        self._angles = np.asarray(lidar.angles)
        w = envs.world.pool_window
        self._pooled_angles = self._angles.reshape(-1, w).mean(axis=1)
        if monitor.enabled:
            log_map(monitor, envs.map_spec)

    def step(self, env_step: int, learner_step: int, obs: np.ndarray) -> None:
        """Extend world 0's trail and draw the world view when it is due."""
        if not self.monitor.enabled:
            return
        ep = self.envs.episodes[0]
        if ep.steps == 0 or ep.steps < len(self._trail):  # world 0 started a new episode
            self._trail = []
        pose = ep.pose
        self._trail.append((pose[0], pose[1]))
        if not self.monitor.world_view_due(env_step):
            return
        layout = self.envs.layout
        self.monitor.world_view(
            map_name=self.envs.map_spec.name,
            pose=ep.pose,
            trajectory=np.asarray(self._trail),
            goal=np.asarray(ep.goal),
            angles=self._angles,
            ranges=self.envs.last_scans[0],
            imagined_ranges=obs[0, : layout.pooled_beams],
            imagined_angles=self._pooled_angles,
            imagined_goal=(float(obs[0, layout.goal_dist]), float(obs[0, layout.goal_angle])),
            rho=ep.rho,
            robot_radius_m=simulated_radius(self.envs.env_cfg.robot_radius_m, ep.rho),
            env_step=env_step,
            learner_step=learner_step,
        )

    def episode(self, ep: EpisodeSummary, env_step: int, learner_step: int) -> None:
        """One finished episode: return, length, outcome, the rho it sampled, windowed success rate."""
        self.monitor.episode(
            outcome=ep.outcome,
            episode_return=ep.episode_return,
            length=ep.length,
            rho=ep.rho,
            env_step=env_step,
            learner_step=learner_step,
            scope=self.scope,
        )

    def stats(self, metrics: Mapping[str, object], env_step: int, learner_step: int) -> None:
        """Every numeric ``actor/...`` value of the actor's flat stats (keys as in ``Stats.metrics``)."""
        values = {
            name: float(value)
            for name, value in metrics.items()
            if name.startswith(NAMESPACE) and isinstance(value, (int, float))
        }
        self.monitor.scalars(values, env_step=env_step, learner_step=learner_step, scope=self.scope)


def log_eval(monitor: Monitor, learner_step: int, report: EvalReport) -> None:
    """Per-task score lines, their mean, every trajectory on its map, and one event line."""
    if not monitor.enabled:
        return
    specs = {name: load_map(name) for name in sorted({r.map_name for r in report.results})}
    for spec in specs.values():
        log_map(monitor, spec)
    monitor.eval_result(
        learner_step,
        report.scores(),
        report.mean_score,
        trajectories={r.key: (specs[r.map_name].name, r.trajectory) for r in report.results},
        success={r.key: float(r.success) for r in report.results},
        collided={r.key: float(r.outcome == Outcome.COLLIDED) for r in report.results},
    )
    monitor.text(
        f"eval at {learner_step} updates: mean score {report.mean_score:+.3f}, success {report.success_rate:.0%}",
        scope=Role.EVALUATOR,
    )


def log_validation(monitor: Monitor, learner_step: int, report: EvalReport) -> None:
    """The validation suite's mean S (the model-selection score) beside the test tasks' mean."""
    if monitor.enabled:
        monitor.scalars({"evaluator/validation/mean": report.mean_score}, learner_step=learner_step, scope=Role.EVALUATOR)
