"""Logging cost of the live monitor: actor steps/s with logging on against off.

Target (issue "Live monitoring in rerun"): logging-on >= 0.95x logging-off.

It runs the real acting loop of ``scenaug actor``: a :class:`Rollout` over a
:class:`BatchedNavEnv`, driven by the PID guide (or the untrained policy with
``--policy``), with :class:`ActorTelemetry` on a ``save`` Monitor or on
``Monitor.off()``. Each round runs the two modes back to back, in alternating
order, so that load from other processes hits both alike; the ratio of each
round is on/off and the median is reported with the absolute figures and the
machine. Not a test: nothing asserts on speed.

    .venv/bin/python bench/monitor.py [--steps 6000] [--rounds 5] [--worlds 1] [--every 50] [--policy]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.algorithms.interface import make_agent
from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.rollout import Rollout
from scenaug.actors.telemetry import ActorTelemetry
from scenaug.common.config.sections import AugmentConfig, Config, MonitorConfig
from scenaug.common.monitor.recording import Monitor

STATS_PERIOD_S = 1.0  # as actors/service.py


def machine() -> str:
    return machine_line("rerun-sdk")


def run(
    mode: str, steps: int, worlds: int, every: int, use_policy: bool, run_dir: Path, seed: int
) -> tuple[float, float]:
    """(env steps per wall second, per CPU second of the whole process) of the actor loop with
    the monitor in ``mode`` ('off' or 'save'). CPU time counts rerun's own threads (batching,
    encoding, writing) and is less sensitive than wall time to other load on a shared machine."""
    cfg = Config()
    envs = BatchedNavEnv(worlds, cfg.env, AugmentConfig(enabled=True), seed=seed)  # as sac_saug: rho varies
    layout = envs.layout
    rollout = Rollout(envs, make_agent(cfg, layout, seed))
    mcfg = MonitorConfig(rerun=mode, world_view_every_steps=every)  # type: ignore[arg-type]
    monitor = Monitor.open(mcfg, "bench", run_dir, "actor", f"bench-{mode}") if mode != "off" else Monitor.off()
    with monitor:
        telemetry = ActorTelemetry(monitor, envs)
        version = 0
        start = last_t = time.perf_counter()
        cpu0 = time.process_time()
        last_steps = 0
        next_stats = start + STATS_PERIOD_S
        while rollout.env_steps < steps:
            out = rollout.step(warmup=not use_policy, policy_version=version)
            for ep in out.finished:
                telemetry.episode(ep, rollout.env_steps, version)
            telemetry.step(rollout.env_steps, version, rollout.obs)
            now = time.perf_counter()
            if now >= next_stats:
                rate = (rollout.env_steps - last_steps) / (now - last_t)
                last_t, last_steps = now, rollout.env_steps
                telemetry.stats({"actor/steps_per_s": rate, "actor/policy_version": version,
                                 "actor/credit_wait_s": 0.0, "actor/pending": 0},
                                rollout.env_steps, version)  # fmt: skip
                next_stats = now + STATS_PERIOD_S
            elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu0
    # Opening the sink, the static map and the final flush are paid once per process,
    # not per step: they stay out of the measurement (a real actor runs for hours).
    return rollout.env_steps / elapsed, rollout.env_steps / cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--steps", type=int, default=6000, help="env steps per measurement")
    parser.add_argument("--rounds", type=int, default=5, help="off/save pairs, alternating order")
    parser.add_argument("--worlds", type=int, default=1, help="worlds per actor (runtime.worlds_per_actor)")
    parser.add_argument("--every", type=int, default=MonitorConfig().world_view_every_steps,
                        help="monitor.world_view_every_steps")  # fmt: skip
    parser.add_argument("--policy", action="store_true", help="act with the (untrained) policy, not the PID guide")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as every actor process
    print(f"machine: {machine()}")
    driver = "policy" if args.policy else "PID guide"
    print(f"actor loop: {args.worlds} world(s), {driver}, {args.steps} env steps per run, "
          f"world view every {args.every} steps, {args.rounds} rounds")  # fmt: skip
    offs: list[float] = []
    ons: list[float] = []
    ratios: list[float] = []
    cpu_ratios: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        run("off", min(200, args.steps), args.worlds, args.every, args.policy, Path(tmp), 99)  # warm caches
        for i in range(args.rounds):
            order = ("off", "save") if i % 2 == 0 else ("save", "off")
            rates = {m: run(m, args.steps, args.worlds, args.every, args.policy, Path(tmp), i) for m in order}
            (off, off_cpu), (on, on_cpu) = rates["off"], rates["save"]
            offs.append(off)
            ons.append(on)
            ratios.append(on / off)
            cpu_ratios.append(on_cpu / off_cpu)
            print(f"  round {i}: off {off:7.0f} steps/s, save {on:7.0f} steps/s, ratio {ratios[-1]:.3f} "
                  f"(per CPU second: off {off_cpu:.0f}, save {on_cpu:.0f}, ratio {cpu_ratios[-1]:.3f})")  # fmt: skip
        size = sum(p.stat().st_size for p in Path(tmp).rglob("*.rrd"))
    print(
        f"off {statistics.median(offs):.0f} steps/s, save {statistics.median(ons):.0f} steps/s (medians); "
        f"median ratio {statistics.median(ratios):.3f} (min {min(ratios):.3f}, max {max(ratios):.3f}; "
        f"target >= 0.95); per CPU second median ratio {statistics.median(cpu_ratios):.3f}; "
        f"{size / 1e6:.1f} MB of .rrd for {args.rounds * args.steps} logged steps"
    )


if __name__ == "__main__":
    main()
