"""Run identity and on-disk layout, shared by every role.

    runs/<run_id>/
        checkpoint.pt        latest learner state (atomic: temp, fsync, rename)
        best.pt              the policy with the best mean eval score (and its scores)
        policy_version       highest policy version announced (so a resume continues after it)
        eval.jsonl           one line per evaluation
        logs/<child>.log     child output when started by `scenaug launch`
        rerun/*.rrd          per-process recordings (monitor.rerun = save)
"""

from __future__ import annotations

import datetime as _dt
import os
import secrets
from dataclasses import dataclass
from pathlib import Path


def new_run_id() -> str:
    """Sortable and unique enough across machines: UTC time plus 4 random hex."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    return f"{stamp}-{secrets.token_hex(2)}"


def new_incarnation() -> str:
    """A fresh identity for one process start (never reused, not a random stream)."""
    return f"{os.getpid():x}-{secrets.token_hex(4)}"


@dataclass(frozen=True)
class RunPaths:
    run_dir: Path
    run_id: str

    @property
    def root(self) -> Path:
        return self.run_dir / self.run_id

    @property
    def checkpoint(self) -> Path:
        return self.root / "checkpoint.pt"

    @property
    def best_checkpoint(self) -> Path:
        return self.root / "best.pt"

    @property
    def version_mark(self) -> Path:
        """The highest policy version the learner announced (survives a crash)."""
        return self.root / "policy_version"

    @property
    def eval_log(self) -> Path:
        return self.root / "eval.jsonl"

    @property
    def logs(self) -> Path:
        return self.root / "logs"

    def ensure(self) -> RunPaths:
        self.root.mkdir(parents=True, exist_ok=True)
        return self
