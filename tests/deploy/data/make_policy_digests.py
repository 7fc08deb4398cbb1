"""Digests of the policies that 3,000 steps of ``sac_saug`` leave behind in the serial modes:
``scenaug train`` and ``train --seeds 2``. Issue 24 (one training core) must not change them: a
test trains the same runs at the new commit and compares its digests with the ones this script
wrote at the commit before the redesign (``policy_digests.json``).

A 1-actor ``launch`` is not in the record: at this commit it is not reproducible (two runs of
the same command gave two digests; which policy version the actor acts with, and how many
updates come between two inserts, follow the processes' timing), so it has no digest to keep.

    .venv/bin/python tests/deploy/data/make_policy_digests.py            # print them
    .venv/bin/python tests/deploy/data/make_policy_digests.py --write    # and store them here

A digest is SHA-256 over the policy's tensors in name order (name, dtype, shape, bytes), so it
changes with any bit of any weight and with nothing else (not the checkpoint's other keys).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

from scenaug.common.checkpoint import load_checkpoint

HERE = Path(__file__).resolve().parent
OUT = HERE / "policy_digests.json"
STEPS = 3000
CLI = [sys.executable, "-m", "scenaug.deploy.cli"]
MODES: dict[str, list[str]] = {
    "serial": ["train", "--config", "sac_saug", "--steps", str(STEPS), "--seed", "0"],
    "seeds-2": ["train", "--config", "sac_saug", "--steps", str(STEPS), "--seed", "0", "--seeds", "2"],
}


def policy_digest(policy: dict[str, torch.Tensor]) -> str:
    h = hashlib.sha256()
    for name in sorted(policy):
        t = policy[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def checkpoints(run: Path) -> dict[str, Path]:
    """The run's checkpoint, or each member's (``seed-<s>/checkpoint.pt``) for a multi-seed run."""
    members = sorted(run.glob("seed-*/checkpoint.pt"))
    if members:
        return {p.parent.name: p for p in members}
    return {"": run / "checkpoint.pt"}


def digests(work: Path) -> dict[str, str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    found: dict[str, str] = {}
    for mode, argv in MODES.items():
        done = subprocess.run([*CLI, *argv, "--run-dir", str(work), "--run-id", mode], env=env, capture_output=True,
                              text=True, timeout=900)  # fmt: skip
        if done.returncode != 0:
            raise SystemExit(f"{mode}: exit {done.returncode}\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
        for member, path in checkpoints(work / mode).items():
            state = load_checkpoint(path)
            found[f"{mode}/{member}" if member else mode] = policy_digest(state["policy"])
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"store them in {OUT.name}")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        found = digests(Path(tmp))
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    record = {"commit": commit, "steps": STEPS, "torch": torch.__version__, "digests": found}
    print(json.dumps(record, indent=1))
    if args.write:
        OUT.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
