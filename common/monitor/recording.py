"""Live monitoring in rerun: one recording per run, written by every process.

Each process (learner, every actor, the evaluator, the serial trainer) opens one
:class:`Monitor`. All of them log into the same recording (application id
``scenaug``, recording id = the run id) through an explicit
``rr.RecordingStream``, so the viewer shows one run however many processes and
machines it spans. This package is the only code that imports ``rerun``.

Call sequence (an actor)::

    mon = Monitor.open(cfg.monitor, run_id, run_dir, role="actor", ident="3")
    mon.log_map(spec.name, spec.obstacles, bounds=spec.bounds,      # a maps.MapSpec; static, sent once
                tasks={t.name: (t.start_xy, t.goal_xy) for t in spec.tasks})
    ...
    mon.scalars({"actor/steps_per_s": 812.0}, env_step=t, learner_step=policy_version)
    mon.episode(outcome="reached", episode_return=9.1, length=57, rho=2.3)
    if mon.world_view_due(t):
        mon.world_view(map_name="env1", pose=(x, y, yaw), trajectory=xy, goal=g,
                       angles=beam_angles, ranges=raw, imagined_ranges=pooled * rho, rho=rho)
    mon.close()                     # flush; idempotent

The launcher (or the serial trainer) calls :func:`merge_recordings` when a
``save`` run ends. The learner sends the layout with
:func:`scenaug.common.monitor.blueprint.send_blueprint`. Sinks (``--rerun``: off,
save, spawn, connect, serve) and the fallback to ``save`` are described in
:mod:`scenaug.common.monitor.sinks`.

Timelines: ``learner_step`` (the learner's update count; actors pass the
version of the weights they act with, so every plot shares it), ``env_step``
(an actor's own step count), ``wall_time`` (on every row).

**Naming rule.** A metric is named once, where its value is computed, in its
role's namespace (``learner/...``, ``actor/...``, ``evaluator/...``), and that
name is its entity path; nothing renames it on the way. A learner or evaluator
metric is logged at ``/<name>``; an actor's at ``/<name>/<actor id>``, because
every actor computes the same names and one plot of ``/<name>/**`` then shows
the whole fleet, an actor that joins later included. So the stats key
``learner/updates_per_s`` is ``/learner/updates_per_s``, and actor ``actor-0``'s
``actor/steps_per_s`` is ``/actor/steps_per_s/actor-0``. The serial trainer logs
its learning as the learner and its acting as actor ``trainer``.

Entity paths (``<a>`` = actor id, ``<m>`` = map, ``<t>`` = task)::

    learner/<stat>                          every numeric learner stat (scenaug.learner.service)
    learner/loss/{q1,q2,v,policy}  learner/alpha  learner/q/mean  learner/policy/entropy   (sac.METRIC_NAMES)
    learner/policy_lag                      (BarChart: count per lag in versions)
    actor/<stat>/<a>                        every numeric actor stat (scenaug.actors.service)
    actor/episode/{return,length,rho,success_rate}/<a>
    actor/episode/outcome/{reached,collided,timeout}/<a>   (1 on the episode's end row)
    evaluator/score/<t>  evaluator/score/mean  evaluator/{success,collision}/<t>
    actors/<a>/world/{map,trajectory,robot,heading,goal,scan,pedestrians}   (world frame)
    actors/<a>/imagined/{robot,goal,scan,rays}              (robot frame, as the policy sees it)
    maps/<m>/{obstacles,bounds}  maps/<m>/tasks/{starts,goals}   (static)
    maps/<m>/eval/<t>                       (latest eval trajectory, on learner_step; <t> without "<m>/")
    <root>/log                              (TextLog; root = learner, actors/<a>, evaluator)

The 2-D views and event logs are not metrics: they keep one subtree per process
(``actors/<a>/...``), which is what a spatial view's origin needs.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import rerun as rr
from scenaug.common.config.sections import MonitorConfig
from scenaug.common.wire.vocabulary import Outcome, Role
from scenaug.common.monitor.episodes import EpisodeBatch
from scenaug.common.monitor.metrics_csv import METRICS_FILE, MetricsCsv
from scenaug.common.monitor.sinks import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT, SERVING_ROLES, MonitorError, SinkChoice
from scenaug.common.monitor.sinks import attach_sink, merge_recordings, probe_grpc_url
from scenaug.common.monitor.view import WorldView, WorldViewPainter, outline_strips, paint_eval_trajectories, paint_map

__all__ = ["APP_ID", "DEFAULT_GRPC_PORT", "DEFAULT_WEB_PORT", "Monitor", "MonitorError", "SinkChoice", "WorldView"]
__all__ += ["MetricsCsv", "merge_recordings", "probe_grpc_url"]

APP_ID = "scenaug"
Scope = Literal[Role.LEARNER, Role.ACTOR, Role.EVALUATOR]
"""The subtree a process logs under (the serial trainer logs as both learner and actor)."""
Points2D = npt.NDArray[np.float32]  # (N, 2)
WORLD_VIEW_MIN_PERIOD_S = 0.25
"""The live world view is drawn at most 4 times a second, however fast the actor steps."""

_ROLE_SCOPE: dict[str, Scope] = {Role.LEARNER: Role.LEARNER, Role.TRAINER: Role.LEARNER, Role.ACTOR: Role.ACTOR, Role.EVALUATOR: Role.EVALUATOR}
_LEVELS = {"debug": "DEBUG", "info": "INFO", "warning": "WARN", "warn": "WARN", "error": "ERROR"}


class Monitor:
    """One process's handle on the run's rerun recording; see the module docstring for the naming rule.

    Open with :meth:`open`. Every method is a no-op when the sink is ``off``.
    Calls are cheap enough for an actor loop, but log on intervals: use
    :meth:`world_view_due` to subsample the world view.
    """

    def __init__(
        self,
        rec: rr.RecordingStream | None,
        sink: SinkChoice,
        *,
        role: Role | str,
        ident: str,
        world_view_every_steps: int = 50,
        world_view_min_period_s: float = WORLD_VIEW_MIN_PERIOD_S,
        success_window: int = 100,
        table: MetricsCsv | None = None,
    ) -> None:
        self._rec = rec
        self.table = table
        """``runs/<run>/metrics.csv``, fed every scalar logged here (the run's writer only; else None)."""
        self.sink = sink
        self.role = role
        self.ident = ident
        self._logged_maps: set[str] = set()
        self.layout_actors: list[str] = []
        """The actors the viewer layout last sent shows (see blueprint.show_fleet)."""
        self._learner_step: int | None = None
        self._env_step: int | None = None
        self._episodes = EpisodeBatch(success_window)
        self._map_strips: dict[str, list[Points2D]] = {}
        self._painter = WorldViewPainter(world_view_every_steps, world_view_min_period_s)
        self._closed = False

    @classmethod
    def off(cls, role: Role | str = Role.ACTOR, ident: str = "0") -> Monitor:
        """A monitor that logs nothing (the default where none is passed)."""
        return cls(None, SinkChoice("off", ""), role=role, ident=ident)

    @classmethod
    def open(
        cls,
        cfg: MonitorConfig,
        run_id: str,
        run_dir: Path,
        role: Role | str,
        ident: str = "0",
        *,
        grpc_port: int = DEFAULT_GRPC_PORT,
        web_port: int = DEFAULT_WEB_PORT,
        connect_wait_s: float = 1.0,
        serve_wait_s: float = 10.0,
        world_view_min_period_s: float = WORLD_VIEW_MIN_PERIOD_S,
    ) -> Monitor:
        """Choose the sink from ``cfg.rerun``, falling back to ``save`` with one printed line.

        :param run_dir: ``runs/<run>``; ``save`` writes under ``run_dir/rerun/``.
        :param role: ``learner``, ``actor``, ``evaluator`` or ``trainer``; the
            learner and trainer serve under ``serve``, the rest connect to them.
        :param ident: the process id within its role (actor id); part of the file name.
        :param grpc_port: the port the ``serve`` role listens on (``rerun_url``'s port wins when set).
        :param web_port: the web viewer's port under ``serve``.
        :param connect_wait_s: how long ``connect`` waits for the URL to answer.
        :param serve_wait_s: how long a non-serving role under ``serve`` waits for the learner's server.
        :param world_view_min_period_s: the live world view is drawn at most once per this
            many seconds, whatever the step rate (see :meth:`world_view_due`).
        """
        if role not in _ROLE_SCOPE:
            raise ValueError(f"unknown monitor role {role!r}")
        rec: rr.RecordingStream | None = None
        sink = SinkChoice("off", "")
        if cfg.rerun != "off":
            rec = rr.RecordingStream(APP_ID, recording_id=run_id, send_properties=role in SERVING_ROLES)
            sink = attach_sink(rec, cfg, Path(run_dir), role, str(ident), grpc_port, web_port, connect_wait_s, serve_wait_s)
        # The roles that write the run directory keep its metrics.csv, whatever the rerun sink.
        table = MetricsCsv(Path(run_dir) / METRICS_FILE) if role in SERVING_ROLES else None
        return cls(rec, sink, role=role, ident=str(ident), world_view_every_steps=cfg.world_view_every_steps,
                   world_view_min_period_s=world_view_min_period_s, table=table)  # fmt: skip

    # --- clocks -----------------------------------------------------------------------------
    @property
    def enabled(self) -> bool:
        """False when nothing is kept (rerun ``off``, no metrics.csv) or the monitor is closed: callers may skip work."""
        return (self._rec is not None or self.table is not None) and not self._closed

    @property
    def recording(self) -> rr.RecordingStream | None:
        """The underlying stream, for :func:`scenaug.common.monitor.blueprint.send_blueprint`."""
        return self._rec

    def _stamp(self, learner_step: int | None, env_step: int | None) -> rr.RecordingStream | None:
        """Set this thread's time: wall time plus the last known step counters.

        The counters are sticky so that, e.g., an actor's world view carries the
        ``learner_step`` of its weights and shows on the shared timeline.
        """
        rec = self._rec
        if rec is None or self._closed:
            return None
        self._advance(learner_step, env_step)
        rec.reset_time()
        rec.set_time("wall_time", timestamp=time.time())
        if self._learner_step is not None:
            rec.set_time("learner_step", sequence=self._learner_step)
        if self._env_step is not None:
            rec.set_time("env_step", sequence=self._env_step)
        return rec

    def _advance(self, learner_step: int | None, env_step: int | None) -> None:
        """Remember the step counters given; the others keep their last values."""
        if learner_step is not None:
            self._learner_step = int(learner_step)
        if env_step is not None:
            self._env_step = int(env_step)

    def root(self, scope: Scope | None = None) -> str:
        """The subtree of this process's 2-D views and event log, or of ``scope`` (``actors/<id>`` for an actor)."""
        scope = scope or _ROLE_SCOPE[self.role]
        return f"actors/{self.ident}" if scope == Role.ACTOR else scope

    def metric_path(self, name: str, scope: Scope | None = None) -> str:
        """The entity path of metric ``name``: the name itself, plus ``/<actor id>`` for an actor's.

        >>> Monitor.off("actor", "actor-0").metric_path("actor/steps_per_s")
        'actor/steps_per_s/actor-0'
        >>> Monitor.off("trainer", "trainer").metric_path("learner/alpha")
        'learner/alpha'
        """
        scope = scope or _ROLE_SCOPE[self.role]
        return f"{name}/{self.ident}" if scope == Role.ACTOR else name

    # --- plots ------------------------------------------------------------------------------
    def scalars(
        self,
        values: Mapping[str, float],
        *,
        learner_step: int | None = None,
        env_step: int | None = None,
        scope: Scope | None = None,
    ) -> None:
        """Log each value as one point at :meth:`metric_path` of its name (e.g. ``learner/loss/q1``).

        Also sends the episodes :meth:`episode` holds back, so that an actor's
        once-a-second stats bound their delay.
        """
        if self._episodes:
            self._episodes.send(self._rec if self.enabled else None)
        self._tabulate(values, learner_step, env_step, scope)
        rec = self._stamp(learner_step, env_step)
        if rec is None:
            return
        for name, value in values.items():
            rec.log(self.metric_path(name, scope), rr.Scalars(float(value)))

    def episode(
        self,
        *,
        outcome: Outcome | str,
        episode_return: float,
        length: int,
        rho: float,
        env_step: int | None = None,
        learner_step: int | None = None,
        scope: Scope | None = None,
    ) -> None:
        """Log one finished episode under ``actor/episode/``, with the success rate over the
        last ``success_window`` episodes.

        Episodes are stamped now but sent in batches, at most one batch per
        :data:`~scenaug.common.monitor.episodes.EPISODE_BATCH_S` (and by the next
        :meth:`scalars` or :meth:`close`); see :mod:`scenaug.common.monitor.episodes`.
        """
        if not self.enabled:
            return
        self._advance(learner_step, env_step)  # stamped now, sent later
        values = {
            "actor/episode/return": float(episode_return),
            "actor/episode/length": float(length),
            "actor/episode/rho": float(rho),
            f"actor/episode/outcome/{outcome}": 1.0,
        }
        scope = scope or Role.ACTOR
        named = self._episodes.add(values, reached=outcome == Outcome.REACHED, path=lambda name: self.metric_path(name, scope),
                                   learner_step=self._learner_step, env_step=self._env_step)  # fmt: skip
        self._tabulate(named, None, None, scope)
        if self._episodes.due():
            self._episodes.send(self._rec)

    def _tabulate(self, values: Mapping[str, float], learner_step: int | None, env_step: int | None,
                  scope: Scope | None) -> None:
        """Add ``values`` to metrics.csv (when this process keeps it), stamped like the rerun rows."""
        if self.table is not None and not self._closed:
            self._advance(learner_step, env_step)
            scope = scope or _ROLE_SCOPE[self.role]
            self.table.add(scope, self.ident, values, learner_step=self._learner_step, env_step=self._env_step)

    def histogram(
        self,
        name: str,
        counts: npt.ArrayLike,
        *,
        learner_step: int | None = None,
        env_step: int | None = None,
        scope: Scope | None = None,
    ) -> None:
        """Log ``counts`` (bin i = value i, e.g. ``np.bincount(policy_lags)``) as a bar chart at :meth:`metric_path`."""
        rec = self._stamp(learner_step, env_step)
        if rec is None:
            return
        rec.log(self.metric_path(name, scope), rr.BarChart(np.asarray(counts, dtype=np.float64)))

    def text(self, msg: str, level: str = "info", *, scope: Scope | None = None) -> None:
        """Log one event line at ``<root>/log`` (level: debug, info, warning, error)."""
        rec = self._stamp(None, None)
        if rec is None:
            return
        rec.log(f"{self.root(scope)}/log", rr.TextLog(msg, level=_LEVELS.get(level.lower(), level.upper())))

    # --- maps and evaluation ------------------------------------------------------------------
    def log_map(
        self,
        map_name: str,
        obstacles: Sequence[npt.ArrayLike],
        *,
        bounds: tuple[float, float, float, float] | None = None,
        tasks: Mapping[str, tuple[npt.ArrayLike, npt.ArrayLike]] | None = None,
        closed: bool = True,
    ) -> None:
        """Log a map once, static, at ``maps/<map>/``, and remember it for the world view.

        :param obstacles: one (K, 2) outline per obstacle, in metres.
        :param bounds: (x_min, y_min, x_max, y_max) of the arena.
        :param tasks: ``{task: (start_xy, goal_xy)}``, drawn as labelled points.
        :param closed: outlines are polygons: the last point joins the first.
        """
        strips = self._map_strips[map_name] = outline_strips(obstacles, closed)
        rec = self._rec
        if rec is None or self._closed or map_name in self._logged_maps:
            return  # static data: once per process is enough (the evaluator calls this every eval)
        self._logged_maps.add(map_name)
        paint_map(rec, map_name, strips, bounds, tasks)

    def eval_result(
        self,
        learner_step: int,
        per_task_scores: Mapping[str, float],
        mean: float,
        trajectories: Mapping[str, tuple[str, npt.ArrayLike]] | None = None,
        *,
        success: Mapping[str, float] | None = None,
        collided: Mapping[str, float] | None = None,
    ) -> None:
        """Log one evaluation under ``evaluator/``: a score line per task plus the mean, and each
        task's trajectory on its map.

        :param trajectories: ``{task: (map_name, (N, 2) xy)}``, drawn at ``maps/<map>/eval/<task>``
            (a task key that starts with ``<map>/``, like ``env1/task1``, loses that prefix there).
        :param success: optional per-task success rates; ``collided`` likewise, the share of
            episodes that ended :attr:`Outcome.COLLIDED` (logged at ``evaluator/collision/<t>``, a
            metric path kept as users' recordings have it).
        """
        values = {f"evaluator/score/{t}": s for t, s in per_task_scores.items()} | {"evaluator/score/mean": mean}
        values |= {f"evaluator/success/{t}": s for t, s in (success or {}).items()}
        values |= {f"evaluator/collision/{t}": s for t, s in (collided or {}).items()}
        self.scalars(values, learner_step=learner_step, scope=Role.EVALUATOR)
        rec = self._rec
        if rec is not None and not self._closed and trajectories:
            paint_eval_trajectories(rec, trajectories)

    # --- the live actor view ----------------------------------------------------------------------
    def world_view_due(self, env_step: int) -> bool:
        """True when a world view should be drawn now (at most every ``world_view_every_steps``
        env steps and ``world_view_min_period_s``; see :meth:`WorldViewPainter.due`)."""
        return self._rec is not None and not self._closed and self._painter.due(env_step)

    def world_view(
        self, *, env_step: int | None = None, learner_step: int | None = None, **fields: Any
    ) -> None:
        """Draw what the simulated robot sees (world frame) beside what the policy
        sees (robot frame); ``fields`` are those of :class:`WorldView`."""
        rec = self._stamp(learner_step, env_step)
        if rec is None:
            return
        view = WorldView(**fields)
        self._painter.paint(rec, f"actors/{self.ident}", self._map_strips.get(view.map_name), view)

    def close(self) -> None:
        """Flush everything and finish the sink (the ``.rrd`` footer); idempotent."""
        if self._closed:
            return
        self._episodes.send(self._rec)
        self._closed = True
        if self.table is not None:
            self.table.close()
        if self._rec is not None:
            try:
                self._rec.flush(timeout_sec=10.0)
            except RuntimeError as exc:  # e.g. the viewer went away; monitoring never stops a run
                print(f"scenaug monitor: could not flush rerun data ({exc})", file=sys.stderr, flush=True)
            self._rec.disconnect()

    def __enter__(self) -> Monitor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
