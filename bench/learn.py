"""Does it learn? SAC_SR and SAC_SAug trained serially on Env1, then scored on the 8 tasks.

    .venv/bin/python bench/learn.py                         # 100k steps each, seed 0
    .venv/bin/python bench/learn.py --steps 3000            # smoke run
    .venv/bin/python bench/learn.py --methods sac_saug --seed 1 --set replay.min_size=500

Each method is one :class:`scenaug.deploy.train.serial.SerialTrainer` run (the same
code as ``scenaug train --config <method>``), seeded, under
``<run-dir>/bench-<method>-s<seed>-<stamp>/`` with its checkpoint, eval.jsonl
and the trainer's own output in train.log. While it runs this prints one line
per evaluation (the eval curve, every ``--eval-every`` steps); at the end a
table per method: training success rate over the last 100 training episodes
(the PID warm-up episodes count while fewer than 100 policy episodes ran), the mean score S on all 8 tasks (final, and the mean of the last 5 evaluations), wall time, milliseconds per
learner update (``DelayedSAC.update`` alone) and env steps per second
excluding updates and evaluations (replay sampling counts as env time).

Not a test: it takes hours at the default budget. Other processes share this
machine, so the wall-clock figures are upper bounds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.config.sections import load_config
from scenaug.common.lifecycle import Status, install_stop_handlers
from scenaug.common.runs import RunPaths
from scenaug.deploy.train.serial import SerialTrainer

METHODS = ("sac_sr", "sac_saug")


def machine() -> str:
    return machine_line("torch")


@dataclass
class Timing:
    """Where the wall time went (the update and evaluate calls are timed directly)."""

    update_s: float = 0.0
    updates: int = 0
    eval_s: float = 0.0
    curve: list[dict[str, Any]] = field(default_factory=list)


def instrument(trainer: SerialTrainer, timing: Timing, method: str) -> None:
    """Time every learner update and evaluation of ``trainer``, and print each
    evaluation as one curve line. (Wraps two bound methods of this one object;
    the trainer's own code is unchanged.)"""
    update, evaluate = trainer.algo.update, trainer.evaluate

    def timed_update(batch: Any) -> dict[str, float]:
        t = time.perf_counter()
        out = update(batch)
        timing.update_s += time.perf_counter() - t
        timing.updates += 1
        return out

    def timed_evaluate() -> Any:
        t = time.perf_counter()
        report = evaluate()
        timing.eval_s += time.perf_counter() - t
        point = {
            "env_steps": trainer.env_steps,
            "updates": trainer.algo.updates,
            "episodes": trainer.episodes,
            "train_success": trainer.rollout.success_rate(),
            "mean_score": report.mean_score,
            "tasks_solved": sum(r.success for r in report.results),
        }
        timing.curve.append(point)
        print(f"  {method:<9} {point['env_steps']:>8d} steps {point['updates']:>8d} upd {point['episodes']:>6d} ep | "
              f"train succ {point['train_success']:4.0%} | eval mean S {point['mean_score']:+.3f}, "
              f"{point['tasks_solved']}/{len(report.results)} solved", flush=True)
        return report

    trainer.algo.update = timed_update  # type: ignore[method-assign]
    trainer.evaluate = timed_evaluate  # type: ignore[method-assign]


def train_one(method: str, args: argparse.Namespace, stamp: str, stop: Any) -> dict[str, Any]:
    overrides = [
        f"train.steps={args.steps}",
        f"train.seed={args.seed}",
        f"train.eval_interval={args.eval_every}",
        f"train.checkpoint_interval={max(args.eval_every, 10_000)}",
        "env.map=\"env1\"",
        *args.overrides,
    ]
    cfg = load_config(method, overrides)
    paths = RunPaths(Path(args.run_dir), f"bench-{method}-s{args.seed}-{stamp}").ensure()
    timing = Timing()
    with (paths.root / "train.log").open("w") as log_file:
        trainer = SerialTrainer(cfg, paths, out=log_file)
        instrument(trainer, timing, method)
        t0 = time.perf_counter()
        status = trainer.run(stop)
        wall = time.perf_counter() - t0
    recent = list(trainer.rollout.recent)
    final = timing.curve[-1] if timing.curve else None
    env_s = wall - timing.update_s - timing.eval_s
    return {
        "method": method,
        "seed": args.seed,
        "status": Status(status).name,
        "run": str(paths.root),
        "env_steps": trainer.env_steps,
        "episodes": trainer.episodes,
        "updates": trainer.algo.updates,
        "train_success_last": trainer.rollout.success_rate(),
        "train_window": len(recent),
        "final_mean_score": final["mean_score"] if final else None,
        "final_tasks_solved": final["tasks_solved"] if final else None,
        # Never the best over evaluations: that selects on the test tasks (learner/selection.py).
        "last5_mean_score": sum(p["mean_score"] for p in timing.curve[-5:]) / len(timing.curve[-5:]) if timing.curve else None,
        "final_scores": trainer.last_report.scores() if trainer.last_report else {},
        "wall_s": wall,
        "update_s": timing.update_s,
        "eval_s": timing.eval_s,
        "ms_per_update": 1e3 * timing.update_s / timing.updates if timing.updates else None,
        "env_steps_per_s": trainer.env_steps / env_s if env_s > 0 else None,
        "curve": timing.curve,
    }


def summary_table(results: list[dict[str, Any]]) -> str:
    head = (f"{'method':<9} {'steps':>8} {'episodes':>8} {'updates':>8} {'train succ':>14} "
            f"{'S final':>8} {'S last5':>7} {'solved':>6} {'wall s':>8} {'ms/upd':>7} {'env st/s':>8}")
    rows = [head, "-" * len(head)]
    for r in results:
        fmt = lambda v, spec: format(v, spec) if v is not None else "-"  # noqa: E731
        succ = f"{r['train_success_last']:.0%} of {r['train_window']}"
        solved = f"{r['final_tasks_solved']}/8" if r["final_tasks_solved"] is not None else "-"
        rows.append(
            f"{r['method']:<9} {r['env_steps']:>8d} {r['episodes']:>8d} {r['updates']:>8d} {succ:>14} "
            f"{fmt(r['final_mean_score'], '+.3f'):>8} {fmt(r['last5_mean_score'], '+.3f'):>7} {solved:>6} "
            f"{r['wall_s']:>8.0f} {fmt(r['ms_per_update'], '.2f'):>7} {fmt(r['env_steps_per_s'], '.0f'):>8}"
        )
    return "\n".join(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000, help="env steps per method (default 100k)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", nargs="+", default=list(METHODS), metavar="PRESET",
                    help=f"presets to train, in order (default {' '.join(METHODS)})")
    ap.add_argument("--eval-every", type=int, default=None,
                    help="env steps between evaluations (default 10k, or steps/5 for short runs)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--run-dir", default="runs", help="where the runs go (default runs/)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="extra config override for every method (repeatable)")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()
    if args.steps <= 0:
        ap.error("--steps must be > 0")
    args.eval_every = args.eval_every or min(10_000, max(1, args.steps // 5))
    torch.set_num_threads(args.threads)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    print(f"machine: {machine()}")
    print(f"bench/learn.py: {' '.join(args.methods)} on env1, {args.steps} steps each, seed {args.seed}, "
          f"eval every {args.eval_every} steps; overrides {args.overrides or 'none'}", flush=True)
    stop = install_stop_handlers()
    results = []
    for method in args.methods:
        print(f"\n{method}: training", flush=True)
        results.append(train_one(method, args, stamp, stop))
        r = results[-1]
        print(f"  {method} done in {r['wall_s']:.0f} s ({r['status']}): {r['updates']} updates at "
              f"{r['ms_per_update'] or float('nan'):.2f} ms, evaluations {r['eval_s']:.0f} s; run {r['run']}",
              flush=True)
        if stop.is_set():
            break
    print("\n" + summary_table(results))
    for r in results:
        print(f"\n{r['method']} final scores: " + ", ".join(f"{k} {v:+.3f}" for k, v in r["final_scores"].items()))
    if args.json is not None:
        args.json.write_text(json.dumps({"machine": machine(), "args": vars(args) | {"json": str(args.json)},
                                         "results": results}, indent=1))
        print(f"\nresults written to {args.json}")
    return 0 if all(r["status"] == "SUCCESS" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
