"""Replay-log benchmark: what ``replay.persist`` costs the learner's ingest, and its commits' latency.

    .venv/bin/python bench/replay_log.py [--rows 200000] [--rounds 3] [--fsync-period-s 1]

One process, no zenoh: pre-encoded TransitionBatches go through the learner's
:class:`~scenaug.learner.fleet.ingest.Ingest` (decode, validate, exactly-once, replay insert)
into a ReplayBuffer, with the replay log (append per batch; ``tick`` per batch, which
fsyncs and commits every ``--fsync-period-s``) and, as the baseline in the same run,
without it; rounds alternate, and the medians are reported. The ratio is the log's
share of ingest at full speed (a training learner takes in a few thousand transitions
a second); a commit's time (fsync of what came in since the last, index rewrite) is
what one learner loop tick pays once a period.

Then the cost of checking on resume: a log of ``--verify-rows`` rows (the default replay
capacity) is written and opened as ``--resume`` opens it (every record's CRC, identity and
values checked, sealed chunks included), and a checkpoint holding a replay of that size is
saved and loaded (its SHA-256 digest computed and verified), each timed with a cold and a
warm page cache where the box allows (cold needs root: ``/proc/sys/vm/drop_caches``).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.config.sections import ReplayConfig
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import TransitionBatch
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.replay.persistence import ReplayPersistence
from scenaug.common.runs import Identity
from scenaug.common.checkpoint import load_checkpoint, save_checkpoint
from scenaug.learner.replay.uniform import ReplayBuffer, row_checks, row_width
from scenaug.learner.replay.log import ReplayLog

OBS, ACT = 34, 2
CAPACITY = 500_000


def payloads(n: int, count: int, codec: Codec) -> list[bytes]:
    """``count`` consecutive batches of ``n`` transitions of one identity."""
    rng = np.random.default_rng(0)
    return [
        codec.encode(TransitionBatch.build(
            actor_id="a0", incarnation="bench", batch_seq=k, first_seq=k * n, episode_id=np.zeros(n), step=np.arange(n),
            rho=np.ones(n), policy_version=np.zeros(n), observation=rng.normal(size=(n, OBS)),
            action=rng.uniform(-1, 1, (n, ACT)), reward=rng.normal(size=n), next_observation=rng.normal(size=(n, OBS)),
            terminal=np.zeros(n, bool), truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32),
            config_fingerprint="bench",
        ))  # fmt: skip
        for k in range(count)
    ]


def run(batches: list[bytes], n: int, persist: bool, fsync_period_s: float) -> tuple[float, list[float]]:
    """(transitions/s ingested, commit durations in ms) for ``batches`` of ``n``."""
    codec = Codec(OBS, ACT)
    cfg = ReplayConfig(capacity=CAPACITY, min_size=0, persist=persist, fsync_period_s=fsync_period_s)
    with tempfile.TemporaryDirectory(dir=Path.cwd()) as tmp:  # the run directory's disk, not a tmpfs
        keeper = ReplayPersistence(cfg, Path(tmp) / "replay", OBS, ACT)
        keeper.open(None)
        ingest = Ingest(ReplayBuffer(OBS, ACT, CAPACITY, seed=0), codec, on_stored=keeper.on_stored)
        commits: list[float] = []
        count, t0 = 0, time.perf_counter()
        for payload in batches:
            count += ingest.accept("a0", payload) is not None
            fsyncs = keeper.log.fsyncs if keeper.log else 0
            t_tick = time.perf_counter()
            keeper.tick()
            if keeper.log and keeper.log.fsyncs != fsyncs:
                commits.append((time.perf_counter() - t_tick) * 1e3)
        rate = count * n / (time.perf_counter() - t0)
        keeper.close()
    return rate, commits


def _drop_caches() -> bool:
    try:
        Path("/proc/sys/vm/drop_caches").write_text("1\n")
        return True
    except OSError:
        return False


def verify_cost(rows: int, rounds: int) -> None:
    """Seconds to open (check) a log of ``rows`` rows, and to save/load a checkpoint of that replay."""
    width = row_width(OBS, ACT)
    rng = np.random.default_rng(0)
    block = rng.uniform(-1, 1, (256, width)).astype(np.float32)
    block[:, -1] = 0.0
    with tempfile.TemporaryDirectory(dir=Path.cwd()) as tmp:
        directory = Path(tmp) / "replay"
        log = ReplayLog.open(directory, width, 16384, CAPACITY)
        for k in range(rows // 256):
            log.append(Identity("a0", "bench"), 256 * k, block, np.zeros(256, np.uint32))
        log.commit()
        log.close()
        opened: dict[str, list[float]] = {"cold": [], "warm": []}
        for _ in range(rounds):
            for cache in ("cold", "warm"):
                if cache == "cold" and not _drop_caches():
                    continue
                t0 = time.perf_counter()
                ReplayLog.open(directory, width, 16384, CAPACITY, check_rows=row_checks(OBS, ACT)).close()
                opened[cache].append(time.perf_counter() - t0)
        for cache, took in opened.items():
            if took:
                print(f"open --resume of a {rows}-row log ({rows * log.dtype.itemsize / 2**20:.0f} MiB), {cache} cache: "
                      f"median {np.median(took):.2f} s ({rows / np.median(took) / 1e6:.2f} M rows/s)")  # fmt: skip
        state = {"replay": {"table": np.tile(block, (rows // 256, 1))}}
        ck = Path(tmp) / "checkpoint.pt"
        saves, loads = [], []
        for _ in range(rounds):
            t0 = time.perf_counter()
            save_checkpoint(ck, state, keep_previous=True)
            saves.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            load_checkpoint(ck)
            loads.append(time.perf_counter() - t0)
        size = ck.stat().st_size / 2**20
        print(f"checkpoint of that replay ({size:.0f} MiB): save median {np.median(saves):.2f} s, "
              f"load (digest verified) median {np.median(loads):.2f} s")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=200_000, help="transitions per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--fsync-period-s", type=float, default=1.0)
    parser.add_argument("--verify-rows", type=int, default=CAPACITY, help="rows of the log a resume checks")
    parser.add_argument("--only-verify", action="store_true", help="skip the ingest rounds")
    args = parser.parse_args()
    print(machine_line("numpy"))
    print("== checking on resume ==")
    verify_cost(args.verify_rows, args.rounds)
    if args.only_verify:
        return
    print(f"== learner ingest with and without the replay log (fsync every {args.fsync_period_s:g} s) ==")
    for n in (32, 256):
        batches = payloads(n, max(1, args.rows // n), Codec(OBS, ACT))
        rates: dict[bool, list[float]] = {False: [], True: []}
        commits: list[float] = []
        for _ in range(args.rounds):
            for persist in (False, True):
                rate, took = run(batches, n, persist, args.fsync_period_s)
                rates[persist].append(rate)
                commits += took
        base, ours = (float(np.median(rates[p])) for p in (False, True))
        p50 = float(np.median(commits)) if commits else float("nan")
        print(f"batch {n:4d}: {ours:9.0f} transitions/s with the log, {base:9.0f} without ({ours / base:.2f}); "
              f"{len(commits)} commits, median {p50:.1f} ms")  # fmt: skip


if __name__ == "__main__":
    main()
