"""The validation suite: deterministic, feasible, apart from the test tasks, and solvable.

Real maps and the real env throughout: the solvability check drives the PID
guide along a grid path to every task's goal in :class:`NavEnv`.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
import pytest

from scenaug.actors.world.env import NavEnv
from scenaug.common.algorithms.pid import pid_action
from scenaug.actors.evaluation.validation import Reachability, near_test_task, validation_tasks
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import AugmentConfig, Config, EnvConfig, ValidationConfig, WarmupConfig, load_config
from scenaug.common.errors import ConfigError, MapError
from scenaug.common.maps.catalog import eval_tasks, load_map
from scenaug.common.maps.spec import MapSpec, Task, parse_map

CFG = Config()
SUITE = validation_tasks(CFG.env, CFG.validation)


def test_sixteen_named_tasks_on_the_training_map() -> None:
    assert [m for m, _ in SUITE] == ["env1"] * 16
    assert [t.name for _, t in SUITE] == [f"val/{i:02d}" for i in range(16)]


def test_the_suite_is_deterministic_and_follows_validation_seed_only() -> None:
    from scenaug.actors.evaluation import validation

    validation._suite.cache_clear()  # a fresh draw, not the cached tuple
    assert validation_tasks(CFG.env, CFG.validation) == SUITE
    other_run = load_config("sac_saug", ["train.seed=7"])  # another run seed: the same suite
    assert validation_tasks(other_run.env, other_run.validation) == SUITE
    reseeded = validation_tasks(CFG.env, dataclasses.replace(CFG.validation, seed=1))
    assert all(a.start_xy != b.start_xy for (_, a), (_, b) in zip(reseeded, SUITE))


def test_sac_pret_is_validated_on_env1_the_map_it_is_trained_for() -> None:
    pret = load_config("sac_pret")
    assert pret.pretrain.map == "env4"
    assert validation_tasks(pret.env, pret.validation) == SUITE


def test_every_task_is_clear_within_bounds_and_connected() -> None:
    spec = load_map("env1")
    val = CFG.validation
    reach = Reachability(spec, CFG.env.robot_radius_m)
    for _, t in SUITE:
        gaps = spec.clearance(np.array([t.start_xy, t.goal_xy]))
        assert np.all(gaps > CFG.env.robot_radius_m + val.clearance_margin_m), (t.name, gaps)
        assert val.min_distance_m <= math.dist(t.start_xy, t.goal_xy) <= val.max_distance_m, t.name
        assert reach.connected(t.start_xy, t.goal_xy), t.name
        assert -math.pi <= t.start_yaw <= math.pi


def test_no_task_repeats_an_env1_test_task() -> None:
    tests = [t for m, t in eval_tasks() if m == "env1"]
    assert len(tests) == 2
    for _, v in SUITE:
        for t in tests:
            same = math.dist(v.start_xy, t.start_xy) < 0.5 and math.dist(v.goal_xy, t.goal_xy) < 0.5
            swapped = math.dist(v.start_xy, t.goal_xy) < 0.5 and math.dist(v.goal_xy, t.start_xy) < 0.5
            assert not (same or swapped), (v.name, t.name)


def test_near_test_task_catches_a_copy_either_way_round() -> None:
    spec = load_map("env1")
    test = spec.tasks[0]
    nudged = Task("val/x", (test.start_xy[0] + 0.3, test.start_xy[1]), 0.0, (test.goal_xy[0], test.goal_xy[1] - 0.3))
    reversed_ = Task("val/y", test.goal_xy, 0.0, test.start_xy)
    assert near_test_task(nudged, spec, 0.5) and near_test_task(reversed_, spec, 0.5)
    assert not near_test_task(nudged, spec, 0.2)
    half = Task("val/z", test.start_xy, 0.0, (4.0, 4.0))  # only the start in common: a different task
    assert not near_test_task(half, spec, 0.5)


def _walled_room() -> MapSpec:
    """8 x 8 m cut in two by a full-height wall at x = 4."""
    wall = {"type": "rect", "center": [4.0, 4.0], "size": [0.2, 8.0]}
    return parse_map({"name": "split", "bounds": [0, 0, 8, 8], "obstacles": [wall]}, "split.json")


def test_reachability_separates_walled_off_parts() -> None:
    reach = Reachability(_walled_room(), 0.2)
    assert reach.connected((1.0, 1.0), (3.0, 7.0))
    assert not reach.connected((1.0, 1.0), (7.0, 1.0))
    assert not reach.connected((4.0, 4.0), (4.0, 4.0))  # inside the wall: in no part


def test_bounds_the_map_cannot_hold_are_fitted_to_it_and_said(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level("INFO", logger="scenaug.actors.evaluation.validation"):
        tasks = validation_tasks(CFG.env, ValidationConfig(tasks=2, min_distance_m=11.0, max_distance_m=12.0))
    assert len(tasks) == 2  # env1's free part spans 10.7 m: drawn at least 3.7 m apart
    assert any("validation.min_distance_m=11" in r.getMessage() and "env1" in r.getMessage() for r in caplog.records)
    with pytest.raises(MapError, match=r"env1.*validation\.min_distance_m"):
        validation_tasks(CFG.env, ValidationConfig(tasks=2, min_distance_m=11.0, max_distance_m=12.0, clearance_margin_m=3.5))


@pytest.mark.parametrize(
    "override, key",
    [("validation.tasks=0", "validation.tasks"), ("validation.max_distance_m=1.0", "validation.max_distance_m"),
     ("validation.seed=-1", "validation.seed")],
)  # fmt: skip
def test_bad_validation_settings_name_the_key(override: str, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        load_config("sac_saug", [override])


# ---- solvable: the PID guide, steered along a grid path ------------------------------------------


def _grid_path(spec: MapSpec, start: tuple[float, float], goal: tuple[float, float], clear: float) -> np.ndarray:
    """Shortest 8-connected path (cell centres) through cells with clearance > ``clear``."""
    cell = 0.1
    xmin, ymin, xmax, ymax = spec.bounds
    nx, ny = int((xmax - xmin) / cell), int((ymax - ymin) / cell)
    centres = np.stack(np.meshgrid(xmin + (np.arange(nx) + 0.5) * cell, ymin + (np.arange(ny) + 0.5) * cell,
                                   indexing="ij"), axis=-1)  # fmt: skip
    free = (spec.clearance(centres.reshape(-1, 2)) > clear).reshape(nx, ny)

    def nearest_free(xy: tuple[float, float]) -> tuple[int, int]:
        d = np.where(free, np.hypot(centres[..., 0] - xy[0], centres[..., 1] - xy[1]), np.inf)
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        return int(i), int(j)

    src, dst = nearest_free(start), nearest_free(goal)
    parent: dict[tuple[int, int], tuple[int, int]] = {src: src}
    queue = deque([src])
    while queue and dst not in parent:
        i, j = queue.popleft()
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                n = (i + di, j + dj)
                if 0 <= n[0] < nx and 0 <= n[1] < ny and free[n] and n not in parent:
                    parent[n] = (i, j)
                    queue.append(n)
    assert dst in parent, "no grid path"
    cells = [dst]
    while cells[-1] != src:
        cells.append(parent[cells[-1]])
    return np.array([centres[c] for c in reversed(cells)] + [goal])


def _drive(env_cfg: EnvConfig, task: Task, lookahead_m: float = 0.3) -> str:
    """Run ``task`` in NavEnv with the PID guide aimed at a point ``lookahead_m`` along the path
    (a path 0.3 m wider than the robot each side: the guide's arcs cut corners)."""
    env = NavEnv(env_cfg, AugmentConfig(enabled=False), evaluation=True)
    obs, _ = env.reset(seed=0, options={"task": task, "rho": 1.0})
    path = _grid_path(env.map_spec, task.start_xy, task.goal_xy, env_cfg.robot_radius_m + 0.3)
    layout, guide = ObsLayout.from_env(env_cfg), WarmupConfig()
    while True:
        x, y, yaw = env.pose
        k = int(np.argmin(np.hypot(path[:, 0] - x, path[:, 1] - y)))
        ahead = np.cumsum(np.r_[0.0, np.hypot(*np.diff(path[k:], axis=0).T)])
        tx, ty = path[k + min(int(np.searchsorted(ahead, lookahead_m)), len(ahead) - 1)]
        steer = obs.copy()
        steer[layout.goal_dist] = math.hypot(tx - x, ty - y)
        steer[layout.goal_angle] = math.remainder(math.atan2(ty - y, tx - x) - yaw, math.tau)
        obs, _, terminated, truncated, info = env.step(pid_action(steer, layout, guide))
        if terminated or truncated:
            return str(info["outcome"])


@pytest.mark.slow
def test_the_pid_guide_along_a_grid_path_solves_most_of_the_suite() -> None:
    """Proves the tasks are sane: feasible for a controller that knows the way.
    (The straight-line guide alone reaches few of them: Env1's straight lines are blocked.)"""
    outcomes = [_drive(CFG.env, t) for _, t in SUITE]
    solved = outcomes.count("reached")
    assert solved >= 14, outcomes  # 16 of 16 today
