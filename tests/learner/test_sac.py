"""Delayed SAC update (learner/sac.py): targets, gradients, delay, Polyak step."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from scenaug.common.config.sections import NetworkConfig, SACConfig
from scenaug.common.errors import CheckpointError
from scenaug.common.algorithms.sac.fused import policy_forward
from scenaug.common.algorithms.sac.learning import DelayedSAC


def _clone(learner: DelayedSAC) -> DelayedSAC:
    other = DelayedSAC(learner.layout, learner.net_cfg, learner.cfg, seed=12345)
    other.load_state_dict(learner.state_dict())
    return other


def _hand_losses(ref: DelayedSAC, batch, masks, zeta):  # noqa: ANN001, ANN202
    """The losses of the module docstring, written out with plain per-member Q
    passes and a float64 log-density, on the reference learner's networks."""
    s, a, r, s2, d = batch.transitions
    gamma, alpha = ref.cfg.gamma, ref.alpha
    mu, log_std = ref.policy(s, masks)
    u = mu + log_std.exp() * zeta
    a_new = torch.tanh(u)
    log_prob = (
        -0.5 * zeta.double() ** 2
        - log_std.double()
        - 0.5 * math.log(2 * math.pi)
        - torch.log1p(-torch.tanh(u.double()) ** 2)
    ).sum(-1)
    q_params = list(ref.q.parameters())
    saved = [p.detach().clone() for p in q_params]
    q1_new, q2_new = ref.q.member(0, s, a_new), ref.q.member(1, s, a_new)
    min_q_new = torch.minimum(q1_new, q2_new)
    with torch.no_grad():
        y_q = r + gamma * (1 - d) * ref.v_targ(s2)
        y_v = min_q_new - alpha * log_prob.float()
    j_q = ((ref.q.member(0, s, a) - y_q) ** 2).mean() + ((ref.q.member(1, s, a) - y_q) ** 2).mean()
    j_v = ((ref.v(s) - y_v) ** 2).mean()
    j_pi = (alpha * log_prob.float() - min_q_new).mean()
    assert all(torch.equal(p, q) for p, q in zip(saved, q_params))
    return y_q, y_v, j_q, j_v, j_pi, log_prob


def test_targets_match_hand_computation(layout, small_net, make_batch) -> None:  # noqa: ANN001
    learner = DelayedSAC(layout, small_net, SACConfig(gamma=0.9, alpha=0.2), seed=0)
    batch = make_batch(layout, 16)
    masks, zeta = learner.draw_noise(16)
    out = learner.compute_losses(batch, masks, zeta, update_policy=True)
    y_q, y_v, j_q, j_v, j_pi, log_prob = _hand_losses(learner, batch, masks, zeta)
    torch.testing.assert_close(out.q_target, y_q)
    torch.testing.assert_close(out.v_target, y_v, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(out.log_prob.double(), log_prob, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(out.loss_q, j_q, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out.loss_v, j_v, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out.loss_policy, j_pi, rtol=1e-4, atol=1e-5)
    # Terminal rows do not bootstrap; a timeout (done = 0) does.
    term = batch.done == 1
    torch.testing.assert_close(out.q_target[term], batch.rew[term])


@pytest.mark.parametrize(
    "net_kw, sac_kw",
    [
        ({}, {}),
        ({"policy_dropout": 0.0}, {}),
        ({"log_std_min": -0.1, "log_std_max": 0.1}, {}),  # some of log σ clamped, some not (asserted below)
        ({}, {"auto_alpha": True, "alpha": 0.3}),
    ],
    ids=["default", "no-dropout", "clamped-log-std", "auto-alpha"],
)
def test_update_optimises_exactly_the_hand_losses(layout, make_batch, net_kw, sac_kw) -> None:  # noqa: ANN001
    """The gradients the update applies (hand-written backward passes) equal the
    autograd gradients of the hand-written J_Q, J_V, J_π and J(α): in particular
    J_π never reaches the critics."""
    learner = DelayedSAC(layout, NetworkConfig(hidden_units=16, **net_kw), SACConfig(**sac_kw), seed=1)
    batch = make_batch(layout, 16, seed=2)
    learner.update(make_batch(layout, 16, seed=3))  # call 1; call 2 below updates the policy
    ref = _clone(learner)
    gen_state = learner.gen.get_state()
    masks, zeta = ref.draw_noise(16)
    ref.gen.set_state(gen_state)
    _, _, j_q, j_v, j_pi, log_prob = _hand_losses(ref, batch, masks, zeta)
    if "log_std_max" in net_kw:  # the clamp is really exercised, both ways
        with torch.no_grad():
            raw_log_std = policy_forward(ref.policy, batch.obs, masks)[2][-1][:, 2:]
        clamped = raw_log_std.abs() > net_kw["log_std_max"]
        assert clamped.any() and not clamped.all()
    metrics = learner.update(batch)
    assert metrics["learner/policy/updated"] == 1.0
    for name, loss in (("q", j_q), ("v", j_v), ("policy", j_pi)):
        expected = torch.autograd.grad(loss, list(getattr(ref, name).parameters()), retain_graph=True)
        got = [p.grad for p in getattr(learner, name).parameters()]
        for g_exp, g_got in zip(expected, got, strict=True):
            torch.testing.assert_close(g_got, g_exp, rtol=1e-4, atol=1e-6)
    if learner.cfg.auto_alpha:
        j_alpha = -(ref.log_alpha * (log_prob.float().detach() + ref.cfg.target_entropy)).mean()
        (expected,) = torch.autograd.grad(j_alpha, [ref.log_alpha])
        torch.testing.assert_close(learner.log_alpha.grad, expected, rtol=1e-4, atol=1e-6)


def test_policy_updates_every_second_call_and_target_moves_by_tau(layout, small_net, make_batch) -> None:  # noqa: ANN001
    cfg = SACConfig(tau=0.05, lr=1e-2, target_update_every=1)
    learner = DelayedSAC(layout, small_net, cfg, seed=0)
    flags = []
    for k in range(6):
        pol0 = [p.detach().clone() for p in learner.policy.parameters()]
        q0 = [p.detach().clone() for p in learner.q.parameters()]
        targ0 = [p.detach().clone() for p in learner.v_targ.parameters()]
        metrics = learner.update(make_batch(layout, 16, seed=k))
        flags.append(metrics["learner/policy/updated"])
        moved = any(not torch.equal(a, b) for a, b in zip(pol0, learner.policy.parameters()))
        assert moved == (metrics["learner/policy/updated"] == 1.0)
        assert all(not torch.equal(a, b) for a, b in zip(q0, learner.q.parameters()))
        for t0, v, t1 in zip(targ0, learner.v.parameters(), learner.v_targ.parameters()):
            torch.testing.assert_close(t1, cfg.tau * v.detach() + (1 - cfg.tau) * t0, rtol=1e-6, atol=1e-7)
    assert flags == [0.0, 1.0, 0.0, 1.0, 0.0, 1.0]
    assert learner.updates == 6 and learner.policy_version == 3


def test_metrics_names_and_values(layout, small_net, make_batch) -> None:  # noqa: ANN001
    learner = DelayedSAC(layout, small_net, SACConfig(), seed=0)
    metrics = learner.update(make_batch(layout))
    assert set(metrics) == {
        "learner/loss/q1", "learner/loss/q2", "learner/loss/v", "learner/loss/policy", "learner/alpha",
        "learner/q/mean", "learner/policy/entropy", "learner/policy/updated",
    }
    assert all(isinstance(v, float) and math.isfinite(v) for v in metrics.values())
    assert metrics["learner/alpha"] == 0.01


def test_auto_alpha_moves_alpha_on_policy_steps(layout, small_net, make_batch) -> None:  # noqa: ANN001
    learner = DelayedSAC(layout, small_net, SACConfig(auto_alpha=True, alpha=0.5, lr=1e-2), seed=0)
    a0 = learner.alpha
    learner.update(make_batch(layout, seed=0))
    assert learner.alpha == a0  # no policy (and α) step on call 1
    learner.update(make_batch(layout, seed=1))
    assert learner.alpha != a0


def test_update_is_a_pure_function_of_state_and_batch(layout, small_net, make_batch) -> None:  # noqa: ANN001
    a = DelayedSAC(layout, small_net, SACConfig(), seed=7)
    b = DelayedSAC(layout, small_net, SACConfig(), seed=7)
    torch.manual_seed(0)
    torch.rand(5)  # the global RNG must not matter
    for k in range(3):
        batch = make_batch(layout, seed=k)
        assert a.update(batch) == b.update(batch)
    np.testing.assert_array_equal(a.act(np.ones(layout.dim)), b.act(np.ones(layout.dim)))


def test_v2_variant_has_no_dropout(layout, make_batch) -> None:  # noqa: ANN001
    learner = DelayedSAC(layout, NetworkConfig(hidden_units=16, policy_dropout=0.0), SACConfig(), seed=0)
    masks, _ = learner.draw_noise(8)
    assert masks is None
    learner.update(make_batch(layout, 8))


def test_load_state_dict_rejects_mismatch(layout, small_net, make_batch) -> None:  # noqa: ANN001
    state = DelayedSAC(layout, small_net, SACConfig(), seed=0).state_dict()
    wider = DelayedSAC(layout, NetworkConfig(hidden_units=32), SACConfig(), seed=0)
    with pytest.raises(CheckpointError, match="does not fit"):
        wider.load_state_dict(state)
    with pytest.raises(CheckpointError, match="auto_alpha"):
        DelayedSAC(layout, small_net, SACConfig(auto_alpha=True), seed=0).load_state_dict(state)
    del state["optim"]
    with pytest.raises(CheckpointError, match="lacks 'optim'"):
        DelayedSAC(layout, small_net, SACConfig(), seed=0).load_state_dict(state)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_update_on_cuda(layout, small_net, make_batch) -> None:  # noqa: ANN001  # pragma: no cover
    learner = DelayedSAC(layout, small_net, SACConfig(device="cuda"), seed=0)
    metrics = learner.update(make_batch(layout))
    assert math.isfinite(metrics["learner/loss/q1"])


@pytest.mark.parametrize("impl", ["fused", "autograd"])
def test_target_v_moves_on_every_nth_critic_update(layout, small_net, make_batch, impl: str) -> None:  # noqa: ANN001
    """The default ``sac.target_update_every=2`` is the authors' period (1 moves it on every update)."""
    from scenaug.common.algorithms.sac.reference import make_sac

    assert SACConfig().target_update_every == 2
    sac = make_sac(layout, small_net, SACConfig(impl=impl), seed=3)
    moved = []
    for i in range(6):
        before = [p.clone() for p in sac.v_targ.parameters()]
        sac.update(make_batch(layout, seed=i))
        moved.append(any(not torch.equal(a, b) for a, b in zip(before, sac.v_targ.parameters())))
    assert moved == [False, True] * 3
