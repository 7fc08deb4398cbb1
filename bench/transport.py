"""Transport benchmark, part 1: codec speed, learner ingest capacity, weight broadcast latency.

    .venv/bin/python bench/transport.py [--window-s 3] [--actors 2]

Every figure comes with a baseline measured in the same run, on the same
machine: the same bytes through the same zenoh transport with no codec and no
validation. The ratio (ours / baseline) is the cost of the wire schema; the
absolute numbers say whether the learner can ingest fast enough (target
>= 100k transitions/s on loopback).

Synthetic actors are separate processes (zenoh clients) that publish one
pre-encoded batch over and over, so that the learner side (a router that
subscribes, decodes and validates) is what is measured.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import socket
import statistics
import time
from typing import Any

import numpy as np
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.config.sections import NetworkConfig, RuntimeConfig
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import PolicyWeights, TransitionBatch
from scenaug.common.wire.topics import Topics
from scenaug.common.transport.zenoh import ZenohTransport

TOPICS = Topics("bench")
OBS_DIM, ACT_DIM = 34, 2


def machine() -> str:
    return machine_line("eclipse-zenoh")


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def make_batch(n: int, actor: str = "a0") -> TransitionBatch:
    rng = np.random.default_rng(0)
    return TransitionBatch.build(
        actor_id=actor, incarnation="bench", batch_seq=0, first_seq=0,
        episode_id=np.zeros(n), step=np.arange(n), rho=rng.uniform(1, 3, n),
        policy_version=np.zeros(n), observation=rng.normal(size=(n, OBS_DIM)),
        action=rng.uniform(-1, 1, (n, ACT_DIM)), reward=rng.normal(size=n),
        next_observation=rng.normal(size=(n, OBS_DIM)), terminal=np.zeros(n, bool),
        truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32), config_fingerprint="bench",
    )  # fmt: skip


def make_weights(hidden: int, layers: int, version_: int = 0) -> PolicyWeights:
    """Tensors shaped like the policy network (``layers`` hidden layers, mean and log-std heads)."""
    rng = np.random.default_rng(0)
    sizes = [OBS_DIM] + [hidden] * layers
    tensors = {}
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        tensors[f"hidden.{i}.weight"] = rng.normal(size=(b, a)).astype(np.float32)
        tensors[f"hidden.{i}.bias"] = np.zeros(b, np.float32)
    for head in ("mean", "log_std"):
        tensors[f"{head}.weight"] = rng.normal(size=(ACT_DIM, hidden)).astype(np.float32)
        tensors[f"{head}.bias"] = np.zeros(ACT_DIM, np.float32)
    return PolicyWeights(version=version_, learner_generation="bench", learner_session="bench", learner_updates=0, env_steps=0, tensors=tensors)


# ---- codec alone -------------------------------------------------------------------------


def bench_codec(batch_sizes: list[int]) -> None:
    codec = Codec(OBS_DIM, ACT_DIM)
    print("\n== codec, one thread ==")
    for n in batch_sizes:
        batch = make_batch(n)
        data = codec.encode(batch)
        reps = max(200, 200_000 // n)
        t0 = time.perf_counter()
        for _ in range(reps):
            codec.encode(batch)
        t_enc = (time.perf_counter() - t0) / reps
        t0 = time.perf_counter()
        for _ in range(reps):
            codec.decode(data, TransitionBatch)
        t_dec = (time.perf_counter() - t0) / reps
        print(
            f"batch {n:4d} ({len(data) / 1024:6.1f} KiB): encode {t_enc * 1e6:7.1f} us, "
            f"decode+validate {t_dec * 1e6:7.1f} us = {n / t_dec / 1e3:8.0f}k transitions/s"
        )


# ---- ingest ------------------------------------------------------------------------------


def _actor(endpoint: str, actor: str, payload: bytes, stop: Any) -> None:
    with ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=10) as transport:
        publisher = transport.declare_publisher(TOPICS.transitions(actor))  # reliable, BLOCK
        while not stop.is_set():
            for _ in range(50):
                publisher.put(payload)


def bench_ingest(n: int, actors: int, window_s: float, decode: bool) -> float:
    """Transitions/s arriving (and, with ``decode``, decoded and validated) at the learner."""
    ctx = mp.get_context("spawn")
    endpoint = free_endpoint()
    codec = Codec(OBS_DIM, ACT_DIM)
    stop = ctx.Event()
    with ZenohTransport.open("router", listen=[endpoint]) as learner:
        sub = learner.subscribe(TOPICS.all_transitions, capacity=256)
        procs = [
            ctx.Process(target=_actor, args=(endpoint, f"a{i}", codec.encode(make_batch(n, f"a{i}")), stop))
            for i in range(actors)
        ]
        for p in procs:
            p.start()
        try:
            if sub.recv(timeout_s=30) is None:
                raise RuntimeError("no actor connected")
            warm_until = time.monotonic() + 0.5
            while time.monotonic() < warm_until:
                sub.recv(timeout_s=1)
            count, t0 = 0, time.perf_counter()
            while (elapsed := time.perf_counter() - t0) < window_s:
                item = sub.recv(timeout_s=1)
                if item is None:
                    continue
                if decode:
                    count += codec.decode(item.payload, TransitionBatch).count
                else:
                    count += n
            return count / elapsed
        finally:
            stop.set()
            # Keep draining: a BLOCK publisher stuck on a full subscriber never sees `stop`.
            deadline = time.monotonic() + 5
            while any(p.is_alive() for p in procs) and time.monotonic() < deadline:
                sub.recv(timeout_s=0.05)
            sub.close()
            for p in procs:
                p.join(1)
                if p.is_alive():
                    p.kill()


# ---- weight broadcast latency ------------------------------------------------------------


def _weights_client(endpoint: str, decode: bool, expected: int, out: Any, ready: Any) -> None:
    codec = Codec(OBS_DIM, ACT_DIM, max_bytes=64 * 1024 * 1024)
    received: dict[int, float] = {}
    with ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=10) as transport:
        with transport.subscribe(TOPICS.policy) as sub:
            transport.publish(TOPICS.stats("evaluator", "bench"), b"ready")
            ready.set()
            while len(received) < expected:
                item = sub.recv(timeout_s=5)
                if item is None:
                    break
                if decode:
                    v = codec.decode(item.payload, PolicyWeights).version
                else:
                    v = int.from_bytes(item.payload[-8:], "little")  # baseline: version in a trailer
                received[v] = time.monotonic()
    out.put(received)


def bench_broadcast(hidden: int, layers: int, count: int, decode: bool) -> tuple[int, list[float]]:
    """One-way latencies (s) router -> client, publish call to decoded message."""
    ctx = mp.get_context("spawn")
    endpoint = free_endpoint()
    codec = Codec(OBS_DIM, ACT_DIM, max_bytes=64 * 1024 * 1024)
    base = make_weights(hidden, layers)
    raw = codec.encode(base)
    out, ready = ctx.Queue(), ctx.Event()
    with ZenohTransport.open("router", listen=[endpoint]) as learner:
        with learner.subscribe(TOPICS.all_stats) as hello:
            proc = ctx.Process(target=_weights_client, args=(endpoint, decode, count, out, ready))
            proc.start()
            hello.recv(timeout_s=30)  # the client's subscription is declared before this put
        sent: dict[int, float] = {}
        for v in range(count):
            if decode:
                payload = codec.encode(PolicyWeights(version=v, learner_generation="bench", learner_session="bench", learner_updates=0, env_steps=0, tensors=base.tensors))
            else:
                payload = raw + v.to_bytes(8, "little")
            sent[v] = time.monotonic()
            learner.publish(TOPICS.policy, payload)
            time.sleep(0.01)  # a weight broadcast is periodic, not a flood; this is the period
        received = out.get(timeout=30)
        proc.join(10)
    return len(raw), [received[v] - sent[v] for v in sorted(received)]


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


# ---- policy lag --------------------------------------------------------------------------


def bench_policy_lag(window_s: float, actors: int) -> None:
    """Policy lag in a real short run: the learner's newest published version minus
    the oldest version that acted in each ingested TransitionBatch.

    A learner and ``actors`` actor processes (bench/scaling.py's Fleet: default
    limiter, small warm-up) train for ``window_s`` after the warm-up; the learner's
    stats carry ``learner/policy_lag_{min,mean,max}`` for each one-second window.
    """
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from scaling import Fleet  # a sibling script, not a package

    publish_every = RuntimeConfig().publish_every_updates
    print(f"\n== policy lag, {actors} actor processes + learner, weights every {publish_every} updates, {window_s:.0f} s ==")
    with Fleet(actors, []) as fleet:
        fleet.feed.wait_for(
            lambda: fleet.learner().get("learner/warmup") == 0 and fleet.learner().get("learner/updates", 0) > 0,
            120,
            "training after the warm-up",
        )
        start = time.monotonic()
        fleet.feed.wait_for(lambda: time.monotonic() >= start + window_s, window_s + 5, "window")
        windows = [m for _, m in fleet.feed.series("learner", "learner", start) if "learner/policy_lag_mean" in m]
        last = fleet.learner()
    if not windows:
        print("no batches acted by a policy in the window")
        return
    lo = min(int(m["learner/policy_lag_min"]) for m in windows)
    hi = max(int(m["learner/policy_lag_max"]) for m in windows)
    mean = statistics.fmean(float(m["learner/policy_lag_mean"]) for m in windows)
    print(
        f"lag in policy versions per batch: min {lo}, mean {mean:.2f}, max {hi} "
        f"(mean of {len(windows)} one-second windows) | learner {float(last.get('learner/updates_per_s', 0)):.0f} updates/s, "
        f"UTD {float(last.get('learner/utd_ratio', 0)):.2f}; one version = {publish_every} updates"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window-s", type=float, default=3.0, help="ingest measurement window")
    parser.add_argument("--actors", type=int, default=2, help="synthetic actor processes")
    parser.add_argument("--broadcasts", type=int, default=200, help="weight messages per size")
    parser.add_argument("--lag-window-s", type=float, default=10.0, help="policy-lag measurement window")
    parser.add_argument("--only-lag", action="store_true", help="run only the policy-lag measurement")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    if args.only_lag:
        bench_policy_lag(args.lag_window_s, args.actors)
        return
    bench_codec([32, 256])

    print(f"\n== learner ingest, {args.actors} actor processes -> router, loopback tcp endpoint (zenoh may carry payloads in shared memory, its default) ==")
    for n in (32, 256):
        raw = bench_ingest(n, args.actors, args.window_s, decode=False)
        ours = bench_ingest(n, args.actors, args.window_s, decode=True)
        print(
            f"batch {n:4d}: decoded {ours / 1e3:7.0f}k transitions/s | baseline (same bytes, no codec) "
            f"{raw / 1e3:7.0f}k/s | ratio {ours / raw:.2f} | target 100k/s: {'met' if ours >= 1e5 else 'MISSED'}"
        )

    print("\n== weight broadcast latency, router -> client (publish to decoded) ==")
    net = NetworkConfig()
    for hidden in (net.hidden_units, 256):
        size, ours = bench_broadcast(hidden, net.hidden_layers, args.broadcasts, decode=True)
        _, raw = bench_broadcast(hidden, net.hidden_layers, args.broadcasts, decode=False)
        print(
            f"{net.hidden_layers}x{hidden} policy ({size / 1024:.0f} KiB): p50 {pct(ours, 50) * 1e3:.2f} ms, "
            f"p99 {pct(ours, 99) * 1e3:.2f} ms (n={len(ours)}) | baseline p50 {pct(raw, 50) * 1e3:.2f} ms, "
            f"p99 {pct(raw, 99) * 1e3:.2f} ms | p50 ratio {statistics.median(ours) / statistics.median(raw):.2f}"
        )
    bench_policy_lag(args.lag_window_s, args.actors)


if __name__ == "__main__":
    main()
