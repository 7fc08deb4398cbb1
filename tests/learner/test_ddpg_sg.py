"""DDPG_SG's learner: the switch's REINFORCE sign on a toy bandit, episodes rebuilt
from interleaved streams (and dropped when they cannot be trusted), DDPG learning
a one-step task through prioritized replay, metrics, weights and checkpoints."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, load_config
from scenaug.common.errors import CheckpointError
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.vocabulary import Controller
from scenaug.learner.algorithm import make_algorithm, make_replay, train_on
from scenaug.common.checkpoint import load_checkpoint, save_checkpoint
from scenaug.common.algorithms.ddpg_sg.learning import DDPGSG, METRIC_NAMES, SWITCH_SHARE_NAMES, SWITCH_UPDATE_NAMES
from scenaug.learner.replay.prioritized import PrioritizedReplay
from scenaug.common.algorithms.ddpg_sg.switch import EpisodeTracker

torch.set_num_threads(1)

CFG = load_config("ddpg_sg", ["network.hidden_units=32"])
LAYOUT = ObsLayout.from_env(CFG.env)
POINT = ObsLayout(pooled_beams=0, range_max=1.0, goal_dist_max=2.0, v_max=1.0, w_max=1.0)
"""A layout without LiDAR sectors for the one-step task: [d, φ, v, ω]."""


def columns(
    obs: np.ndarray, reward: np.ndarray, controller: np.ndarray, episode_id: np.ndarray, step: np.ndarray,
    terminal: np.ndarray,
) -> TransitionColumns:
    n = len(reward)
    return TransitionColumns.of(
        episode_id=episode_id, step=step, rho=np.ones(n), policy_version=np.zeros(n), observation=obs,
        action=np.zeros((n, 2)), reward=reward, next_observation=obs, terminal=terminal,
        truncated=np.zeros(n, bool), controller=controller,
    )  # fmt: skip


def one_step_episode(obs: np.ndarray, reward: float, controller: int, episode_id: int) -> TransitionColumns:
    return columns(obs[None], np.array([reward]), np.array([controller]), np.array([episode_id]), np.array([0]),
                   np.array([True]))  # fmt: skip


def switch_probs(algo: DDPGSG, obs: np.ndarray) -> np.ndarray:
    return algo.switch.probabilities(obs[None])[0]


@pytest.mark.slow
@pytest.mark.parametrize("control_variance", [True, False])
def test_reinforce_raises_the_probability_of_the_controller_that_pays(control_variance: bool) -> None:
    """Two contexts: PID earns +1 in the first, OA in the second, everything else -1. Controllers are
    drawn on-policy from π_ω; after 300 one-step episodes each context prefers its own winner."""
    cfg = load_config("ddpg_sg", ["network.hidden_units=32", f"ddpg.control_variance={str(control_variance).lower()}"])
    algo = DDPGSG(LAYOUT, cfg, seed=0)
    contexts = {Controller.PID: LAYOUT.upper_limits(), Controller.OBSTACLE_AVOIDANCE: LAYOUT.lower_limits()}
    before = {c: switch_probs(algo, o)[int(c)] for c, o in contexts.items()}
    assert all(abs(p - 1 / 3) < 0.01 for p in before.values())
    rng = np.random.default_rng(0)
    for e in range(300):
        good = list(contexts)[e % 2]
        obs = contexts[good].astype(np.float32)
        chosen = int(rng.choice(3, p=switch_probs(algo, obs)))
        metrics = algo.observe(one_step_episode(obs, 1.0 if chosen == good else -1.0, chosen, e), "actor-0/1")
        assert set(SWITCH_UPDATE_NAMES) <= set(metrics)
    for good, obs in contexts.items():
        p = switch_probs(algo, obs.astype(np.float32))
        assert p[int(good)] > 0.6 and p.argmax() == int(good), (good, p)


def test_switch_stops_learning_once_it_no_longer_acts() -> None:
    cfg = load_config("ddpg_sg", ["network.hidden_units=8", "ddpg.switch_decay_start_steps=1",
                                  "ddpg.switch_decay_end_steps=3"])  # fmt: skip
    algo, obs = DDPGSG(LAYOUT, cfg, seed=0), LAYOUT.upper_limits()
    assert "learner/loss/switch" in algo.observe(one_step_episode(obs, 1.0, 1, 0), "s")
    algo.observe(one_step_episode(obs, 1.0, 1, 1), "s")
    frozen = {k: v.clone() for k, v in algo.switch.state_dict().items()}
    assert "learner/loss/switch" not in algo.observe(one_step_episode(obs, 1.0, 1, 2), "s")  # T = 3 = end
    assert all(torch.equal(frozen[k], v) for k, v in algo.switch.state_dict().items())


def test_episodes_are_rebuilt_per_source_and_id_from_interleaved_rows() -> None:
    """Two worlds of one source and a second source, interleaved; decisions every 5th step;
    R = Σ γ^{T-1-t} r_t (Xie's running ep_reward)."""
    tracker = EpisodeTracker(CFG.ddpg)
    rng = np.random.default_rng(1)
    lengths = {("a", 7): 12, ("a", 8): 6, ("b", 7): 9}
    rewards = {key: rng.normal(size=n) for key, n in lengths.items()}
    observations = {key: rng.uniform(0, 1, (n, LAYOUT.dim)).astype(np.float32) for key, n in lengths.items()}
    finished = {}
    for t in range(12):
        for source in ("a", "b"):
            keys = [k for k in lengths if k[0] == source and t < lengths[k]]
            if not keys:
                continue
            cols = columns(
                np.stack([observations[k][t] for k in keys]), np.array([rewards[k][t] for k in keys]),
                np.array([t % 3 for _ in keys]), np.array([k[1] for k in keys]), np.array([t for _ in keys]),
                np.array([t == lengths[k] - 1 for k in keys]),
            )  # fmt: skip
            for ep in tracker.feed(cols, source):
                key = next(k for k in keys if np.array_equal(observations[k][0], ep.obs[0]))
                finished[key] = ep
    assert set(finished) == set(lengths)
    for key, ep in finished.items():
        n = lengths[key]
        decisions = np.arange(0, n, CFG.ddpg.switch_hold_steps)
        np.testing.assert_array_equal(ep.obs, observations[key][decisions])
        np.testing.assert_array_equal(ep.controller, decisions % 3)
        want = sum(CFG.ddpg.gamma ** (n - 1 - t) * r for t, r in enumerate(rewards[key]))
        assert ep.episode_return == pytest.approx(want, rel=1e-5)
    assert tracker.dropped == 0 and not any(tracker.open.values())


def test_untrusted_episodes_are_dropped_and_idle_sources_forgotten() -> None:
    cfg = load_config("ddpg_sg", ["ddpg.max_episode_steps=4", "ddpg.idle_source_steps=10"]).ddpg
    tracker = EpisodeTracker(cfg)
    obs = np.zeros((1, LAYOUT.dim), np.float32)

    def feed(source: str, eid: int, step: int, done: bool) -> int:
        one = columns(obs, np.ones(1), np.zeros(1), np.array([eid]), np.array([step]), np.array([done]))
        return len(tracker.feed(one, source))

    assert feed("s", 1, 3, False) + feed("s", 1, 4, True) == 0  # first seen mid-episode (a resumed learner)
    assert sum(feed("s", 2, t, t == 5) for t in range(6)) == 0  # longer than max_episode_steps
    assert feed("s", 3, 0, False) + feed("s", 3, 2, True) == 0  # a gap
    assert tracker.dropped == 3
    feed("idle", 9, 0, False)  # an actor that dies mid-episode ...
    for t in range(12):
        feed("s", 10 + t, 0, True)  # ... while another keeps sending
    assert "idle" not in tracker.open and tracker.dropped == 4


def one_step_task(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """States [d, φ, 0, 0] and their best action a*(s) = 0.8 (cos φ, sin φ)."""
    phi, d = rng.uniform(-math.pi, math.pi, n), rng.uniform(0.3, 2.0, n)
    obs = np.stack([d, phi, np.zeros(n), np.zeros(n)], 1).astype(np.float32)
    return obs, 0.8 * np.stack([np.cos(phi), np.sin(phi)], 1)


@pytest.mark.slow
def test_ddpg_learns_a_one_step_task_through_prioritized_replay() -> None:
    """r = -|a - a*(s)|², terminal: the critic must learn r(s, a) and the actor climb ∇_a Q to a*(s).
    Xie's rates (1e-4 / 1e-3), τ, batch 32; random behaviour actions."""
    cfg = load_config("ddpg_sg", ["network.hidden_units=64"])
    algo = DDPGSG(POINT, cfg, seed=0)
    replay = PrioritizedReplay(POINT.dim, 2, 10_000, 0, cfg.ddpg)
    rng = np.random.default_rng(0)
    obs, best = one_step_task(rng, 2000)
    act = rng.uniform(-1, 1, (2000, 2))
    replay.add_batch(obs, act, -((act - best) ** 2).sum(1), obs, np.ones(2000))
    test_obs, test_best = one_step_task(rng, 500)
    before = np.abs(algo.actor.act(test_obs) - test_best).mean()
    for _ in range(2000):
        metrics = train_on(algo, replay, cfg.ddpg.batch_size)
    after = np.abs(algo.actor.act(test_obs) - test_best).mean()
    assert set(metrics) == set(METRIC_NAMES) and algo.policy_version == algo.updates == 2000
    assert after < 0.15 and after < 0.3 * before, (before, after)
    assert replay.state_dict()["priorities"].std() > 0  # priorities came back from the TD errors


def test_shares_of_controllers_are_reported_by_label() -> None:
    algo = DDPGSG(LAYOUT, CFG, seed=0)
    obs = np.zeros((4, LAYOUT.dim), np.float32)
    ctrl = np.array([0, 1, 1, 2])
    metrics = algo.observe(columns(obs, np.zeros(4), ctrl, np.arange(4), np.ones(4, int), np.zeros(4, bool)), "s")
    assert SWITCH_SHARE_NAMES == ("learner/switch/policy", "learner/switch/pid", "learner/switch/oa")
    assert [metrics[k] for k in SWITCH_SHARE_NAMES] == pytest.approx([0.25, 0.5, 0.25])
    assert algo.env_steps == 4 and algo.policy_weights()["schedule/env_steps"].tolist() == [4.0]


def fill(cfg: Config, seed: int) -> PrioritizedReplay:
    replay = make_replay(cfg, LAYOUT, seed)
    assert isinstance(replay, PrioritizedReplay)
    rng = np.random.default_rng(seed)
    n = 300
    replay.add_batch(rng.uniform(0, 1, (n, LAYOUT.dim)), rng.uniform(-1, 1, (n, 2)), rng.normal(size=n),
                     rng.uniform(0, 1, (n, LAYOUT.dim)), rng.random(n) < 0.1)  # fmt: skip
    return replay


def episodes(algo: DDPGSG, first_id: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for e in range(first_id, first_id + 3):
        n = 7
        algo.observe(columns(rng.uniform(0, 1, (n, LAYOUT.dim)), rng.normal(size=n), rng.integers(0, 3, n),
                             np.full(n, e), np.arange(n), np.arange(n) == n - 1), "actor-0/1")  # fmt: skip


def test_checkpoint_round_trip_continues_bit_identically(tmp_path: Path) -> None:
    a, replay_a = DDPGSG(LAYOUT, CFG, seed=1), fill(CFG, 1)
    episodes(a, 0, seed=2)
    for _ in range(20):
        train_on(a, replay_a, 32)
    save_checkpoint(tmp_path / "c.pt", {"algorithm": a.state_dict(), "replay": replay_a.state_dict()})
    state = load_checkpoint(tmp_path / "c.pt")  # weights_only=True
    b, replay_b = DDPGSG(LAYOUT, CFG, seed=9), make_replay(CFG, LAYOUT, seed=9)
    b.load_state_dict(state["algorithm"])
    replay_b.load_state_dict(state["replay"])
    for algo, replay in ((a, replay_a), (b, replay_b)):
        episodes(algo, 10, seed=3)
        for _ in range(20):
            last = train_on(algo, replay, 32)
        algo.last = last  # type: ignore[attr-defined]
    assert a.last == b.last  # type: ignore[attr-defined]
    sa, sb = a.state_dict(), b.state_dict()
    for key in ("actor", "critic", "actor_targ", "critic_targ", "switch", "baseline"):
        assert all(torch.equal(sa[key][k], sb[key][k]) for k in sa[key]), key
    assert (sa["updates"], sa["switch_updates"], sa["env_steps"]) == (sb["updates"], sb["switch_updates"],
                                                                      sb["env_steps"]) == (40, 6, 42)  # fmt: skip
    assert all(np.array_equal(a.policy_weights()[k], v) for k, v in b.policy_weights().items())


def test_a_checkpoint_that_does_not_fit_is_a_one_line_error() -> None:
    algo = DDPGSG(LAYOUT, CFG, seed=0)
    wider = DDPGSG(LAYOUT, load_config("ddpg_sg", ["network.hidden_units=16"]), seed=0)
    with pytest.raises(CheckpointError, match="does not fit") as err:
        algo.load_state_dict(wider.state_dict())
    assert "\n" not in str(err.value)
    sac = make_algorithm(load_config("sac_sr", ["network.hidden_units=16"]), LAYOUT, seed=0)
    with pytest.raises(CheckpointError, match="algorithm"):
        algo.load_state_dict(sac.state_dict())
    state = algo.state_dict()
    del state["opt_switch"]
    with pytest.raises(CheckpointError, match="lacks"):
        algo.load_state_dict(state)
