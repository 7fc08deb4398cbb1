"""Wall time of scoring K policies: K separate evaluate() calls against evaluate_members().

    .venv/bin/python bench/evaluate_members.py [--k 5] [--rounds 3]

Members: ``mixed`` is the shipped trained policy (tests/deploy/data/env3_sac_sr.pt)
plus K - 1 differently seeded untrained ones (they crash within tens of steps);
``trained`` is that policy K times over, the case of K similar members, whose
copies all run for hundreds of steps. Each is scored on the 8 test tasks and
on the 16-task validation suite three ways: K ``evaluate`` calls (the
reference), ``evaluate_members`` (equal to it, checked here on every round),
and ``evaluate_members(exact=False)`` (one policy call per member per step;
not equal). One torch thread, as ``scenaug eval`` and every role run. The
rounds run interleaved and the median is reported. Not a test: nothing asserts
on speed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.algorithms.interface import Agent, make_agent
from scenaug.actors.evaluation.paper_tasks import ActFn, EvalReport, evaluate
from scenaug.actors.evaluation.member_policies import evaluate_members
from scenaug.actors.evaluation.validation import validation_tasks
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config
from scenaug.deploy.evaluate import load_policy

CHECKPOINT = Path(__file__).resolve().parents[1] / "tests" / "deploy" / "data" / "env3_sac_sr.pt"
Suite = Callable[[], list[EvalReport]]


def acts_of(agents: list[Agent]) -> list[ActFn]:
    return [lambda obs, a=agent: a.act(obs, deterministic=True) for agent in agents]


def members(k: int) -> tuple[dict[str, list[ActFn]], Config]:
    trained, cfg, _ = load_policy(CHECKPOINT)
    layout = ObsLayout.from_env(cfg.env)
    untrained = []
    for seed in range(1, k):
        torch.manual_seed(seed)
        untrained.append(make_agent(cfg, layout, seed))
    return {"mixed": acts_of([trained, *untrained]), "trained": acts_of([trained] * k)}, cfg


def same(a: list[EvalReport], b: list[EvalReport]) -> bool:
    return all(
        x.results == y.results and all((r.trajectory == s.trajectory).all() for r, s in zip(x.results, y.results))
        for x, y in zip(a, b, strict=True)
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--k", type=int, default=5, help="members")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(machine_line("torch", "numpy", "pymunk"))
    sets, cfg = members(args.k)
    suites = {"8 test tasks": None, "validation (16)": validation_tasks(cfg.env, cfg.validation)}
    print(f"K = {args.k}; seconds per evaluation of all K members (median of {args.rounds} rounds)")
    print(f"{'members':<8} {'suite':<16} {'K evaluate':>10} {'members':>8} {'speed-up':>8} {'exact=False':>11}")
    for name, acts in sets.items():
        for label, tasks in suites.items():
            ways: dict[str, Suite] = {
                "single": lambda: [evaluate(act, cfg.env, tasks) for act in acts],
                "members": lambda: evaluate_members(acts, cfg.env, tasks),
                "fast": lambda: evaluate_members(acts, cfg.env, tasks, exact=False),
            }
            times: dict[str, list[float]] = {way: [] for way in ways}
            for r in range(args.rounds):
                order = list(ways)[r % 3 :] + list(ways)[: r % 3]
                out: dict[str, list[EvalReport]] = {}
                for way in order:
                    t0 = time.perf_counter()
                    out[way] = ways[way]()
                    times[way].append(time.perf_counter() - t0)
                if not same(out["members"], out["single"]):
                    print(f"evaluate_members differs from evaluate on {name}/{label}", file=sys.stderr)
                    return 1
            med = {way: statistics.median(t) for way, t in times.items()}
            print(f"{name:<8} {label:<16} {med['single']:>10.2f} {med['members']:>8.2f} "
                  f"{med['single'] / med['members']:>7.2f}x {med['fast']:>11.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
