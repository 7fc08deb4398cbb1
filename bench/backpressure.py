"""Backpressure: SIGSTOP the learner for 30 s and measure what its actors hold and lose.

    .venv/bin/python bench/backpressure.py [--stop-s 30] [--actors 2] [--budget 8000] [--set KEY=VALUE ...]

A learner (the zenoh router, on a free loopback port, with a transition budget) and
N actor processes train on ``sac_saug`` with a short warm-up. Once every actor streams
and acts with trained weights (policy v1 or later), the learner is SIGSTOPped for
``--stop-s`` seconds, then SIGCONTed, and the run goes on to its budget. Printed:

* the bound on what one blocked actor holds, from the config (``actors/backpressure.py``);
* per actor: RSS before the stop, its peak during the stop (sampled every 0.25 s) and
  after; its CPU share during the stop; the most ``actor/pending`` and ``actor/unacked``
  it reported; sent (its summary) against accepted (the learner's), gaps, rows resent;
* the learner: updates and policy version before the stop and at the end, the seconds
  from SIGCONT to its first new update, rows it received again and did not store.

``tests/integration/test_backpressure.py`` asserts the same properties over a 12 s stop.
Figures depend on the machine and its load, so nothing here is a test.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scaling import StatsFeed, free_endpoint  # a sibling script
from scenaug.actors.backpressure import hold_bound
from scenaug.common.config.sections import load_config

CLI = [sys.executable, "-m", "scenaug.deploy.cli"]
FAST = ["warmup.pid_episodes=3", "replay.min_size=100"]


def start(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    with open(log, "ab") as f:  # the child keeps its own copy
        return subprocess.Popen([*CLI, *argv], stdout=f, stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip


def rss_mib(pid: int) -> float:
    return psutil.Process(pid).memory_info().rss / 2**20


def cpu_s(pid: int) -> float:
    t = psutil.Process(pid).cpu_times()
    return float(t.user + t.system)


def accepted(metrics: dict[str, Any], actor_id: str) -> int:
    return sum(int(v) for k, v in metrics.items() if k.startswith(f"learner/accepted/{actor_id}:"))


Procs = dict[str, subprocess.Popen[bytes]]


def stop_learner(learner: subprocess.Popen[bytes], actors: Procs, stop_s: float) -> dict[str, Any]:
    """SIGSTOP for ``stop_s``, sampling the actors; SIGCONT. Returns the samples."""
    rss0 = {a: rss_mib(p.pid) for a, p in actors.items()}
    cpu0 = {a: cpu_s(p.pid) for a, p in actors.items()}
    peak = dict(rss0)
    os.kill(learner.pid, signal.SIGSTOP)
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < stop_s:
            peak = {a: max(peak[a], rss_mib(p.pid)) for a, p in actors.items()}
            time.sleep(0.25)
        cpu = {a: (cpu_s(p.pid) - cpu0[a]) / (time.monotonic() - t0) for a, p in actors.items()}
    finally:
        os.kill(learner.pid, signal.SIGCONT)
    return {"rss0": rss0, "peak": peak, "cpu": cpu, "stopped_s": time.monotonic() - t0}


def run(args: argparse.Namespace, root: Path) -> None:
    overrides = [*FAST, *args.set]
    bound = hold_bound(load_config("sac_saug", overrides))
    run_id, ep = "backpressure", free_endpoint()
    common = ["--seed", "1", *[a for o in overrides for a in ("--set", o)], "--run-dir", str(root), "--run-id", run_id]
    learner = start(["learner", "--listen", ep, "--steps", str(args.budget), *common], root / "learner.log")
    ids = [f"actor-{i}" for i in range(args.actors)]
    actors = {a: start(["actor", "--connect", ep, "--actor-id", a, *common], root / f"{a}.log") for a in ids}
    feed = StatsFeed(ep, run_id)
    try:
        before = feed.wait_for(  # RSS "before" in the steady state: every actor acts with trained weights
            lambda: (m := feed.latest("learner", "learner")).get("learner/updates", 0) > 0 and all(accepted(m, a) > 0
            and feed.latest("actor", a).get("actor/policy_version", -1) >= 1 for a in ids) and m,
            180, "training, every actor acting on trained weights",
        )  # fmt: skip
        s = stop_learner(learner, actors, args.stop_s)
        t_cont = time.monotonic()
        first = feed.wait_for(lambda: next((t for t, m in feed.series("learner", "learner", t_cont)
                                            if m["learner/updates"] > before["learner/updates"]), None), 120,
                              "an update after SIGCONT")  # fmt: skip
        rss_after = {a: rss_mib(p.pid) for a, p in actors.items()}
        learner.wait(timeout=600)
        for p in actors.values():
            p.wait(timeout=60)
        pending = {a: max(int(m.get("actor/pending", 0)) for m in feed.metrics("actor", a)) for a in ids}
        unacked = {a: max(int(m.get("actor/unacked", 0)) for m in feed.metrics("actor", a)) for a in ids}
    finally:
        feed.close()
        for p in [learner, *actors.values()]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
    report(root / run_id, bound, s, rss_after, (pending, unacked), before, first - t_cont)


def report(run_root: Path, bound: Any, s: dict[str, Any], rss_after: dict[str, float],
           held: tuple[dict[str, int], dict[str, int]], before: dict[str, Any], resumed_s: float) -> None:  # fmt: skip
    summary = json.loads((run_root / "learner_summary.json").read_text())
    print(f"bound per blocked actor: {bound.describe()}")
    print(f"learner SIGSTOPped {s['stopped_s']:.1f} s; first update {resumed_s:.2f} s after SIGCONT")
    for path in sorted((run_root / "actors").glob("*.json")):
        actor = json.loads(path.read_text())
        a, ident = actor["actor_id"], f"{actor['actor_id']}:{actor['incarnation']}"
        grew = s["peak"][a] - s["rss0"][a]
        print(f"{a}: RSS {s['rss0'][a]:.1f} MiB before, peak {s['peak'][a]:.1f} during (+{grew:.2f}),"
              f" {rss_after[a]:.1f} after; CPU {s['cpu'][a]:.1%} of a core while blocked; max pending {held[0][a]},"
              f" max unacknowledged {held[1][a]} rows; sent {actor['sent']},"
              f" accepted {summary['learner/accepted_by_identity'].get(ident, 0)},"
              f" gaps {summary['learner/gaps'].get(ident, 0)}, resent {actor['resent']}")  # fmt: skip
    print(f"learner: updates {before['learner/updates']} -> {summary['learner/updates']}, policy v"
          f"{before['learner/policy_version']} -> v{summary['learner/policy_version']}, rows received again and "
          f"not stored {summary['learner/duplicate_rows']}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-s", type=float, default=30.0, help="how long the learner stays stopped")
    parser.add_argument("--actors", type=int, default=2)
    parser.add_argument("--budget", type=int, default=8000, help="the learner's transition budget")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (repeat)")
    args = parser.parse_args()
    print(f"machine: {machine_line('eclipse-zenoh', 'torch')}")
    print(f"sac_saug, {args.actors} actors, budget {args.budget}, overrides {' '.join([*FAST, *args.set])}")
    with tempfile.TemporaryDirectory(prefix="scenaug-backpressure-") as tmp:
        run(args, Path(tmp))


if __name__ == "__main__":
    main()
