"""The fused machinery (learner/fused.py): stacked critics and flat parameters."""

from __future__ import annotations

import torch

from scenaug.common.config.sections import NetworkConfig
from scenaug.common.networks import Policy, TwinQ, ValueNet
from scenaug.common.algorithms.sac.fused import CriticGroup, flatten_parameters, policy_forward


def _inputs(layout, n: int = 9) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:  # noqa: ANN001
    g = torch.Generator().manual_seed(0)
    obs = torch.rand(n, layout.dim, generator=g) * torch.from_numpy(layout.upper_limits())
    return obs, torch.rand(n, 2, generator=g) * 2 - 1, torch.rand(n, 2, generator=g) * 2 - 1


def test_critic_group_computes_the_modules_and_shares_their_parameters(layout) -> None:  # noqa: ANN001
    cfg = NetworkConfig(hidden_units=12)
    q, v = TwinQ(layout, cfg), ValueNet(layout, cfg)
    obs, act, act_new = _inputs(layout)
    with torch.no_grad():
        want = (q(obs, act), v(obs), q(obs, act_new))
        group = CriticGroup(q, v)
        values, q_new, _ = group.forward(obs, act, act_new)
    torch.testing.assert_close(values[:2], want[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(values[2], want[1], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(q_new, want[2], rtol=1e-5, atol=1e-6)
    n_params = sum(p.numel() for p in [*q.parameters(), *v.parameters()])
    assert group.flat.numel() == n_params
    with torch.no_grad():
        group.flat.add_(0.01)  # the modules see every change of the flat tensor
        torch.testing.assert_close(group.forward(obs, act, act_new)[0][2], v(obs), rtol=1e-5, atol=1e-6)
    assert all(p.grad is not None and p.grad.data_ptr() != 0 for p in q.parameters())


def test_flatten_parameters_rebinds_data_and_grad_as_views(layout) -> None:  # noqa: ANN001
    policy = Policy(layout, NetworkConfig(hidden_units=8, policy_dropout=0.0))
    obs = _inputs(layout)[0]
    before = policy(obs)
    state = {k: t.clone() for k, t in policy.state_dict().items()}
    flat = flatten_parameters(list(policy.parameters()))
    assert flat.numel() == sum(p.numel() for p in policy.parameters())
    torch.testing.assert_close(policy(obs), before)
    with torch.no_grad():
        flat.zero_()
    assert all(torch.count_nonzero(p) == 0 for p in policy.parameters())
    policy.load_state_dict(state)  # writes through into flat
    torch.testing.assert_close(flat.detach(), torch.cat([state[k].reshape(-1) for k, _ in policy.named_parameters()]))
    flat.grad.fill_(2.0)
    assert all(torch.all(p.grad == 2.0) for p in policy.parameters())


def test_policy_forward_equals_the_module(layout) -> None:  # noqa: ANN001
    policy = Policy(layout, NetworkConfig(hidden_units=8, log_std_min=-0.5, log_std_max=0.5))
    obs = _inputs(layout)[0]
    masks = policy.dropout_masks(obs.shape[0], torch.Generator().manual_seed(1))
    with torch.no_grad():
        mu, log_std, saved = policy_forward(policy, obs, masks)
        want_mu, want_log_std = policy(obs, masks)
    torch.testing.assert_close(mu, want_mu)
    torch.testing.assert_close(log_std, want_log_std)
    assert len(saved) == len(policy.hidden) + 2 and saved[-1].shape == (obs.shape[0], 4)
