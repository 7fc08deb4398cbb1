"""The PID guide in an empty room: it reaches the goal from any start pose.

tests/actors/world/test_env.py drives the guide on one fixed env4 task and checks
that it is batched; here hypothesis draws the start pose and the goal in an
empty 8 x 8 m room (a map file written to tmp), so the property covers every
heading, every side the goal may lie on, and short and long distances.

A goal straight behind is included: the authors' law stalls there (v clips to
0 and K_y * d * sin(pi) = 0), so the guide turns at full rate when the goal is
behind; a dedicated test pins the exact-behind case.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from scenaug.actors.world.env import NavEnv
from scenaug.common.algorithms.pid import pid_action
from scenaug.common.config.sections import WarmupConfig
from scenaug.common.maps.spec import Task

ROOM = 8.0
MARGIN = 0.7
"""Start and goal keep this far from the walls. The guide does not avoid
obstacles, and its path swings up to about 0.4 m outside the start-goal box
(worst for a goal abeam at about 1 m); add the 0.2 m robot radius. At 0.6 m
hypothesis finds a start 0.6 m from a wall, facing it, goal 1 m to the side."""


@pytest.fixture(scope="module")
def empty_env(tmp_path_factory: pytest.TempPathFactory) -> NavEnv:
    path: Path = tmp_path_factory.mktemp("maps") / "empty.json"
    path.write_text(json.dumps({"name": "empty", "bounds": [0, 0, ROOM, ROOM], "obstacles": [], "tasks": []}))
    env = NavEnv(map=str(path))
    assert env.map_spec.obstacles == ()
    return env


def drive(env: NavEnv, start: tuple[float, float], yaw: float, goal: tuple[float, float]) -> dict[str, object]:
    """One training-length episode (200 steps) driven by the guide; the last info."""
    obs, info = env.reset(seed=0, options={"task": Task("t", start, yaw, goal), "rho": 1.0})
    cfg = WarmupConfig()
    while True:
        obs, _, terminated, truncated, info = env.step(pid_action(obs, env.layout, cfg))
        if terminated or truncated:
            return info


coord = st.floats(MARGIN, ROOM - MARGIN, allow_nan=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sx=coord, sy=coord, yaw=st.floats(-math.pi, math.pi), gx=coord, gy=coord)
def test_pid_reaches_goal_in_empty_room(
    empty_env: NavEnv, sx: float, sy: float, yaw: float, gx: float, gy: float
) -> None:
    dx, dy = gx - sx, gy - sy
    assume(math.hypot(dx, dy) > 0.25)  # not already inside the 0.2 m goal tolerance
    info = drive(empty_env, (sx, sy), yaw, (gx, gy))
    assert info["outcome"] == "reached", info
    assert float(info["goal_dist_real"]) < empty_env.env_cfg.goal_tolerance_m


def test_pid_turns_round_for_a_goal_behind(empty_env: NavEnv) -> None:
    """Off the exact axis the guide does turn round (slowly for near goals)."""
    for dist in (0.5, 1.0, 3.0):
        info = drive(empty_env, (4.0, 4.0), 0.0, (4.0 - dist * math.cos(0.05), 4.0 + dist * math.sin(0.05)))
        assert info["outcome"] == "reached", (dist, info)


def test_pid_goal_straight_behind(empty_env: NavEnv) -> None:
    info = drive(empty_env, (4.0, 4.0), 0.0, (3.0, 4.0))
    assert info["outcome"] == "reached", info


def test_pid_action_is_in_range_and_points_at_the_goal() -> None:
    env = NavEnv(map="env4")
    layout, cfg = env.layout, WarmupConfig()
    rng = np.random.default_rng(3)
    obs = np.zeros((200, layout.dim), np.float32)
    obs[:, layout.goal_dist] = rng.uniform(0.0, 10.0, 200)
    obs[:, layout.goal_angle] = rng.uniform(-math.pi, math.pi, 200)
    act = pid_action(obs, layout, cfg)
    assert act.dtype == np.float32 and np.all(np.abs(act) <= 1.0)
    phi = obs[:, layout.goal_angle]
    # Turns toward the goal's side; drives forward only when the goal is ahead.
    turning = np.abs(np.sin(phi)) * obs[:, layout.goal_dist] > 1e-3
    assert np.all(np.sign(act[turning, 1]) == np.sign(np.sin(phi[turning])))
    assert np.all(np.abs(act[np.cos(phi) < 0, 1]) == 1.0)  # behind: full turn
    assert np.all(act[np.cos(phi) <= 0, 0] == -1.0)
    assert np.all(act[(np.cos(phi) > 0.1) & (obs[:, layout.goal_dist] > 0.1), 0] > -1.0)


def test_the_authors_plain_law_stalls_with_the_goal_straight_behind() -> None:
    """``warmup.pid_turn_behind=false`` restores the authors' law, with the stall it has."""
    layout = NavEnv(map="env1").layout
    obs = np.zeros(layout.dim, np.float32)
    obs[layout.goal_dist], obs[layout.goal_angle] = 2.0, math.pi  # straight behind
    plain = pid_action(obs, layout, WarmupConfig(pid_turn_behind=False))
    ours = pid_action(obs, layout, WarmupConfig())
    assert plain[0] == -1.0 and abs(plain[1]) < 1e-6  # no forward speed, no turn: stuck
    assert ours[0] == -1.0 and abs(ours[1]) == 1.0
