"""The trajectories of `scenaug report`: each method's final policy on the paper8 tasks.

The paper's Fig. 7 shows where the robots went. The table has no paths, so
the report evaluates the policies again: each method's member runs listed in
``study.json`` (the lowest seed, or every seed), their final ``checkpoint.pt``
(the newest ``snapshots/policy-<env_steps>.pt`` where a run has none), all in
one batched pass per env config (:func:`scenaug.actors.evaluation.member_policies.evaluate_members`:
K policies, K copies of each task)::

    found = find_policies(study_dir, all_seeds=False)        # [(method, seed, checkpoint path)], missing
    paths = policy_paths(found)                              # {method: [Path2D, ...]}

``exact=False`` steps every policy on its running copies in one call; a path
then may differ from ``scenaug eval``'s by float rounding, which a figure
does not show.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from scenaug.common.algorithms.interface import Agent
from scenaug.actors.evaluation.paper_tasks import ActFn
from scenaug.actors.evaluation.member_policies import evaluate_members
from scenaug.common.config.sections import EnvConfig
from scenaug.common.errors import ScenaugError
from scenaug.common.maps.catalog import eval_tasks
from scenaug.deploy.evaluate import load_policy
from scenaug.deploy.report.figures import Path2D

STUDY_FILE = "study.json"
_SNAPSHOT = re.compile(r"policy-(\d+)\.pt$")


class Policy(NamedTuple):
    method: str
    seed: int
    checkpoint: Path


def read_study(study_dir: Path) -> dict[str, object]:
    """``study.json`` as a dict, with a one-line error naming the file and what is wrong."""
    path = study_dir / STUDY_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ScenaugError(f"{path}: no study file there") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ScenaugError(f"{path}: unreadable study file ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
        raise ScenaugError(f"{path}: not a study file (expected an object with a 'runs' list)")
    return data


def final_checkpoint(run_dir: Path) -> Path | None:
    """The run's checkpoint.pt, else its newest snapshot, else None."""
    if (run_dir / "checkpoint.pt").is_file():
        return run_dir / "checkpoint.pt"
    snaps = [(int(m.group(1)), p) for p in (run_dir / "snapshots").glob("policy-*.pt") if (m := _SNAPSHOT.search(p.name))]
    return max(snaps)[1] if snaps else None


def find_policies(study_dir: Path, all_seeds: bool = False) -> tuple[list[Policy], list[str]]:
    """Each method's final policies (the lowest seed that has one, or every seed's) and one
    line per run (per method, for the lowest seed) that has none."""
    runs = read_study(study_dir)["runs"]
    assert isinstance(runs, list)
    by_method: dict[str, list[tuple[int, Path]]] = {}
    for run in runs:
        if not isinstance(run, dict) or not {"method", "seed", "dir"} <= set(run):
            raise ScenaugError(f"{study_dir / STUDY_FILE}: a run entry lacks method, seed or dir: {run!r}")
        by_method.setdefault(str(run["method"]), []).append((int(run["seed"]), study_dir / str(run["dir"])))
    found: list[Policy] = []
    missing: list[str] = []
    for method, members in sorted(by_method.items()):
        have = [(seed, run_dir, final_checkpoint(run_dir)) for seed, run_dir in sorted(members)]
        if all_seeds:
            missing += [f"{method} seed {s}: no checkpoint.pt or snapshot in {d}" for s, d, c in have if c is None]
        found_here = [Policy(method, s, c) for s, _d, c in have if c is not None]
        if not all_seeds and not found_here:
            missing.append(f"{method}: no seed has a checkpoint.pt or snapshot (looked in {have[0][1].parent})")
        found += found_here if all_seeds else found_here[:1]  # the lowest seed that has one
    return found, missing


def policy_paths(policies: Sequence[Policy]) -> dict[str, list[Path2D]]:
    """Every policy's paths on the 8 paper tasks, evaluated in one batched pass per env config."""
    import torch  # here: a report without trajectories (or one refused for bad input) never starts torch

    torch.set_num_threads(1)
    groups: list[tuple[EnvConfig, list[tuple[Policy, ActFn]]]] = []
    for policy in policies:
        agent, cfg, _meta = load_policy(policy.checkpoint)
        act = _act_of(agent)
        for env_cfg, members in groups:
            if env_cfg == cfg.env:
                members.append((policy, act))
                break
        else:
            groups.append((cfg.env, [(policy, act)]))
    out: dict[str, list[Path2D]] = {}
    for env_cfg, members in groups:
        tasks = eval_tasks(env_cfg.robot_radius_m)
        reports = evaluate_members([act for _, act in members], env_cfg, tasks, exact=False)
        for (policy, _act), report in zip(members, reports):
            out.setdefault(policy.method, []).extend(
                Path2D(r.map_name, r.task_name, policy.seed, r.outcome, r.trajectory) for r in report.results
            )
    return out


def _act_of(agent: Agent) -> ActFn:
    def deterministic(obs: np.ndarray) -> np.ndarray:
        return np.asarray(agent.act(obs, deterministic=True))

    return deterministic

