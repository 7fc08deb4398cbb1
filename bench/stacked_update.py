"""Member-updates/s of K delayed-SAC learners stacked in one (StackedSAC) against one DelayedSAC.

    .venv/bin/python bench/stacked_update.py [--members 1 2 5 10 20] [--threads 1 2] [--rounds 7] [--slice-s 0.3]
                                             [--evict-mib 0]

The baseline is the single learner's ``DelayedSAC.update`` (``sac.impl =
"fused"``), measured in the same run; the contender is ``StackedSAC.update``
with K members (learner/stacked/sac.py), whose throughput counts K member-updates
per call. Batch 100, obs 34, the default network (100 units, 3 hidden layers,
policy dropout 0.1, as in the sac_saug preset), batches pre-sampled from a
replay buffer (the update alone is timed). Other processes share this machine,
so the contenders run interleaved in rounds, each for one time slice per
round; a figure is the median over rounds, and the ratio is the median of
the per-round ratios to the single learner's round. Beside the wall-clock
rate, the rate per CPU-second of this process (``time.process_time``, all its
threads) says how much of a core each contender needs, whatever the load.

OMP_WAIT_POLICY defaults to PASSIVE here (set it to override): on a loaded
machine, spinning OpenMP workers that wait on a descheduled peer burn their
slices, and at 2 threads both contenders drop to a few updates/s.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch starts OpenMP

import argparse  # noqa: E402
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig, SACConfig
from scenaug.learner.replay.uniform import Batch, ReplayBuffer
from scenaug.common.algorithms.sac.learning import DelayedSAC
from scenaug.learner.stacked.sac import StackedSAC

OBS, ACT, BATCH, POOL = 34, 2, 100, 8


def _replay(layout: ObsLayout) -> ReplayBuffer:
    rng = np.random.default_rng(0)
    n = 20_000
    replay = ReplayBuffer(OBS, ACT, n, seed=0)
    obs = rng.uniform(0, 1, (n, OBS)).astype(np.float32) * layout.upper_limits()
    replay.add_batch(obs, rng.uniform(-1, 1, (n, ACT)), rng.normal(size=n), np.roll(obs, 1, 0), rng.random(n) < 0.05)
    return replay


def _stacked_batch(replay: ReplayBuffer, members: int) -> Batch:
    batches = [replay.sample(BATCH) for _ in range(members)]
    return Batch(*(torch.stack(column).contiguous() for column in zip(*(b.transitions for b in batches))))


def _contenders(layout: ObsLayout, replay: ReplayBuffer, members: list[int]) -> dict[str, tuple[Callable[[], None], int]]:
    """name → (one update call, member-updates per call)."""
    net_cfg, sac_cfg = NetworkConfig(), SACConfig()
    single = DelayedSAC(layout, net_cfg, sac_cfg, seed=0)
    pool = [replay.sample(BATCH) for _ in range(POOL)]
    calls = [0]

    def run_single() -> None:
        calls[0] += 1
        single.update(pool[calls[0] % POOL])

    out: dict[str, tuple[Callable[[], None], int]] = {"single": (run_single, 1)}
    for k in members:
        stacked = StackedSAC(layout, net_cfg, sac_cfg, seeds=list(range(k)))
        batches = [_stacked_batch(replay, k) for _ in range(POOL)]

        def run(stacked: StackedSAC = stacked, batches: list[Batch] = batches) -> None:
            calls[0] += 1
            stacked.update(batches[calls[0] % POOL])

        out[f"stacked K={k}"] = (run, k)
    return out


Rates = dict[str, list[tuple[float, float]]]
"""contender → per round (member-updates per wall second, per CPU second)."""


def _time(
    contenders: dict[str, tuple[Callable[[], None], int]], rounds: int, slice_s: float, evict_mib: int
) -> Rates:
    """Member-updates/s of every contender per round, the contenders interleaved.

    With ``evict_mib``, that many MiB are written between two update calls (not
    timed), as a training loop's env steps would between its updates: each
    update then starts with cold caches instead of the last update's data."""
    rates: Rates = {name: [] for name in contenders}
    scratch = torch.zeros(evict_mib * (1 << 18)) if evict_mib else None
    for fn, _ in contenders.values():  # warm-up: allocator, lazy init
        for _ in range(5):
            fn()
    for _ in range(rounds):
        for name, (fn, members) in contenders.items():
            calls, wall, cpu, t_end = 0, 0.0, 0.0, time.perf_counter() + slice_s
            while time.perf_counter() < t_end or calls < 2:
                if scratch is not None:
                    scratch.add_(1.0)
                t0, c0 = time.perf_counter(), time.process_time()
                fn()
                wall, cpu = wall + time.perf_counter() - t0, cpu + time.process_time() - c0
                calls += 1
            rates[name].append((calls * members / wall, calls * members / cpu))
    return rates


def _report(threads: int, rates: Rates) -> None:
    base = rates["single"]
    print(f"threads {threads}: member-updates/s, median of rounds (min-max); per CPU-second; both vs the single learner")
    for name, values in rates.items():
        wall, cpu = [v[0] for v in values], [v[1] for v in values]
        ratio = statistics.median(v[0] / b[0] for v, b in zip(values, base))
        cpu_ratio = statistics.median(v[1] / b[1] for v, b in zip(values, base))
        spread = f"{min(wall):.0f}-{max(wall):.0f}"
        print(
            f"  {name:14s} {statistics.median(wall):7.0f} ({spread:>9s}) {ratio:5.2f}x"
            f"   per CPU-s {statistics.median(cpu):7.0f} {cpu_ratio:5.2f}x"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, nargs="+", default=[1, 2, 5, 10, 20], help="K values to time")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch.set_num_threads values")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--slice-s", type=float, default=0.3, help="seconds per contender per round")
    ap.add_argument("--evict-mib", type=int, default=0, help="MiB written between updates (cold caches, as in a loop)")
    args = ap.parse_args()
    torch.manual_seed(0)
    layout = ObsLayout(30, 5.0, 10.0, 0.5, np.pi / 2)
    replay = _replay(layout)
    for threads in args.threads:
        torch.set_num_threads(threads)
        print("machine:", machine_line("torch"), f"| {threads} thread(s), OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}")
        if args.evict_mib:
            print(f"  {args.evict_mib} MiB written between two updates (untimed): caches cold at every update")
        _report(threads, _time(_contenders(layout, replay, args.members), args.rounds, args.slice_s, args.evict_mib))
    print("machine:", machine_line("torch"))


if __name__ == "__main__":
    main()
