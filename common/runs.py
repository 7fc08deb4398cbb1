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

from scenaug.common.config import TrainConfig
from scenaug.common.errors import CheckpointError, ConfigError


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


def run_paths(train: TrainConfig, *, resume: bool = False, joining: str | None = None) -> RunPaths:
    """The run's paths, checked before anything opens or writes.

    ``resume``: the run id is required and its checkpoint must exist.
    ``joining``: a client role (actor, evaluator) that must name the learner's run.
    A fresh run without an id gets a new one.
    """
    if (resume or joining) and not train.run_id:
        need = "--resume" if resume else f"the {joining}"
        raise ConfigError(f"{need} needs --run-id (the run's id, as in runs/<run-id>/)")
    paths = RunPaths(Path(train.run_dir), train.run_id or new_run_id())
    if resume and not paths.checkpoint.is_file():
        raise CheckpointError(f"{paths.checkpoint}: no checkpoint to resume from")
    return paths
