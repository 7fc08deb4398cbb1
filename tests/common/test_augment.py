"""Unit tests of the augmentation math (Eq. 10-12), rewards, step caps and the score."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from scenaug.common import augment
from scenaug.common.augment import ObsLayout
from scenaug.common.wire.vocabulary import Outcome
from scenaug.common.config.sections import AugmentConfig, EnvConfig

ENV = EnvConfig()
LAYOUT = ObsLayout.from_env(ENV)


def obs_within_limits(raw: np.ndarray) -> np.ndarray:
    lo, hi = LAYOUT.lower_limits(), LAYOUT.upper_limits()
    return (lo + (hi - lo) * raw).astype(np.float32)


unit_obs = arrays(np.float64, (LAYOUT.dim,), elements=st.floats(0.0, 1.0))


@settings(max_examples=100, deadline=None)
@given(raw=unit_obs, rho=st.floats(1.0, 5.0))
def test_eq10_scales_distance_entries_and_clips_at_limits(raw: np.ndarray, rho: float) -> None:
    obs = obs_within_limits(raw)
    out = augment.imagined_observation(obs, rho, LAYOUT)
    mask, hi = LAYOUT.distance_mask(), LAYOUT.upper_limits()
    np.testing.assert_allclose(out[mask], np.minimum(obs[mask] * np.float32(rho), hi[mask]), rtol=1e-6)
    np.testing.assert_array_equal(out[~mask], obs[~mask])  # angles and w untouched
    assert np.all(out <= hi) and np.all(out >= LAYOUT.lower_limits())
    assert out.dtype == np.float32


@given(raw=unit_obs)
def test_eq10_is_the_identity_at_rho_one(raw: np.ndarray) -> None:
    obs = obs_within_limits(raw)
    np.testing.assert_array_equal(augment.imagined_observation(obs, 1.0, LAYOUT), obs)


def test_eq10_batched_and_bad_input() -> None:
    batch = np.ones((5, LAYOUT.dim), np.float32)
    assert augment.imagined_observation(batch, 2.0, LAYOUT).shape == (5, LAYOUT.dim)
    with pytest.raises(ValueError):
        augment.imagined_observation(batch, 0.5, LAYOUT)
    with pytest.raises(ValueError):
        augment.imagined_observation(np.ones(3), 2.0, LAYOUT)
    assert list(np.flatnonzero(~LAYOUT.distance_mask())) == [LAYOUT.goal_angle, LAYOUT.w]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), p=st.floats(0.0, 1.0), m=st.floats(1.0, 4.0))
def test_sample_rho_range_and_reproducibility(seed: int, p: float, m: float) -> None:
    cfg = AugmentConfig(enabled=True, probability=p, max_scale=m)
    a = [augment.sample_rho(np.random.default_rng(seed), cfg) for _ in range(2)]
    assert a[0] == a[1] and 1.0 <= a[0] <= m
    off = augment.sample_rho(np.random.default_rng(seed), AugmentConfig(enabled=False, probability=p))
    assert off == 1.0
    # Two draws whether or not augmentation is on: the streams stay aligned.
    r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
    augment.sample_rho(r1, cfg)
    augment.sample_rho(r2, AugmentConfig(enabled=False))
    assert r1.random() == r2.random()


def test_sample_rho_distribution() -> None:
    rng = np.random.default_rng(0)
    cfg = AugmentConfig(enabled=True, probability=0.5, max_scale=3.0)
    rhos = np.array([augment.sample_rho(rng, cfg) for _ in range(20_000)])
    scaled = rhos[rhos > 1.0]
    assert abs(scaled.size / rhos.size - 0.5) < 0.02
    assert abs(scaled.mean() - 2.0) < 0.03 and scaled.max() <= 3.0
    hist, _ = np.histogram(scaled, bins=4, range=(1, 3))
    assert np.all(np.abs(hist / scaled.size - 0.25) < 0.02)  # uniform on [1, M]


@given(v=st.floats(0.0, 0.5), w=st.floats(-math.pi / 2, math.pi / 2))
def test_action_velocity_round_trip(v: float, w: float) -> None:
    a = augment.velocity_to_action(v, w, ENV.v_max, ENV.w_max)
    v2, w2 = augment.action_to_velocity(a, ENV.v_max, ENV.w_max)
    assert v2 == pytest.approx(v, abs=1e-6) and w2 == pytest.approx(w, abs=1e-6)
    assert augment.action_to_velocity(np.array([-1.0, -1.0]), 0.5, 2.0) == (0.0, -2.0)
    assert augment.action_to_velocity(np.array([1.0, 1.0]), 0.5, 2.0) == (0.5, 2.0)


@given(rho=st.floats(1.0, 5.0))
def test_eq11_scaling_and_radius(rho: float) -> None:
    assert augment.real_velocity(0.4, 0.3, rho) == (0.4 / rho, 0.3)
    assert augment.simulated_radius(0.2, rho) == pytest.approx(0.2 / rho)


def test_step_reward() -> None:
    sparse, dense = EnvConfig(reward="sparse"), EnvConfig(reward="dense", time_penalty=0.01)
    assert augment.step_reward(Outcome.REACHED, 1.0, 0.1, sparse) == 10.0
    assert augment.step_reward(Outcome.COLLIDED, 1.0, 0.9, sparse) == -10.0
    assert augment.step_reward(Outcome.RUNNING, 1.0, 0.9, sparse) == 0.0
    assert augment.step_reward(Outcome.TIMEOUT, 1.0, 0.9, sparse) == 0.0
    assert augment.step_reward(Outcome.RUNNING, 1.0, 0.9, dense) == pytest.approx(2 * 0.1 - 0.01)
    assert augment.step_reward(Outcome.REACHED, 1.0, 0.1, dense) == pytest.approx(10.0 - 0.01)
    assert Outcome.REACHED.terminal and Outcome.COLLIDED.terminal
    assert not Outcome.TIMEOUT.terminal and not Outcome.RUNNING.terminal


@given(rho=st.floats(1.0, 5.0), steps=st.integers(1, 1000))
def test_step_cap(rho: float, steps: int) -> None:
    env = EnvConfig(max_steps=steps)
    assert augment.step_cap(env, 1.0) == steps
    assert augment.step_cap(env, rho) == math.ceil(steps * rho - 1e-9)
    assert augment.step_cap(EnvConfig(max_steps=steps, scale_max_steps_with_rho=False), rho) == steps
    assert augment.step_cap(env, rho, evaluation=True) == env.eval_max_steps


@given(steps=st.integers(0, 800))
def test_score(steps: int) -> None:
    s = augment.score(True, steps, 800)
    assert s == pytest.approx(1 - 2 * steps / 800) and -1.0 <= s <= 1.0
    assert augment.score(False, steps, 800) == -1.0
    assert augment.score(True, 0, 800) == 1.0 and augment.score(True, 400, 800) == 0.0
    with pytest.raises(ValueError):
        augment.score(True, 1, 0)
