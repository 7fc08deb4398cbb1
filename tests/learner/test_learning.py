"""The update learns: a point reaches random goals in a tiny 2-D task.

The task, written here so the learner is tested without the pymunk world: a
point starts at the origin of a 2-D plane, the goal is drawn uniformly in an
annulus (radius 0.3 to 1.0), and the action a ∈ [-1, 1]² moves the point by
STEP · a. The observation uses a tiny layout (no LiDAR sectors): [d_goal,
φ_goal, 0, 0] with φ the goal's bearing. Reward: 5 · (d_t - d_{t+1}), +10 on
reaching (d < TOL, terminal); a timeout at MAX_STEPS truncates (done = 0).
Training follows the serial loop: ratio schedule, one update per step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
import time

import numpy as np
import pytest
import torch

from scenaug.common.algorithms.interface import make_agent
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig, SACConfig, ScheduleConfig, load_config
from scenaug.learner.algorithm import make_algorithm, train_on
from scenaug.learner.replay.uniform import ReplayBuffer
from scenaug.common.algorithms.sac.learning import DelayedSAC
from scenaug.learner.schedule import UpdateSchedule

STEP, TOL, MAX_STEPS = 0.15, 0.1, 25
LAYOUT = ObsLayout(pooled_beams=0, range_max=1.0, goal_dist_max=2.0, v_max=1.0, w_max=1.0)


class PointGoal:
    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self) -> np.ndarray:
        r, th = self.rng.uniform(0.3, 1.0), self.rng.uniform(-math.pi, math.pi)
        self.goal = np.array([r * math.cos(th), r * math.sin(th)])
        self.pos = np.zeros(2)
        self.t = 0
        return self._obs()

    def _obs(self) -> np.ndarray:
        rel = self.goal - self.pos
        return np.array([np.hypot(*rel), math.atan2(rel[1], rel[0]), 0.0, 0.0], np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        d0 = np.hypot(*(self.goal - self.pos))
        self.pos = self.pos + STEP * np.clip(action, -1, 1)
        self.t += 1
        d1 = np.hypot(*(self.goal - self.pos))
        reached = d1 < TOL
        reward = 5.0 * (d0 - d1) + (10.0 if reached else 0.0)
        return self._obs(), float(reward), bool(reached), self.t >= MAX_STEPS


def _success_rate(act: Callable[[np.ndarray], np.ndarray], episodes: int, seed: int) -> float:
    """Share of ``episodes`` fresh goals that ``act`` (a deterministic policy) reaches."""
    env, wins = PointGoal(seed), 0
    for _ in range(episodes):
        obs, done, timeout = env.reset(), False, False
        while not (done or timeout):
            obs, _, done, timeout = env.step(act(obs))
        wins += done
    return wins / episodes


@pytest.mark.slow
def test_delayed_sac_learns_point_goal() -> None:
    torch.set_num_threads(1)
    start = time.perf_counter()
    learner = DelayedSAC(LAYOUT, NetworkConfig(hidden_units=64), SACConfig(lr=1e-3, alpha=0.01), seed=0)
    replay = ReplayBuffer(LAYOUT.dim, 2, 20_000, seed=0)
    sched = UpdateSchedule(ScheduleConfig(mode="ratio", updates_per_step=1.0), min_replay=200)
    env, rng = PointGoal(1), np.random.default_rng(2)
    before = _success_rate(lambda obs: learner.act(obs, deterministic=True), 50, seed=100)
    obs = env.reset()
    for step in range(3000):
        action = rng.uniform(-1, 1, 2) if len(replay) < 200 else learner.act(obs)
        nxt, reward, done, timeout = env.step(action)
        replay.add(obs, action, reward, nxt, done)  # a timeout stores done = 0
        obs = env.reset() if (done or timeout) else nxt
        for _ in range(sched.on_step(len(replay))):
            learner.update(replay.sample(100))
    after = _success_rate(lambda obs: learner.act(obs, deterministic=True), 100, seed=200)
    elapsed = time.perf_counter() - start
    assert before < 0.5
    assert after >= 0.9, f"success {after:.2f} after {learner.updates} updates ({elapsed:.0f} s)"


@pytest.mark.slow
def test_sac_v2_learns_point_goal() -> None:
    """SAC-v2 through the protocol and its agent reaches ≥ 90% of random goals
    after 3,000 steps (the delayed-SAC test of test_learning.py, same task)."""
    torch.set_num_threads(1)
    cfg = load_config(None, ["algorithm.name=sac_v2", "sac.policy_delay=1", "sac.lr=1e-3", "sac.alpha=0.01", "network.hidden_units=64"])
    algo = make_algorithm(cfg, LAYOUT, seed=0)
    agent = make_agent(cfg, LAYOUT, seed=1)
    replay = ReplayBuffer(LAYOUT.dim, 2, 20_000, seed=0)
    env, rng = PointGoal(1), np.random.default_rng(2)

    def success_rate(episodes: int, seed: int) -> float:
        agent.load_weights(algo.policy_weights())
        return _success_rate(lambda obs: agent.act(obs, deterministic=True), episodes, seed)

    before = success_rate(50, seed=100)
    obs = env.reset()
    for _ in range(3000):
        if len(replay) < 200:
            action = rng.uniform(-1, 1, 2)
        else:
            agent.load_weights(algo.policy_weights())
            action = agent.decide(obs[None], warmup=False).action[0]
        nxt, reward, done, timeout = env.step(action)
        replay.add(obs, action, reward, nxt, done)
        obs = env.reset() if (done or timeout) else nxt
        if len(replay) >= 200:
            train_on(algo, replay, 100)
    after = success_rate(100, seed=200)
    assert before < 0.5
    assert after >= 0.9, f"success {after:.2f} after {algo.updates} updates"
