"""Backpressure with real processes: a learner that takes nothing stops its actors, in bounded
memory, and loses nothing.

The learner is SIGSTOPped past the zenoh lease (``STOP_S``; ``bench/backpressure.py``
measures a 30 s stop), while two actors stream with credit in hand. Every actor must
block (its CPU time stays flat), hold no more than the config allows
(``actors/backpressure.py``: ``actor/pending``, ``actor/unacked`` and the growth of its RSS), and after
SIGCONT the run goes on (more updates, newer policies) to its budget with every
transition an actor sent stored once (sent = accepted per identity, no gap).
"""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import psutil
import pytest
from scenaug.actors.backpressure import hold_bound
from scenaug.common.config.sections import load_config

from .conftest import Proc, Processes, StatsProbe, free_port, loopback, read_json, wait_for

STOP_S = 12.0
"""Past the 10 s zenoh lease: both sides see the other leave, and the links are rebuilt."""
BUDGET = 8000
"""Well above what the actors hold credit for at the stop (about 1.5k each), so that
training after SIGCONT is more than the held batches: a smaller budget could be spent by
them alone, with no update after the stop (it was, on a loaded machine)."""
OVERRIDES = [
    "warmup.pid_episodes=3", "replay.min_size=100",
    "limiter.target_ratio=0.1", "limiter.credit_batch=512",  # credit in hand: batches in flight at the stop
]  # fmt: skip
RSS_SLACK_BYTES = 4 * 2**20
"""Allocator and zenoh reconnection noise on top of the bound (an actor that went on
stepping and queueing for 12 s would grow by tens of MiB)."""
ACTORS = ("a0", "a1")


def rss(proc: Proc) -> int:
    """Resident bytes of ``proc`` and its descendants."""
    p = psutil.Process(proc.pid)
    return sum(q.memory_info().rss for q in [p, *p.children(recursive=True)])


def cpu_s(proc: Proc) -> float:
    t = psutil.Process(proc.pid).cpu_times()
    return float(t.user + t.system)


def accepted_by(metrics: dict[str, object], actor_id: str) -> int:
    prefix = f"learner/accepted/{actor_id}:"
    return sum(int(v) for k, v in metrics.items() if k.startswith(prefix) and isinstance(v, int))


@pytest.mark.slow  # about 40 s: the 12 s stop, the fleet's start and the rest of the budget
def test_a_stopped_learner_blocks_the_actors_in_bounded_memory_and_loses_nothing(tmp_path: Path) -> None:
    """Issue 12; and issue 8 item 1 (a stalled learner used to wedge training for good): the budget is spent."""
    bound = hold_bound(load_config("sac_saug", OVERRIDES))
    run_id, ep = "stall", loopback(free_port())
    sets = [arg for o in OVERRIDES for arg in ("--set", o)]
    common = ["--seed", "11", *sets, "--run-dir", str(tmp_path), "--run-id", run_id]
    with Processes() as procs:
        learner = procs.start("learner", ["learner", "--listen", ep, "--steps", str(BUDGET), *common], tmp_path)
        actors = {
            a: procs.start(f"actor-{a}", ["actor", "--connect", ep, "--actor-id", a, *common], tmp_path) for a in ACTORS
        }
        with StatsProbe(ep, run_id) as probe:
            before = probe.wait_for(  # RSS "before" in the steady state: both act with trained weights
                lambda: (m := probe.learner()).get("learner/updates", 0) > 0 and all(accepted_by(m, a) > 0
                and probe.latest("actor", a).get("actor/policy_version", -1) >= 1 for a in actors) and m,
                90, "training with both actors acting on trained weights",
            )  # fmt: skip
            rss0 = {a: rss(p) for a, p in actors.items()}
            cpu0 = {a: cpu_s(p) for a, p in actors.items()}
            learner.send(signal.SIGSTOP)
            t_stop = time.monotonic()
            peak = dict(rss0)
            try:
                for p in actors.values():
                    wait_for(lambda p=p: "learner gone" in p.output(), 40, f"{p.name} to see the learner gone")
                while time.monotonic() - t_stop < STOP_S:  # the stop's length, sampled: not a wait for an event
                    peak = {a: max(peak[a], rss(p)) for a, p in actors.items()}
                    time.sleep(0.25)
                stopped_s = time.monotonic() - t_stop
                cpu_share = {a: (cpu_s(p) - cpu0[a]) / stopped_s for a, p in actors.items()}
            finally:
                os.kill(learner.pid, signal.SIGCONT)
            wait_for(lambda: not learner.running(), 120, "the learner to spend its budget")
            pending = {a: max(int(m.get("actor/pending", 0)) for m in probe.metrics("actor", a)) for a in actors}
            unacked = {a: max(int(m.get("actor/unacked", 0)) for m in probe.metrics("actor", a)) for a in actors}
        assert learner.wait(5) == 0, learner.output()[-3000:]
        wait_for(lambda: not any(p.running() for p in actors.values()), 15, "the actors to stop when told")
    for a, p in actors.items():  # blocked, not acting: an actor stepping on uses most of a core
        assert cpu_share[a] < 0.25, (a, cpu_share)
        assert peak[a] - rss0[a] <= bound.total_bytes + RSS_SLACK_BYTES, (a, peak[a] - rss0[a], bound)
        assert pending[a] <= bound.queued_rows and unacked[a] <= bound.unacked_rows, (a, pending, unacked, bound)
    summary = read_json(tmp_path / run_id / "learner_summary.json")
    assert summary is not None
    for key in ("learner/updates", "learner/policy_version"):  # it trained on after SIGCONT
        assert summary[key] > before[key], (key, summary[key], before[key])
    actor_summaries = [read_json(p) for p in (tmp_path / run_id / "actors").glob("*.json")]
    sent = {f"{s['actor_id']}:{s['incarnation']}": s["sent"] for s in actor_summaries}
    assert summary is not None and len(sent) == len(ACTORS)
    assert summary["learner/accepted_by_identity"] == sent
    assert set(summary["learner/gaps"].values()) == {0}
    assert summary["learner/duplicate_rows"] <= sum(s["resent"] for s in actor_summaries)  # only resent rows
    out = learner.output()
    assert re.search(r"the learner's loop did not run for (1[2-9]|[2-9]\d)\.\d s", out), out[-3000:]
    for a in actors:
        assert re.search(rf"actor {a} silent for [0-9.]+ s, back \(this learner was stalled for", out), out[-3000:]
