"""What `scenaug launch` prints when it ends: why a child failed, what was saved, how to go on.

A child's clear error (a corrupt checkpoint, a busy port) sits in its log; the
launcher quotes it instead of a bare exit code. The checkpoint line is printed
only for files this launch wrote, and an interrupted run ends with the command
that resumes it, as the serial trainer's does::

    ends = sup.stop()
    for line in failure_lines(ends, paths.logs):   # "learner failed (exit 2):" + "  learner | ..."
        print(line, file=sys.stderr)
    for line in stop_notes(ends):                  # a kill by the launcher, in words
        print(line)
    print(saved_line(paths, before) or "")      # before = checkpoint_files(paths), taken at start
    hint = resume_hint(paths, argv, steps, budget) # after Ctrl-C: "interrupted at N steps; resume with: ..."
"""

from __future__ import annotations

import os
import shlex
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths
from scenaug.deploy.launch.monitoring import shown_path
from scenaug.deploy.launch.supervisor import ChildExit, Ending


def _describe(end: ChildExit) -> str:
    if end.code < 0:
        return f"killed by signal {-end.code}"
    if end.code == Status.USER_ERROR:
        return "exit 2: a config or input error"
    return f"exit {end.code}"


def failure_lines(ends: Mapping[str, ChildExit], log_dir: Path) -> list[str]:
    """Per failed child, its exit and its last error lines prefixed with its name; then where the logs are."""
    out: list[str] = []
    for end in ends.values():
        if not end.failed:
            continue
        restarted = f", after {end.restarts} restart(s)" if end.restarts else ""
        out.append(f"{end.name} failed ({_describe(end)}{restarted}):")
        out += [f"  {end.name} | {line}" for line in end.error_lines()] or [f"  {end.name} | (its log is empty)"]
    if out:
        out.append(f"full logs: {shown_path(log_dir)}/")
    return out


def stop_notes(ends: Mapping[str, ChildExit], grace_s: float) -> list[str]:
    """One line per child the launcher had to kill: said in words, and not as a failure."""
    notes = []
    for end in ends.values():
        if end.ending is not Ending.KILLED:
            continue
        why = ("an evaluation cut short loses nothing" if end.expendable
               else f"what it had not saved is lost; see {shown_path(end.log_path)}")  # fmt: skip
        notes.append(f"{end.name} was still busy {grace_s:.1f} s after the stop: killed ({why})")
    return notes


Snapshot = dict[Path, tuple[int, int] | None]
"""Each checkpoint file's (mtime_ns, size), or None when missing."""


def checkpoint_files(paths: RunPaths) -> Snapshot:
    """The run's checkpoint files as they are now (taken before the children start)."""
    out: Snapshot = {}
    for path in (paths.checkpoint, paths.best_checkpoint):
        try:
            st = path.stat()
            out[path] = (st.st_mtime_ns, st.st_size)
        except OSError:
            out[path] = None
    return out


def saved_line(paths: RunPaths, before: Snapshot) -> str | None:
    """``run R: checkpoint runs/R/checkpoint.pt, best policy runs/R/best.pt``, for files this
    launch wrote (a corrupt or old checkpoint left in place is no news); else None."""
    now = checkpoint_files(paths)
    written = [p for p, state in now.items() if state is not None and state != before.get(p)]
    if not written:
        return None
    names = {paths.checkpoint: "checkpoint", paths.best_checkpoint: "best policy"}
    return f"run {paths.run_id}: " + ", ".join(f"{names[p]} {shown_path(p)}" for p in written)


def _without_run_flags(argv: Iterable[str]) -> list[str]:
    """``argv`` less ``--resume [RUN_DIR]`` and ``--run-id X`` (the hint puts its own)."""
    out: list[str] = []
    skip = after_resume = False
    for arg in argv:
        if skip or (after_resume and not arg.startswith("-")):  # --resume's optional RUN_DIR
            skip = after_resume = False
        elif arg in ("--run-id", "--resume"):
            skip, after_resume = arg == "--run-id", arg == "--resume"
        elif not arg.startswith(("--run-id=", "--resume=")):
            after_resume = False
            out.append(arg)
    return out


def scenaug_command() -> str:
    """How to call the ``scenaug`` script from here: by path beside this interpreter
    (``.venv/bin/scenaug`` is on PATH only in an activated venv), else as a module."""
    exe = Path(sys.executable).with_name("scenaug")
    if exe.is_file() and os.access(exe, os.X_OK):
        return shown_path(exe)
    return f"{shown_path(Path(sys.executable))} -m scenaug.deploy.cli"


def resume_command(launch_argv: list[str], run_id: str) -> str:
    """The launch line that continues ``run_id``: the same options, with ``--run-id`` and ``--resume``."""
    return shlex.join([*scenaug_command().split(" "), "launch", *_without_run_flags(launch_argv),
                       "--run-id", run_id, "--resume"])  # fmt: skip


def resume_hint(paths: RunPaths, launch_argv: list[str], steps: int | None, budget: int) -> str:
    """After an interrupt: where the run stands and the command that resumes it (or that it cannot be)."""
    if not paths.checkpoint.is_file():
        return f"interrupted before the learner wrote a checkpoint: run {paths.run_id} cannot be resumed"
    where = "interrupted" if steps is None else f"interrupted at {steps} steps" + (f" of {budget}" if budget > 0 else "")
    return f"{where}; resume with: {resume_command(launch_argv, paths.run_id)}"
