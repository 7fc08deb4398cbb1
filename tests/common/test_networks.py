"""Policy, twin Q and the weight wire format (common/networks.py)."""

from __future__ import annotations

import warnings

import math

import numpy as np
import pytest
import torch

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig
from scenaug.common.errors import ScenaugError, WeightsError
from scenaug.common.networks import (
    Policy,
    TwinQ,
    ValueNet,
    build_policy,
    load_policy_weights,
    policy_weights,
    resolve_device,
)

torch.set_num_threads(1)
LAYOUT = ObsLayout(30, 5.0, 10.0, 0.5, math.pi / 2)


def _analytic_log_prob(mu: np.ndarray, log_std: np.ndarray, u: np.ndarray) -> np.ndarray:
    """log density of tanh(N(μ, σ)) at tanh(u), in float64, written independently:
    log N(u) - log(1 - tanh² u) with log(1 - tanh² u) = -2 log cosh u."""
    sigma = np.exp(log_std)
    log_normal = -0.5 * ((u - mu) / sigma) ** 2 - log_std - 0.5 * np.log(2 * np.pi)
    log_cosh = np.logaddexp(u, -u) - np.log(2.0)
    return (log_normal + 2.0 * log_cosh).sum(-1)


def test_log_prob_matches_float64_change_of_variables() -> None:
    g = torch.Generator().manual_seed(0)
    mu = torch.randn(500, 2, generator=g) * 3.0
    log_std = torch.rand(500, 2, generator=g) * 4.0 - 3.0
    zeta = torch.randn(500, 2, generator=g)
    zeta[:5] = 8.0  # far tail: |u| up to ~25, where a naive log(1 - a²) is -inf in float32
    a, log_prob = Policy.squash(mu, log_std, zeta)
    u = mu.double() + log_std.double().exp() * zeta.double()
    expected = _analytic_log_prob(mu.double().numpy(), log_std.double().numpy(), u.numpy())
    assert torch.isfinite(log_prob).all()
    np.testing.assert_allclose(log_prob.numpy(), expected, rtol=1e-4, atol=2e-3)
    np.testing.assert_allclose(a.numpy(), np.tanh(u.numpy()), atol=1e-6)


def test_log_prob_is_the_density_of_the_samples() -> None:
    """Histogram of 400k samples against the density integrated over each bin."""
    g = torch.Generator().manual_seed(1)
    mu_1, ls_1 = torch.tensor([0.4, -0.8]), torch.tensor([-0.5, -0.7])
    n = 400_000
    zeta = torch.randn(n, 2, generator=g)
    a, _ = Policy.squash(mu_1.expand(n, 2), ls_1.expand(n, 2), zeta)
    bins = 12
    counts, _, _ = np.histogram2d(a[:, 0].numpy(), a[:, 1].numpy(), bins=bins, range=[[-1, 1], [-1, 1]])
    # Density on a fine grid: invert a -> u -> ζ and evaluate log π at that ζ.
    k = 20  # grid points per bin per axis
    centres = (np.arange(bins * k) + 0.5) / (bins * k) * 2 - 1
    ga, gb = np.meshgrid(centres, centres, indexing="ij")
    grid_a = torch.tensor(np.stack([ga.ravel(), gb.ravel()], -1), dtype=torch.float32)
    u = torch.atanh(grid_a)
    m = grid_a.shape[0]
    zeta_grid = (u - mu_1) / ls_1.exp()
    _, log_p = Policy.squash(mu_1.expand(m, 2), ls_1.expand(m, 2), zeta_grid)
    cell = (2.0 / (bins * k)) ** 2
    mass = (log_p.exp().numpy() * cell).reshape(bins, k, bins, k).sum(axis=(1, 3))
    assert abs(mass.sum() - 1.0) < 5e-3
    np.testing.assert_allclose(counts / n, mass, atol=3e-3)


def test_inputs_are_normalised_by_layout_limits() -> None:
    cfg = NetworkConfig(hidden_units=8, policy_dropout=0.0)
    policy = Policy(LAYOUT, cfg)
    np.testing.assert_array_equal(policy.obs_scale.numpy(), 1.0 / LAYOUT.upper_limits())
    obs = torch.from_numpy(LAYOUT.upper_limits()).unsqueeze(0)
    first = policy.hidden[0]
    with torch.no_grad():
        expected_pre = first(torch.ones(1, LAYOUT.dim))
        got_pre = first(obs * policy.obs_scale)
    torch.testing.assert_close(got_pre, expected_pre)
    assert torch.equal(ValueNet(LAYOUT, cfg).obs_scale, policy.obs_scale)
    assert torch.equal(TwinQ(LAYOUT, cfg).obs_scale, policy.obs_scale)


def test_twin_q_equals_two_plain_mlps() -> None:
    q = TwinQ(LAYOUT, NetworkConfig(hidden_units=24))
    g = torch.Generator().manual_seed(0)
    obs = torch.rand(7, LAYOUT.dim, generator=g) * torch.from_numpy(LAYOUT.upper_limits())
    act = torch.rand(7, 2, generator=g) * 2 - 1
    both = q(obs, act)
    assert both.shape == (2, 7)
    for i in range(2):
        torch.testing.assert_close(both[i], q.member(i, obs, act), rtol=1e-5, atol=1e-6)
    assert not torch.allclose(both[0], both[1])  # members are initialised independently


def test_act_shapes_bounds_and_determinism() -> None:
    policy = build_policy(LAYOUT, NetworkConfig())
    obs = np.random.default_rng(0).uniform(0, 1, (5, LAYOUT.dim)) * LAYOUT.upper_limits()
    a1 = policy.act(obs[0], deterministic=False, generator=torch.Generator().manual_seed(3))
    assert a1.shape == (2,) and a1.dtype == np.float32
    batch = policy.act(obs, deterministic=False, generator=torch.Generator().manual_seed(3))
    assert batch.shape == (5, 2) and np.all(np.abs(batch) <= 1.0)
    again = policy.act(obs, deterministic=False, generator=torch.Generator().manual_seed(3))
    np.testing.assert_array_equal(batch, again)
    det = policy.act(obs, deterministic=True)
    mu, _ = policy(torch.as_tensor(obs, dtype=torch.float32))
    np.testing.assert_allclose(det, torch.tanh(mu).detach().numpy(), atol=1e-7)
    with pytest.raises(ValueError, match="obs must be"):
        policy.act(np.zeros(LAYOUT.dim + 1), deterministic=True)


def test_acting_never_uses_dropout() -> None:
    policy = Policy(LAYOUT, NetworkConfig(policy_dropout=0.5))
    obs = np.ones((4, LAYOUT.dim), np.float32)
    policy.train()
    train_mode = policy.act(obs, False, torch.Generator().manual_seed(1))
    policy.eval()
    eval_mode = policy.act(obs, False, torch.Generator().manual_seed(1))
    np.testing.assert_array_equal(train_mode, eval_mode)


def test_dropout_masks_keep_rate_and_scale() -> None:
    policy = Policy(LAYOUT, NetworkConfig(hidden_units=100, policy_dropout=0.1))
    masks = policy.dropout_masks(1000, torch.Generator().manual_seed(0))
    assert masks is not None and masks.shape == (3, 1000, 100)
    values = torch.unique(masks)
    torch.testing.assert_close(values, torch.tensor([0.0, 1.0 / 0.9]))
    keep = (masks > 0).float().mean().item()
    assert abs(keep - 0.9) < 0.003  # 300k Bernoulli(0.9) draws: sd 5.5e-4
    assert Policy(LAYOUT, NetworkConfig(policy_dropout=0.0)).dropout_masks(10) is None


def test_weights_round_trip_gives_identical_actions() -> None:
    src = Policy(LAYOUT, NetworkConfig())
    dst = build_policy(LAYOUT, NetworkConfig())
    weights = policy_weights(src)
    assert all(isinstance(v, np.ndarray) and v.dtype == np.float32 for v in weights.values())
    load_policy_weights(dst, weights)
    obs = np.full((3, LAYOUT.dim), 0.5, np.float32)
    np.testing.assert_array_equal(src.act(obs, True), dst.act(obs, True))


def test_read_only_weights_from_the_wire_load_without_a_warning() -> None:
    """The codec hands out read-only arrays; loading them used to print torch's
    'NumPy array is not writable' warning in every actor log."""
    src, dst = Policy(LAYOUT, NetworkConfig()), build_policy(LAYOUT, NetworkConfig())
    frozen = {}
    for name, arr in policy_weights(src).items():
        view = np.frombuffer(arr.tobytes(), dtype=np.float32).reshape(arr.shape)  # as the wire decodes
        assert not view.flags.writeable
        frozen[name] = view
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_policy_weights(dst, frozen)
    obs = np.full((3, LAYOUT.dim), 0.5, np.float32)
    np.testing.assert_array_equal(src.act(obs, True), dst.act(obs, True))


@pytest.mark.parametrize(
    "corrupt, match",
    [
        (lambda w: w.pop("head.bias"), "missing tensor 'head.bias'"),
        (lambda w: w.__setitem__("extra", np.zeros(1, np.float32)), "unexpected tensor 'extra'"),
        (lambda w: w.__setitem__("head.weight", np.zeros((3, 3), np.float32)), "'head.weight' has shape"),
        (lambda w: w.__setitem__("head.bias", w["head.bias"].astype(np.float64)), "'head.bias' has dtype float64"),
        (lambda w: w["hidden.1.weight"].__setitem__((0, 0), np.nan), "'hidden.1.weight' has non-finite"),
        (lambda w: w.__setitem__("obs_scale", w["obs_scale"] * 2), "obs_scale' differs"),
    ],
)
def test_bad_weights_raise_naming_the_tensor(corrupt, match) -> None:  # noqa: ANN001
    policy = build_policy(LAYOUT, NetworkConfig())
    before = policy_weights(policy)
    weights = policy_weights(Policy(LAYOUT, NetworkConfig()))
    corrupt(weights)
    with pytest.raises(WeightsError, match=match) as info:
        load_policy_weights(policy, weights)
    assert isinstance(info.value, ScenaugError) and "\n" not in str(info.value)
    after = policy_weights(policy)
    assert all(np.array_equal(before[k], after[k]) for k in before)  # nothing half-loaded


def test_resolve_device() -> None:
    assert resolve_device("cpu").type == "cpu"
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_policy_runs_on_cuda() -> None:  # pragma: no cover - GPU machines only
    policy = build_policy(LAYOUT, NetworkConfig()).to("cuda")
    out = policy.act(np.ones((2, LAYOUT.dim)), False, torch.Generator("cuda").manual_seed(0))
    assert out.shape == (2, 2)
