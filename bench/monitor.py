"""Logging cost of the live monitor: actor steps/s with logging on against off.

Target (issue "Live monitoring in rerun"): logging-on >= 0.95x logging-off.

SKELETON: until the actor exists, ``fake_actor_step`` stands in for one env
step (a numpy ray cast of about the LiDAR's cost). The lead replaces it with
the real ``actors`` loop; the measurement and the report stay as they are.

    .venv/bin/python bench/monitor.py --steps 3000
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from scenaug.common.config import MonitorConfig
from scenaug.common.monitor import Monitor

BEAMS = 1080
ANGLES = np.linspace(-np.deg2rad(135), np.deg2rad(135), BEAMS, dtype=np.float32)


def fake_actor_step(rng: np.random.Generator, segments: np.ndarray) -> np.ndarray:
    """Stand-in for World.step: ray-segment intersections for one scan (replace with the real actor)."""
    d = np.stack([np.cos(ANGLES), np.sin(ANGLES)], axis=1)[:, None, :]
    p, q = segments[None, :, 0, :], segments[None, :, 1, :]
    e = q - p
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (p[..., 0] * e[..., 1] - p[..., 1] * e[..., 0]) / denom
        u = (p[..., 0] * d[..., 1] - p[..., 1] * d[..., 0]) / denom
    t = np.where((t > 0) & (u >= 0) & (u <= 1), t, np.inf)
    return np.minimum(t.min(axis=1), 5.0).astype(np.float32)


def run(mode: str, steps: int, every: int, run_dir: Path) -> float:
    """Steps/s of the fake actor loop with the monitor in ``mode`` ('off' or 'save')."""
    rng = np.random.default_rng(0)
    segments = rng.uniform(-5, 5, size=(60, 2, 2)).astype(np.float32)
    cfg = MonitorConfig(rerun=mode, world_view_every_steps=every)  # type: ignore[arg-type]
    traj = np.zeros((0, 2), dtype=np.float32)
    with Monitor.open(cfg, "bench", run_dir, "actor", "0") as mon:
        mon.log_map("bench", list(segments))
        start = time.perf_counter()
        for t in range(steps):
            ranges = fake_actor_step(rng, segments)
            pose = (0.01 * t, 0.0, 0.0)
            traj = np.vstack([traj, [pose[:2]]])[-200:]
            if t % 200 == 0:
                mon.scalars({"throughput/env_steps_per_s": 0.0}, env_step=t, learner_step=t // 100)
            if mon.world_view_due(t):
                pooled = ranges.reshape(30, -1).min(axis=1)
                mon.world_view(map_name="bench", pose=pose, trajectory=traj, goal=(3.0, 3.0), angles=ANGLES,
                               ranges=ranges, imagined_ranges=pooled * 2.0, rho=2.0)  # fmt: skip
        elapsed = time.perf_counter() - start
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--every", type=int, default=MonitorConfig().world_view_every_steps)
    parser.add_argument("--repeats", type=int, default=5, help="alternating off/save pairs; the median ratio is reported")
    args = parser.parse_args()
    ratios, offs, ons = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):  # alternate so that load from other processes hits both modes alike
            offs.append(run("off", args.steps, args.every, Path(tmp)))
            ons.append(run("save", args.steps, args.every, Path(tmp)))
            ratios.append(ons[-1] / offs[-1])
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}")
    print(
        f"world view every {args.every} steps: off {statistics.median(offs):.0f} steps/s, "
        f"save {statistics.median(ons):.0f} steps/s, median ratio {statistics.median(ratios):.3f} "
        f"(min {min(ratios):.3f}, max {max(ratios):.3f}; target >= 0.95)"
    )


if __name__ == "__main__":
    main()
