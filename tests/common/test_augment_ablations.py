"""The two ablations' pure parts (common/augment.py): which worlds or actors a mixed fleet
pins, and the goal-distance cap on what the policy sees."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from scenaug.common import augment
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import AugmentConfig, EnvConfig, load_config
from scenaug.common.errors import ConfigError
from scenaug.common.runs import config_fingerprint

CAP = 5.657
LAYOUT = ObsLayout.from_env(EnvConfig())
CAPPED = ObsLayout.from_env(EnvConfig(goal_distance_cap_m=CAP))


def test_four_actors_at_one_half_pin_actors_0_and_1() -> None:
    assert [augment.is_pinned(i, 4, 0.5) for i in range(4)] == [True, True, False, False]
    assert [augment.is_pinned(i, 4, 0.0) for i in range(4)] == [False] * 4
    assert [augment.is_pinned(i, 4, 1.0) for i in range(4)] == [True] * 4


@pytest.mark.parametrize("n", range(0, 13))
@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.25, 1 / 3, 0.5, 0.75, 0.9, 1.0])
def test_the_pinned_count_is_fraction_times_n_rounded_half_up(n: int, fraction: float) -> None:
    count = augment.pinned_count(fraction, n)
    assert 0 <= count <= n and abs(count - fraction * n) <= 0.5 + 1e-9
    if abs(fraction * n - math.floor(fraction * n) - 0.5) < 1e-9:  # an exact half goes up
        assert count == math.ceil(fraction * n)
    assert [augment.is_pinned(i, n, fraction) for i in range(n)] == [i < count for i in range(n)]


def test_pinned_worlds_per_run_and_the_pinned_key_pins_them_all() -> None:
    mixed = AugmentConfig(enabled=True, probability=1.0, pinned_fraction=0.5)
    assert augment.pinned_worlds(mixed, 2) == [True, False]
    assert augment.pinned_worlds(mixed, 5) == [True, True, True, False, False]
    assert augment.pinned_worlds(AugmentConfig(), 3) == [False] * 3
    assert augment.pinned_worlds(dataclasses.replace(mixed, pinned_fraction=0.0, pinned=True), 3) == [True] * 3


def test_bad_fractions_and_indices_are_named() -> None:
    with pytest.raises(ConfigError, match=r"augment\.pinned_fraction: must be in \[0, 1\]"):
        load_config("sac_saug", ["augment.pinned_fraction=1.5"])
    with pytest.raises(ConfigError, match=r"env\.goal_distance_cap_m: must be >= 0"):
        load_config("sac_sr", ["env.goal_distance_cap_m=-1"])
    with pytest.raises(ValueError, match="index 4 is not one of 4"):
        augment.is_pinned(4, 4, 0.5)


def test_a_pinned_world_draws_rho_1_but_consumes_the_stream_as_an_unpinned_one() -> None:
    cfg = AugmentConfig(enabled=True, probability=1.0, max_scale=3.0)
    pinned, free = np.random.default_rng(7), np.random.default_rng(7)
    for _ in range(50):
        assert augment.sample_rho(pinned, dataclasses.replace(cfg, pinned=True)) == 1.0
        assert augment.sample_rho(free, cfg) > 1.0
        assert pinned.random() == free.random()  # the next draw of each stream is the same


def obs_with_goal(d: float, layout: ObsLayout = LAYOUT) -> np.ndarray:
    obs = np.full(layout.dim, 1.0, dtype=np.float32)
    obs[layout.goal_dist] = d
    return obs


@pytest.mark.parametrize("rho", [1.0, 1.7, 3.0])
def test_the_cap_clips_the_goal_distance_after_the_rho_scaling_and_nothing_else(rho: float) -> None:
    for d in (0.5, 1.9, 4.0, 15.0):
        obs = obs_with_goal(d)
        capped = augment.imagined_observation(obs, rho, CAPPED)
        plain = augment.imagined_observation(obs, rho, LAYOUT)
        assert capped[CAPPED.goal_dist] == np.float32(min(rho * np.float32(d), CAP, 10.0))
        others = np.arange(LAYOUT.dim) != LAYOUT.goal_dist
        np.testing.assert_array_equal(capped[others], plain[others])
        if plain[LAYOUT.goal_dist] <= np.float32(CAP):  # a goal nearer than the cap is untouched
            assert capped[CAPPED.goal_dist] == plain[LAYOUT.goal_dist]


def test_the_cap_bounds_what_is_seen_not_the_networks_normalisation() -> None:
    assert CAPPED.observed_upper()[CAPPED.goal_dist] == np.float32(CAP)
    np.testing.assert_array_equal(CAPPED.upper_limits(), LAYOUT.upper_limits())
    np.testing.assert_array_equal(LAYOUT.observed_upper(), LAYOUT.upper_limits())  # off: the old clip
    above = ObsLayout.from_env(EnvConfig(goal_distance_cap_m=30.0))  # above d_max: d_max still clips
    assert above.observed_upper()[above.goal_dist] == np.float32(10.0)


def test_clip_observation_is_the_envs_clip_for_a_robots_observation() -> None:
    far = obs_with_goal(15.0)
    far[LAYOUT.w] = 9.0  # odometry beyond the trained |w|
    clipped = augment.clip_observation(far, CAPPED)
    assert clipped[CAPPED.goal_dist] == np.float32(CAP) and clipped[CAPPED.w] == np.float32(math.pi / 2)
    near = obs_with_goal(2.0)
    np.testing.assert_array_equal(augment.clip_observation(near, CAPPED), augment.imagined_observation(near, 1.0, CAPPED))
    with pytest.raises(ValueError, match="observation has 3 entries, expected 34"):
        augment.clip_observation(np.ones(3), CAPPED)


def test_the_cap_is_data_changing_and_the_fleet_keys_are_not_fingerprinted() -> None:
    sr = load_config("sac_sr")
    assert config_fingerprint(load_config("sac_sr_goalcap")) != config_fingerprint(sr)
    assert config_fingerprint(load_config("sac_saug_mixed")) == config_fingerprint(load_config("sac_saug"))


def test_the_ablation_presets_say_what_they_are() -> None:
    mixed, goalcap = load_config("sac_saug_mixed"), load_config("sac_sr_goalcap")
    assert (mixed.augment.enabled, mixed.augment.probability, mixed.augment.pinned_fraction) == (True, 1.0, 0.5)
    assert mixed.runtime.worlds_per_actor == 2 and augment.pinned_worlds(mixed.augment, 2) == [True, False]
    assert not goalcap.augment.enabled and goalcap.env.goal_distance_cap_m == pytest.approx(4 * math.sqrt(2), abs=1e-3)
    assert dataclasses.replace(goalcap.env, goal_distance_cap_m=0.0) == load_config("sac_sr").env


def test_a_fraction_that_pins_none_or_all_is_warned_about() -> None:
    mixed = load_config("sac_saug_mixed").augment
    assert augment.pinning_warning(mixed, 1, "worlds per run") is not None  # round(0.5) = 1 of 1: all pinned
    assert augment.pinning_warning(dataclasses.replace(mixed, pinned_fraction=0.2), 2, "actors") is not None  # none
    assert augment.pinning_warning(mixed, 2, "worlds per run") is None
    assert augment.pinning_warning(mixed, 4, "actors") is None
    assert augment.pinning_warning(AugmentConfig(), 1, "actors") is None  # off: nothing to say
