"""Faults that once broke a running fleet, each replayed with real processes on loopback
(a learner stalled past the zenoh lease is test_backpressure.py's):

* an actor id containing ``:`` must stream past its first credit window;
* an actor on another config must be refused, on both sides.
"""

from __future__ import annotations

from pathlib import Path

from .conftest import Proc, Processes, SMALL_NETS, StatsProbe, free_port, loopback

FAST = [
    "--seed", "11",
    "--set", "warmup.pid_episodes=3",
    "--set", "replay.min_size=100",
    "--set", "limiter.tolerance=100",
    *SMALL_NETS,
]  # fmt: skip


def start_fleet(
    procs: Processes, tmp_path: Path, run_id: str, actor_ids: list[str], extra: list[str] | None = None
) -> tuple[str, Proc, dict[str, Proc]]:
    ep = loopback(free_port())
    common = [*FAST, *(extra or []), "--run-dir", str(tmp_path), "--run-id", run_id]
    learner = procs.start("learner", ["learner", "--listen", ep, "--steps", "0", *common], tmp_path)
    actors = {
        a: procs.start(f"actor-{i}", ["actor", "--connect", ep, "--actor-id", a, *common], tmp_path)
        for i, a in enumerate(actor_ids)
    }
    return ep, learner, actors


def accepted_by(metrics: dict[str, object], actor_id: str) -> int:
    """Transitions the learner accepted from every incarnation of ``actor_id``."""
    prefix = f"learner/accepted/{actor_id}:"
    return sum(int(v) for k, v in metrics.items() if k.startswith(prefix) and isinstance(v, int))


def test_actor_id_with_a_colon_streams_past_its_first_window(tmp_path: Path) -> None:
    """Issue 8 item 6: the identity ``host:0:<inc>`` was split at the first ``:``."""
    with Processes() as procs:
        ep, learner, _ = start_fleet(procs, tmp_path, "colon", ["lab:0"])
        with StatsProbe(ep, "colon") as probe:
            probe.wait_for(
                lambda: accepted_by(probe.learner(), "lab:0") >= 20 * 64
                and probe.learner().get("learner/updates", 0) > 0,
                90,
                "an actor named lab:0 to stream 20 credit windows",
            )
            assert learner.running()


def test_an_actor_on_another_config_is_refused_on_both_sides(tmp_path: Path) -> None:
    """Issue 8 item 5: a learner used to store transitions of actors on any config (here
    a 10 m LiDAR range), silently; the actor drove the PID guide for the whole run.
    Since the served config (issue 12) it is refused at join, naming the key on both sides."""
    with Processes() as procs:
        ep, learner, actors = start_fleet(procs, tmp_path, "mismatch", ["good"])
        common = [*FAST, "--run-dir", str(tmp_path), "--run-id", "mismatch", "--set", "env.lidar_range_m=10"]
        odd = procs.start("odd", ["actor", "--connect", ep, "--actor-id", "odd", *common], tmp_path)
        with StatsProbe(ep, "mismatch") as probe:
            assert odd.wait(60) == 2, odd.output()[-2000:]
            named = "env.lidar_range_m: 5.0 (learner) vs 10.0 (odd)"
            assert named in odd.output() and "refused by the learner of run mismatch" in odd.output()
            assert [line for line in learner.output().splitlines() if named in line], learner.output()[-2000:]
            probe.wait_for(
                lambda: accepted_by(probe.learner(), "good") > 0 and probe.learner().get("learner/updates", 0) > 0,
                90,
                "the good actor to train",
            )
            metrics = probe.learner()
            assert accepted_by(metrics, "odd") == 0
            assert learner.running() and actors["good"].running()
