"""Digests of the policies that 3,000 steps of ``sac_saug`` leave behind: ``scenaug train``,
``train --seeds 2`` and a 1-actor ``launch --set runtime.lockstep=true``. Issue 24 (one training
core) must not change the serial ones: a test trains the same runs at the new commit and compares
its digests with the ones this script wrote at the commit before the redesign (``policy_digests.json``;
``recorded_at`` names the commit each digest was first written at).

A 1-actor ``launch`` is reproducible only in lockstep (``runtime.lockstep``: the learner takes one
batch per pass and runs exactly the updates it makes due, the actor waits for the version that
follows each batch); without it, which policy version the actor acts with and how many updates
come between two inserts follow the processes' timing, and two runs give two digests. The
lockstep launch (``launch-1-lockstep``, first recorded when the flag came) is run twice here, and
two different digests are an error, not a record.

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
import socket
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
LISTEN = "{listen}"
"""Stands for a free loopback endpoint in a launch's argv (:func:`command`)."""
MODES: dict[str, list[str]] = {
    "serial": ["train", "--config", "sac_saug", "--steps", str(STEPS), "--seed", "0"],
    "seeds-2": ["train", "--config", "sac_saug", "--steps", str(STEPS), "--seed", "0", "--seeds", "2"],
    "launch-1-lockstep": ["launch", "--config", "sac_saug", "--steps", str(STEPS), "--seed", "0", "--actors", "1",
                          "--no-evaluator", "--set", "runtime.lockstep=true", "--listen", LISTEN],
}  # fmt: skip
LAUNCHES = ("launch-1-lockstep",)
"""The modes that run as processes talking over zenoh: run twice, they must agree."""
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def command(mode: str, work: Path, run_id: str | None = None) -> list[str]:
    """The CLI line of ``mode``, its run in ``work/<run_id or mode>``, a launch on a free port."""
    argv = [free_endpoint() if a == LISTEN else a for a in MODES[mode]]
    return [*CLI, *argv, "--run-dir", str(work), "--run-id", run_id or mode]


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


def run_digests(mode: str, work: Path, run_id: str | None = None) -> dict[str, str]:
    """Train ``mode`` once; the digest of its policy, or of each member's (``mode/seed-<s>``)."""
    run_id = run_id or mode
    done = subprocess.run(command(mode, work, run_id), env=ENV, capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise SystemExit(f"{mode}: exit {done.returncode}\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return {f"{mode}/{member}" if member else mode: policy_digest(load_checkpoint(path)["policy"])
            for member, path in checkpoints(work / run_id).items()}  # fmt: skip


def digests(work: Path) -> dict[str, str]:
    found: dict[str, str] = {}
    for mode in MODES:
        found.update(run_digests(mode, work))
        if mode in LAUNCHES and (again := run_digests(mode, work, f"{mode}-again")) != run_digests_of(found, mode):
            raise SystemExit(f"{mode}: not reproducible: {run_digests_of(found, mode)} then {again}")
    return found


def run_digests_of(found: dict[str, str], mode: str) -> dict[str, str]:
    return {k: v for k, v in found.items() if k == mode or k.startswith(f"{mode}/")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"store them in {OUT.name}")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        found = digests(Path(tmp))
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    old = json.loads(OUT.read_text()) if OUT.exists() else {"digests": {}}
    since = old.get("recorded_at", dict.fromkeys(old["digests"], old.get("commit")))
    recorded_at = {k: since[k] if old["digests"].get(k) == v and since.get(k) else commit for k, v in found.items()}
    record = {"commit": commit, "steps": STEPS, "torch": torch.__version__, "digests": found, "recorded_at": recorded_at}
    print(json.dumps(record, indent=1))
    if args.write:
        OUT.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
