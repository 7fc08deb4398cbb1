"""Derived random streams (common/seeding.py)."""

from __future__ import annotations

import numpy as np
import pytest

from scenaug.common.seeding import derive_rng, derive_seed


def test_same_keys_same_stream_different_keys_independent() -> None:
    assert derive_rng(3, "actor", 1).random() == derive_rng(3, "actor", 1).random()
    seeds = {derive_seed(r, "actor", a) for r in range(5) for a in range(5)}
    assert len(seeds) == 25  # no run/actor offset collisions
    assert derive_seed(0, 1) != derive_seed(1, 0)
    assert 0 <= derive_seed(2**40, "evaluator") < 2**63
    a = derive_rng(0, "x").random(1000)
    b = derive_rng(0, "y").random(1000)
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.1


@pytest.mark.parametrize("bad", [(-1,), (1.5,), (True,)])
def test_bad_seeds(bad: tuple) -> None:
    with pytest.raises((ValueError, TypeError)):
        derive_seed(*bad)
    with pytest.raises((ValueError, TypeError)):
        derive_seed(0, -2)
