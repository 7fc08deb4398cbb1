"""The launcher's end-of-run lines and its ETA, on fake inputs (the real commands: tests/integration/test_launch_reports.py)."""

from __future__ import annotations

import shlex
from pathlib import Path

from scenaug.common.runs import RunPaths
from scenaug.deploy.launch.child_logs import error_lines
from scenaug.deploy.launch.launcher import launch_argv
from scenaug.deploy.launch.progress import Progress, format_duration
from scenaug.deploy.launch.exit_report import checkpoint_files, failure_lines, resume_command, saved_line, stop_notes
from scenaug.deploy.launch.supervisor import ChildExit, Ending


def test_eta_is_measured_from_steady_training_not_warm_up() -> None:
    progress = Progress(budget=10_000)
    for t in range(5):  # warm-up: fast PID steps, no updates
        progress.sample(float(t), 500 * t, training=False)
    assert progress.eta_s() is None and progress.announcement() is None
    for t in range(5, 16):  # training at 100 steps/s
        progress.sample(float(t), 2000 + 100 * (t - 5), training=True)
    assert progress.rate() == 100.0
    line = progress.announcement()
    assert line == ("expected to reach the 10000-step budget in about 70 s "
                    "(at 100 env steps/s; the status line keeps the ETA)")  # fmt: skip
    assert progress.announcement() is None  # once
    assert progress.status() == "   3000/10000  30% ETA 70 s"
    progress.sample(16.0, 10_010, training=True)
    assert progress.status() == "  10010/10000 100% finishing"


def test_unbounded_run_has_no_eta() -> None:
    progress = Progress(budget=0)
    for t in range(20):
        progress.sample(float(t), 100 * t, training=True)
    assert progress.announcement() is None
    assert progress.status() == "   1900"


def test_durations_read_at_a_glance() -> None:
    assert [format_duration(s) for s in (0.2, 40, 400, 5400)] == ["1 s", "40 s", "7 min", "1 h 30 min"]


def test_error_lines_come_from_the_last_start_only(tmp_path: Path) -> None:
    log = tmp_path / "learner.log"
    log.write_text("scenaug learner: error: an old failure\n")
    offset = log.stat().st_size
    with log.open("a") as f:
        f.write("INFO starting\nTraceback (most recent call last):\n  File 'x.py'\nValueError: bad value\n")
    assert error_lines(log, offset) == ["Traceback (most recent call last):", "ValueError: bad value"]
    with log.open("a") as f:
        f.write("no error word here\n")
    assert error_lines(log, log.stat().st_size) == []


def _exit(tmp_path: Path, name: str, code: int, ending: Ending, expendable: bool = False) -> ChildExit:
    log = tmp_path / f"{name}.log"
    log.write_text(f"{name} says: error: it broke\n")
    return ChildExit(name, code, ending, log, 0, 0, expendable)


def test_only_the_childs_own_failures_are_failures(tmp_path: Path) -> None:
    ends = {
        "learner": _exit(tmp_path, "learner", 2, Ending.EXITED),
        "actor-0": _exit(tmp_path, "actor-0", -15, Ending.STOPPED),
        "actor-1": _exit(tmp_path, "actor-1", 130, Ending.STOPPED),
        "evaluator": _exit(tmp_path, "evaluator", -9, Ending.KILLED, expendable=True),
    }
    lines = failure_lines(ends, tmp_path)
    assert lines == [
        "learner failed (exit 2: a config or input error):",
        "  learner | learner says: error: it broke",
        f"full logs: {tmp_path}/",
    ]
    assert stop_notes(ends, 4.5) == [
        "evaluator was still busy 4.5 s after the stop: killed (an evaluation cut short loses nothing)"
    ]
    assert _exit(tmp_path, "actor-2", 1, Ending.STOPPED).failed  # a crash while stopping is one


def test_saved_line_names_only_what_this_launch_wrote(tmp_path: Path) -> None:
    paths = RunPaths(tmp_path, "cc")
    paths.root.mkdir()
    paths.checkpoint.write_text("garbage left by someone")
    before = checkpoint_files(paths)
    assert saved_line(paths, before) is None
    paths.best_checkpoint.write_text("new")
    assert saved_line(paths, before) == f"run cc: best policy {paths.best_checkpoint}"


def test_resume_command_repeats_the_launch_with_run_id_and_resume() -> None:
    argv = launch_argv(["scenaug", "--log-level", "DEBUG", "launch", "--actors", "2", "--run-id", "old",
                        "--set", "a.b='x y'", "--resume"])  # fmt: skip
    command = shlex.split(resume_command(argv, "r1"))
    assert command[-8:] == ["launch", "--actors", "2", "--set", "a.b='x y'", "--run-id", "r1", "--resume"]
    assert command.count("--run-id") == 1 and command.count("--resume") == 1
