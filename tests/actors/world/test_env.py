"""NavEnv: gymnasium API, registration, seeding, termination semantics, bad input."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import scenaug.actors  # noqa: F401 - registers scenaug/Nav-v0
from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.world.env import NavEnv
from scenaug.common.algorithms.pid import pid_action
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import AugmentConfig, EnvConfig, WarmupConfig
from scenaug.common.errors import ActionError, MapError
from scenaug.common.maps.catalog import eval_tasks
from scenaug.common.maps.spec import Task
from scenaug.common.seeding import derive_seed

FULL = np.array([1.0, 0.0], dtype=np.float32)
STOP = np.array([-1.0, 0.0], dtype=np.float32)


@pytest.mark.parametrize("augment", [False, True])
def test_passes_gymnasium_env_checker(augment: bool) -> None:
    env = gymnasium.make("scenaug/Nav-v0", map="env1", reward="sparse", augment=augment)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (34,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    for key in ("rho", "outcome", "goal_dist_real", "goal_dist_imagined", "steps"):
        assert key in info


def test_make_without_import_and_no_torch() -> None:
    code = (
        "import gymnasium, sys\n"
        "env = gymnasium.make('scenaug.actors:scenaug/Nav-v0', map='env2', reward='dense', augment=True)\n"
        "env.reset(seed=1); env.step(env.action_space.sample())\n"
        "assert 'torch' not in sys.modules, 'torch imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def rollout(env: NavEnv, seed: int, n: int = 80) -> list[tuple]:
    rng = np.random.default_rng(99)
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), info["rho"])]
    for _ in range(n):
        obs, r, te, tr, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out.append((obs.copy(), r, te, tr, info["outcome"]))
        if te or tr:
            obs, info = env.reset()
            out.append((obs.copy(), info["rho"]))
    return out


def test_seeding_is_deterministic() -> None:
    a = NavEnv(map="env1", augment=True)
    b = NavEnv(map="env1", augment=True)
    ra, rb = rollout(a, 7), rollout(b, 7)
    assert len(ra) == len(rb)
    for x, y in zip(ra, rb):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]
    rc = rollout(NavEnv(map="env1", augment=True), 8)
    assert not np.array_equal(ra[0][0], rc[0][0])


def test_rho_is_sampled_per_episode_from_the_seed() -> None:
    env = NavEnv(map="env1", augment_cfg=AugmentConfig(enabled=True, probability=1.0, max_scale=3.0))
    rhos = [env.reset(seed=s)[1]["rho"] for s in range(30)]
    assert all(1.0 <= r <= 3.0 for r in rhos) and len(set(rhos)) == 30
    assert env.reset(seed=4)[1]["rho"] == rhos[4]
    assert NavEnv(map="env1", augment=False).reset(seed=4)[1]["rho"] == 1.0


def task_ahead(dist: float) -> Task:
    return Task("near", (1.0, 0.55), 0.0, (1.0 + dist, 0.55))


def test_reaching_terminates_with_reward() -> None:
    env = NavEnv(map="env1", reward="sparse")
    env.reset(seed=0, options={"task": task_ahead(0.25)})
    obs, r, te, tr, info = env.step(FULL)  # 0.1 m: imagined distance 0.15 < 0.2
    assert (te, tr, info["outcome"], r) == (True, False, "reached", 10.0)
    assert info["is_success"]


def test_reach_uses_imagined_distance() -> None:
    env = NavEnv(map="env1", augment=True)
    _, info = env.reset(seed=0, options={"task": task_ahead(0.325), "rho": 2.0})
    assert info["goal_dist_imagined"] == pytest.approx(0.65)
    for _ in range(4):  # 0.05 m real per step at rho = 2
        _, _, te, _, info = env.step(FULL)
    assert not te and info["goal_dist_imagined"] == pytest.approx(0.25)
    _, r, te, _, info = env.step(FULL)
    assert te and info["outcome"] == "reached" and info["goal_dist_real"] == pytest.approx(0.075)


def test_collision_terminates_with_crash_reward() -> None:
    env = NavEnv(map="env1", reward="dense")
    # Heading straight into the bottom wall from 0.5 m.
    env.reset(seed=0, options={"task": Task("wall", (6.0, 0.5), -math.pi / 2, (7.0, 7.0))})
    for _ in range(10):
        obs, r, te, tr, info = env.step(FULL)
        if te:
            break
    assert (te, tr, info["outcome"], r) == (True, False, "collided", -10.0)
    assert env.pose[1] == pytest.approx(0.2, abs=1e-8)  # stopped at contact
    assert env.last_scan.shape == (1080,) and env.last_scan.min() == pytest.approx(0.2, abs=1e-6)
    with pytest.raises(RuntimeError):
        env.step(FULL)


def test_timeout_is_a_truncation_and_cap_scales_with_rho() -> None:
    cfg = EnvConfig(max_steps=3)
    env = NavEnv(cfg, augment=True)
    _, info = env.reset(seed=0, options={"rho": 2.0})
    assert info["max_steps"] == 6
    for i in range(6):
        _, r, te, tr, info = env.step(STOP)
    assert (te, tr, info["outcome"], r, info["steps"]) == (False, True, "timeout", 0.0, 6)
    fixed = NavEnv(EnvConfig(max_steps=3, scale_max_steps_with_rho=False), augment=True)
    assert fixed.reset(seed=0, options={"rho": 2.0})[1]["max_steps"] == 3


def test_evaluation_mode_uses_rho_one_and_t_max() -> None:
    env = NavEnv(map="env1", augment=True, evaluation=True)
    name, task = eval_tasks()[0]
    _, info = env.reset(seed=0, options={"task": task})
    assert info["rho"] == 1.0 and info["max_steps"] == 800 and info["task"] == task.name
    assert env.pose == (*task.start_xy, task.start_yaw)
    train = NavEnv(map="env1", augment=True)
    assert train.reset(seed=0, options={"evaluation": True})[1]["max_steps"] == 800


def test_dense_reward_is_progress_on_imagined_distance() -> None:
    env = NavEnv(map="env1", reward="dense", augment=True)
    _, info = env.reset(seed=0, options={"task": task_ahead(3.0), "rho": 1.5})
    d0 = info["goal_dist_imagined"]
    _, r, _, _, info = env.step(FULL)
    assert r == pytest.approx(2.0 * (d0 - info["goal_dist_imagined"]))
    assert r == pytest.approx(2.0 * 0.1)  # imagined progress is v_max * dt at any rho


@pytest.mark.parametrize(
    "bad", [[np.nan, 0.0], [0.0, np.inf], [1.5, 0.0], [0.0, -1.01], [0.0], [[0.0, 0.0]], "go"]
)
def test_bad_actions_raise_action_error(bad: object) -> None:
    env = NavEnv(map="env1")
    env.reset(seed=0)
    with pytest.raises(ActionError):
        env.step(bad)  # type: ignore[arg-type]


def test_unknown_map_lists_known_ones() -> None:
    with pytest.raises(MapError, match="env1, env2, env3, env4"):
        NavEnv(map="nowhere")


def test_pid_guide_reaches_goals_and_is_batched() -> None:
    env = NavEnv(map="env4")
    layout, cfg = env.layout, WarmupConfig()
    obs, _ = env.reset(seed=0, options={"task": Task("open", (1.5, 1.5), 0.0, (1.5, 6.0))})
    for _ in range(200):
        obs, _, te, tr, info = env.step(pid_action(obs, layout, cfg))
        if te or tr:
            break
    assert info["outcome"] == "reached"
    batch = np.random.default_rng(0).uniform(-1, 1, (16, layout.dim)).astype(np.float32)
    batch[:, layout.goal_dist] = np.abs(batch[:, layout.goal_dist]) * 5
    batch[:, layout.goal_angle] *= math.pi
    many = pid_action(batch, layout, cfg)
    assert many.shape == (16, 2)
    for row, act in zip(batch, many):
        np.testing.assert_array_equal(pid_action(row, layout, cfg), act)
    behind = np.zeros(layout.dim, np.float32)
    behind[layout.goal_dist], behind[layout.goal_angle] = 3.0, math.pi * 0.9
    a = pid_action(behind, ObsLayout.from_env(EnvConfig()), cfg)
    assert a[0] == -1.0 and 0 < a[1] <= 1.0  # v clipped at 0, turning left


def test_batched_env_matches_single_envs_and_keeps_final_obs() -> None:
    k, seed = 3, 11
    batched = BatchedNavEnv(k, EnvConfig(max_steps=15), AugmentConfig(enabled=True), seed=seed)
    singles = [NavEnv(EnvConfig(max_steps=15), augment=True) for _ in range(k)]
    obs = batched.reset()
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=derive_seed(seed, i))[0])
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(40):
        acts = rng.uniform(-1, 1, (k, 2)).astype(np.float32)
        nxt, rew, te, tr, infos = batched.step(acts)
        for i, env in enumerate(singles):
            o, r, t1, t2, info = env.step(acts[i])
            np.testing.assert_array_equal(infos["final_obs"][i], o)
            assert (rew[i], te[i], tr[i], infos["outcome"][i]) == (r, t1, t2, info["outcome"])
            if t1 or t2:
                ended += 1
                o, _ = env.reset()
            np.testing.assert_array_equal(nxt[i], o)
    assert ended > 0
    with pytest.raises(ActionError, match="world 1"):
        batched.step(np.array([[0, 0], [np.nan, 0], [0, 0]]))
