"""`scenaug eval`: score a saved policy on its run's test tasks or on eval suites, offline.

Without ``--suite`` or ``--map`` it scores the tasks the run was tested on while it trained
(``eval.suite``, :func:`scenaug.common.maps.eval_suites.chosen_test_suite`): the 8 tasks for a run on a
built-in map, the training map's own tasks otherwise (said in one line).

Takes any checkpoint the tool writes: ``best.pt`` (the policy best on validation),
or a learner or serial-trainer ``checkpoint.pt``. The env settings come from
the config stored in the checkpoint, so a policy is scored in the world it was
trained for; ``--set`` overrides them (e.g. ``--set env.eval_max_steps=1200``).
Nothing is unpickled: ``torch.load(weights_only=True)`` reads plain tensors.

    scenaug eval runs/<run>/best.pt
    scenaug eval runs/<run>                              # its best.pt, else its final checkpoint.pt (said which)
    scenaug eval runs/<run>/checkpoint.pt --json scores.json
    scenaug eval runs/<run>/best.pt --suite env2-50 --suite paper8 --json rows.json
    scenaug eval runs/<run>/best.pt --suite all          # every shipped suite (`scenaug maps suites`)
    scenaug eval runs/<run>/best.pt --map lab.yaml       # the tasks stored in a map (a ROS map, a .json, a name)

With ``--suite`` (repeatable; a shipped name, ``all``, or a suite file), every
suite's episodes run batched (:func:`scenaug.actors.evaluation.suite_episodes.evaluate_suite`;
``--exact`` calls the policy one observation at a time, equal to the 8-task loop bit
for bit), and a table per suite gives mean S, success, SPL and the collided and
timeout shares, then the same per family; ``--json`` writes one row per episode.
``--map`` (repeatable) scores a map's own tasks the same way, as the suite ``map:<name>``
(:func:`scenaug.common.maps.eval_suites.map_suite`).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from scenaug.common.algorithms.interface import Agent
from scenaug.actors.evaluation.paper_tasks import EvalReport, TaskResult, evaluate
from scenaug.actors.evaluation.suite_episodes import DEFAULT_BATCH, evaluate_suite
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, load_config
from scenaug.common.errors import CheckpointError, WeightsError
from scenaug.common.runs import RunPaths, atomic_write_text, check_output_file
from scenaug.deploy.launch.monitoring import report_summary_table
from scenaug.deploy.launch.progress import SuiteProgress
from scenaug.common.maps.eval_suites import chosen_test_suite, load_suite, map_suite, suite_names
from scenaug.common.wire.vocabulary import Outcome
from scenaug.common.checkpoint import load_checkpoint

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
    from scenaug.common.algorithms.interface import make_agent  # torch: only once there is a policy to load

    agent = make_agent(cfg, ObsLayout.from_env(cfg.env), seed=0)
    try:
        agent.load_weights({k: np.asarray(v, dtype=np.float32) for k, v in tensors.items()})
    except WeightsError as err:
        raise CheckpointError(f"{path}: {err}") from err
    keys = ("policy_version", "learner_updates", "validation_mean", "mean_score", "env_steps")
    meta: dict[str, Any] = {k: state[k] for k in keys if k in state}
    return agent, cfg, meta


def checkpoint_in(path: Path) -> Path:
    """``path`` itself, or for a run directory the checkpoint in it to score: ``best.pt``
    (the policy best on validation), else ``checkpoint.pt`` (the final state); which one
    is said on stdout, so a score is never read as the other's."""
    if not path.is_dir():
        return path
    run = RunPaths(path.parent, path.name)
    for found, what in ((run.best_checkpoint, "the policy best on validation"),
                        (run.checkpoint, "its final checkpoint: the run has no best.pt")):  # fmt: skip
        if found.is_file():
            print(f"scenaug eval: {path} is a run directory: scoring {found} ({what})", flush=True)
            return found
    members = sorted(p.parent.name for p in path.glob("*/best.pt"))
    hint = f"; it holds the runs {', '.join(members)}: name one, e.g. {path / members[0]}" if members else ""
    raise CheckpointError(f"{path}: a directory with neither best.pt nor checkpoint.pt{hint}")


def report_json(report: EvalReport) -> dict[str, Any]:
    return {
        "mean_score": report.mean_score,
        "success_rate": report.success_rate,
        "tasks": {
            r.key: {"score": r.score, "outcome": r.outcome, "steps": r.steps, "trajectory": r.trajectory.tolist()}
            for r in report.results
        },
    }


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def episode_row(suite: str, r: TaskResult) -> dict[str, Any]:
    """One episode as a JSON row (NaN, an unknown optimum's SPL, becomes null)."""
    return {
        "suite": suite, "family": r.family, "map": r.map_name, "task": r.key, "score": r.score,
        "success": r.success, "outcome": r.outcome, "spl": _finite(r.spl), "time_s": r.time_s, "steps": r.steps,
        "path_length_m": r.path_length_m, "optimal_length_m": _finite(r.optimal_length_m),
    }


def suite_table(reports: dict[str, EvalReport]) -> str:
    """Per suite: episodes, mean S, success, mean SPL, collided and timeout shares; then per family."""
    head = f"{'suite / family':<24} {'episodes':>8} {'mean S':>7} {'success':>8} {'SPL':>6} {Outcome.COLLIDED:>9} {Outcome.TIMEOUT:>8}"

    def row(label: str, rep: EvalReport) -> str:
        return (
            f"{label:<24} {len(rep.results):>8d} {rep.mean_score:>7.3f} {rep.success_rate:>8.1%} {rep.mean_spl:>6.3f} "
            f"{rep.share(Outcome.COLLIDED):>9.1%} {rep.share(Outcome.TIMEOUT):>8.1%}"
        )

    lines = [head]
    for name, rep in reports.items():
        lines.append(row(name, rep))
        families = rep.by_family()
        if len(families) > 1:
            lines.extend(row(f"  {family}", sub) for family, sub in families.items())
    return "\n".join(lines)


def chosen_suites(names: list[str]) -> list[str]:
    """``all`` expands to every shipped suite, in place; repeats are dropped."""
    out: list[str] = []
    for name in names:
        out.extend(suite_names() if name == "all" else [name])
    return list(dict.fromkeys(out))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", type=Path, help="best.pt or checkpoint.pt of a run, or the run's directory (its best.pt)")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
        help="override the saved config (repeatable), e.g. --set env.eval_max_steps=1200",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write scores and trajectories here (with --suite: one row per episode)")
    parser.add_argument(
        "--suite", dest="suites", action="append", default=[], metavar="NAME",
        help="score an eval suite instead of the run's test tasks (repeatable; 'all' = every shipped suite; or a suite .json)",
    )
    parser.add_argument(
        "--map", dest="maps", action="append", default=[], metavar="MAP",
        help="score the tasks stored in a map (repeatable; a name, a map .json or a ROS map .yaml)",
    )
    parser.add_argument("--batch", type=int, default=DEFAULT_BATCH, help="episodes stepped together (with --suite)")
    parser.add_argument("--exact", action="store_true", help="one policy call per observation: equal to the sequential loop bit for bit")


def run(args: argparse.Namespace) -> int:
    if args.json is not None:
        check_output_file(args.json, "--json")  # before the evaluation, not after it
    args.checkpoint = checkpoint_in(args.checkpoint)
    agent, cfg, meta = load_policy(args.checkpoint, args.overrides)  # a bad path: one line, before torch starts
    import torch

    torch.set_num_threads(1)
    suites = [load_suite(name, cfg.env.robot_radius_m) for name in chosen_suites(args.suites)]  # a bad name fails before any episode
    suites += [map_suite(ref, cfg.env.robot_radius_m) for ref in dict.fromkeys(args.maps)]
    title = f"{args.checkpoint} ({cfg.name}" + "".join(f", {k} {v}" for k, v in meta.items()) + "):"
    act = lambda obs: agent.act(obs, deterministic=True)  # noqa: E731
    if not suites:  # the run's own test tasks: paper8, or the training map's (eval.suite, chosen_test_suite)
        test = chosen_test_suite(cfg.env.map, cfg.eval.suite, cfg.env.robot_radius_m)
        if test.note is not None:
            print(test.note)
        report = evaluate(act, cfg.env, test.suite.tasks())
        print(report_summary_table(report, cfg, title=title))
        if args.json is not None:
            _write(args.json, json.dumps(report_json(report), indent=1))
        return 0
    # One batched pass per suite, not one over all: a batched policy call rounds by what else is
    # in the block, so a suite scores the same whatever else is asked (and as `scenaug study` scores it).
    reports = {}
    for i, suite in enumerate(suites, 1):
        with SuiteProgress(suite.name, len(suite.episodes), f"{i}/{len(suites)}") as progress:
            reports[suite.name] = evaluate_suite(act, cfg.env, suite, batch=args.batch, exact=args.exact,
                                                 on_progress=progress.update)  # fmt: skip
            progress.result = reports[suite.name].mean_score
    print(title)
    print(suite_table(reports))
    if args.json is not None:
        rows = [episode_row(name, r) for name, rep in reports.items() for r in rep.results]
        _write(args.json, json.dumps(rows, indent=1))
    return 0


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)  # check_output_file checked the way there
    atomic_write_text(path, text)
