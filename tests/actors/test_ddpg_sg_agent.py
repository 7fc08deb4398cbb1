"""DDPG_SG's acting side: the obstacle-avoidance guide in a real world, forced
switching on schedule, held switch decisions, noise, acting and weights.

The OA tests drive a real pymunk world (an empty 8 x 8 m room written to tmp);
the switch is steered through published weights, never patched.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.common.algorithms.ddpg_sg.acting import DDPGSGAgent, forced_probability, make_ddpg_sg_agent, oa_action
from scenaug.actors.world.env import NavEnv
from scenaug.common.algorithms.pid import pid_action
from scenaug.actors.rollout import Rollout
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, load_config
from scenaug.common.algorithms.ddpg_sg.networks import SWITCH_PREFIX, ddpg_weights
from scenaug.common.errors import WeightsError
from scenaug.common.maps.spec import Task
from scenaug.common.wire.vocabulary import Controller

ROOM = 8.0
CFG = load_config("ddpg_sg")
LAYOUT = ObsLayout.from_env(CFG.env)


@pytest.fixture(scope="module")
def room(tmp_path_factory: pytest.TempPathFactory) -> NavEnv:
    path: Path = tmp_path_factory.mktemp("maps") / "empty.json"
    path.write_text(json.dumps({"name": "empty", "bounds": [0, 0, ROOM, ROOM], "obstacles": [], "tasks": []}))
    return NavEnv(map=str(path))


def steered(agent: DDPGSGAgent, env_steps: int, logits: tuple[float, float, float] | None = None) -> None:
    """Publish the agent's own networks with ``env_steps`` and, optionally, a switch head
    whose bias fixes the logits (its weights zeroed: the same choice in every state)."""
    weights = ddpg_weights(agent.actor, agent.switch, env_steps)
    if logits is not None:
        weights[SWITCH_PREFIX + "head.weight"] = np.zeros_like(weights[SWITCH_PREFIX + "head.weight"])
        weights[SWITCH_PREFIX + "head.bias"] = np.asarray(logits, dtype=np.float32)
    agent.load_weights(weights)


@pytest.mark.parametrize("yaw, turn", [(0.5, +1.0), (-0.5, -1.0)])
def test_oa_turns_away_from_a_wall(room: NavEnv, yaw: float, turn: float) -> None:
    """1 m from the east wall, heading 0.5 rad to its left (right): the wall's nearest point
    lies to the right (left), so OA turns left (right) and the heading swings away from the wall."""
    obs, _ = room.reset(seed=0, options={"task": Task("wall", (ROOM - 1.0, 4.0), yaw, (1.0, 4.0)), "rho": 1.0})
    headings = [room.pose[2]]
    for _ in range(4):
        action = oa_action(obs, LAYOUT, CFG.ddpg.oa_threshold_m)
        assert np.sign(action[1]) == turn, action
        obs, _, terminated, _, info = room.step(action)
        assert not terminated, info["outcome"]
        headings.append(room.pose[2])
    swing = np.diff(np.unwrap(headings))
    assert (np.sign(swing) == turn).all() and abs(headings[-1] - headings[0]) > 0.4, headings


def test_oa_goes_straight_with_the_last_speed_when_nothing_is_near(room: NavEnv) -> None:
    obs, _ = room.reset(seed=0, options={"task": Task("open", (2.0, 4.0), 0.0, (6.0, 4.0)), "rho": 1.0})
    obs = obs.copy()
    obs[LAYOUT.v] = 0.3  # the robot moves at 0.3 m/s: OA keeps it
    action = oa_action(obs, LAYOUT, CFG.ddpg.oa_threshold_m)
    assert action[1] == 0.0 and math.isclose((action[0] + 1) / 2 * LAYOUT.v_max, 0.3, abs_tol=1e-6)


def test_oa_ignores_obstacles_behind_the_frontal_half() -> None:
    obs = np.full(LAYOUT.dim, LAYOUT.range_max, np.float32)
    obs[0] = obs[LAYOUT.pooled_beams - 1] = 0.3  # close on the far right and far left (outside ±67.5°)
    assert oa_action(obs, LAYOUT, 1.2)[1] == 0.0
    obs[LAYOUT.pooled_beams // 2 + 2] = 0.6  # now close ahead-left: turn right at Xie's rate
    want = -min(1.0, 1.2 - 0.6 / 1.2)
    assert math.isclose(float(oa_action(obs, LAYOUT, 1.2)[1]), want, rel_tol=1e-6)


def executed_guides(agent: DDPGSGAgent, k: int = 64, steps: int = 50, seed: int = 0) -> float:
    """Fraction of decisions executed by a guide (not the policy) over k worlds."""
    rng = np.random.default_rng(seed)
    agent.episodes_started(np.arange(k))
    guided = 0
    for _ in range(steps):
        obs = rng.uniform(LAYOUT.lower_limits(), LAYOUT.upper_limits(), (k, LAYOUT.dim)).astype(np.float32)
        guided += int((agent.decide(obs, warmup=False).controller != int(Controller.POLICY)).sum())
    return guided / (k * steps)


@pytest.mark.parametrize(
    "env_steps, expected, tol",
    [(0, 1.0, 0.0), (69_999, 1.0, 0.0), (72_500, 0.75, 0.03), (75_000, 0.5, 0.03), (80_000, 0.0, 0.0),
     (200_000, 0.0, 0.0)],
)  # fmt: skip
def test_forced_switching_decays_on_schedule(env_steps: int, expected: float, tol: float) -> None:
    """A switch that never picks the policy: what runs is a guide exactly with probability
    1 before 70k steps, falling linearly to 0 at 80k, and never after."""
    agent = make_ddpg_sg_agent(CFG, LAYOUT, seed=3)
    steered(agent, env_steps, logits=(-50.0, 0.0, 0.0))
    assert forced_probability(env_steps, CFG.ddpg) == pytest.approx(expected, abs=1e-4)
    assert executed_guides(agent) == pytest.approx(expected, abs=tol)


def test_switch_choices_hold_for_five_steps_and_restart_with_an_episode() -> None:
    agent = make_ddpg_sg_agent(CFG, LAYOUT, seed=4)
    steered(agent, 0, logits=(0.0, 0.0, 0.0))  # uniform switch
    k, hold = 32, CFG.ddpg.switch_hold_steps
    agent.episodes_started(np.arange(k))
    obs = np.ones((k, LAYOUT.dim), np.float32)
    seen = np.stack([agent.decide(obs, warmup=False).controller for _ in range(4 * hold)])
    blocks = seen.reshape(4, hold, k)
    assert (blocks == blocks[:, :1]).all()  # constant within each hold window
    assert len(np.unique(blocks[:, 0])) == 3  # all three controllers drawn
    agent.episodes_started(np.array([0]))
    agent.decide(obs, warmup=False)  # world 0 decided afresh: its step counter restarted
    assert agent.step[0] == 1 and (agent.step[1:k] == 4 * hold + 1).all()


def test_guides_and_policy_act_as_chosen_and_noise_ends_on_schedule() -> None:
    agent = make_ddpg_sg_agent(CFG, LAYOUT, seed=5)
    obs = np.random.default_rng(0).uniform(LAYOUT.lower_limits(), LAYOUT.upper_limits(), (8, LAYOUT.dim))
    obs = obs.astype(np.float32)
    for who, want in (
        (Controller.PID, pid_action(obs, LAYOUT, CFG.warmup)),
        (Controller.OBSTACLE_AVOIDANCE, oa_action(obs, LAYOUT, CFG.ddpg.oa_threshold_m)),
    ):
        logits = tuple(0.0 if c is who else -50.0 for c in Controller)
        steered(agent, 0, logits=logits)  # T = 0: switching forced, OU noise on
        agent.episodes_started(np.arange(8))
        noisy = agent.decide(obs, warmup=False)
        assert (noisy.controller == int(who)).all() and not np.allclose(noisy.action, want)  # OU noise on
    steered(agent, CFG.ddpg.noise_end_steps, logits=(0.0, -50.0, -50.0))
    quiet = agent.decide(obs, warmup=False)
    assert (quiet.controller == int(Controller.POLICY)).all()
    np.testing.assert_array_equal(quiet.action, agent.actor.act(obs))  # past noise_end: μ(s) exactly
    np.testing.assert_array_equal(agent.act(obs, deterministic=True), agent.actor.act(obs))


def test_pid_and_oa_rows_equal_their_guides_once_noise_is_off() -> None:
    cfg = load_config("ddpg_sg", ["ddpg.noise_end_steps=0"])
    agent = make_ddpg_sg_agent(cfg, LAYOUT, seed=6)
    obs = np.random.default_rng(1).uniform(LAYOUT.lower_limits(), LAYOUT.upper_limits(), (16, LAYOUT.dim))
    obs = obs.astype(np.float32)
    steered(agent, 0, logits=(0.0, 0.0, 0.0))
    agent.episodes_started(np.arange(16))
    d = agent.decide(obs, warmup=False)
    guides = {
        Controller.POLICY: agent.actor.act(obs),
        Controller.PID: pid_action(obs, LAYOUT, cfg.warmup),
        Controller.OBSTACLE_AVOIDANCE: oa_action(obs, LAYOUT, cfg.ddpg.oa_threshold_m),
    }
    for who, want in guides.items():
        rows = d.controller == int(who)
        assert rows.any()
        np.testing.assert_allclose(d.action[rows], want[rows], atol=1e-6)


def test_same_seed_same_decisions_and_bad_weights_load_nothing() -> None:
    a, b = make_ddpg_sg_agent(CFG, LAYOUT, seed=7), make_ddpg_sg_agent(CFG, LAYOUT, seed=7)
    obs = np.ones((4, LAYOUT.dim), np.float32)
    for agent in (a, b):
        agent.episodes_started(np.arange(4))
    for _ in range(10):
        da, db = a.decide(obs, False), b.decide(obs, False)
        np.testing.assert_array_equal(da.action, db.action)
        np.testing.assert_array_equal(da.controller, db.controller)
    before = {k: v.clone() for k, v in a.actor.state_dict().items()}
    weights = ddpg_weights(a.actor, a.switch, 5)
    weights["actor/head.bias"] = weights["actor/head.bias"] + 1.0
    weights["switch/head.bias"] = np.zeros(4, np.float32)  # the switch does not fit: nothing loads
    with pytest.raises(WeightsError, match="switch"):
        a.load_weights(weights)
    assert all(torch.equal(before[k], v) for k, v in a.actor.state_dict().items()) and a.env_steps == 0
    with pytest.raises(WeightsError, match="unexpected"):
        a.load_weights({**ddpg_weights(a.actor, a.switch, 5), "policy/x": np.zeros(1, np.float32)})


def test_rollout_records_the_executed_controller_in_a_real_world() -> None:
    cfg: Config = load_config("ddpg_sg", ["env.max_steps=30"])
    envs = BatchedNavEnv(4, cfg.env, cfg.augment, seed=0)
    agent = make_ddpg_sg_agent(cfg, LAYOUT, seed=8)
    rollout = Rollout(envs, agent)
    controllers, versions = [], []
    for _ in range(40):
        cols = rollout.step(warmup=False, policy_version=3).columns
        controllers.append(cols.controller)
        versions.append(cols.policy_version)
    c, v = np.concatenate(controllers), np.concatenate(versions)
    assert set(np.unique(c)) == {0, 1, 2}  # the fresh switch mixes all three
    assert ((v == 3) == (c == int(Controller.POLICY))).all()
