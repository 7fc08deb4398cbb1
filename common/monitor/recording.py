"""Live monitoring in rerun: one recording per run, written by every process.

Each process (learner, every actor, the evaluator, the serial trainer) opens one
:class:`Monitor`. All of them log into the same recording (application id
``scenaug``, recording id = the run id) through an explicit
``rr.RecordingStream``, so the viewer shows one run however many processes and
machines it spans. This module, :mod:`scenaug.common.monitor.sinks`, :mod:`scenaug.common.monitor.view` and
:mod:`scenaug.common.monitor.blueprint` are the only code that imports ``rerun``.

Call sequence (an actor)::

    mon = Monitor.open(cfg.monitor, run_id, run_dir, role="actor", ident="3")
    mon.log_map(spec.name, spec.obstacles, bounds=spec.bounds,      # a maps.MapSpec; static, sent once
                tasks={t.name: (t.start_xy, t.goal_xy) for t in spec.tasks})
    ...
    mon.scalars({"throughput/env_steps_per_s": 812.0}, env_step=t, learner_step=policy_version)
    mon.episode(outcome="reached", episode_return=9.1, length=57, rho=2.3)
    if mon.world_view_due(t):
        mon.world_view(map_name="env1", pose=(x, y, yaw), trajectory=xy, goal=g,
                       angles=beam_angles, ranges=raw, imagined_ranges=pooled * rho, rho=rho)
    mon.close()                     # flush; idempotent

The launcher (or the serial trainer) calls :func:`merge_recordings` when a
``save`` run ends. The learner sends the layout with
:func:`scenaug.common.monitor.blueprint.send_blueprint`. Periodic metrics can also go
through :class:`scenaug.common.monitor.console.RerunMetrics`, a ``MetricsSink``.

Sinks (``--rerun``: off, save, spawn, connect, serve) and the fallback to ``save``
are described in :mod:`scenaug.common.monitor.sinks`.

Timelines: ``learner_step`` (the learner's update count; actors pass the
version of the weights they act with, so every plot shares it), ``env_step``
(an actor's own step count), ``wall_time`` (on every row).

Entity paths (``<a>`` = actor id, ``<m>`` = map, ``<t>`` = task)::

    learner/loss/{q,v,policy}  learner/alpha  learner/q_mean  learner/policy_entropy
    learner/throughput/{updates_per_s,ingested_per_s}
    learner/replay/size  learner/utd/{actual,target}  learner/limiter/blocked_s
    learner/policy_lag                      (BarChart: count per lag in versions)
    learner/broadcast_latency_ms  learner/rejected/<reason>
    actors/<a>/throughput/env_steps_per_s   actors/<a>/health/{policy_version,queue_depth,blocked_s}
    actors/<a>/episode/{return,length,rho,success_rate}
    actors/<a>/episode/outcome/{reached,collided,timeout}   (1 on the episode's end row)
    actors/<a>/world/{map,trajectory,robot,heading,goal,scan,pedestrians}   (world frame)
    actors/<a>/imagined/{robot,goal,scan,rays}              (robot frame, as the policy sees it)
    evaluator/score/<t>  evaluator/score/mean  evaluator/{success,collision}/<t>
    maps/<m>/{obstacles,bounds}  maps/<m>/tasks/{starts,goals}   (static)
    maps/<m>/eval/<t>                       (latest eval trajectory, on learner_step; <t> without "<m>/")
    <root>/log                              (TextLog; root = learner, actors/<a>, evaluator)

The ``learner/*`` names and ``actors/<a>/{throughput,health}/*`` are a contract
for what the processes pass to :meth:`Monitor.scalars` (the keys without the
root); the helper methods write everything else.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import rerun as rr
from scenaug.common.config import MonitorConfig
from scenaug.common.wire.vocabulary import Outcome, Role
from scenaug.common.monitor.sinks import (
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    SERVING_ROLES,
    MonitorError,
    SinkChoice,
    attach_sink,
    merge_recordings,
    probe_grpc_url,
)
from scenaug.common.monitor.view import (
    GOAL_RGBA,
    ROBOT_RGBA,
    WALL_RGBA,
    WorldView,
    WorldViewPainter,
)

__all__ = [
    "APP_ID",
    "DEFAULT_GRPC_PORT",
    "DEFAULT_WEB_PORT",
    "Monitor",
    "WorldView",
    "MonitorError",
    "SinkChoice",
    "merge_recordings",
    "probe_grpc_url",
]

APP_ID = "scenaug"
Scope = Literal["learner", "actor", "evaluator"]
"""The subtree a process logs under (the serial trainer logs as both learner and actor)."""
Points2D = npt.NDArray[np.float32]  # (N, 2)
WORLD_VIEW_MIN_PERIOD_S = 0.25
"""The live world view is drawn at most 4 times a second, however fast the actor steps."""
EPISODE_BATCH_S = 1.0
"""Episodes that end closer together than this are sent together (one column per path)."""

_ROLE_SCOPE: dict[str, Scope] = {"learner": "learner", "trainer": "learner", "actor": "actor", "evaluator": "evaluator"}
_LEVELS = {"debug": "DEBUG", "info": "INFO", "warning": "WARN", "warn": "WARN", "error": "ERROR"}


class Monitor:
    """One process's handle on the run's rerun recording; see the module docstring for paths.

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
    ) -> None:
        self._rec = rec
        self.sink = sink
        self.role = role
        self.ident = ident
        self._every = world_view_every_steps
        self._view_period_s = world_view_min_period_s
        self._next_view_step = 0
        self._next_view_s = -math.inf
        self._logged_maps: set[str] = set()
        self.layout_actors: list[str] = []
        """The actors the viewer layout last sent shows (see blueprint.show_fleet)."""
        self._learner_step: int | None = None
        self._env_step: int | None = None
        self._outcomes: deque[bool] = deque(maxlen=success_window)
        # (values, learner_step, env_step, wall time, scope) of episodes not yet sent
        self._episode_rows: list[tuple[dict[str, float], int | None, int | None, float, Scope]] = []
        self._episodes_sent_s = -math.inf
        self._map_strips: dict[str, list[Points2D]] = {}
        self._painter = WorldViewPainter()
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
        return cls(
            rec,
            sink,
            role=role,
            ident=str(ident),
            world_view_every_steps=cfg.world_view_every_steps,
            world_view_min_period_s=world_view_min_period_s,
        )

    # --- clocks -----------------------------------------------------------------------------
    @property
    def enabled(self) -> bool:
        """False when the sink is ``off`` or the monitor is closed: callers may skip work."""
        return self._rec is not None and not self._closed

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
        if learner_step is not None:
            self._learner_step = int(learner_step)
        if env_step is not None:
            self._env_step = int(env_step)
        rec.reset_time()
        rec.set_time("wall_time", timestamp=time.time())
        if self._learner_step is not None:
            rec.set_time("learner_step", sequence=self._learner_step)
        if self._env_step is not None:
            rec.set_time("env_step", sequence=self._env_step)
        return rec

    def root(self, scope: Scope | None = None) -> str:
        """The entity root of this process, or of ``scope`` (the serial trainer logs all three)."""
        scope = scope or _ROLE_SCOPE[self.role]
        return f"actors/{self.ident}" if scope == "actor" else scope

    # --- plots ------------------------------------------------------------------------------
    def scalars(
        self,
        values: Mapping[str, float],
        *,
        learner_step: int | None = None,
        env_step: int | None = None,
        scope: Scope | None = None,
    ) -> None:
        """Log each value as one point at ``<root>/<key>``; keys are slash paths like ``loss/q``.

        Also sends the episodes :meth:`episode` holds back, so that an actor's
        once-a-second stats bound their delay.
        """
        if self._episode_rows:
            self._send_episodes()
        rec = self._stamp(learner_step, env_step)
        if rec is None:
            return
        root = self.root(scope)
        for key, value in values.items():
            rec.log(f"{root}/{key}", rr.Scalars(float(value)))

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
        """Log one finished episode, and the success rate over the last ``success_window`` episodes.

        Episodes are stamped now but sent in batches, at most one batch per
        ``EPISODE_BATCH_S`` (and by the next :meth:`scalars` or :meth:`close`):
        with short episodes, six ``log`` calls each were most of an actor's
        logging cost, and a column per path costs about as much as one of them.
        """
        if not self.enabled:
            return
        self._outcomes.append(outcome == "reached")
        if learner_step is not None:  # sticky, as in _stamp
            self._learner_step = int(learner_step)
        if env_step is not None:
            self._env_step = int(env_step)
        values = {
            "episode/return": float(episode_return),
            "episode/length": float(length),
            "episode/rho": float(rho),
            "episode/success_rate": sum(self._outcomes) / len(self._outcomes),
            f"episode/outcome/{outcome}": 1.0,
        }
        row = (values, self._learner_step, self._env_step, time.time(), scope or "actor")
        self._episode_rows.append(row)
        if time.monotonic() - self._episodes_sent_s >= EPISODE_BATCH_S:
            self._send_episodes()

    def _send_episodes(self) -> None:
        """Send the held-back episodes: per entity path, one column with its time columns."""
        rows, self._episode_rows = self._episode_rows, []
        self._episodes_sent_s = time.monotonic()
        rec = self._rec
        if rec is None or self._closed or not rows:
            return
        series: dict[tuple[str, bool, bool], list[tuple[int | None, int | None, float, float]]] = {}
        for values, learner_step, env_step, wall_s, scope in rows:
            root = self.root(scope)
            clocks = (learner_step is not None, env_step is not None)
            for key, value in values.items():
                series.setdefault((f"{root}/{key}", *clocks), []).append((learner_step, env_step, wall_s, value))
        for (path, has_learner, has_env), points in series.items():
            indexes = [rr.TimeColumn("wall_time", timestamp=[p[2] for p in points])]
            if has_learner:
                indexes.append(rr.TimeColumn("learner_step", sequence=[int(p[0]) for p in points]))  # type: ignore[arg-type]
            if has_env:
                indexes.append(rr.TimeColumn("env_step", sequence=[int(p[1]) for p in points]))  # type: ignore[arg-type]
            rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=[p[3] for p in points]))

    def histogram(
        self,
        name: str,
        counts: npt.ArrayLike,
        *,
        learner_step: int | None = None,
        env_step: int | None = None,
        scope: Scope | None = None,
    ) -> None:
        """Log ``counts`` (bin i = value i, e.g. ``np.bincount(policy_lags)``) as a bar chart."""
        rec = self._stamp(learner_step, env_step)
        if rec is None:
            return
        rec.log(f"{self.root(scope)}/{name}", rr.BarChart(np.asarray(counts, dtype=np.float64)))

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
        strips = [np.asarray(o, dtype=np.float32).reshape(-1, 2) for o in obstacles]
        if closed:
            strips = [np.vstack([s, s[:1]]) if len(s) > 2 else s for s in strips]
        self._map_strips[map_name] = strips
        rec = self._rec
        if rec is None or self._closed or map_name in self._logged_maps:
            return  # static data: once per process is enough (the evaluator calls this every eval)
        self._logged_maps.add(map_name)
        base = f"maps/{map_name}"
        rec.log(f"{base}/obstacles", rr.LineStrips2D(strips, colors=WALL_RGBA, radii=0.03), static=True)
        if bounds is not None:
            x0, y0, x1, y1 = bounds
            rec.log(f"{base}/bounds", rr.Boxes2D(mins=[x0, y0], sizes=[x1 - x0, y1 - y0], colors=WALL_RGBA), static=True)
        if tasks:
            names = list(tasks)
            starts = [np.asarray(tasks[n][0], dtype=np.float32)[:2] for n in names]
            goals = [np.asarray(tasks[n][1], dtype=np.float32)[:2] for n in names]
            rec.log(f"{base}/tasks/starts", rr.Points2D(starts, labels=names, colors=ROBOT_RGBA, radii=0.12), static=True)
            rec.log(f"{base}/tasks/goals", rr.Points2D(goals, labels=names, colors=GOAL_RGBA, radii=0.12), static=True)

    def eval_result(
        self,
        learner_step: int,
        per_task_scores: Mapping[str, float],
        mean: float,
        trajectories: Mapping[str, tuple[str, npt.ArrayLike]] | None = None,
        *,
        success: Mapping[str, float] | None = None,
        collision: Mapping[str, float] | None = None,
    ) -> None:
        """Log one evaluation: a score line per task plus the mean, and each task's trajectory on its map.

        :param trajectories: ``{task: (map_name, (N, 2) xy)}``, drawn at ``maps/<map>/eval/<task>``
            (a task key that starts with ``<map>/``, like ``env1/task1``, loses that prefix there).
        :param success: optional per-task success rates; ``collision`` likewise.
        """
        values = {f"score/{t}": s for t, s in per_task_scores.items()} | {"score/mean": mean}
        values |= {f"success/{t}": s for t, s in (success or {}).items()}
        values |= {f"collision/{t}": s for t, s in (collision or {}).items()}
        self.scalars(values, learner_step=learner_step, scope="evaluator")
        rec = self._rec
        if rec is None or self._closed:
            return
        for task, (map_name, xy) in (trajectories or {}).items():
            strip = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
            name = task.removeprefix(f"{map_name}/")
            rec.log(f"maps/{map_name}/eval/{name}", rr.LineStrips2D([strip], labels=[task], radii=0.04))

    # --- the live actor view ----------------------------------------------------------------------
    def world_view_due(self, env_step: int) -> bool:
        """True when a world view should be drawn now; the next one becomes due then.

        Due once ``world_view_every_steps`` env steps have passed since the last
        view (a threshold, so an actor whose count grows by K worlds per step
        keeps the rate) and at least ``world_view_min_period_s`` later: a fast
        actor must not spend its time drawing (a view costs about 0.6 ms of
        CPU plus rerun's encoding, so 4 per second stay well under 1% of a
        core), and a person watching needs no more. Cheap when not due.
        """
        if env_step < self._next_view_step or not self.enabled:
            return False
        now = time.monotonic()
        if now < self._next_view_s:
            return False
        self._next_view_step = env_step + self._every
        self._next_view_s = now + self._view_period_s
        return True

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
        if self._episode_rows:
            self._send_episodes()
        self._closed = True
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
