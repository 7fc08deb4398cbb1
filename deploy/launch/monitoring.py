"""End-of-run monitoring for `scenaug launch` and `scenaug train`: merge, tell, summarise.

The launcher, before it starts its children (whose own lines go to their logs)::

    line = launch_notice(cfg, paths)         # where to watch, or that nothing can be reached
    if line:
        print(line)

After every process of the run has closed its Monitor (the launcher: after its
children stop; the serial trainer: after ``monitor.close()``)::

    line = finish_recordings(cfg, paths)     # runs/<run>/rerun/*.rrd -> runs/<run>/<run>.rrd
    if line:
        print(line)
    print(summary_table(last_eval, cfg))     # EvalResult (launcher) ...
    print(run_summary_lines(paths) or "")    # ... then summary.json's figures (the learner wrote it)
    print(report_summary_table(report, cfg)) # ... or EvalReport (serial trainer)

Nothing here stops a run: a failed merge becomes the returned line. The
per-process files are kept beside the merged one, so a merge can be redone.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from scenaug.common.config.sections import Config, EnvConfig
from scenaug.common.monitor.console import render_summary_table
from scenaug.common.runs import RunPaths
from scenaug.common.wire.vocabulary import Outcome, Role

if TYPE_CHECKING:
    from scenaug.actors.evaluation.paper_tasks import EvalReport
    from scenaug.actors.telemetry import ActorTelemetry
    from scenaug.common.wire.messages import EvalResult
    from scenaug.common.monitor.recording import Monitor

__all__ = [
    "TrainerRates",
    "finish_recordings",
    "launch_notice",
    "open_command",
    "report_summary_table",
    "run_summary_lines",
    "shown_path",
    "summary_rows",
    "summary_table",
]


def shown_path(path: Path) -> str:
    """``path`` relative to the working directory when it lies below it (shorter to copy)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def open_command(rrd: Path) -> str:
    """The shell command that opens ``rrd`` in the rerun viewer shipped with rerun-sdk.

    The viewer binary sits beside this interpreter (``.venv/bin/rerun``), which
    is on PATH only in an activated venv, so the command names it by path.
    """
    exe = Path(sys.executable).with_name("rerun")
    viewer = shown_path(exe) if exe.is_file() and os.access(exe, os.X_OK) else f"{shown_path(Path(sys.executable))} -m rerun"
    return f"{viewer} {shown_path(rrd)}"


def launch_notice(cfg: Config, paths: RunPaths) -> str | None:
    """One console line for the launcher about the viewer, since its children print theirs to their logs.

    ``connect`` to a URL nobody answers: every process will fall back to
    ``save`` (each checks for itself; this only tells the person at the
    console). ``serve``: the address the learner serves. Otherwise None.
    """
    mon = cfg.monitor
    from scenaug.common.monitor.sinks import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT, probe_grpc_url

    folder = shown_path(paths.root / "rerun")
    if mon.rerun == "connect":
        url = mon.rerun_url or f"rerun+http://127.0.0.1:{DEFAULT_GRPC_PORT}/proxy"
        why = probe_grpc_url(url)
        if why is None:
            return f"rerun: every process logs to the viewer at {url}"
        return f"rerun: no viewer at {url} ({why}); every process saves to {folder}/ instead, merged at the end"
    if mon.rerun == "serve":
        import socket
        from urllib.parse import urlsplit

        host = socket.gethostname()
        port = (urlsplit(mon.rerun_url).port if mon.rerun_url else None) or DEFAULT_GRPC_PORT
        grpc = f"rerun+http://{host}:{port}/proxy"
        return (f"rerun: the learner serves this run: browse to http://{host}:{DEFAULT_WEB_PORT}/?url={grpc} "
                f"or run: rerun {grpc} (see logs/learner.log if it could not)")  # fmt: skip
    return None


def finish_recordings(cfg: Config, paths: RunPaths) -> str | None:
    """Merge the run's per-process ``.rrd`` files into ``runs/<run>/<run>.rrd`` and say how to open it.

    Files are there under ``--rerun save``, and under any sink that fell back to
    ``save`` (no viewer reachable), so the check is on the files, not the setting.

    :returns: one line for the console (the merged file and the command that
        opens it, or why merging failed), or None when monitoring was off or
        nothing was saved.
    """
    if cfg.monitor.rerun == "off":
        return None
    parts = sorted((paths.root / "rerun").glob("*.rrd"))
    if not parts:
        return None
    from scenaug.common.monitor.sinks import MonitorError, merge_recordings  # imports rerun: only when needed

    try:
        merged = merge_recordings(paths.root, paths.run_id)
    except MonitorError as exc:
        return f"rerun: could not merge the {len(parts)} recordings in {shown_path(paths.root / 'rerun')} ({exc})"
    return (
        f"rerun: merged {len(parts)} recording(s) into {shown_path(merged)}; "
        f"open it with: {open_command(merged)}  (headless: add --web-viewer and browse to the URL it prints)"
    )


class TrainerRates:
    """The serial trainer's throughput for the viewer, once per ``period_s``.

    What a distributed run gets from its actors' and learner's stats, under
    the same names: env steps/s at ``actor/steps_per_s/trainer``, updates/s
    and the replay size at ``learner/updates_per_s`` and ``learner/replay_size``.

        rates = TrainerRates()
        while training:
            ...
            rates.tick(monitor, telemetry, env_steps, updates, len(replay), time.monotonic())
    """

    def __init__(self, period_s: float = 1.0) -> None:
        self.period_s = period_s
        self._last: tuple[float, int, int] | None = None

    def tick(
        self,
        monitor: Monitor | None,
        telemetry: ActorTelemetry,
        env_steps: int,
        updates: int,
        replay_size: int,
        now: float,
    ) -> None:
        """Log the rates since the previous logged tick, if ``period_s`` has passed; else nothing."""
        if monitor is None or not monitor.enabled:
            return
        if self._last is None:
            self._last = (now, env_steps, updates)
            return
        t0, steps0, updates0 = self._last
        dt = now - t0
        if dt < self.period_s:
            return
        self._last = (now, env_steps, updates)
        from scenaug.learner.telemetry import log_learner

        telemetry.stats({"actor/steps_per_s": (env_steps - steps0) / dt}, env_steps, updates)
        stats = {"learner/updates_per_s": (updates - updates0) / dt, "learner/replay_size": replay_size}
        log_learner(monitor, stats, updates, scope=Role.LEARNER)


def summary_rows(
    task_names: tuple[str, ...] | list[str],
    scores: list[float],
    outcomes: list[str],
    steps: list[float],
    env: EnvConfig,
) -> dict[str, dict[str, float]]:
    """Per task, the columns of :func:`scenaug.common.monitor.console.render_summary_table`.

    ``time_s`` is the time to reach the goal (steps x control period) and NaN
    (shown as ``-``) when the goal was not reached.
    """
    rows: dict[str, dict[str, float]] = {}
    for name, s, outcome, n in zip(task_names, scores, outcomes, steps):
        reached = outcome == Outcome.REACHED
        rows[name] = {
            "score": float(s),
            "success_rate": 1.0 if reached else 0.0,
            "collision_rate": 1.0 if outcome == Outcome.COLLIDED else 0.0,
            "time_s": float(n) * env.control_period_s if reached else math.nan,
        }
    return rows


def summary_table(result: EvalResult, cfg: Config, final: bool = True) -> str:
    """The launcher's table from the last :class:`EvalResult`: score, success, collisions, time.

    ``final`` False (a stopped run): titled as the last evaluation before the stop,
    since it scores an earlier policy than the one the checkpoint holds."""
    rows = summary_rows(
        result.task_names,
        [float(x) for x in result.scores],
        list(result.outcomes),
        [float(n) for n in result.mean_steps],
        cfg.env,
    )
    which = "final evaluation" if final else "last evaluation before the stop"
    title = f"{which} (policy v{result.policy_version}, {result.learner_updates} updates):"
    validation = (f"validation S {result.validation_mean:+.3f} over {len(result.validation_names)} tasks "
                  "on the training map (best.pt is chosen on it)")  # fmt: skip
    return render_summary_table(rows, title=title) + "\n" + validation


def run_summary_lines(paths: RunPaths) -> str | None:
    """The reported figures of a run's ``summary.json`` (final, last-5 mean, best.pt's
    validation score) as console lines, or None when the run wrote none."""
    import json

    from scenaug.learner.selection import SUMMARY_FILE, RunSummary, summary_lines

    try:
        data = json.loads((paths.root / SUMMARY_FILE).read_text())
        return summary_lines(RunSummary(**data))
    except (OSError, ValueError, TypeError):
        return None


def report_summary_table(report: EvalReport, cfg: Config, title: str | None = None) -> str:
    """The serial trainer's final table from an :class:`EvalReport` (which knows each outcome)."""
    rows = summary_rows(
        [r.key for r in report.results],
        [r.score for r in report.results],
        [r.outcome for r in report.results],
        [float(r.steps) for r in report.results],
        cfg.env,
    )
    return render_summary_table(rows, title=title)
