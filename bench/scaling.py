"""Actor scaling: aggregate env steps/s with 1 and 2 actor processes, and the efficiency.

    .venv/bin/python bench/scaling.py [--window-s 10] [--settle-s 3] [--worlds 1] [--modes idle busy]

Each point is a real fleet: ``scenaug learner`` (the zenoh router, on a free loopback
port) and N ``scenaug actor`` processes, measured from the actors' own
``stats/actor/<id>`` (cumulative ``actor/env_steps`` over a window, after the PID
warm-up has ended and a settling time). The rate limiter must not throttle the
actors, so the learner runs in one of two ways, chosen with config overrides
(there is no ``limiter.enabled`` switch):

* ``idle``: ``limiter.target_ratio=0.001`` (tolerance 64): the insert cap is out of
  reach and the learner makes about one update per thousand transitions, so the
  actors own the CPU.
* ``busy``: ``limiter.tolerance=1e9``: no cap either, and the learner trains flat out
  beside the actors (what a real run on one small machine looks like).

Efficiency = rate(2 actors) / (2 x rate(1 actor)); 1.0 is perfect scaling. Speed
depends on the machine and its load, so nothing here is a test.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Self

from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.monitor.stats_history import StatsHistory
from scenaug.common.wire.topics import Topics
from scenaug.common.transport.zenoh import ZenohTransport

CLI = [sys.executable, "-m", "scenaug.deploy.cli", "--log-level", "WARNING"]
FAST = ["--set", "warmup.pid_episodes=3", "--set", "replay.min_size=100"]
MODES = {
    "idle": ["--set", "limiter.target_ratio=0.001", "--set", "limiter.tolerance=64"],
    "busy": ["--set", "limiter.tolerance=1e9"],
}


def machine() -> str:
    return machine_line("eclipse-zenoh", "torch")


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class StatsFeed(StatsHistory):
    """Every Stats message of a run, with monotonic arrival times (a zenoh client)."""

    def __init__(self, endpoint: str, run_id: str) -> None:
        super().__init__(clock=time.monotonic)
        self.transport = ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=60)
        self.transport.subscribe(Topics(run_id).all_stats, self.on_stats)

    def close(self) -> None:
        self.transport.close()


class Fleet:
    """A learner, N actors and optionally the evaluator as child processes (own
    process groups), stopped on exit. ``fast`` shortens the warm-up (3 PID
    episodes, 100 transitions in replay); ``keep`` leaves the run directory."""

    def __init__(
        self, actors: int, extra: list[str], worlds: int = 1, *, evaluator: bool = False, fast: bool = True,
        keep: bool = False,
    ) -> None:
        self.root, self.keep = Path(tempfile.mkdtemp(prefix="scenaug-bench-")), keep
        self.run_id, self.endpoint = "bench", free_endpoint()
        common = [*(FAST if fast else []), *extra, "--run-dir", str(self.root), "--run-id", self.run_id]
        self.actor_ids = [f"actor-{i}" for i in range(actors)]
        self.names = ["learner", *self.actor_ids] + (["evaluator"] if evaluator else [])
        self.procs: list[subprocess.Popen[bytes]] = []
        argvs = [["learner", "--listen", self.endpoint, "--steps", "0", *common]]
        for a in self.actor_ids:
            argvs.append(["actor", "--connect", self.endpoint, "--actor-id", a, "--worlds", str(worlds), *common])
        if evaluator:
            argvs.append(["evaluator", "--connect", self.endpoint, *common])
        with open(self.root / "fleet.log", "ab") as log:  # the children keep their own copies
            for argv in argvs:
                self.procs.append(
                    subprocess.Popen([*CLI, *argv], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
                )
        self.feed = StatsFeed(self.endpoint, self.run_id)

    def learner(self) -> dict[str, Any]:
        series = self.feed.series("learner", "learner")
        return series[-1][1] if series else {}

    def stop(self, name: str, timeout_s: float = 15.0) -> int:
        """SIGTERM one child (by its name in ``names``) and wait for its exit code (killed if late)."""
        proc = self.procs[self.names.index(name)]
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            return proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            return proc.wait()

    def close(self) -> None:
        self.feed.close()
        for proc in self.procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + 10
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        if not self.keep:
            shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def rate(series: list[tuple[float, dict[str, Any]]], key: str) -> float:
    """Slope of a cumulative counter between the first and last sample."""
    if len(series) < 2:
        return float("nan")
    (t0, m0), (t1, m1) = series[0], series[-1]
    return (float(m1[key]) - float(m0[key])) / max(1e-9, t1 - t0)


def measure(
    actors: int, mode: str, window_s: float, settle_s: float, worlds: int
) -> dict[str, float]:
    """Aggregate env steps/s of ``actors`` actors (and the learner's updates/s) over one window."""
    with Fleet(actors, MODES[mode], worlds) as fleet:
        fleet.feed.wait_for(
            lambda: (
                fleet.learner().get("learner/warmup") == 0
                and all(fleet.feed.series("actor", a) for a in fleet.actor_ids)
            ),
            120,
            "end of warm-up",
        )
        start = time.monotonic() + settle_s
        fleet.feed.wait_for(
            lambda: time.monotonic() >= start + window_s,
            window_s + settle_s + 5,
            "window",
        )
        per_actor = [
            rate(fleet.feed.series("actor", a, start), "actor/env_steps")
            for a in fleet.actor_ids
        ]
        learner = fleet.feed.series("learner", "learner", start)
        return {
            "env_steps_per_s": sum(per_actor),
            "updates_per_s": rate(learner, "learner/updates"),
            "transitions_per_s": rate(learner, "learner/inserted"),
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--window-s", type=float, default=10.0, help="measurement window per point"
    )
    parser.add_argument(
        "--settle-s",
        type=float,
        default=3.0,
        help="wait after warm-up before measuring",
    )
    parser.add_argument(
        "--worlds", type=int, default=1, help="worlds per actor process"
    )
    parser.add_argument(
        "--modes", nargs="+", choices=sorted(MODES), default=["idle", "busy"]
    )
    args = parser.parse_args()
    print(f"machine: {machine()}")
    print(
        f"window {args.window_s:.0f} s after {args.settle_s:.0f} s settling; {args.worlds} world(s) per actor\n"
    )
    for mode in args.modes:
        one = measure(1, mode, args.window_s, args.settle_s, args.worlds)
        two = measure(2, mode, args.window_s, args.settle_s, args.worlds)
        for n, r in ((1, one), (2, two)):
            print(
                f"{mode:4s} learner, {n} actor(s): {r['env_steps_per_s']:7.1f} env steps/s "
                f"(learner ingest {r['transitions_per_s']:7.1f}/s, {r['updates_per_s']:6.1f} updates/s)"
            )
        eff = two["env_steps_per_s"] / (2 * one["env_steps_per_s"])
        print(f"{mode:4s} learner: efficiency 2 actors / (2 x 1 actor) = {eff:.2f}\n")


if __name__ == "__main__":
    main()
