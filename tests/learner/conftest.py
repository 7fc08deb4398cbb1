"""Shared fixtures for learner tests: tiny layouts and configs, one torch thread."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig
from scenaug.common.algorithms.interface import Batch

torch.set_num_threads(1)


@pytest.fixture
def layout() -> ObsLayout:
    return ObsLayout(30, 5.0, 10.0, 0.5, math.pi / 2)


@pytest.fixture
def small_net() -> NetworkConfig:
    return NetworkConfig(hidden_units=16)


def random_batch(layout: ObsLayout, n: int = 32, seed: int = 0) -> Batch:
    rng = np.random.default_rng(seed)
    lim = layout.upper_limits()
    obs = (rng.uniform(0, 1, (n, layout.dim)) * lim).astype(np.float32)
    nxt = (rng.uniform(0, 1, (n, layout.dim)) * lim).astype(np.float32)
    act = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    rew = rng.normal(size=n).astype(np.float32)
    done = (rng.random(n) < 0.3).astype(np.float32)
    return Batch(*(torch.from_numpy(x) for x in (obs, act, rew, nxt, done)))


@pytest.fixture
def make_batch():  # noqa: ANN201 - returns random_batch
    """random_batch(layout, n=32, seed=0) -> Batch, as a fixture (no test-package imports)."""
    return random_batch
