"""Run identity and on-disk layout, shared by every role.

    runs/<run_id>/
        checkpoint.pt        latest learner state (atomic: temp, fsync, rename)
        checkpoint.replay.pt a serial run's replay at that checkpoint (replay.persist; learner/replay/snapshot.py)
        best.pt              the policy with the best validation score (and its test scores)
        policy_version       highest policy version announced (so a resume continues after it)
        credit_reserved.json bound on every credit limit granted (so a resume can check sequence numbers)
        accepted             transitions accepted so far (so a resume can say what a crash lost)
        replay/              the replay log: every accepted transition, fsynced chunk files
                             (learner/replay/log.py; a resume rebuilds the replay from it)
        config.toml          the resolved config, as run (--config runs/<run>/config.toml reruns it)
        eval.jsonl           one line per evaluation (test tasks and validation suite)
        eval.csv             the same, one row per evaluation (common/monitor/eval_csv.py)
        metrics.csv          every scalar of the learner (or trainer) and the actors, long format
                             (common/monitor/metrics_csv.py)
        plots/*.png          learning curves, written by `scenaug plot RUN`
        summary.json         the reported figures: final, last-5 mean, best validation
        snapshots/policy-<n>.pt  the policy at env step n (train.snapshot_interval; the best.pt format)
        logs/<child>.log     child output when started by `scenaug launch`
        rerun/*.rrd          per-process recordings (monitor.rerun = save)
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import errno as _errno
import hashlib
import json
import logging
import os
import secrets
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from scenaug.common.config.sections import Config, TrainConfig, to_dict
from scenaug.common.errors import CheckpointError, ConfigError, RunDirError

log = logging.getLogger(__name__)

SNAPSHOT_DIR = "snapshots"


FINGERPRINT_SECTIONS = ("env", "network", "pretrain")
"""The sections every process of a run must share: ``env`` fixes what a stored
transition means (observation layout, LiDAR, reward, dynamics), ``network`` whether
an actor can act with the learner's weights, ``pretrain`` which map each stage
runs on (Control announces a stage by index). ``augment`` is left out on purpose:
a fleet may mix rho ranges per actor (``launch --actor-set``), and each
transition carries its own rho."""


def config_fingerprint(cfg: Config) -> str:
    """A short hash of :data:`FINGERPRINT_SECTIONS`, sent with every transition
    batch and every Control so that a process on another config is refused, not
    silently mixed into replay.

        >>> from scenaug.common.config.sections import load_config
        >>> config_fingerprint(load_config("sac_sr")) == config_fingerprint(load_config("sac_saug"))
        True
        >>> config_fingerprint(load_config("sac_sr")) == config_fingerprint(load_config("sac_dr"))
        False
    """
    data = {name: to_dict(getattr(cfg, name)) for name in FINGERPRINT_SECTIONS}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.blake2b(text.encode(), digest_size=8).hexdigest()


def config_mismatch(sender: str, theirs: str, learners: str) -> str:
    """The one line both sides print when a process runs another config than the learner."""
    return (
        f"{sender}: config fingerprint {theirs!r} differs from the learner's {learners!r} (env, network "
        "or pretrain config); start it with only --connect and --run-id to use the learner's config"
    )


def new_run_id() -> str:
    """Sortable and unique enough across machines: UTC time plus 4 random hex."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    return f"{stamp}-{secrets.token_hex(2)}"


def new_incarnation() -> str:
    """A fresh identity for one process start (never reused, not a random stream).

    64 random bits, so that no two starts share one. Only its :func:`incarnation_tag`
    names it on the shared keys (liveliness, credit); its batches carry it, so it is no
    secret from whoever reads ``transitions/*``: what makes a batch unforgeable is the
    HMAC under the key the incarnation receives at its join (:mod:`scenaug.learner.fleet.admission`)."""
    return f"{os.getpid():x}-{secrets.token_hex(8)}"


def incarnation_tag(incarnation: str) -> str:
    """The public name of an incarnation: a hash that identifies it in liveliness
    keys and credit grants without revealing it (see :func:`new_incarnation`)."""
    return hashlib.blake2b(incarnation.encode(), digest_size=8).hexdigest()


class Identity(NamedTuple):
    """Who sent a transition: one actor process start. Transition k of a batch is
    (identity, first_seq + k); the learner never stores one twice.

    A tuple everywhere, so that no separator inside an actor id (``lab:0``) can
    split it wrongly; ``str()`` is only for display and stats keys.

        >>> ident = Identity("lab:0", "1f-00aa")
        >>> str(ident), ident.public == ("lab:0", incarnation_tag("1f-00aa"))
        ('lab:0:1f-00aa', True)
    """

    actor_id: str
    incarnation: str

    @property
    def public(self) -> PublicIdentity:
        return PublicIdentity(self.actor_id, incarnation_tag(self.incarnation))

    def __str__(self) -> str:
        return f"{self.actor_id}:{self.incarnation}"


class PublicIdentity(NamedTuple):
    """An identity as everyone may see it: the actor id and the incarnation's tag
    (liveliness keys, credit grants)."""

    actor_id: str
    tag: str


@dataclass(frozen=True)
class RunPaths:
    run_dir: Path
    run_id: str
    created: bool = field(default=False, compare=False)
    """Whether :meth:`ensure` made ``root`` in this process: a start that fails removes it
    again when nothing but its start-up files are in it (:mod:`scenaug.common.shell`)."""

    @property
    def root(self) -> Path:
        return self.run_dir / self.run_id

    @property
    def checkpoint(self) -> Path:
        return self.root / "checkpoint.pt"

    @property
    def replay_snapshot(self) -> Path:
        """A serial run's replay as of its checkpoint (``replay.persist``), so a resume continues with it."""
        return self.root / "checkpoint.replay.pt"

    @property
    def best_checkpoint(self) -> Path:
        return self.root / "best.pt"

    @property
    def version_mark(self) -> Path:
        """The highest policy version the learner announced (survives a crash)."""
        return self.root / "policy_version"

    @property
    def credit_reservations(self) -> Path:
        """Bounds on the credit granted to each actor incarnation (survives a crash)."""
        return self.root / "credit_reserved.json"

    @property
    def incarnation_keys(self) -> Path:
        """The batch key of each admitted actor incarnation (mode 600; survives a crash)."""
        return self.root / "incarnation_keys.json"

    @property
    def accepted_mark(self) -> Path:
        """How many transitions the learner had accepted (survives a crash)."""
        return self.root / "accepted"

    @property
    def replay_log(self) -> Path:
        """The learner's replay log (``replay.persist``): what it stored survives a crash."""
        return self.root / "replay"

    @property
    def eval_log(self) -> Path:
        return self.root / "eval.jsonl"

    @property
    def logs(self) -> Path:
        return self.root / "logs"

    def snapshot(self, env_steps: int) -> Path:
        """The policy kept at ``env_steps`` (``train.snapshot_interval``), in the best.pt format."""
        return self.root / SNAPSHOT_DIR / f"policy-{env_steps}.pt"

    def ensure(self) -> RunPaths:
        """Create runs/<run>/ and check that it takes writes, so that a read-only or
        full run directory is one error line at start, not a crash hours later."""
        created = False
        try:
            self.root.parent.mkdir(parents=True, exist_ok=True)
            try:
                self.root.mkdir()  # exclusive: of two starts racing, one made it
                created = True
            except FileExistsError:
                if not self.root.is_dir():
                    raise
        except OSError as exc:
            raise RunDirError(f"run directory {self.root}: cannot create it: {describe_os_error(exc)}") from exc
        return dataclasses.replace(self, created=created or self.created).check_writable()

    def for_writer(self, resume: bool) -> RunPaths:
        """The run directory a trainer writes: a fresh run creates it (:meth:`ensure`); a resume
        checks the existing one and never creates it (a mistyped run id is then the restore's
        one-line error, not a stray empty folder)."""
        if not resume:
            return self.ensure()
        return self.check_writable() if self.root.is_dir() else self

    def check_writable(self) -> RunPaths:
        """Write, fsync and delete a small probe file in runs/<run>/ (RunDirError if that fails)."""
        try:
            fd, probe = tempfile.mkstemp(prefix=".write-check.", dir=self.root)
        except OSError as exc:
            raise RunDirError(f"run directory {self.root}: not writable: {describe_os_error(exc)}") from exc
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(b"scenaug write check\n" * 8)
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise RunDirError(f"run directory {self.root}: not writable: {describe_os_error(exc)}") from exc
        finally:
            Path(probe).unlink(missing_ok=True)
        return self


def atomic_write_text(path: Path, text: str, fsync: bool = False, mode: int = 0o666) -> None:
    """Replace ``path`` with ``text`` at once (temp file, rename): readers and a
    resumed process see the old or the new content, never half of it. ``fsync``
    also survives a power loss, for marks that later checks rely on. The temp file's
    name is unique, so two processes writing the same file (actors on one host
    filling a shared cache) never write into each other's; it is removed on failure.
    ``mode`` (less the umask) is the new file's: 0o600 for secrets."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)  # the umask's mode, as open() gives
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def describe_os_error(exc: OSError) -> str:
    """'No space left on device (errno 28, ENOSPC)': what a person needs from an OSError."""
    name = _errno.errorcode.get(exc.errno or 0, "?")
    return f"{exc.strerror or exc} (errno {exc.errno}, {name})"


def check_output_file(path: Path, flag: str) -> None:
    """Refuse, with one line naming ``flag``, an output file that could not be written:
    a directory, a path under a file, a read-only or missing place. Called before the
    work whose result it holds (an evaluation, a map conversion), so that a typo costs
    a second, not the whole run and then a traceback. The nearest existing folder on
    the way is probed with a real temporary file (permission bits say nothing to root,
    nor about a read-only mount); folders still missing are created only when writing."""
    if path.is_dir():
        raise RunDirError(f"{flag} {path}: is a directory; give a file name, e.g. {path / 'out.json'}")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise RunDirError(f"{flag} {path}: {folder} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-check.", dir=folder)
    except OSError as exc:
        raise RunDirError(f"{flag} {path}: cannot write in {folder}: {describe_os_error(exc)}") from exc
    os.close(fd)
    Path(probe).unlink(missing_ok=True)
    if path.exists() and not os.access(path, os.W_OK):
        raise RunDirError(f"{flag} {path}: the file is not writable")


def write_text_safely(path: Path, text: str, what: str) -> bool:
    """Write ``text`` to ``path`` atomically (temp file, rename); on an OSError log one
    line and return False. For end-of-run records (summaries): a full or read-only
    disk must not turn a finished or requested stop into a crash."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
    except OSError as exc:
        log.error("could not write %s %s: %s", what, path, describe_os_error(exc))
        return False
    return True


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
