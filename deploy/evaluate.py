"""`scenaug eval`: score a saved policy on the 8 tasks, offline.

Takes any checkpoint the tool writes: ``best.pt`` (the policy best on validation),
or a learner or serial-trainer ``checkpoint.pt``. The env settings come from
the config stored in the checkpoint, so a policy is scored in the world it was
trained for; ``--set`` overrides them (e.g. ``--set env.eval_max_steps=1200``).
Nothing is unpickled: ``torch.load(weights_only=True)`` reads plain tensors.

    scenaug eval runs/<run>/best.pt
    scenaug eval runs/<run>/checkpoint.pt --json scores.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scenaug.actors.agent import Agent, make_agent
from scenaug.actors.evaluate import EvalReport, evaluate
from scenaug.common.augment import ObsLayout
from scenaug.common.config import Config, load_config
from scenaug.common.errors import CheckpointError, WeightsError
from scenaug.deploy.monitoring import report_summary_table
from scenaug.learner.checkpoint import load_checkpoint

KINDS = ("scenaug-policy", "scenaug-learner", "scenaug-serial")


def load_policy(path: Path, overrides: list[str] | None = None) -> tuple[Agent, Config, dict[str, Any]]:
    """The agent of a checkpoint's policy (any algorithm), the config it was
    trained with (plus overrides), and its metadata. Every checkpoint kind
    stores the policy's wire weights under "policy"; a learner or trainer
    checkpoint older than that has them in its SAC state."""
    state = load_checkpoint(path)
    kind = state.get("kind")
    if kind not in KINDS:
        raise CheckpointError(f"{path}: not a scenaug checkpoint (kind {kind!r}; expected one of {', '.join(KINDS)})")
    if not isinstance(state.get("config"), dict):
        raise CheckpointError(f"{path}: has no config")
    cfg = load_config(state["config"], overrides)
    tensors = state.get("policy") or state.get("sac", {}).get("policy")
    if not isinstance(tensors, dict):
        raise CheckpointError(f"{path}: holds no policy weights")
    agent = make_agent(cfg, ObsLayout.from_env(cfg.env), seed=0)
    try:
        agent.load_weights({k: np.asarray(v, dtype=np.float32) for k, v in tensors.items()})
    except WeightsError as err:
        raise CheckpointError(f"{path}: {err}") from err
    keys = ("policy_version", "learner_updates", "validation_mean", "mean_score", "env_steps")
    meta: dict[str, Any] = {k: state[k] for k in keys if k in state}
    return agent, cfg, meta


def report_json(report: EvalReport) -> dict[str, Any]:
    return {
        "mean_score": report.mean_score,
        "success_rate": report.success_rate,
        "tasks": {
            r.key: {"score": r.score, "outcome": r.outcome, "steps": r.steps, "trajectory": r.trajectory.tolist()}
            for r in report.results
        },
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", type=Path, help="best.pt or checkpoint.pt of a run")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
        help="override the saved config (repeatable), e.g. --set env.eval_max_steps=1200",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write scores and trajectories here")


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(1)
    agent, cfg, meta = load_policy(args.checkpoint, args.overrides)
    report = evaluate(lambda obs: agent.act(obs, deterministic=True), cfg.env)
    title = f"{args.checkpoint} ({cfg.name}" + "".join(f", {k} {v}" for k, v in meta.items()) + "):"
    print(report_summary_table(report, cfg, title=title))
    if args.json is not None:
        args.json.write_text(json.dumps(report_json(report), indent=1))
    return 0
