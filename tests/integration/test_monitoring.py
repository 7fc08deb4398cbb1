"""Live monitoring end to end: real processes write one rerun recording, read back from disk.

A short ``scenaug launch --rerun save`` (learner, two actors, evaluator) and a
serial trainer pointed at a dead viewer. The recording is read with
``rerun.chunk.RrdReader``; the eval scores are checked against the tables the
evaluator printed in its log.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun.blueprint as rrb
from scenaug.common.monitor.blueprint import build_blueprint
from scenaug.common.config.sections import Config, EnvConfig, MonitorConfig
from scenaug.common.maps.catalog import eval_tasks, map_names
from scenaug.common.wire.messages import EvalResult
from scenaug.common.monitor.sinks import Recording, read_recording
from scenaug.common.runs import RunPaths
from scenaug.common.algorithms.sac.learning import METRIC_NAMES
from scenaug.deploy.launch.monitoring import (
    finish_recordings,
    launch_notice,
    open_command,
    summary_table,
)

from .conftest import SMALL_NETS

RUN_ID = "monitoring-it"
ACTORS = ("actor-0", "actor-1")
TINY = ["--set", "warmup.pid_episodes=3", "--set", "replay.min_size=100", "--set", "train.eval_interval=300", *SMALL_NETS]
Rows = dict[str, list[dict[str, Any]]]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run(argv: list[str], cwd: Path, timeout_s: float) -> subprocess.CompletedProcess[str]:
    """Run a scenaug command in its own process group; on a timeout, stop the whole group."""
    cmd = [sys.executable, "-m", "scenaug.deploy.cli", "--log-level", "WARNING", *argv]
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)  # the launcher stops its children on SIGTERM
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
        pytest.fail(f"{argv[0]} did not finish in {timeout_s} s\n{out[-3000:]}\n{err[-3000:]}")
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _read(path: Path) -> tuple[Recording, Rows]:
    rec = read_recording(path)
    return rec, rec.rows


def _timed(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted((r for r in rows if r.get("wall_time") is not None), key=lambda r: r["wall_time"])


@pytest.fixture(scope="module")
def launched(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Recording, Rows]]:
    """One launch with --rerun save; the merged recording (merged here if the launcher did not)."""
    work = tmp_path_factory.mktemp("launch")
    argv = ["launch", "--actors", str(len(ACTORS)), "--steps", "1200", "--listen", f"tcp/127.0.0.1:{_free_port()}",
            *TINY, "--run-dir", str(work / "runs"), "--run-id", RUN_ID, "--rerun", "save", "--quiet"]  # fmt: skip
    done = _run(argv, work, timeout_s=150)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    paths = RunPaths(work / "runs", RUN_ID)
    merged = paths.root / f"{RUN_ID}.rrd"
    if not merged.exists():  # until the launcher merges at its end
        line = finish_recordings(Config(monitor=MonitorConfig(rerun="save")), paths)
        assert line and "merged" in line, line
    yield (paths.root, *_read(merged))


def test_every_process_logs_into_one_recording(launched: tuple[Path, Recording, Rows]) -> None:
    root, reader, _ = launched
    parts = sorted(p.name for p in (root / "rerun").glob("*.rrd"))
    assert {"learner.rrd", "evaluator.rrd", *(f"{a}.rrd" for a in ACTORS)} <= set(parts), parts
    assert reader.recordings == [("scenaug", RUN_ID)]
    # Sent by the learner, once per change of the live fleet (actors that join apart give one each).
    assert reader.blueprints and set(reader.blueprints) == {"scenaug"}, reader.blueprints
    assert len(reader.blueprints) <= len(ACTORS)


def test_expected_entity_paths_from_every_role(launched: tuple[Path, Recording, Rows]) -> None:
    _, _, rows = launched
    learner = {f"/{name}" for name in METRIC_NAMES} | {f"/learner/{p}" for p in (
        "updates_per_s", "ingest_per_s", "replay_size", "utd_ratio", "utd_target", "limiter_blocked_s",
        "rejected", "policy_lag", "broadcast_latency_ms", "broadcast_latency_ms_p50", "broadcast_latency_ms_p99",
        "policy/updated", "updates", "policy_version",
    )}  # fmt: skip
    actors = {f"/actor/{p}/{a}" for a in ACTORS for p in (
        "steps_per_s", "policy_version", "credit_wait_s", "pending", "env_steps", "episode/return",
        "episode/length", "episode/rho", "episode/success_rate",
    )}  # fmt: skip
    actors |= {f"/actors/{a}/{p}" for a in ACTORS for p in (
        "world/map", "world/scan", "world/trajectory", "world/robot", "world/goal",
        "imagined/scan", "imagined/rays", "imagined/robot", "imagined/goal",
    )}  # fmt: skip
    tasks = eval_tasks()
    evaluator = {f"/evaluator/score/{t.name}" for _, t in tasks} | {"/evaluator/score/mean", "/evaluator/log",
                                                                     "/evaluator/validation/mean"}
    maps = {f"/maps/{m}/eval/{t.name.removeprefix(m + '/')}" for m, t in tasks}
    maps |= {f"/maps/{m}/{p}" for m in map_names() for p in ("obstacles", "bounds", "tasks/starts", "tasks/goals")}
    missing = (learner | actors | evaluator | maps) - set(rows)
    assert not missing, sorted(missing)
    assert len([p for p in rows if p.startswith("/evaluator/score/")]) == len(tasks) + 1  # 8 lines plus the mean


def test_scalars_have_monotone_time(launched: tuple[Path, Recording, Rows]) -> None:
    _, _, rows = launched
    checked = 0
    for path, entity_rows in rows.items():
        timed = [r for r in _timed(entity_rows) if r.get("Scalars:scalars")]
        if not timed:
            continue
        clocks = ["learner_step"] + (["env_step"] if path.startswith("/actors/") else [])
        for clock in clocks:
            values = [r[clock] for r in timed]
            assert None not in values, (path, clock)
            assert values == sorted(values), (path, clock, values)
        checked += 1
    assert checked >= 40


def _printed_evals(log: str) -> list[tuple[int, dict[str, tuple[float, int]]]]:
    """(learner updates, {task: (score, steps)}) of each table the evaluator printed."""
    evals = []
    for block in re.split(r"^eval at ", log, flags=re.M)[1:]:
        head = re.match(r"(\d+) env steps, (\d+) updates", block)
        assert head, block[:80]
        updates = int(head.group(2))
        table = {m[1]: (float(m[2]), int(m[3])) for m in re.finditer(r"^(\S+/\S+)\s+(-?\d+\.\d+)\s+\w+\s+(\d+)$", block, re.M)}
        evals.append((updates, table))
    return evals


def test_logged_eval_scores_equal_the_printed_ones(launched: tuple[Path, Recording, Rows]) -> None:
    root, _, rows = launched
    printed = _printed_evals((root / "logs" / "evaluator.log").read_text())
    assert len(printed) >= 2, "expected evals at 300 updates and at the end"
    for task, _map in ((t.name, m) for m, t in eval_tasks()):
        logged = [(r["learner_step"], r["Scalars:scalars"][0]) for r in _timed(rows[f"/evaluator/score/{task}"])]
        assert [s for s, _ in logged] == [u for u, _ in printed]
        assert [v for _, v in logged] == pytest.approx([t[task][0] for _, t in printed], abs=5e-4)
        # the latest trajectory drawn on its map is that of the last printed eval
        traj = _timed(rows[f"/maps/{_map}/eval/{task.removeprefix(_map + '/')}"])
        assert len(traj) == len(printed)
        assert len(traj[-1]["LineStrips2D:strips"][0]) == printed[-1][1][task][1] + 1


def test_world_view_shows_real_and_imagined_scans(launched: tuple[Path, Recording, Rows]) -> None:
    _, _, rows = launched
    env = EnvConfig()
    for a in ACTORS:
        real = _timed(rows[f"/actors/{a}/world/scan"])
        imagined = _timed(rows[f"/actors/{a}/imagined/scan"])
        assert len(real) == len(imagined) >= 2
        assert len(real[-1]["Points2D:positions"]) == env.lidar_beams
        assert len(imagined[-1]["Points2D:positions"]) == env.pooled_beams
        assert len(_timed(rows[f"/actors/{a}/imagined/rays"])[-1]["LineStrips2D:strips"]) == env.pooled_beams


def _views(container: Any) -> Iterator[Any]:
    if hasattr(container, "origin"):
        yield container
    else:
        for child in container.contents:
            yield from _views(child)


def test_blueprint_views_match_what_the_processes_logged(launched: tuple[Path, Recording, Rows]) -> None:
    _, _, rows = launched
    logged = set(rows)
    blueprint = build_blueprint(map_names(), list(ACTORS))
    for view in _views(blueprint.root_container):
        contents = view.contents if isinstance(view.contents, list) else [f"+ {view.origin}/**"]
        prefixes = [c.removeprefix("+ ").removesuffix("/**").replace("$origin", str(view.origin)) for c in contents]
        found = [any(p == q or p.startswith(q + "/") for p in logged) for q in prefixes]
        if isinstance(view, rrb.TextLogView):
            assert any(found), (view.name, prefixes)  # the learner logs no events yet
        else:
            assert all(found), (view.name, [q for q, f in zip(prefixes, found) if not f])
        per_actor = [f"{q}/{a}" for q in prefixes if q.startswith("/actor/") for a in ACTORS]
        assert set(per_actor) <= logged, (view.name, sorted(set(per_actor) - logged))  # every actor in every plot


def test_dead_viewer_falls_back_to_save_and_training_goes_on(tmp_path: Path) -> None:
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    # One update per step after the warm-up: the learner's losses are logged (at 100 updates)
    # whatever the length of the first policy episode.
    argv = ["train", "--config", "sac_saug", "--steps", "300", *TINY, "--set", "schedule.mode=ratio",
            "--run-dir", str(tmp_path / "runs"), "--run-id", "dead-viewer", "--rerun", "connect", url]  # fmt: skip
    done = _run(argv, tmp_path, timeout_s=90)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    fallback = [line for line in done.stderr.splitlines() if line.startswith("scenaug monitor:")]
    assert len(fallback) == 1 and f"no rerun viewer at {url}" in fallback[0] and "saving to" in fallback[0]
    root = tmp_path / "runs" / "dead-viewer"
    assert (root / "checkpoint.pt").exists() and "run dead-viewer: 300 steps" in done.stdout
    assert "collisions" in done.stdout  # the final summary table
    merged = root / "dead-viewer.rrd"
    assert "open it with: " in done.stdout and str(merged.relative_to(tmp_path)) in done.stdout
    reader, rows = _read(merged)
    assert [rid for _, rid in reader.recordings] == ["dead-viewer"]
    expected = {"/learner/loss/q1", "/actor/episode/return/trainer", "/actors/trainer/world/scan",
                "/evaluator/score/mean"}  # the rates need a second of training: not asserted  # fmt: skip
    assert expected <= set(rows), sorted(expected - set(rows))


def test_summary_table_reports_score_success_collisions_and_time() -> None:
    cfg = Config()
    names = ("env1/task1", "env1/task2", "env2/task1")
    result = EvalResult(
        policy_version=4, learner_generation="g", learner_updates=900, env_steps=1000, task_names=names,
        scores=np.array([0.5, -1.0, -1.0]), mean_score=-0.5, success_rate=np.array([1.0, 0.0, 0.0]),
        mean_steps=np.array([200.0, 37.0, float(cfg.env.eval_max_steps)]),
        outcomes=("reached", "collided", "timeout"),
        validation_names=("val/00", "val/01"), validation_scores=np.array([0.5, 0.0]), validation_mean=0.25,
    )  # fmt: skip
    lines = summary_table(result, cfg).splitlines()
    assert lines[0] == "final evaluation (policy v4, 900 updates):"
    assert lines[1].split() == ["task", "score", "success", "collisions", "time", "[s]"]
    rows = {line.split()[0]: line.split()[1:] for line in lines[3:-3]}
    assert rows["env1/task1"] == ["0.500", "100%", "0%", f"{200 * cfg.env.control_period_s:.1f}"]
    assert rows["env1/task2"] == ["-1.000", "0%", "100%", "-"]  # the evaluator said it collided
    assert rows["env2/task1"] == ["-1.000", "0%", "0%", "-"]  # the evaluator said it timed out
    assert lines[-2].split() == ["mean", "-0.500", "33%", "33%", f"{200 * cfg.env.control_period_s:.1f}"]
    assert lines[-1] == "validation S +0.250 over 2 tasks on the training map (best.pt is chosen on it)"


def test_finish_recordings_only_when_something_was_saved(tmp_path: Path) -> None:
    paths = RunPaths(tmp_path, "nothing-saved").ensure()
    assert finish_recordings(Config(), paths) is None  # monitoring off
    assert finish_recordings(Config(monitor=MonitorConfig(rerun="connect")), paths) is None  # no files
    (paths.root / "rerun").mkdir()
    (paths.root / "rerun" / "learner.rrd").write_bytes(b"")  # a process killed before it logged anything
    line = finish_recordings(Config(monitor=MonitorConfig(rerun="save")), paths) or ""
    assert line.startswith("rerun: merged 1 recording(s) into ") and "open it with: " in line
    assert (paths.root / "nothing-saved.rrd").exists()
    assert open_command(tmp_path / "x.rrd").endswith(f"rerun {tmp_path / 'x.rrd'}")


def test_launch_notice_says_once_that_no_viewer_answers(tmp_path: Path) -> None:
    paths = RunPaths(tmp_path, "notice")
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    line = launch_notice(Config(monitor=MonitorConfig(rerun="connect", rerun_url=url)), paths) or ""
    assert line.startswith(f"rerun: no viewer at {url}") and "saves to" in line
    assert launch_notice(Config(monitor=MonitorConfig(rerun="save")), paths) is None
    assert "serves this run" in (launch_notice(Config(monitor=MonitorConfig(rerun="serve")), paths) or "")
