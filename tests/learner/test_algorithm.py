"""One suite for every algorithm behind the Algorithm protocol (learner/algorithm.py).

Each algorithm is built the way every loop builds it (``make_algorithm`` from a
Config) and driven only through the protocol and its agent
(``actors.agent.make_agent``): what the serial trainer, the learner service and
the multi-seed path rely on. test_learning.py runs its point-goal learning test
for SAC-v2 through the same protocol.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.algorithms.interface import make_agent
from scenaug.common.config.sections import Config, load_config
from scenaug.common.errors import CheckpointError
from scenaug.learner.algorithm import Algorithm, batch_size, make_algorithm, make_replay, train_on
from scenaug.common.checkpoint import load_checkpoint, save_checkpoint
from scenaug.learner.replay.uniform import ReplayBuffer


CASES = {
    "delayed_sac/fused": ["algorithm.name=delayed_sac", "sac.impl=fused"],
    "delayed_sac/autograd": ["algorithm.name=delayed_sac", "sac.impl=autograd"],
    "sac_v2/fixed_alpha": ["algorithm.name=sac_v2", "sac.policy_delay=1"],
    "sac_v2/auto_alpha": ["algorithm.name=sac_v2", "sac.policy_delay=1", "sac.auto_alpha=true", "sac.alpha=1.0"],
    "ddpg_sg": ["algorithm.name=ddpg_sg"],
}


def config_of(case: str) -> Config:
    return load_config(None, [*CASES[case], "network.hidden_units=16"])


@pytest.fixture(params=sorted(CASES))
def case(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def _stepped(cfg: Config, layout, make_batch, n: int, seed: int = 1) -> Algorithm:  # noqa: ANN001
    algo = make_algorithm(cfg, layout, seed)
    for k in range(n):
        algo.update(make_batch(layout, 32, seed=k))
    return algo


@pytest.mark.slow
def test_update_returns_its_metric_names_and_counts(case: str, layout, make_batch) -> None:  # noqa: ANN001
    cfg = config_of(case)
    algo = make_algorithm(cfg, layout, seed=0)
    assert algo.name == cfg.algorithm.name and (algo.updates, algo.policy_version) == (0, 0)
    versions = []
    for k in range(4):
        metrics = algo.update(make_batch(layout, 32, seed=k))
        assert set(algo.metric_names) <= set(metrics), set(algo.metric_names) - set(metrics)
        assert all(np.isfinite(v) for v in metrics.values()), metrics
        versions.append(algo.policy_version)
    assert algo.updates == 4 and versions == sorted(versions) and versions[-1] >= 2
    prioritized = cfg.algorithm.name == "ddpg_sg"  # DDPG_SG's replay wants |TD errors| back
    assert (algo.priorities() is None) is not prioritized and algo.observe is not None


def test_the_agent_acts_with_the_published_weights(case: str, layout, make_batch) -> None:  # noqa: ANN001
    """make_agent(cfg) loaded with policy_weights() acts as the learner's policy does."""
    cfg = config_of(case)
    fresh, trained = make_algorithm(cfg, layout, seed=0), _stepped(cfg, layout, make_batch, 6)
    obs = make_batch(layout, 8, seed=9).obs.numpy()
    agent = make_agent(cfg, layout, seed=0)
    agent.load_weights(fresh.policy_weights())
    before = agent.act(obs, deterministic=True)
    agent.load_weights(trained.policy_weights())
    after = agent.act(obs, deterministic=True)
    twin = make_agent(cfg, layout, seed=5)
    twin.load_weights(trained.policy_weights())
    np.testing.assert_array_equal(after, twin.act(obs, deterministic=True))  # deterministic: weights alone decide
    assert not np.allclose(before, after), "the updates changed the policy the agent runs"
    assert after.shape == (8, 2) and np.abs(after).max() <= 1.0


def test_state_round_trip_continues_bit_identically(case: str, layout, make_batch, tmp_path) -> None:  # noqa: ANN001
    cfg = config_of(case)
    algo = _stepped(cfg, layout, make_batch, 3)
    save_checkpoint(tmp_path / "a.pt", {"algorithm": algo.state_dict()})
    restored = make_algorithm(cfg, layout, seed=77)  # other init: everything must come from the state
    restored.load_state_dict(load_checkpoint(tmp_path / "a.pt")["algorithm"])
    assert (restored.updates, restored.policy_version) == (algo.updates, algo.policy_version)
    for k in range(3, 6):
        batch = make_batch(layout, 32, seed=k)
        assert algo.update(batch) == restored.update(batch)


def test_a_checkpoint_of_another_algorithm_is_one_clear_error(layout) -> None:  # noqa: ANN001
    delayed, v2 = config_of("delayed_sac/fused"), config_of("sac_v2/fixed_alpha")
    with pytest.raises(CheckpointError, match="algorithm 'delayed_sac'"):
        make_algorithm(v2, layout, 0).load_state_dict(make_algorithm(delayed, layout, 0).state_dict())
    with pytest.raises(CheckpointError, match="algorithm 'sac_v2'"):
        make_algorithm(delayed, layout, 0).load_state_dict(make_algorithm(v2, layout, 0).state_dict())


def test_train_on_samples_the_configured_batch_and_uniform_replay_has_no_rows(layout, make_batch) -> None:  # noqa: ANN001
    cfg = config_of("sac_v2/fixed_alpha")
    replay = make_replay(cfg, layout, seed=0)
    assert isinstance(replay, ReplayBuffer)
    b = make_batch(layout, 200, seed=3)
    replay.add_batch(b.obs, b.act, b.rew, b.next_obs, b.done)
    assert replay.sample(4).rows is None and batch_size(cfg) == cfg.sac.batch_size
    algo = make_algorithm(cfg, layout, seed=0)
    train_on(algo, replay, batch_size(cfg))
    assert algo.updates == 1


def test_sac_v2_presets_are_sb3_style() -> None:
    for name, augmented in (("sacv2_sr", False), ("sacv2_saug", True)):
        cfg = load_config(name)
        assert cfg.algorithm.name == "sac_v2" and cfg.augment.enabled is augmented
        assert (cfg.sac.policy_delay, cfg.sac.target_update_every, cfg.sac.auto_alpha) == (1, 1, True)
        assert cfg.network.policy_dropout == 0.0 and cfg.env.reward == "sparse"


@pytest.mark.parametrize("variant", ["fixed_alpha", "auto_alpha"])
def test_a_sac_v2_checkpoint_from_before_it_shared_sacbase_loads_and_trains_on(variant: str, layout, make_batch) -> None:  # noqa: ANN001
    """data/sac_v2_before_shared_base.pt was written by SACv2 at commit 0cd260e, before it built on
    SACBase (no "impl", no "act_gen"): it still loads, and the next two updates give the
    metrics the old code gave (stored beside the state)."""
    saved = load_checkpoint(Path(__file__).parent / "data" / "sac_v2_before_shared_base.pt")
    sets = {"fixed_alpha": ["sac.policy_delay=1"], "auto_alpha": ["sac.policy_delay=2", "sac.auto_alpha=true", "sac.alpha=1.0"]}
    cfg = load_config(None, ["algorithm.name=sac_v2", *sets[variant], "network.hidden_units=16", "network.policy_dropout=0.1"])
    algo = make_algorithm(cfg, layout, seed=77)
    algo.load_state_dict(saved[variant])
    assert algo.updates == 3
    got = [algo.update(make_batch(layout, 32, seed=k)) for k in (3, 4)]
    assert [[m[n] for n in sorted(m)] for m in got] == saved[f"{variant}/next"].tolist()


def test_building_and_running_an_agent_imports_no_learning_half() -> None:
    """make_agent loads its half by name (import-linter cannot see that import), so check the
    modules a process that only acts ends up with: no learning module of any algorithm."""
    code = (
        "import sys, numpy as np\n"
        "from scenaug.common.algorithms.interface import make_agent\n"
        "from scenaug.common.augment import ObsLayout\n"
        "from scenaug.common.config.sections import load_config\n"
        "for name in ('delayed_sac', 'sac_v2', 'ddpg_sg'):\n"
        "    cfg = load_config(None, [f'algorithm.name={name}'])\n"
        "    layout = ObsLayout.from_env(cfg.env)\n"
        "    make_agent(cfg, layout, 0).decide(np.zeros((2, layout.dim), np.float32), warmup=False)\n"
        "print(sorted(m for m in sys.modules if m.startswith('scenaug.') and m.rsplit('.', 1)[-1] in\n"
        "             ('learning', 'fused', 'reference', 'switch') or m.startswith('scenaug.learner')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout
