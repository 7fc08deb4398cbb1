"""`scenaug export`: onnxruntime matches the torch policy; metadata; refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from robot_testing import CHECKPOINT

from scenaug.actors.world.env import NavEnv
from scenaug.common.augment import ObsLayout, action_to_velocity
from scenaug.common.config.sections import load_config, to_dict
from scenaug.common.errors import CheckpointError
from scenaug.common.networks import build_policy, policy_weights
from scenaug.deploy.cli import main
from scenaug.deploy.evaluate import load_policy
from scenaug.deploy.robot.export import export
from scenaug.deploy.robot.policy import OnnxPolicy
from scenaug.common.checkpoint import save_checkpoint

PARITY_TOL = 1e-5


def episode_observations(act: object, count: int, seed: int = 0) -> np.ndarray:
    """Observations the torch policy meets when it drives env3 (random starts and goals)."""
    env = NavEnv(map="env3", evaluation=True)
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while len(out) < count:
        obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
        done = False
        while not done and len(out) < count:
            out.append(obs)
            obs, _, term, trunc, _ = env.step(act(obs))  # type: ignore[operator]
            done = term or trunc
    return np.stack(out).astype(np.float32)


@pytest.mark.slow
def test_onnxruntime_matches_the_torch_policy_on_10k_observations(onnx_path: Path) -> None:
    agent, cfg, _ = load_policy(CHECKPOINT)
    layout = ObsLayout.from_env(cfg.env)
    rng = np.random.default_rng(1)
    lo, hi = layout.lower_limits(), layout.upper_limits()
    random_obs = rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), size=(5000, layout.dim)).astype(np.float32)
    real_obs = episode_observations(lambda o: agent.act(o, deterministic=True), 5000)
    obs = np.concatenate([random_obs, real_obs])
    torch_action = agent.act(obs, deterministic=True)
    action, velocity = OnnxPolicy.load(onnx_path).run(obs)
    err = float(np.abs(action - torch_action).max())
    print(f"parity: max |onnx - torch| = {err:.2e} over {len(obs)} observations")
    assert err <= PARITY_TOL
    expected_v = np.array([action_to_velocity(a, cfg.env.v_max, cfg.env.w_max) for a in torch_action[:500]])
    np.testing.assert_allclose(velocity[:500], expected_v, rtol=0, atol=1e-5)


def test_metadata_describes_the_policy_and_its_training_world(onnx_path: Path) -> None:
    info = OnnxPolicy.load(onnx_path).info
    assert (info.lidar.fov_deg, info.lidar.beams, info.lidar.sectors, info.lidar.range_m) == (270.0, 1080, 30, 5.0)
    assert (info.v_max, info.w_max, info.control_period_s) == (0.5, pytest.approx(np.pi / 2), 0.2)
    assert info.method == {"name": "sac_sr", "algorithm": "delayed_sac", "map": "env3"}
    assert info.policy_version > 0 and "mean_score" in info.scores and len(info.scores["scores"]) == 8  # type: ignore[arg-type]
    assert info.obs_dim == 34 and info.upper[30] == 10.0 and info.lower[30] == 0.0
    import onnx

    props = {p.key: p.value for p in onnx.load(str(onnx_path)).metadata_props}
    assert json.loads(props["scenaug/observation"])["dim"] == 34


def test_a_fresh_sac_v2_policy_exports_too(tmp_path: Path) -> None:
    cfg = load_config("sacv2_sr")
    torch.manual_seed(0)
    policy = build_policy(ObsLayout.from_env(cfg.env), cfg.network)
    ckpt = tmp_path / "best.pt"
    save_checkpoint(ckpt, {"kind": "scenaug-policy", "policy": policy_weights(policy), "config": to_dict(cfg)})
    export(ckpt, tmp_path / "p.onnx")
    obs = np.random.default_rng(0).uniform(0, 1, (64, 34)).astype(np.float32) * policy_weights(policy)["obs_scale"] ** -1
    action, _ = OnnxPolicy.load(tmp_path / "p.onnx").run(obs)
    assert np.abs(action - policy.act(obs, deterministic=True)).max() <= PARITY_TOL


def test_other_algorithms_are_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = to_dict(load_config("sac_sr"))
    cfg["algorithm"]["name"] = "ddpg_sg"
    ckpt = tmp_path / "best.pt"
    save_checkpoint(ckpt, {"kind": "scenaug-policy", "policy": {"actor.0.weight": np.zeros((2, 2), np.float32)}, "config": cfg})
    assert main(["export", str(ckpt), "--out", str(tmp_path / "p.onnx")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "'ddpg_sg' cannot be exported" in err
    assert not (tmp_path / "p.onnx").exists()


def test_a_missing_checkpoint_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="no such file"):
        export(tmp_path / "nope.pt", tmp_path / "p.onnx")
