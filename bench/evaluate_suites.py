"""Wall time of scoring one checkpoint on every shipped eval suite: the sequential loop against evaluate_suite().

    .venv/bin/python bench/evaluate_suites.py [--suite NAME ...] [--rounds 1]

The policy is the shipped trained one (tests/deploy/data/env3_sac_sr.pt), which
drives for hundreds of steps before it crashes or times out. Three ways over
the same episodes: ``run_task`` (what ``evaluate`` loops over) one episode at a
time (the reference), ``evaluate_suite(exact=True)`` (every episode stepped
together, the policy called per observation; checked equal to the reference
on every round), and ``evaluate_suite`` per suite as ``scenaug eval --suite`` runs it (one
policy call per step on every running world of the suite; rounds differently,
so its scores are shown beside the exact ones). One torch thread, as ``scenaug eval`` runs. Ways run in rotated order
per round, the median is reported. Not a test: nothing asserts on speed.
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
from scenaug.actors.evaluation.paper_tasks import EvalReport, run_task
from scenaug.actors.evaluation.suite_episodes import evaluate_suite
from scenaug.common.maps.eval_suites import load_suite, suite_names
from scenaug.deploy.evaluate import load_policy

CHECKPOINT = Path(__file__).resolve().parents[1] / "tests" / "deploy" / "data" / "env3_sac_sr.pt"


def same(a: EvalReport, b: EvalReport) -> bool:
    return a.results == b.results and all((r.trajectory == s.trajectory).all() for r, s in zip(a.results, b.results))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", dest="suites", action="append", default=[], help="default: every shipped suite")
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(machine_line("torch", "numpy", "pymunk"))
    agent, cfg, _ = load_policy(CHECKPOINT)
    act = lambda obs: agent.act(obs, deterministic=True)  # noqa: E731
    names = args.suites or suite_names()
    episodes = [ep for name in names for ep in load_suite(name).episodes]
    ways: dict[str, Callable[[], EvalReport]] = {
        "sequential": lambda: EvalReport(tuple(run_task(act, cfg.env, e.map_name, e.task, e.optimal_length_m, e.family) for e in episodes)),
        "exact": lambda: evaluate_suite(act, cfg.env, episodes, exact=True),
        "batched": lambda: EvalReport(tuple(r for n in names for r in evaluate_suite(act, cfg.env, load_suite(n)).results)),
    }
    times: dict[str, list[float]] = {way: [] for way in ways}
    out: dict[str, EvalReport] = {}
    for r in range(args.rounds):
        for way in list(ways)[r % 3 :] + list(ways)[: r % 3]:
            t0 = time.perf_counter()
            out[way] = ways[way]()
            times[way].append(time.perf_counter() - t0)
        if not same(out["exact"], out["sequential"]):
            print("evaluate_suite(exact=True) differs from the sequential loop", file=sys.stderr)
            return 1
    steps = sum(r.steps for r in out["exact"].results)
    print(f"suites {', '.join(names)}: {len(episodes)} episodes, {steps} env steps (exact); median of {args.rounds} round(s)")
    print(f"{'way':<11} {'seconds':>8} {'steps/s':>8} {'vs sequential':>13} {'mean S':>7} {'success':>8} {'SPL':>6}")
    base = statistics.median(times["sequential"])
    for way, t in times.items():
        med, rep = statistics.median(t), out[way]
        n = sum(x.steps for x in rep.results)
        print(f"{way:<11} {med:>8.1f} {n / med:>8.0f} {base / med:>12.2f}x {rep.mean_score:>7.3f} {rep.success_rate:>8.1%} {rep.mean_spl:>6.3f}")
    print(machine_line())  # the load after the run, too
    return 0


if __name__ == "__main__":
    sys.exit(main())
