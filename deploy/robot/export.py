"""`scenaug export CKPT --out policy.onnx`: the deterministic policy as one ONNX file.

The graph is written directly with ``onnx.helper`` from the checkpoint's wire
weights rather than traced by ``torch.onnx.export``: the policy is a small MLP,
so the graph is four Gemm nodes, and building it by hand needs no exporter
(torch 2.13's default dynamo exporter wants onnxscript), no tracing and no
torch at all beyond reading the checkpoint. Per row s of the input::

    h_0 = s                                   (34 raw values, metres and radians)
    h_1 = LeakyReLU(h_0 (W_1 diag(c))^T + b_1)   c = obs_scale = 1 / upper limits (folded in)
    h_l = LeakyReLU(h_{l-1} W_l^T + b_l)      l = 2 .. L
    mu  = h_L W_mu^T + b_mu                   (the first two rows of the head)
    action   = tanh(mu)                       in [-1, 1]^2
    velocity = action * (v_max/2, w_max) + (v_max/2, 0)   = (v, w), augment.action_to_velocity

The model's metadata (``metadata_props``, read back with onnxruntime's
``custom_metadata_map``) holds what a robot needs to feed it: see
:data:`METADATA_KEYS`. Only SAC policies are exported (registry lines with ``onnx_policy``:
delayed SAC, SAC-v2).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from scenaug.common.augment import ObsLayout
from scenaug.common.config.method import algorithms
from scenaug.common.config.sections import Config, load_config
from scenaug.common.errors import CheckpointError
from scenaug.deploy.robot.policy import FORMAT


OPSET = 17
SCORE_KEYS = ("policy_version", "env_steps", "selected_on", "validation_mean", "validation_scores", "mean_score", "scores")
"""What a checkpoint says about the policy's scores (best.pt: validation suite and test tasks)."""
OBS_NAMES = "r_0 .. r_{N-1} (min-pooled LiDAR sectors, m, clockwise-most first), d_goal (m), phi_goal (rad, robot frame), v (m/s), w (rad/s)"
METADATA_KEYS = (
    "scenaug/format", "scenaug/observation", "scenaug/v_max", "scenaug/w_max", "scenaug/lidar",
    "scenaug/control_period_s", "scenaug/goal_tolerance_m", "scenaug/method", "scenaug/policy_version",
    "scenaug/scores",
)


def read_checkpoint(path: Path) -> tuple[dict[str, np.ndarray], Config, dict[str, Any]]:
    """The policy's wire weights, the training config and the score metadata of a checkpoint."""
    from scenaug.common.checkpoint import load_checkpoint  # the only torch use: reading the file

    state = load_checkpoint(path)
    if not isinstance(state.get("config"), dict):
        raise CheckpointError(f"{path}: has no config; not a scenaug checkpoint")
    cfg = load_config(state["config"])
    exportable = [spec.name for spec in algorithms().values() if spec.onnx_policy]
    if cfg.algorithm.name not in exportable:
        raise CheckpointError(
            f"{path}: algorithm {cfg.algorithm.name!r} cannot be exported (only {', '.join(exportable)} policies)"
        )
    tensors = state.get("policy") or state.get("sac", {}).get("policy")
    if not isinstance(tensors, dict):
        raise CheckpointError(f"{path}: holds no policy weights")
    weights: dict[str, np.ndarray] = {str(k): np.asarray(v.numpy() if hasattr(v, "numpy") else v, dtype=np.float32) for k, v in tensors.items()}
    meta: dict[str, Any] = {k: state[k] for k in SCORE_KEYS if k in state}
    evals = json.loads(state["evals"]) if isinstance(state.get("evals"), str) else []
    if evals and "mean_score" not in meta:  # a serial trainer's checkpoint: its last evaluation
        meta.update({"mean_score": evals[-1].get("mean"), "scores": evals[-1].get("scores")})
    algo = state.get("algorithm")
    algo = algo if isinstance(algo, dict) else {}
    if "policy_version" not in meta and "updates" in algo:  # serial: the version is the update count
        meta["policy_version"] = int(algo["updates"])
    return weights, cfg, meta


def _layers(weights: dict[str, np.ndarray], cfg: Config) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W, b) of each Gemm, obs_scale folded into the first, the head cut to μ."""
    n = cfg.network.hidden_layers
    expected = {f"hidden.{i}.{p}" for i in range(n) for p in ("weight", "bias")} | {"head.weight", "head.bias", "obs_scale"}
    if set(weights) != expected:
        odd = sorted(set(weights) ^ expected)
        raise CheckpointError(f"policy weights do not match a {n}-layer SAC policy (tensor {odd[0]!r})")
    layers = [(weights[f"hidden.{i}.weight"], weights[f"hidden.{i}.bias"]) for i in range(n)]
    w0, b0 = layers[0]
    layers[0] = (w0 * weights["obs_scale"][None, :], b0)
    half = weights["head.weight"].shape[0] // 2
    layers.append((weights["head.weight"][:half], weights["head.bias"][:half]))
    return layers


def build_model(weights: dict[str, np.ndarray], cfg: Config, meta: dict[str, Any]) -> onnx.ModelProto:
    """The ONNX model: observation (N, 34) float32 -> action (N, 2), velocity (N, 2)."""
    layout = ObsLayout.from_env(cfg.env)
    layers = _layers(weights, cfg)
    inits, nodes, x = [], [], "observation"
    for i, (w, b) in enumerate(layers):
        inits += [numpy_helper.from_array(w.astype(np.float32), f"W{i}"), numpy_helper.from_array(b.astype(np.float32), f"b{i}")]
        nodes.append(helper.make_node("Gemm", [x, f"W{i}", f"b{i}"], [f"z{i}"], transB=1))
        x = f"z{i}"
        if i < len(layers) - 1:
            nodes.append(helper.make_node("LeakyRelu", [x], [f"h{i}"], alpha=float(cfg.network.leaky_relu_slope)))
            x = f"h{i}"
    half_v = 0.5 * cfg.env.v_max
    inits += [
        numpy_helper.from_array(np.array([half_v, cfg.env.w_max], dtype=np.float32), "vel_scale"),
        numpy_helper.from_array(np.array([half_v, 0.0], dtype=np.float32), "vel_offset"),
    ]
    nodes += [
        helper.make_node("Tanh", [x], ["action"]),
        helper.make_node("Mul", ["action", "vel_scale"], ["vel_scaled"]),
        helper.make_node("Add", ["vel_scaled", "vel_offset"], ["velocity"]),
    ]
    graph = helper.make_graph(
        nodes, "scenaug_policy",
        [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["batch", layout.dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 2]),
         helper.make_tensor_value_info("velocity", TensorProto.FLOAT, ["batch", 2])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="scenaug")
    model.ir_version = 8  # readable by onnxruntime >= 1.10 on a robot's older image
    model.doc_string = "scenaug deterministic policy tanh(mu(s)); input normalisation folded into the first layer"
    helper.set_model_props(model, metadata(cfg, meta))
    onnx.checker.check_model(model)
    return model


def metadata(cfg: Config, meta: dict[str, Any]) -> dict[str, str]:
    """Every metadata value as a string (JSON for structures)."""
    layout = ObsLayout.from_env(cfg.env)
    env = cfg.env
    observation = {
        "dim": layout.dim, "sectors": layout.pooled_beams, "goal_dist": layout.goal_dist,
        "goal_angle": layout.goal_angle, "v": layout.v, "w": layout.w,
        "upper_limits": [float(u) for u in layout.upper_limits()],
        "lower_limits": [float(u) for u in layout.lower_limits()], "names": OBS_NAMES,
        "goal_dist_cap": layout.goal_dist_cap,
    }
    lidar = {
        "fov_deg": env.lidar_fov_deg, "beams": env.lidar_beams, "sectors": env.pooled_beams,
        "range_m": env.lidar_range_m, "no_return_m": env.lidar_no_return_m or env.lidar_range_m,
    }
    scores = {k: meta[k] for k in SCORE_KEYS if k in meta and k != "policy_version"}
    return {
        "scenaug/format": FORMAT,
        "scenaug/observation": json.dumps(observation),
        "scenaug/v_max": repr(float(env.v_max)),
        "scenaug/w_max": repr(float(env.w_max)),
        "scenaug/lidar": json.dumps(lidar),
        "scenaug/control_period_s": repr(float(env.control_period_s)),
        "scenaug/goal_tolerance_m": repr(float(env.goal_tolerance_m)),
        "scenaug/method": json.dumps({"name": cfg.name, "algorithm": cfg.algorithm.name, "map": env.map}),
        "scenaug/policy_version": str(int(meta.get("policy_version", -1))),
        "scenaug/scores": json.dumps(scores, default=float),
    }


def save_policy_checkpoint(path: Path, weights: dict[str, np.ndarray], cfg: Config, meta: dict[str, Any]) -> None:
    """The policy alone in ``best.pt``'s format (kind "scenaug-policy"): about 100 KB instead of a
    training checkpoint's megabytes, and still loadable by ``scenaug eval`` and ``scenaug export``."""
    from scenaug.common.config.sections import to_dict
    from scenaug.common.checkpoint import save_checkpoint

    state: dict[str, Any] = {"kind": "scenaug-policy", "policy": weights, "config": to_dict(cfg)}
    state.update({k: meta[k] for k in SCORE_KEYS if meta.get(k) is not None})
    save_checkpoint(path, state)


def export(checkpoint: Path, out: Path, policy_checkpoint: Path | None = None) -> onnx.ModelProto:
    weights, cfg, meta = read_checkpoint(checkpoint)
    model = build_model(weights, cfg, meta)
    if policy_checkpoint is not None:
        save_policy_checkpoint(policy_checkpoint, weights, cfg, meta)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_bytes(model.SerializeToString())
    tmp.replace(out)
    return model


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", type=Path, help="best.pt or checkpoint.pt of a SAC run")
    parser.add_argument("--out", type=Path, default=Path("policy.onnx"), help="the ONNX file to write")
    parser.add_argument("--policy-checkpoint", type=Path, default=None,
                        help="also write the policy alone as a small best.pt-style checkpoint")


def run(args: argparse.Namespace) -> int:
    model = export(args.checkpoint, args.out, args.policy_checkpoint)
    props = {p.key: p.value for p in model.metadata_props}
    print(f"wrote {args.out}: {json.loads(props['scenaug/method'])}, policy version {props['scenaug/policy_version']}, "
          f"scores {props['scenaug/scores']}")
    return 0
