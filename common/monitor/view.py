"""The 2-D views in rerun: the maps, and the live actor view (the world as the
simulated robot sees it, beside the imagined world the policy sees, Eq. 10), so
users see what scenario augmentation does. Used by
:meth:`scenaug.common.monitor.recording.Monitor.log_map` and
:meth:`~scenaug.common.monitor.recording.Monitor.world_view`; kept apart from the
Monitor because drawing is geometry and styling, and the Monitor is clocks and names.

Colours and sizes go once as static data, and the map, goal and imagined robot
only when they change, so each view sends little more than positions.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import rerun as rr

REAL_RGBA = (230, 120, 40, 255)
IMAGINED_RGBA = (60, 140, 230, 255)
ROBOT_RGBA = (40, 170, 90, 255)
GOAL_RGBA = (220, 40, 40, 255)
WALL_RGBA = (200, 200, 200, 255)


@dataclass(frozen=True)
class WorldView:
    """One frame of the live actor view.

    :param pose: the simulated robot's (x, y, yaw) in the map.
    :param angles: beam angles in the robot frame (rad); ``ranges`` are the raw returns.
    :param imagined_ranges: what the policy is given, already scaled by ``rho``
        (e.g. the pooled sectors); their angles default to ``angles`` when the
        lengths match, else to sector centres spread over ``angles``' span.
    :param imagined_goal: (distance, angle) of the goal as the policy sees it (the
        observation's entries); defaults to the world goal stretched by ``rho``.
    :param robot_radius_m: the simulated robot's radius; the imagined one is ``rho`` times larger.
    """

    map_name: str
    pose: tuple[float, float, float]
    trajectory: npt.ArrayLike
    goal: npt.ArrayLike
    angles: npt.ArrayLike
    ranges: npt.ArrayLike
    imagined_ranges: npt.ArrayLike
    rho: float
    imagined_angles: npt.ArrayLike | None = None
    imagined_goal: tuple[float, float] | None = None
    robot_radius_m: float = 0.2
    pedestrians_xy: npt.ArrayLike | None = None


class WorldViewPainter:
    """When to draw one actor's view, and drawing it under ``<base>/world`` and ``<base>/imagined``."""

    def __init__(self, every_steps: int = 50, min_period_s: float = 0.25) -> None:
        self._every, self._period_s = every_steps, min_period_s
        self._next_step, self._next_s = 0, -math.inf
        self._static_done = False
        self._drawn_map: str | None = None
        self._drawn_goal_rho: tuple[float, float, float] | None = None

    def due(self, env_step: int) -> bool:
        """True when a view should be drawn now; the next one becomes due then.

        Due once ``every_steps`` env steps have passed since the last view (a
        threshold, so an actor whose count grows by K worlds per step keeps the
        rate) and at least ``min_period_s`` later: a fast actor must not spend
        its time drawing (a view costs about 0.6 ms of CPU plus rerun's
        encoding, so 4 per second stay well under 1% of a core), and a person
        watching needs no more. Cheap when not due.
        """
        if env_step < self._next_step:
            return False
        now = time.monotonic()
        if now < self._next_s:
            return False
        self._next_step, self._next_s = env_step + self._every, now + self._period_s
        return True

    def paint(
        self,
        rec: rr.RecordingStream,
        base: str,
        map_strips: list[npt.NDArray[np.float32]] | None,
        view: WorldView,
    ) -> None:
        """Draw ``view``; the styles, the map, the goal and the imagined robot only when they change."""
        map_name, pose, rho, goal = view.map_name, view.pose, view.rho, view.goal
        robot_radius_m = view.robot_radius_m
        if not self._static_done:
            self._log_styles(rec, base)
        if map_name != self._drawn_map and map_strips is not None:
            rec.log(f"{base}/world/map", rr.LineStrips2D(map_strips, colors=WALL_RGBA, radii=0.03))
            self._drawn_map = map_name
        x, y, yaw = (float(v) for v in pose)
        a = np.asarray(view.angles, dtype=np.float32)
        r = np.asarray(view.ranges, dtype=np.float32)
        c, s = np.cos(a + yaw), np.sin(a + yaw)
        rec.log(f"{base}/world/scan", rr.Points2D.from_fields(positions=np.column_stack([x + r * c, y + r * s])))
        rec.log(f"{base}/world/trajectory", rr.LineStrips2D.from_fields(strips=[np.asarray(view.trajectory, np.float32)]))
        rec.log(f"{base}/world/robot", rr.Points2D.from_fields(positions=[[x, y]], radii=[robot_radius_m]))
        rec.log(f"{base}/world/heading", rr.Arrows2D.from_fields(origins=[[x, y]], vectors=[[np.cos(yaw) * 0.4, np.sin(yaw) * 0.4]]))
        g = np.asarray(goal, dtype=np.float32)[:2]
        if self._drawn_goal_rho != (float(g[0]), float(g[1]), float(rho)):  # changes once per episode
            self._drawn_goal_rho = (float(g[0]), float(g[1]), float(rho))
            rec.log(f"{base}/world/goal", rr.Points2D.from_fields(positions=[g]))
            rec.log(f"{base}/imagined/robot", rr.Points2D.from_fields(positions=[[0.0, 0.0]], radii=[robot_radius_m * rho]))
        if view.pedestrians_xy is not None:
            rec.log(f"{base}/world/pedestrians", rr.Points2D(np.asarray(view.pedestrians_xy, np.float32).reshape(-1, 2), radii=0.2))

        ri = np.asarray(view.imagined_ranges, dtype=np.float32)
        if view.imagined_angles is not None:
            ai = np.asarray(view.imagined_angles, dtype=np.float32)
        elif len(ri) == len(a):
            ai = a
        else:  # sector centres, e.g. 30 pooled sectors over the 270 degree field of view
            edges = np.linspace(a[0], a[-1], len(ri) + 1, dtype=np.float32)
            ai = ((edges[:-1] + edges[1:]) / 2).astype(np.float32)
        hits = np.column_stack([ri * np.cos(ai), ri * np.sin(ai)])
        rec.log(f"{base}/imagined/scan", rr.Points2D.from_fields(positions=hits))
        rec.log(f"{base}/imagined/rays", rr.LineStrips2D.from_fields(strips=np.stack([np.zeros_like(hits), hits], axis=1)))
        if view.imagined_goal is not None:  # exactly what the policy was given (clipped at d_max)
            d_i, phi_i = float(view.imagined_goal[0]), float(view.imagined_goal[1])
            gx, gy = d_i * np.cos(phi_i), d_i * np.sin(phi_i)
        else:  # the goal in the robot frame, stretched by rho as in Eq. 10 (unclipped)
            dx, dy = g[0] - x, g[1] - y
            gx = rho * (np.cos(-yaw) * dx - np.sin(-yaw) * dy)
            gy = rho * (np.sin(-yaw) * dx + np.cos(-yaw) * dy)
        rec.log(f"{base}/imagined/goal", rr.Points2D.from_fields(positions=[[gx, gy]]))

    def _log_styles(self, rec: rr.RecordingStream, base: str) -> None:
        """Colours and sizes once, static, so each world view sends only positions."""
        rec.log(f"{base}/world/scan", rr.Points2D.from_fields(colors=[REAL_RGBA], radii=[0.03]), static=True)
        rec.log(f"{base}/world/trajectory", rr.LineStrips2D.from_fields(colors=[ROBOT_RGBA], radii=[0.03]), static=True)
        rec.log(f"{base}/world/robot", rr.Points2D.from_fields(colors=[ROBOT_RGBA]), static=True)
        rec.log(f"{base}/world/heading", rr.Arrows2D.from_fields(colors=[ROBOT_RGBA]), static=True)
        for frame in ("world", "imagined"):
            rec.log(f"{base}/{frame}/goal", rr.Points2D.from_fields(colors=[GOAL_RGBA], radii=[0.15]), static=True)
        rec.log(f"{base}/imagined/scan", rr.Points2D.from_fields(colors=[IMAGINED_RGBA], radii=[0.06]), static=True)
        rec.log(f"{base}/imagined/rays", rr.LineStrips2D.from_fields(colors=[(60, 140, 230, 90)], radii=[0.01]), static=True)
        rec.log(f"{base}/imagined/robot", rr.Points2D.from_fields(colors=[ROBOT_RGBA]), static=True)
        self._static_done = True



def paint_map(
    rec: rr.RecordingStream,
    map_name: str,
    strips: list[npt.NDArray[np.float32]],
    bounds: tuple[float, float, float, float] | None,
    tasks: Mapping[str, tuple[npt.ArrayLike, npt.ArrayLike]] | None,
) -> None:
    """A map at ``maps/<map>/``, static: outlines, the arena's box and the tasks' labelled starts and goals."""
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


def outline_strips(obstacles: Sequence[npt.ArrayLike], closed: bool = True) -> list[npt.NDArray[np.float32]]:
    """One (K, 2) float32 strip per obstacle outline; ``closed``: the last point joins the first."""
    strips = [np.asarray(o, dtype=np.float32).reshape(-1, 2) for o in obstacles]
    return [np.vstack([s, s[:1]]) if closed and len(s) > 2 else s for s in strips]


def paint_eval_trajectories(rec: rr.RecordingStream, trajectories: Mapping[str, tuple[str, npt.ArrayLike]]) -> None:
    """Each task's latest eval trajectory at ``maps/<map>/eval/<task>``, the task's ``<map>/`` prefix dropped."""
    for task, (map_name, xy) in trajectories.items():
        strip = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
        name = task.removeprefix(f"{map_name}/")
        rec.log(f"maps/{map_name}/eval/{name}", rr.LineStrips2D([strip], labels=[task], radii=0.04))
