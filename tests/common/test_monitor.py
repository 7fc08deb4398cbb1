"""Monitoring: real rerun recordings written by separate processes, merged and read back from disk."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rerun.chunk import RrdReader
from scenaug.common.monitor.blueprint import build_blueprint
from scenaug.common.config.sections import MonitorConfig
from scenaug.common.monitor.console import render_summary_table
from scenaug.common.monitor.recording import Monitor
from scenaug.common.monitor.sinks import MonitorError, merge_recordings, probe_grpc_url
from scenaug.common.monitor.sinks import read_recording

RUN_ID = "run-test-0001"
SCORES = [{"env1/a": 0.25, "env2/b": -0.5}, {"env1/a": 0.75, "env2/b": 0.125}]

# One script per process; ROLE and IDENT are filled in. Each role logs what its
# process will log in a real run, with values the test can predict.
WORKER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from pathlib import Path
    from scenaug.common.monitor.blueprint import send_blueprint
    from scenaug.common.config.sections import MonitorConfig
    from scenaug.common.monitor.recording import Monitor

    role, ident, run_dir, mode, url, port = sys.argv[1:7]
    cfg = MonitorConfig(rerun=mode, rerun_url=url)
    with Monitor.open(cfg, {run_id!r}, Path(run_dir), role, ident, grpc_port=int(port), web_port=int(port) + 1,
                      world_view_min_period_s=0.0) as mon:
        print(mon.sink.kind, flush=True)
        square = [np.array([[2, 2], [3, 2], [3, 3], [2, 3]])]
        mon.log_map("env1", square, bounds=(0, 0, 10, 10), tasks={{"env1/a": ((1, 1), (8, 8))}})
        mon.log_map("env2", square, bounds=(0, 0, 12, 12), tasks={{"env2/b": ((1, 2), (9, 9))}})
        if role == "learner":
            send_blueprint(mon, ["env1", "env2"], ["0"])
            for step in range(20):
                mon.scalars({{"learner/loss/q1": step * 0.5, "learner/utd_ratio": 1.0}}, learner_step=step)
            mon.histogram("learner/policy_lag", np.bincount([0, 1, 1, 2]), learner_step=19)
            mon.text("learner done", "info")
        elif role == "actor":
            angles = np.linspace(-2.356, 2.356, 1080)
            for t in range(0, 150):
                mon.scalars({{"actor/steps_per_s": float(t)}}, env_step=t, learner_step=t // 10)
                if mon.world_view_due(t):
                    mon.world_view(map_name="env1", pose=(1.0 + t * 0.01, 1.0, 0.2), trajectory=np.ones((t + 1, 2)),
                                   goal=(8, 8), angles=angles, ranges=np.full(1080, 2.0),
                                   imagined_ranges=np.full(30, 4.0), rho=2.0)
            mon.episode(outcome="reached", episode_return=9.5, length=150, rho=2.0)
        else:
            for i, scores in enumerate({scores!r}):
                mean = sum(scores.values()) / len(scores)
                traj = {{"env1/a": ("env1", np.linspace((1, 1), (8, 8), 20)), "env2/b": ("env2", np.ones((5, 2)))}}
                mon.eval_result(100 * (i + 1), scores, mean, traj)
        if mode == "serve" and role == "learner":  # keep serving until the test closes stdin
            print("logged", flush=True)
            sys.stdin.readline()
    """
).format(run_id=RUN_ID, scores=SCORES)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _worker(role: str, ident: str, run_dir: Path, mode: str = "save", url: str = "", port: int = 0) -> subprocess.Popen[str]:
    args = [sys.executable, "-c", WORKER, role, ident, str(run_dir), mode, url, str(port)]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> str:
    out, err = proc.communicate(timeout=timeout_s)
    assert proc.returncode == 0, err
    return out


def _read(path: Path) -> tuple[list[str], dict[str, list[dict[str, Any]]]]:
    """(recording ids, {entity path: rows})."""
    rec = read_recording(path)
    return [rid for _, rid in rec.recordings], rec.rows


def _series(rows: list[dict[str, Any]], timeline: str) -> list[tuple[int, int, float]]:
    """(wall_time, timeline value, scalar) sorted by wall time."""
    return sorted((r["wall_time"], r[timeline], r["Scalars:scalars"][0]) for r in rows)


@pytest.fixture(scope="module")
def merged(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str], dict[str, list[dict[str, Any]]]]:
    run_dir = tmp_path_factory.mktemp("runs") / RUN_ID
    procs = [_worker("learner", "0", run_dir), _worker("actor", "0", run_dir), _worker("evaluator", "0", run_dir)]
    for p in procs:
        assert _finish(p).strip() == "save"
    path = merge_recordings(run_dir, RUN_ID)
    return (path, *_read(path))


@pytest.mark.slow
def test_processes_merge_into_one_recording(merged: tuple[Path, list[str], dict]) -> None:
    path, ids, rows = merged
    assert path.name == f"{RUN_ID}.rrd"
    assert sorted(p.name for p in (path.parent / "rerun").iterdir()) == ["actor-0.rrd", "evaluator-0.rrd", "learner-0.rrd"]
    assert ids == [RUN_ID]
    assert [b.application_id for b in RrdReader(path).blueprints()] == ["scenaug"]
    expected = {
        "/learner/loss/q1", "/learner/utd_ratio", "/learner/policy_lag", "/learner/log",
        "/actor/steps_per_s/0", "/actor/episode/success_rate/0", "/actor/episode/outcome/reached/0",
        "/actors/0/world/scan", "/actors/0/world/trajectory", "/actors/0/world/robot", "/actors/0/world/goal",
        "/actors/0/world/map", "/actors/0/imagined/scan", "/actors/0/imagined/rays", "/actors/0/imagined/goal",
        "/evaluator/score/env1/a", "/evaluator/score/env2/b", "/evaluator/score/mean",
        "/maps/env1/obstacles", "/maps/env1/tasks/goals", "/maps/env2/bounds",
        "/maps/env1/eval/a", "/maps/env2/eval/b",
    }  # fmt: skip
    assert expected <= set(rows), expected - set(rows)


@pytest.mark.slow
def test_scalars_have_monotone_time(merged: tuple[Path, list[str], dict]) -> None:
    _, _, rows = merged
    learner = _series(rows["/learner/loss/q1"], "learner_step")
    assert [(s, v) for _, s, v in learner] == [(s, s * 0.5) for s in range(20)]
    actor = _series(rows["/actor/steps_per_s/0"], "env_step")
    assert [s for _, s, _ in actor] == list(range(150))
    assert all(r["learner_step"] == r["env_step"] // 10 for r in rows["/actor/steps_per_s/0"])


@pytest.mark.slow
def test_world_view_is_subsampled_and_drawn_in_both_frames(merged: tuple[Path, list[str], dict]) -> None:
    _, _, rows = merged
    scans = [r for r in rows["/actors/0/world/scan"] if r.get("env_step") is not None]
    assert sorted(r["env_step"] for r in scans) == [0, 50, 100]  # world_view_every_steps = 50
    real = np.asarray(scans[0]["Points2D:positions"])
    assert real.shape == (1080, 2)
    imagined = [r for r in rows["/actors/0/imagined/scan"] if r.get("env_step") is not None]
    hits = np.asarray(imagined[0]["Points2D:positions"])
    assert hits.shape == (30, 2) and np.allclose(np.hypot(hits[:, 0], hits[:, 1]), 4.0, atol=1e-5)


@pytest.mark.slow
def test_eval_scores_read_back_equal(merged: tuple[Path, list[str], dict]) -> None:
    _, _, rows = merged
    for task in ("env1/a", "env2/b"):
        got = [(s, v) for _, s, v in _series(rows[f"/evaluator/score/{task}"], "learner_step")]
        assert got == [(100 * (i + 1), scores[task]) for i, scores in enumerate(SCORES)]
    means = [v for _, _, v in _series(rows["/evaluator/score/mean"], "learner_step")]
    assert means == [sum(s.values()) / 2 for s in SCORES]
    traj = rows["/maps/env1/eval/a"]
    assert [r["learner_step"] for r in traj] == [100, 200]
    assert len(traj[0]["LineStrips2D:strips"][0]) == 20


def test_connect_to_dead_url_falls_back_to_save(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    started = time.monotonic()
    mon = Monitor.open(MonitorConfig(rerun="connect", rerun_url=url), RUN_ID, tmp_path, "actor", "3", connect_wait_s=0.3)
    assert time.monotonic() - started < 5.0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and url in lines[0] and "saving to" in lines[0], lines
    assert mon.sink.kind == "save" and mon.sink.fallback_reason
    mon.scalars({"actor/steps_per_s": 1.0}, env_step=1)
    mon.close()
    mon.close()  # idempotent
    path = tmp_path / "rerun" / "actor-3.rrd"
    ids, rows = _read(path)
    assert ids == [RUN_ID] and [r["env_step"] for r in rows["/actor/steps_per_s/3"]] == [1]


def test_spawn_without_display_falls_back_to_save(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform != "linux":
        pytest.skip("the no-display check applies to Linux")
    with Monitor.open(MonitorConfig(rerun="spawn"), RUN_ID, tmp_path, "learner", "0") as mon:
        mon.scalars({"learner/loss/q1": 2.0}, learner_step=3)
    err = capsys.readouterr().err
    assert "no display" in err and err.count("\n") == 1
    assert (tmp_path / "rerun" / "learner-0.rrd").stat().st_size > 0


def test_serve_on_a_taken_port_falls_back_to_save(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as busy:
        busy.bind(("0.0.0.0", 0))
        busy.listen()
        port = int(busy.getsockname()[1])
        mon = Monitor.open(MonitorConfig(rerun="serve"), RUN_ID, tmp_path, "learner", "0", grpc_port=port, web_port=_free_port())
    mon.close()
    err = capsys.readouterr().err
    assert mon.sink.kind == "save" and f"port {port} is taken" in err and err.count("\n") == 1


@pytest.mark.slow
def test_serve_relays_every_process_to_a_late_viewer(tmp_path: Path) -> None:
    port = _free_port()
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    # The learner holds its server open until its stdin closes; the actor connects to it.
    server = subprocess.Popen(
        [sys.executable, "-c", WORKER, "learner", "0", str(tmp_path), "serve", "", str(port)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    watcher = None
    server_err = ""
    try:
        assert server.stdout is not None and server.stdout.readline().strip() == "serve"
        assert server.stdout.readline().strip() == "logged"
        assert _finish(_worker("actor", "0", tmp_path, "serve", "", port)).strip() == "connect"
        out = tmp_path / "watched.rrd"
        cli = Path(__import__("rerun_cli").__file__).with_name("rerun")
        watcher = subprocess.Popen([str(cli), url, "--save", str(out), "--port", str(_free_port())],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        deadline = time.monotonic() + 30.0
        paths: set[str] = set()
        while not {"/learner/loss/q1", "/actors/0/world/scan"} <= paths and time.monotonic() < deadline:
            try:  # the watcher writes as data arrives; a read may catch a frame half-written
                paths = set(_read(out)[1]) if out.exists() else set()
            except (OSError, RuntimeError, ValueError):
                pass
            with contextlib.suppress(subprocess.TimeoutExpired):  # pace the polls; stop if it died
                watcher.wait(timeout=0.2)
                break
        assert {"/learner/loss/q1", "/actors/0/world/scan"} <= paths, " ".join(sorted(paths))
    finally:
        if watcher is not None:
            watcher.terminate()
            watcher.wait(timeout=10)
        server_err = server.communicate(input="\n", timeout=30)[1]
    assert server.returncode == 0, server_err
    assert "scenaug monitor: watch this run at http://" in server_err


def test_off_and_restart_and_merge_errors(tmp_path: Path) -> None:
    off = Monitor.open(MonitorConfig(rerun="off"), RUN_ID, tmp_path, "actor", "0")
    off.scalars({"x": 1.0}, env_step=0)
    off.world_view(map_name="m", pose=(0, 0, 0), trajectory=np.zeros((1, 2)), goal=(1, 1),
                   angles=np.zeros(3), ranges=np.zeros(3), imagined_ranges=np.zeros(3), rho=1.0)  # fmt: skip
    assert not off.enabled and not off.world_view_due(0)
    off.close()
    assert not (tmp_path / "rerun").exists()
    with pytest.raises(MonitorError):
        merge_recordings(tmp_path, RUN_ID)
    for _ in range(2):  # a restarted actor must not overwrite its predecessor's file
        with Monitor.open(MonitorConfig(rerun="save"), RUN_ID, tmp_path, "actor", "0") as mon:
            mon.scalars({"actor/steps_per_s": 3.0}, env_step=5, learner_step=2)
    assert sorted(p.name for p in (tmp_path / "rerun").iterdir()) == ["actor-0.1.rrd", "actor-0.rrd"]
    _, rows = _read(merge_recordings(tmp_path, RUN_ID))
    assert [(r["env_step"], r["learner_step"]) for r in rows["/actor/steps_per_s/0"]] == [(5, 2)] * 2


def test_merge_survives_a_file_cut_short_by_a_killed_process(tmp_path: Path) -> None:
    for ident in ("0", "1"):
        with Monitor.open(MonitorConfig(rerun="save"), RUN_ID, tmp_path, "actor", ident) as mon:
            mon.scalars({"actor/steps_per_s": 1.0}, env_step=1)
    cut = tmp_path / "rerun" / "actor-1.rrd"
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    ids, rows = _read(merge_recordings(tmp_path, RUN_ID))
    assert ids == [RUN_ID] and "/actor/steps_per_s/0" in rows


def test_entity_path_is_the_metric_name_plus_the_actor_id_for_an_actor(tmp_path: Path) -> None:
    with Monitor.open(MonitorConfig(rerun="save"), RUN_ID, tmp_path, "trainer", "trainer") as mon:
        mon.scalars({"learner/updates_per_s": 1.0}, learner_step=1)  # the trainer's learning: as the learner
        mon.histogram("learner/policy_lag", [2, 1], learner_step=1)
        mon.scalars({"actor/steps_per_s": 2.0}, env_step=5, scope="actor")  # its acting: as actor "trainer"
        mon.episode(outcome="collided", episode_return=-1.0, length=5, rho=1.5, scope="actor")
        mon.eval_result(1, {"env1/a": 0.5}, 0.5)
    _, rows = _read(tmp_path / "rerun" / "trainer.rrd")
    metrics = {p for p, r in rows.items() if any(x.get("Scalars:scalars") or x.get("BarChart:values") for x in r)}
    assert metrics == {
        "/learner/updates_per_s", "/learner/policy_lag", "/actor/steps_per_s/trainer",
        "/actor/episode/return/trainer", "/actor/episode/length/trainer", "/actor/episode/rho/trainer",
        "/actor/episode/success_rate/trainer", "/actor/episode/outcome/collided/trainer",
        "/evaluator/score/env1/a", "/evaluator/score/mean",
    }  # fmt: skip


def test_probe_grpc_url() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        assert probe_grpc_url(f"rerun+http://127.0.0.1:{s.getsockname()[1]}/proxy") is None
    assert "not a rerun gRPC URL" in (probe_grpc_url("http://127.0.0.1:1/") or "")


def test_blueprint_builds_for_any_fleet() -> None:
    build_blueprint(["env1", "env2", "env3", "env4"], [str(i) for i in range(8)])
    build_blueprint([], [])


def test_summary_table() -> None:
    results = {
        "env1/corridor": {"score": 0.8125, "success_rate": 0.9, "collision_rate": 0.1, "time_s": 21.04},
        "env2/maze": {"score": -0.25, "success_rate": 0.5, "collision_rate": 0.5, "time_s": float("nan")},
    }
    assert render_summary_table(results, title="run-1 @ 40k") == "\n".join(
        [
            "run-1 @ 40k",
            "task            score  success  collisions  time [s]",
            "-------------  ------  -------  ----------  --------",
            "env1/corridor   0.812      90%         10%      21.0",
            "env2/maze      -0.250      50%         50%         -",
            "-------------  ------  -------  ----------  --------",
            "mean            0.281      70%         30%      21.0",
        ]
    )
