"""Env throughput: steps/s of our env against two baselines and the navground peer.

    .venv/bin/python bench/env.py [--rounds 7] [--round-s 0.4] [--k 16] [--no-peer]

Contenders, each a loop of random actions with resets where episodes end:

* ``ours``: ``NavEnv`` (1080-beam exact LiDAR with culling), on env1..env4 and
  on the peer scene ``bench/scenes/navground_room.json``;
* ``numpy brute-force``: the same env with the LiDAR swapped for
  ``raycast.BruteForceLidar`` (every beam against every segment, float64 and
  float32), so kinematics, collision and scenes are identical;
* ``pymunk per-beam``: the same env with one ``segment_query_first`` per beam;
* ``navground raw`` and ``navground_learning gym``: the peer simulator in the
  peer scene, built from the same map file (``peer_navground.py``).

Before timing, the brute-force scan is checked against ours on the same poses
(float64 to 1e-6 m) and navground's LiDAR against the scene's exact geometry.
Other processes share the machine, so the contenders run interleaved in
rounds (order rotated each round) and the median round is reported. Not a
test: nothing asserts on speed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from raycast import BruteForceLidar
from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.world.env import NavEnv
from scenaug.actors.world.scene import World
from scenaug.common.config.sections import EnvConfig
from scenaug.common.maps.catalog import load_map

Stepper = Callable[[int], None]
"""stepper(n) takes n env steps."""

ROOM = str(Path(__file__).resolve().parent / "scenes" / "navground_room.json")
SCENES = {"env1": "env1", "env2": "env2", "env3": "env3", "env4": "env4", "room": ROOM}
CHECK_POSES = 20


def machine() -> str:
    return machine_line("pymunk", "numpy", "navground", "navground-learning")


def nav_env(map_path: str, backend: str = "numpy", brute: type[np.floating] | None = None) -> NavEnv:
    """Our env, optionally with the brute-force caster in place of the culled LiDAR."""
    env = NavEnv(EnvConfig(map=map_path), augment=True, lidar_backend=backend)  # type: ignore[arg-type]
    if brute is not None:
        lid = env.world.lidar
        env.world.lidar = BruteForceLidar(  # type: ignore[assignment]
            lid.a, lid.b, lid.angles, lid.max_range, dtype=brute
        )
    return env


def env_stepper(env: NavEnv, seed: int = 0) -> Stepper:
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)

    def run(n: int) -> None:
        for a in rng.uniform(-1, 1, (n, 2)).astype(np.float32):
            _, _, te, tr, _ = env.step(a)
            if te or tr:
                env.reset()

    return run


def batched_stepper(map_path: str, k: int) -> Stepper:
    """K worlds with one LiDAR call per step; n counts world-steps."""
    envs = BatchedNavEnv(k, EnvConfig(map=map_path), seed=0)
    envs.reset()
    rng = np.random.default_rng(0)

    def run(n: int) -> None:
        for _ in range(max(1, n // k)):
            envs.step(rng.uniform(-1, 1, (k, 2)))

    return run


def free_poses(world: World, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    margin = world.cfg.robot_radius_m
    return np.array([(*world.sample_free(rng, margin), rng.uniform(-np.pi, np.pi)) for _ in range(n)])


def check_brute() -> str:
    """Brute force agrees with our LiDAR on the same poses: float64 to 1e-6 m (asserted)."""
    worst = {np.float64: 0.0, np.float32: 0.0}
    for path in SCENES.values():
        world = World(load_map(path), EnvConfig())
        poses = free_poses(world, CHECK_POSES)
        ours = world.lidar.scan(poses)
        for dt in worst:
            lid = world.lidar
            other = BruteForceLidar(lid.a, lid.b, lid.angles, lid.max_range, dtype=dt).scan(poses)
            worst[dt] = max(worst[dt], float(np.abs(other - ours).max()))
    assert worst[np.float64] <= 1e-6, f"brute force float64 disagrees with our LiDAR by {worst[np.float64]:.3g} m"
    return (f"numpy brute-force vs our LiDAR, {CHECK_POSES} poses x {len(SCENES)} scenes x 1080 beams: "
            f"max |diff| float64 {worst[np.float64]:.1e} m (asserted <= 1e-6), float32 {worst[np.float32]:.1e} m")


def check_peer(peer: ModuleType) -> str:
    """navground's LiDAR in the peer scene sees the file's geometry (>= 99% of beams to 1e-4 m, asserted)."""
    cfg = EnvConfig()
    spec, walls, discs = peer.scene(ROOM)
    raw = peer.RawNavground(ROOM, cfg)
    angles = np.asarray(raw.lidar.angles, dtype=np.float64)
    ours_geom = BruteForceLidar(*spec.segments(), angles, cfg.lidar_range_m)
    exact, poly = [], []
    for pose in free_poses(World(spec, cfg), CHECK_POSES):
        ng = raw.scan_at(tuple(pose))
        exact.append(np.abs(ng - peer.exact_scan(walls, discs, tuple(pose), angles, cfg.lidar_range_m)))
        poly.append(np.abs(ng - ours_geom.scan(pose[None])[0]))
    e, p = np.concatenate(exact), np.concatenate(poly)
    share = float(np.mean(e <= 1e-4))
    assert share >= 0.99, f"navground's LiDAR sees another scene: only {share:.1%} of beams within 1e-4 m"
    return (f"navground LiDAR vs the scene's exact geometry (true discs), {CHECK_POSES} poses: "
            f"{share:.2%} of beams within 1e-4 m, max {e.max():.1e} m (float32); "
            f"vs our 32-gon discs: {np.mean(p <= 3e-3):.1%} within 3 mm")


def steps_for(fn: Stepper, round_s: float) -> int:
    """Warm the contender up and size its round to about ``round_s`` seconds."""
    fn(5)
    t = time.perf_counter()
    fn(20)
    rate = 20 / (time.perf_counter() - t)
    return max(20, int(rate * round_s))


def race(contenders: dict[str, Stepper], rounds: int, round_s: float) -> dict[str, list[float]]:
    """Steps/s of every contender in every round; the order rotates so none always goes first."""
    sizes = {name: steps_for(fn, round_s) for name, fn in contenders.items()}
    rates: dict[str, list[float]] = {name: [] for name in contenders}
    names = list(contenders)
    for r in range(rounds):
        for name in names[r % len(names):] + names[: r % len(names)]:
            t = time.perf_counter()
            contenders[name](sizes[name])
            rates[name].append(sizes[name] / (time.perf_counter() - t))
    return rates


def load_peer() -> tuple[ModuleType | None, str]:
    try:
        import peer_navground
    except Exception as exc:  # noqa: BLE001 - any import failure means "skip, say why"
        return None, f"skipped: navground not importable ({type(exc).__name__}: {exc})"
    return peer_navground, peer_navground.versions()


def build(args: argparse.Namespace, peer: ModuleType | None) -> tuple[dict[str, Stepper], dict[str, str]]:
    """All contenders, keyed by a short name, and a one-line description of each."""
    c: dict[str, Stepper] = {}
    d: dict[str, str] = {}
    for scene, path in SCENES.items():
        c[f"ours {scene}"] = env_stepper(nav_env(path))
        d[f"ours {scene}"] = "NavEnv, culled exact LiDAR"
        c[f"brute64 {scene}"] = env_stepper(nav_env(path, brute=np.float64))
        d[f"brute64 {scene}"] = "same env, numpy brute-force float64"
    for scene in ("env1", "room"):
        c[f"brute32 {scene}"] = env_stepper(nav_env(SCENES[scene], brute=np.float32))
        d[f"brute32 {scene}"] = "same env, numpy brute-force float32"
        c[f"pymunk {scene}"] = env_stepper(nav_env(SCENES[scene], backend="pymunk"))
        d[f"pymunk {scene}"] = "same env, pymunk segment_query_first x 1080"
    c[f"batched{args.k} env1"] = batched_stepper("env1", args.k)
    d[f"batched{args.k} env1"] = f"BatchedNavEnv K={args.k}, one LiDAR call (world-steps/s)"
    if peer is not None:
        cfg = EnvConfig()
        raw, gym_env = peer.RawNavground(ROOM, cfg), peer.GymNavground(ROOM, cfg)
        c["navground raw room"], d["navground raw room"] = raw.run, "actuate + update_dry + LiDAR update"
        c["navground gym room"], d["navground gym room"] = gym_env.run, "navground_learning NavgroundEnv.step"
    return c, d


def ratio_lines(med: dict[str, float], k: int) -> list[str]:
    """``numerator / named baseline: Nx`` for every pair whose two sides ran."""
    pairs = [("ours", f"ours {s}", f"brute64 {s}", f"numpy brute-force float64 ({s})") for s in SCENES]
    pairs += [("ours", f"ours {s}", f"brute32 {s}", f"numpy brute-force float32 ({s})") for s in ("env1", "room")]
    pairs += [("ours", f"ours {s}", f"pymunk {s}", f"pymunk per-beam ({s})") for s in ("env1", "room")]
    pairs += [("ours", "ours room", "navground raw room", "navground raw (room)"),
              ("ours", "ours room", "navground gym room", "navground_learning gym env (room)"),
              (f"batched K={k}", f"batched{k} env1", "ours env1", "ours one world (env1), per world-step")]
    return [f"  {label_a} / {label_b}: {med[a] / med[b]:.2f}x"
            for label_a, a, b, label_b in pairs if a in med and b in med]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--round-s", type=float, default=0.4, help="seconds per contender per round")
    p.add_argument("--k", type=int, default=16)
    p.add_argument("--no-peer", action="store_true")
    args = p.parse_args()
    print(f"machine: {machine()}")
    peer, peer_note = (None, "skipped (--no-peer)") if args.no_peer else load_peer()
    print(f"peer: {peer_note}")
    print("scenes: env1..env4 (shipped maps), room = bench/scenes/navground_room.json")
    print(f"check: {check_brute()}")
    if peer is not None:
        print(f"check: {check_peer(peer)}")
    contenders, desc = build(args, peer)
    rates = race(contenders, args.rounds, args.round_s)
    med = {name: statistics.median(v) for name, v in rates.items()}
    print(f"steps/s, median of {args.rounds} interleaved rounds (min-max), random actions, augment on:")
    for name, v in rates.items():
        print(f"  {name:19s} {med[name]:>9,.0f}  ({min(v):,.0f}-{max(v):,.0f})  {desc[name]}")
    print("ratios (contender / named baseline):")
    print("\n".join(ratio_lines(med, args.k)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
