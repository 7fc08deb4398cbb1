"""K delayed-SAC members in one learner (learner/stacked*.py): each member is the
single learner of its seed, members share nothing, and their states convert."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
import torch

from scenaug.common.config.sections import NetworkConfig, SACConfig
from scenaug.common.errors import CheckpointError
from scenaug.common.networks import Policy, load_policy_weights
from scenaug.common.algorithms.sac.reference import AutogradDelayedSAC
from scenaug.common.algorithms.interface import Batch
from scenaug.common.algorithms.sac.learning import DelayedSAC, SACBase
from scenaug.common.algorithms.sac.reference import make_sac
from scenaug.learner.stacked.sac import StackedSAC, make_stacked_sac
from scenaug.learner.stacked.base import StackedBase
from scenaug.learner.stacked.reference import StackedAutogradSAC
from scenaug.learner.stacked.replay import StackedReplay

IMPLS = ["fused", "autograd"]
NETS = ("policy", "q", "v", "v_targ")
SEEDS = [11, 12, 13]


def _stack(batches: list[Batch]) -> Batch:
    return Batch(*(torch.stack(column) for column in zip(*(b.transitions for b in batches))))


def _batches(make_batch, layout, step: int, n: int = 24, members: int = 3) -> list[Batch]:  # noqa: ANN001
    return [make_batch(layout, n, seed=1000 * step + k) for k in range(members)]


def _assert_nets_close(stacked: dict[str, Any], single: dict[str, Any], atol: float = 1e-5) -> None:
    for name in NETS:
        assert stacked[name].keys() == single[name].keys(), name
        for key, want in single[name].items():
            torch.testing.assert_close(stacked[name][key], want, rtol=0, atol=atol, msg=f"{name}.{key}")
    torch.testing.assert_close(stacked["log_alpha"], single["log_alpha"], rtol=0, atol=atol)


def _assert_metrics_close(got: dict[str, float] | None, want: dict[str, float], where: object) -> None:
    assert got is not None and got.keys() == want.keys(), where
    for name, value in want.items():
        assert got[name] == pytest.approx(value, rel=1e-5, abs=1e-6), (where, name)


def _assert_same(a: Any, b: Any, path: str = "") -> None:
    """Nested state dicts equal bit for bit (tensors with torch.equal, NaN = NaN)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            _assert_same(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, torch.Tensor):
        assert a.shape == b.shape and torch.equal(a.nan_to_num(7.0), b.nan_to_num(7.0)), path
    else:
        assert a == b, path


def _pair(impl: str, layout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seeds: list[int]):  # noqa: ANN001, ANN202
    cfg = dataclasses.replace(sac_cfg, impl=impl)
    return make_stacked_sac(layout, net_cfg, cfg, seeds), [make_sac(layout, net_cfg, cfg, s) for s in seeds]


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize(
    "net_kw, sac_kw",
    [
        ({"hidden_units": 16}, {"lr": 1e-3}),
        ({}, {}),  # the sac_saug network: 100 units, 3 layers, policy dropout 0.1
        ({"hidden_units": 16}, {"auto_alpha": True, "alpha": 0.3, "lr": 1e-3}),
    ],
    ids=["small", "default-100-units-dropout", "auto-alpha"],
)
def test_each_member_equals_the_single_learner_of_its_seed(layout, make_batch, impl, net_kw, sac_kw) -> None:  # noqa: ANN001
    """Same seeds and batches: member k's metrics on every call, and after 20
    updates its networks and log α, equal those of the single learner of seed k."""
    net_cfg = NetworkConfig(**net_kw)
    assert net_cfg.policy_dropout > 0
    stacked, singles = _pair(impl, layout, net_cfg, SACConfig(**sac_kw), SEEDS)
    start = [_map_tensors(s.state_dict(), torch.clone) for s in singles]  # a single's state dict holds live views
    for k, single in enumerate(singles):
        _assert_nets_close(stacked.member_state_dict(k), start[k], atol=0.0)
    for step in range(20):
        batches = _batches(make_batch, layout, step)
        got = stacked.update(_stack(batches))
        for k, (single, batch) in enumerate(zip(singles, batches)):
            _assert_metrics_close(got[k], single.update(batch), (step, k))
    for k, single in enumerate(singles):
        want = single.state_dict()
        _assert_nets_close(stacked.member_state_dict(k), want)
        moved = max((want["q"][key] - start[k]["q"][key]).abs().max().item() for key in want["q"])
        assert moved > 1e-3  # trained far beyond the tolerance
        assert stacked.updates(k) == single.updates == 20 and stacked.policy_version(k) == single.policy_version == 10
    if sac_kw.get("auto_alpha"):
        assert stacked.alpha(0) != pytest.approx(sac_kw["alpha"]) and stacked.alpha(0) == pytest.approx(singles[0].alpha)


@pytest.mark.parametrize("impl", IMPLS)
def test_members_of_different_seeds_differ(layout, small_net, make_batch, impl) -> None:  # noqa: ANN001
    stacked = make_stacked_sac(layout, small_net, SACConfig(impl=impl), [0, 1])
    a, b = stacked.member_state_dict(0), stacked.member_state_dict(1)
    assert not torch.equal(a["policy"]["hidden.0.weight"], b["policy"]["hidden.0.weight"])
    assert not torch.equal(a["gen"], b["gen"])
    batch = make_batch(layout, 16)
    m0, m1 = stacked.update(_stack([batch, batch]))  # the same rows: only the seeds differ
    assert m0 is not None and m1 is not None and m0["learner/loss/q1"] != m1["learner/loss/q1"]


@pytest.mark.parametrize("impl", IMPLS)
def test_a_nan_in_one_members_batch_leaves_the_others_exactly_as_without_it(layout, small_net, make_batch, impl) -> None:  # noqa: ANN001
    cfg = SACConfig(impl=impl, auto_alpha=True)
    clean, poisoned = (make_stacked_sac(layout, small_net, cfg, SEEDS) for _ in range(2))
    for step in range(6):
        batches = _batches(make_batch, layout, step)
        want = clean.update(_stack(batches))
        if step == 2:
            batches[1] = batches[1]._replace(obs=batches[1].obs.clone())
            batches[1].obs[3, 5] = float("nan")
        got = poisoned.update(_stack(batches))
        assert got[0] == want[0] and got[2] == want[2]
    for k in (0, 2):
        _assert_same(poisoned.member_state_dict(k), clean.member_state_dict(k))
    assert poisoned.member_state_dict(1)["q"]["w_obs"].isnan().any()  # the NaN did reach its member


@pytest.mark.parametrize("impl", IMPLS)
def test_an_inactive_member_changes_in_nothing_and_continues_like_a_single_that_skipped(layout, small_net, make_batch, impl) -> None:  # noqa: ANN001
    """Members 1 and 2 sit out different calls, so the members fall out of phase
    (θ steps on different calls) and Adam steps subsets of members."""
    stacked, singles = _pair(impl, layout, small_net, SACConfig(lr=1e-3, auto_alpha=True), SEEDS)
    resting = {1: range(3, 6), 2: range(2, 7)}
    for step in range(12):
        active = np.array([step not in resting.get(k, ()) for k in range(3)])
        before = {k: stacked.member_state_dict(k) for k in np.flatnonzero(~active)}
        batches = _batches(make_batch, layout, step)
        got = stacked.update(_stack(batches), active)
        for k, single in enumerate(singles):
            if active[k]:
                _assert_metrics_close(got[k], single.update(batches[k]), (step, k))
            else:
                assert got[k] is None
                _assert_same(stacked.member_state_dict(k), before[k])
    assert [stacked.updates(k) for k in range(3)] == [s.updates for s in singles] == [12, 9, 7]
    for k, single in enumerate(singles):
        _assert_nets_close(stacked.member_state_dict(k), single.state_dict())


@pytest.mark.parametrize("impl", IMPLS)
def test_member_state_dict_is_a_single_learners_and_both_go_on_identically(layout, small_net, make_batch, impl) -> None:  # noqa: ANN001
    cfg = SACConfig(impl=impl, lr=1e-3, auto_alpha=True)
    stacked = make_stacked_sac(layout, small_net, cfg, SEEDS)
    for step in range(5):
        stacked.update(_stack(_batches(make_batch, layout, step)))
    state = stacked.member_state_dict(2)
    trained = make_sac(layout, small_net, cfg, seed=999)
    for step in range(5):
        trained.update(make_batch(layout, 24, seed=step))
    assert _layout(state) == _layout(trained.state_dict())  # names, shapes, dtypes, optimizer layout, counters
    single = make_sac(layout, small_net, cfg, seed=999)
    single.load_state_dict(state)
    _assert_same(single.state_dict(), state)
    for step in range(5, 15):
        batches = _batches(make_batch, layout, step)
        _assert_metrics_close(stacked.update(_stack(batches))[2], single.update(batches[2]), step)
    _assert_nets_close(stacked.member_state_dict(2), single.state_dict())


def _map_tensors(state: Any, fn: Any) -> Any:
    """A nested state dict with ``fn`` applied to every tensor."""
    if isinstance(state, dict):
        return {key: _map_tensors(value, fn) for key, value in state.items()}
    if isinstance(state, list):
        return [_map_tensors(value, fn) for value in state]
    return fn(state) if isinstance(state, torch.Tensor) else state


def _layout(state: Any) -> Any:
    """A state dict with every tensor replaced by its (shape, dtype, device)."""
    return _map_tensors(state, lambda t: (tuple(t.shape), t.dtype, t.device))


@pytest.mark.parametrize("impl", IMPLS)
def test_load_member_state_dict_takes_a_single_learners_checkpoint(layout, small_net, make_batch, impl) -> None:  # noqa: ANN001
    cfg = SACConfig(impl=impl, lr=1e-3)
    single = make_sac(layout, small_net, cfg, seed=5)
    for step in range(3):  # an odd count: the policy Adam has fewer steps than the critic's
        single.update(make_batch(layout, 24, seed=step))
    stacked = make_stacked_sac(layout, small_net, cfg, [0, 1])
    untouched = stacked.member_state_dict(0)
    stacked.load_member_state_dict(1, single.state_dict())
    _assert_same(stacked.member_state_dict(1), single.state_dict())
    _assert_same(stacked.member_state_dict(0), untouched)
    assert stacked.updates(1) == 3 and stacked.policy_version(1) == 1
    for step in range(3, 13):
        batch = make_batch(layout, 24, seed=step)
        _assert_metrics_close(stacked.update(_stack([make_batch(layout, 24, seed=99), batch]))[1], single.update(batch), step)
    _assert_nets_close(stacked.member_state_dict(1), single.state_dict())


def test_load_member_state_dict_rejects_a_mismatch_and_keeps_the_member(layout, small_net) -> None:  # noqa: ANN001
    stacked = StackedSAC(layout, small_net, SACConfig(), [0, 1])
    before = stacked.member_state_dict(1)
    cases = [
        (DelayedSAC(layout, NetworkConfig(hidden_units=32), SACConfig(), seed=0), "does not fit"),
        (DelayedSAC(layout, small_net, SACConfig(auto_alpha=True), seed=0), "auto_alpha"),
        (AutogradDelayedSAC(layout, small_net, SACConfig(impl="autograd"), seed=0), "sac.impl='autograd'"),
        (DelayedSAC(layout, small_net, SACConfig(lr=3e-4), seed=0), "lr=0.0003"),
    ]
    for other, message in cases:
        with pytest.raises(CheckpointError, match=message):
            stacked.load_member_state_dict(1, other.state_dict())
        _assert_same(stacked.member_state_dict(1), before)
    with pytest.raises(CheckpointError, match="lacks 'optim'"):
        stacked.load_member_state_dict(1, {k: v for k, v in before.items() if k != "optim"})


@pytest.mark.parametrize("impl", IMPLS)
def test_member_policy_is_a_live_view_for_acting_and_weights(layout, small_net, make_batch, impl) -> None:  # noqa: ANN001
    stacked, singles = _pair(impl, layout, small_net, SACConfig(lr=1e-2), SEEDS[:2])
    policy = stacked.member_policy(1)
    assert isinstance(policy, Policy) and not policy.training
    obs = np.random.default_rng(0).random((4, layout.dim)) * layout.upper_limits()
    before = policy.act(obs, deterministic=True)
    for step in range(4):
        batches = _batches(make_batch, layout, step, members=2)
        stacked.update(_stack(batches))
        for single, batch in zip(singles, batches):
            single.update(batch)
    assert stacked.member_policy(1) is policy and not np.allclose(policy.act(obs, deterministic=True), before)
    np.testing.assert_allclose(policy.act(obs, deterministic=True), singles[1].act(obs, deterministic=True), atol=1e-5)
    np.testing.assert_allclose(stacked.act(1, obs), singles[1].act(obs), atol=1e-5)  # the member's own act stream
    weights, want = stacked.policy_weights(1), singles[1].policy_weights()
    assert weights.keys() == want.keys() and all(w.dtype == np.float32 for w in weights.values())
    for name in want:
        np.testing.assert_allclose(weights[name], want[name], atol=1e-5)
    fresh = Policy(layout, small_net)
    load_policy_weights(fresh, weights)  # the wire format actors load


@pytest.mark.parametrize("impl", IMPLS)
def test_a_stacked_replay_sample_trains_like_its_contiguous_copy(layout, small_net, make_batch, impl) -> None:  # noqa: ANN001
    """StackedReplay's batches are column views of one (K, B, width) gather."""
    replay = StackedReplay(2, layout.dim, 2, 64, seeds=[1, 2])
    for m in range(2):
        b = make_batch(layout, 64, seed=m)
        replay.add_batch(m, b.obs.numpy(), b.act.numpy(), b.rew.numpy(), b.next_obs.numpy(), b.done.numpy() > 0)
    cfg = SACConfig(impl=impl)
    views, copies = (make_stacked_sac(layout, small_net, cfg, [3, 4]) for _ in range(2))
    for step in range(4):
        batch = replay.sample(16, np.array([True, step != 1]))
        assert not batch.obs.is_contiguous()
        active = np.array([True, step != 1])
        assert views.update(batch, active) == copies.update(Batch(*(t.contiguous() for t in batch.transitions)), active)
    for k in range(2):
        _assert_same(views.member_state_dict(k), copies.member_state_dict(k))


def test_bad_batch_or_active_raise_one_line_errors(layout, small_net, make_batch) -> None:  # noqa: ANN001
    stacked = StackedSAC(layout, small_net, SACConfig(), [0, 1])
    batch = _stack([make_batch(layout, 8)] * 2)
    with pytest.raises(ValueError, match=r"obs must be \(2, B, 34\)"):
        stacked.update(_stack([make_batch(layout, 8)] * 3))
    with pytest.raises(ValueError, match="active must be a bool array of shape"):
        stacked.update(batch, np.array([1, 0]))
    assert stacked.updates(0) == 0  # nothing counted
    with pytest.raises(ValueError, match="at least one seed"):
        StackedSAC(layout, small_net, SACConfig(), [])


@pytest.mark.parametrize("impl", IMPLS)
def test_building_and_training_leave_the_global_rng_alone(layout, small_net, make_batch, impl) -> None:  # noqa: ANN001
    torch.manual_seed(0)
    before = torch.random.get_rng_state()
    stacked = make_stacked_sac(layout, small_net, SACConfig(impl=impl), [0, 1])
    stacked.update(_stack([make_batch(layout, 8)] * 2))
    stacked.load_member_state_dict(0, stacked.member_state_dict(1))
    assert torch.equal(torch.random.get_rng_state(), before)


def test_make_stacked_sac_follows_sac_impl(layout, small_net) -> None:  # noqa: ANN001
    assert type(make_stacked_sac(layout, small_net, SACConfig(), [0])) is StackedSAC
    assert type(make_stacked_sac(layout, small_net, SACConfig(impl="autograd"), [0])) is StackedAutogradSAC
    assert issubclass(StackedSAC, StackedBase) and StackedSAC.SINGLE is DelayedSAC
    assert issubclass(StackedAutogradSAC.SINGLE, SACBase)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("impl", IMPLS)
def test_stacked_update_on_cuda_equals_the_single_learner(layout, small_net, make_batch, impl) -> None:  # noqa: ANN001  # pragma: no cover
    stacked, singles = _pair(impl, layout, small_net, SACConfig(device="cuda", lr=1e-3, auto_alpha=True), SEEDS[:2])
    for step in range(6):
        batches = _batches(make_batch, layout, step, members=2)
        active = np.array([True, step != 2])
        got = stacked.update(_stack(batches), active)
        for k, single in enumerate(singles):
            if active[k]:
                want = single.update(batches[k])
                assert got[k] is not None and all(math.isclose(got[k][n], want[n], rel_tol=1e-4, abs_tol=1e-5) for n in want)
    for k, single in enumerate(singles):
        _assert_nets_close(stacked.member_state_dict(k), single.state_dict(), atol=1e-4)
    assert stacked.member_state_dict(0)["q"]["w_obs"].device.type == "cuda"
