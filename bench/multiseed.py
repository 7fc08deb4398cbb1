"""A 10-run study (2 presets x 5 seeds) as today's separate processes, and packed as `--seeds 5`.

    .venv/bin/python bench/multiseed.py [--window-s 90] [--warmup-s 40] [--ks 1 2 5 10] [--k-window-s 30]

What it measures is the full training loop at UTD 1 (env steps, replay and one
update per transition, ``schedule.mode=ratio``), in two ways, in the same invocation:

* **baseline**: 10 separate single-seed ``scenaug train`` processes started together
  (sac_sr and sac_saug, seeds 0..4), as a user runs a study today. Each process
  runs one torch thread (the role shell's setting), so 10 of them share the cores
  without oversubscribing them: the strongest plain way to run 10 seeds here.
* **packed**: the same 10 runs as ``scenaug train --seeds 5`` processes, one per
  preset (2 here, one per core), exactly as ``scenaug study`` packs them.

Each way runs until every process is out of its PID warm-up and ``--warmup-s`` have
passed, then for ``--window-s``; its figure is the aggregate member env-steps/s
over that window, read from each process's progress lines (printed every 10 s).
Then a table for K in ``--ks`` members in one process (one thread).

To reach the updates in seconds, every process uses warmup.pid_episodes=5 and
replay.min_size=1000 (the study's settings otherwise). Speed depends on the
machine and its load, so nothing here is a test. The last line is exactly
``packed 10-run study speed-up: X.XXx`` (packed / baseline).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field

from machine import machine_line  # noqa: E402  (bench/ is on sys.path)

CLI = [sys.executable, "-m", "scenaug.deploy.cli", "--log-level", "WARNING", "train"]
PRESETS = ("sac_sr", "sac_saug")
SEEDS = 5
COMMON = [
    "--steps", str(10**9), "--set", "schedule.mode=ratio", "--set", "schedule.updates_per_step=1.0",
    "--set", "warmup.pid_episodes=5", "--set", "replay.min_size=1000",
    "--set", f"train.eval_interval={10**9}", "--set", f"train.checkpoint_interval={10**9}",
]  # fmt: skip
LINE = re.compile(r"step\s+(\d+)/\d+(?: x (\d+) seeds)?.*?\|\s*(.*?)\s*\|\s*\S+\s*$")


@dataclass
class Proc:
    """One training process and the (time, member env steps, training) points its progress lines give."""

    popen: subprocess.Popen[str]
    points: list[tuple[float, int, bool]] = field(default_factory=list)

    def read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            m = LINE.search(line)
            if m:
                members = int(m.group(2) or 1)
                training = "warm-up" not in m.group(3)
                self.points.append((time.monotonic(), int(m.group(1)) * members, training))


def start(args: list[str], run_dir: str) -> Proc:
    popen = subprocess.Popen([*CLI, *args, *COMMON, "--run-dir", run_dir], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True, start_new_session=True)  # fmt: skip
    proc = Proc(popen)
    threading.Thread(target=proc.read, daemon=True).start()
    return proc


def stop(procs: list[Proc]) -> None:
    for p in procs:
        if p.popen.poll() is None:
            os.killpg(p.popen.pid, signal.SIGINT)
    for p in procs:
        try:
            p.popen.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(p.popen.pid, signal.SIGKILL)


def measure(commands: list[list[str]], warmup_s: float, window_s: float) -> float:
    """Aggregate member env-steps/s of ``commands`` run together, over ``window_s``
    from the first progress line after all are training and ``warmup_s`` has passed."""
    with tempfile.TemporaryDirectory(prefix="scenaug-multiseed-") as run_dir:
        procs = [start(c, run_dir) for c in commands]
        try:
            t0 = time.monotonic()
            while not all(p.points and p.points[-1][2] for p in procs) or time.monotonic() - t0 < warmup_s:
                if any(p.popen.poll() is not None for p in procs):
                    raise SystemExit(f"a training process exited early: {[p.popen.args for p in procs]}")
                time.sleep(0.5)
            begin = time.monotonic()
            time.sleep(window_s + 11.0)  # one progress period past the window
        finally:
            stop(procs)
        rate = 0.0
        for p in procs:
            inside = [(t, n) for t, n, training in p.points if training and t >= begin]
            first = inside[0]
            last = max((pt for pt in inside if pt[0] <= first[0] + window_s + 1.0), key=lambda pt: pt[0])
            rate += (last[1] - first[1]) / (last[0] - first[0])
        return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--window-s", type=float, default=90.0)
    parser.add_argument("--warmup-s", type=float, default=40.0)
    parser.add_argument("--ks", type=int, nargs="*", default=[1, 2, 5, 10])
    parser.add_argument("--k-window-s", type=float, default=30.0)
    args = parser.parse_args()
    print(machine_line("torch", "numpy", "pymunk"), flush=True)
    baseline_cmds = [["--config", p, "--seed", str(s)] for p in PRESETS for s in range(SEEDS)]
    packed_cmds = [["--config", p, "--seed", "0", "--seeds", str(SEEDS)] for p in PRESETS]
    baseline = measure(baseline_cmds, args.warmup_s, args.window_s)
    packed = measure(packed_cmds, args.warmup_s, args.window_s)
    print(f"\n10-run study ({' + '.join(PRESETS)}, {SEEDS} seeds each), UTD 1, {args.window_s:g} s windows:")
    print(f"{'way':<44} {'processes':>9} {'member env-steps/s':>19}")
    print(f"{'baseline: 10 separate scenaug train':<44} {10:>9d} {baseline:>19.0f}")
    print(f"{'packed: 2 x scenaug train --seeds 5':<44} {2:>9d} {packed:>19.0f}")
    print(f"\nK members in one process (sac_saug, 1 torch thread), {args.k_window_s:g} s windows:")
    print(f"{'K':>3} {'threads':>7} {'member env-steps/s':>19} {'per member':>11}")
    for k in args.ks:
        cmd = ["--config", "sac_saug", "--seed", "0"] + (["--seeds", str(k)] if k > 1 else [])
        rate = measure([cmd], min(args.warmup_s, 20.0), args.k_window_s)
        print(f"{k:>3d} {1:>7d} {rate:>19.0f} {rate / k:>11.0f}", flush=True)
    print(f"\npacked 10-run study speed-up: {packed / baseline:.2f}x")


if __name__ == "__main__":
    main()
