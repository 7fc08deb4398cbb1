"""The autograd learner (learner/reference.py) and the fused learner agree; make_sac picks one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.common.config.sections import Config, NetworkConfig, SACConfig, load_config
from scenaug.common.errors import CheckpointError, ConfigError
from scenaug.common.checkpoint import load_checkpoint, save_checkpoint
from scenaug.common.algorithms.sac.reference import AutogradDelayedSAC, make_sac
from scenaug.common.algorithms.sac.learning import DelayedSAC

VARIANTS = [
    ({}, {}),
    ({"policy_dropout": 0.0}, {}),
    ({"log_std_min": -0.1, "log_std_max": 0.1}, {}),  # log σ clamped on some rows
    ({}, {"auto_alpha": True, "alpha": 0.3}),
    ({}, {"policy_delay": 3, "lr": 1e-2, "tau": 0.05}),
]
IDS = ["default", "no-dropout", "clamped-log-std", "auto-alpha", "delay-3-fast"]
MODULES = ("policy", "q", "v", "v_targ")


def _params(learner: DelayedSAC | AutogradDelayedSAC) -> dict[str, list[torch.Tensor]]:
    return {name: [p.detach().clone() for p in getattr(learner, name).parameters()] for name in MODULES}


@pytest.mark.parametrize("net_kw, sac_kw", VARIANTS, ids=IDS)
def test_fused_equals_autograd_over_many_updates(layout, make_batch, net_kw, sac_kw) -> None:  # noqa: ANN001
    """Same seed (so same initial networks and noise) and same batches: the same
    losses on every call and the same parameters after 12 updates, which have
    moved far beyond the tolerance."""
    net_cfg, sac_cfg = NetworkConfig(hidden_units=16, **net_kw), SACConfig(**{"lr": 1e-3, **sac_kw})
    fused, ref = DelayedSAC(layout, net_cfg, sac_cfg, seed=4), AutogradDelayedSAC(layout, net_cfg, sac_cfg, seed=4)
    start = _params(fused)
    assert all(torch.equal(a, b) for n in MODULES for a, b in zip(start[n], _params(ref)[n]))
    for k in range(12):
        batch = make_batch(layout, 24, seed=k)
        m_fused, m_ref = fused.update(batch), ref.update(batch)
        assert m_fused.keys() == m_ref.keys()
        for name in m_fused:
            assert m_fused[name] == pytest.approx(m_ref[name], rel=1e-5, abs=1e-6), (k, name)
        # The gradients too: Adam hides a per-tensor gradient scale from the parameters.
        stepped = ("q", "v", "policy") if m_ref["learner/policy/updated"] else ("q", "v")
        for name in stepped:
            for p_f, p_r in zip(getattr(fused, name).parameters(), getattr(ref, name).parameters(), strict=True):
                torch.testing.assert_close(p_f.grad, p_r.grad, rtol=1e-4, atol=1e-7)
        if sac_cfg.auto_alpha and m_ref["learner/policy/updated"]:
            torch.testing.assert_close(fused.log_alpha.grad, ref.log_alpha.grad, rtol=1e-5, atol=1e-7)
    assert fused.updates == ref.updates == 12 and fused.policy_version == ref.policy_version
    got, want = _params(fused), _params(ref)
    for name in MODULES:
        for g, w in zip(got[name], want[name], strict=True):
            torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-6)
        moved = max((w - s).abs().max().item() for w, s in zip(want[name], start[name]))
        assert moved > 50e-6, name  # trained far beyond the tolerance
    assert fused.alpha == pytest.approx(ref.alpha, rel=1e-6)
    if sac_cfg.auto_alpha:
        assert ref.alpha != sac_kw["alpha"]
    obs = np.random.default_rng(0).random((3, layout.dim))
    np.testing.assert_allclose(fused.act(obs, True), ref.act(obs, True), atol=1e-5)


def test_losses_agree_for_the_same_noise(layout, make_batch) -> None:  # noqa: ANN001
    cfg = SACConfig(auto_alpha=True, alpha=0.2)
    fused = DelayedSAC(layout, NetworkConfig(hidden_units=16), cfg, seed=0)
    ref = AutogradDelayedSAC(layout, NetworkConfig(hidden_units=16), cfg, seed=0)
    batch = make_batch(layout, 16)
    masks, zeta = fused.draw_noise(16)
    got = fused.compute_losses(batch, masks, zeta, update_policy=True)
    want = ref.compute_losses(batch, masks, zeta, update_policy=True)
    for name in got._fields:
        torch.testing.assert_close(getattr(got, name), getattr(want, name).detach(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(got.loss_q, want.loss_q.detach(), rtol=1e-5, atol=1e-6)
    assert ref.compute_losses(batch, masks, zeta, update_policy=False).loss_alpha is None


def test_policy_loss_never_trains_the_critics(layout, make_batch) -> None:  # noqa: ANN001
    """On a policy call the critics' step equals the one from J_Q1 + J_Q2 + J_V alone."""
    cfg = SACConfig(policy_delay=1)
    ref = AutogradDelayedSAC(layout, NetworkConfig(hidden_units=16), cfg, seed=2)
    batch = make_batch(layout, 16)
    masks, zeta = ref.draw_noise(16)
    out = ref.compute_losses(batch, masks, zeta)
    critic_only = torch.autograd.grad(out.loss_q + out.loss_v, ref.critic_params, retain_graph=True)
    ref.gen.set_state(AutogradDelayedSAC(layout, NetworkConfig(hidden_units=16), cfg, seed=2).gen.get_state())
    ref.update(batch)
    for p, g in zip(ref.critic_params, critic_only, strict=True):
        torch.testing.assert_close(p.grad, g)


@pytest.mark.parametrize("auto_alpha", [False, True])
def test_autograd_checkpoint_round_trip_is_bit_identical(tmp_path: Path, layout, make_batch, auto_alpha) -> None:  # noqa: ANN001
    cfg = SACConfig(auto_alpha=auto_alpha, impl="autograd")
    learner = AutogradDelayedSAC(layout, NetworkConfig(hidden_units=16), cfg, seed=3)
    for k in range(3):
        learner.update(make_batch(layout, 16, seed=k))
    save_checkpoint(tmp_path / "c.pt", {"sac": learner.state_dict()})
    restored = AutogradDelayedSAC(layout, NetworkConfig(hidden_units=16), cfg, seed=99)
    restored.load_state_dict(load_checkpoint(tmp_path / "c.pt")["sac"])
    for k in range(3, 6):
        batch = make_batch(layout, 16, seed=k)
        assert learner.update(batch) == restored.update(batch)


def test_checkpoints_name_their_impl_and_old_ones_load_as_fused(tmp_path: Path, layout, small_net, make_batch) -> None:  # noqa: ANN001
    fused = DelayedSAC(layout, small_net, SACConfig(), seed=0)
    fused.update(make_batch(layout, 16))
    state = fused.state_dict()
    assert state["impl"] == "fused"
    with pytest.raises(CheckpointError, match="sac.impl='fused'"):
        AutogradDelayedSAC(layout, small_net, SACConfig(impl="autograd"), seed=0).load_state_dict(state)
    save_checkpoint(tmp_path / "old.pt", {"sac": {k: v for k, v in state.items() if k != "impl"}})
    restored = DelayedSAC(layout, small_net, SACConfig(), seed=5)  # a checkpoint from before sac.impl
    restored.load_state_dict(load_checkpoint(tmp_path / "old.pt")["sac"])
    batch = make_batch(layout, 16, seed=1)
    assert restored.update(batch) == fused.update(batch)
    auto_state = AutogradDelayedSAC(layout, small_net, SACConfig(impl="autograd"), seed=0).state_dict()
    with pytest.raises(CheckpointError, match="sac.impl='autograd'"):
        DelayedSAC(layout, small_net, SACConfig(), seed=0).load_state_dict(auto_state)


def test_make_sac_follows_sac_impl(layout, small_net) -> None:  # noqa: ANN001
    assert type(make_sac(layout, small_net, SACConfig(), seed=0)) is DelayedSAC
    assert type(make_sac(layout, small_net, SACConfig(impl="autograd"), seed=0)) is AutogradDelayedSAC
    assert load_config("sac_sr", ["sac.impl=autograd"]).sac.impl == "autograd"
    assert Config().sac.impl == "fused"
    with pytest.raises(ConfigError, match="sac.impl"):
        load_config("sac_sr", ["sac.impl=jax"])
