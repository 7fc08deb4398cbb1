"""`scenaug report` on a paper-sized study: 7 methods x 5 seeds x 1M env steps, timed end to end.

    .venv/bin/python bench/report.py [--methods 7] [--seeds 5] [--steps 1000000]

The table is synthetic but has the shape `scenaug study` writes for the
`paper` preset: paper8 evaluated every 2k env steps (500 evaluations x 8
tasks), the 50-pair suites env1-50 .. env4-50, validation (16) and
generated-100 every 20k (50 evaluations); about 0.8M rows. Each method's
lowest seed points at the shipped policy tests/deploy/data/env3_sac_sr.pt, so
the trajectory figures evaluate 7 real policies on the 8 tasks as they would.
What is timed is one `scenaug report` process, start-up included. Speed depends
on the machine and its load, so nothing here is a test. The last line is
exactly ``report: X.X s for N rows``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.maps.catalog import eval_tasks
from scenaug.common.seeding import derive_rng
from scenaug.deploy.study.results import ResultRow, write_table

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "tests" / "deploy" / "data" / "env3_sac_sr.pt"
METHODS = ["sac_sr", "sac_dr", "sac_saug", "sac_pret", "sac_sr_v2", "sac_saug_v2", "ddpg_sg"]


def suites() -> dict[str, tuple[int, list[tuple[str, str]]]]:
    """suite -> (evaluation interval in env steps, [(family, task)])."""
    out: dict[str, tuple[int, list[tuple[str, str]]]] = {"paper8": (2000, [(m, t.name) for m, t in eval_tasks()])}
    for m in ("env1", "env2", "env3", "env4"):
        out[f"{m}-50"] = (20000, [(m, f"{m}-50/{j:02d}") for j in range(50)])
    out["validation"] = (20000, [("env1", f"validation/{j:02d}") for j in range(16)])
    fams = ("clutter", "corridor", "maze", "open-far", "narrow")
    out["generated-100"] = (20000, [(f, f"generated-100/{f}-{j:03d}") for f in fams for j in range(20)])
    return out


def rows(methods: list[str], seeds: int, steps: int) -> list[ResultRow]:
    out: list[ResultRow] = []
    for k, method in enumerate(methods):
        for seed in range(seeds):
            rng = derive_rng(0, "bench-report", method, seed)
            for suite, (interval, tasks) in suites().items():
                for t in range(interval, steps + 1, interval):
                    level = -0.8 + 1.2 * t / steps + 0.05 * k
                    s = np.clip(level + rng.normal(0, 0.3, len(tasks)), -1, 1)
                    for (family, task), v in zip(tasks, s):
                        ok = bool(v > 0)
                        out.append(ResultRow("bench", method, seed, t, t / 300.0, suite, family, task, float(v), ok,
                                             "reached" if ok else "collided", 0.7 if ok else 0.0, 30.0))  # fmt: skip
    return out


def study_dir(root: Path, methods: list[str], seeds: int, steps: int) -> int:
    runs = []
    for method in methods:
        for seed in range(seeds):
            run = root / "runs" / method / f"seed-{seed}"
            run.mkdir(parents=True)
            if seed == 0:
                shutil.copy(POLICY, run / "checkpoint.pt")
            runs.append({"method": method, "seed": seed, "dir": str(run.relative_to(root))})
    study = {"name": "bench", "preset": "paper", "steps": steps, "seeds": list(range(seeds)),
             "methods": {m: {"config": m, "set": []} for m in methods}, "runs": runs}  # fmt: skip
    (root / "study.json").write_text(json.dumps(study))
    table = rows(methods, seeds, steps)
    write_table(root / "results.csv", table)
    return len(table)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", type=int, default=7)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=1_000_000)
    args = parser.parse_args()
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "study"
        root.mkdir()
        n = study_dir(root, METHODS[: args.methods], args.seeds, args.steps)
        size_mb = (root / "results.csv").stat().st_size / 1e6
        print(f"table: {n} rows, {size_mb:.0f} MB CSV")
        cmd = [str(Path(sys.executable).parent / "scenaug"), "report", str(root), "--out", str(root / "report")]
        t0 = time.monotonic()
        subprocess.run(cmd, check=True)
        elapsed = time.monotonic() - t0
    print(f"report: {elapsed:.1f} s for {n} rows")


if __name__ == "__main__":
    main()
