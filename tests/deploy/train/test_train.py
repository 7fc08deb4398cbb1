"""The serial trainer (`scenaug train`): evaluation, checkpoints, resume,
progress display, SAC_PreT's map switch, and one-line CLI errors.

Runs are tiny (16-unit networks, 20-step episodes, 20-step evaluations) so
that each trainer test takes about a second; the CLI tests run their
subprocesses side by side.
"""

from __future__ import annotations

import copy
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.common.algorithms.interface import make_agent
from scenaug.common.config.sections import Config, MonitorConfig, load_config
from scenaug.common.lifecycle import Status
from scenaug.common.maps.catalog import eval_tasks
from scenaug.common.monitor.recording import Monitor
from scenaug.common.monitor.sinks import read_recording
from scenaug.common.runs import RunPaths
from scenaug.deploy.train.serial import SerialTrainer
from scenaug.common.checkpoint import load_checkpoint

torch.set_num_threads(1)

TINY = [
    "env.max_steps=20",
    "env.scale_max_steps_with_rho=false",
    "env.eval_max_steps=20",
    "warmup.pid_episodes=1",
    "replay.min_size=16",
    "sac.batch_size=16",
    "network.hidden_units=16",
    "train.eval_interval=40",
    "train.checkpoint_interval=40",
]
TASK_KEYS = [t.name for _, t in eval_tasks()]


def tiny(tmp_path: Path, *extra: str, preset: str = "sac_saug") -> Config:
    return load_config(preset, [*TINY, f'train.run_dir="{tmp_path}"', 'train.run_id="r"', *extra])


def paths_of(cfg: Config) -> RunPaths:
    return RunPaths(Path(cfg.train.run_dir), cfg.train.run_id)


def state_equal(a: object, b: object) -> bool:
    """Exact equality of nested state dicts (tensors bit for bit)."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(state_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(map(state_equal, a, b))
    return a == b


@pytest.mark.slow
def test_evaluates_every_interval_prints_table_and_logs_jsonl(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=80")
    out = io.StringIO()
    trainer = SerialTrainer(cfg, paths_of(cfg), out=out)
    assert trainer.run() == Status.SUCCESS
    text = out.getvalue()
    records = [json.loads(line) for line in paths_of(cfg).eval_log.read_text().splitlines()]
    assert [r["env_steps"] for r in records] == [40, 80]  # every interval; no extra one at the end
    for rec in records:
        assert list(rec["scores"]) == TASK_KEYS
        assert rec["mean"] == pytest.approx(np.mean(list(rec["scores"].values())))
        assert all(-1.0 <= s <= 1.0 for s in rec["scores"].values())
        # The printed table: a header, one row per task with its score, then the mean.
        block = text.split(f"eval at {rec['env_steps']} steps ({rec['updates']} updates):\n")[1].splitlines()
        assert block[0].split()[:2] == ["task", "score"]
        for row, key in zip(block[1:9], TASK_KEYS):
            assert row.split()[:2] == [key, f"{rec['scores'][key]:.3f}"]
        assert block[9].split()[:2] == ["mean", f"{rec['mean']:.3f}"]
    assert records[-1]["updates"] == trainer.algo.updates > 0
    assert trainer.evals == records
    # Deterministic policy: evaluating the final weights again gives the same scores.
    assert trainer.evaluate().scores() == records[-1]["scores"]
    assert f"run r: 80 steps, {trainer.episodes} episodes" in text


def test_progress_line_shows_rate_episodes_success_and_latest_eval(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=40")
    trainer = SerialTrainer(cfg, paths_of(cfg), out=io.StringIO())
    before = trainer.progress_line(0.0)
    assert "eval   -" in before and "warm-up" in before
    trainer.run()
    line = trainer.progress_line(321.4)
    assert "321 steps/s" in line
    assert f"ep {trainer.episodes:>5d}" in line
    assert f"succ {trainer.rollout.success_rate():4.0%}" in line
    assert f"eval {trainer.last_report.mean_score:+.3f}" in line
    assert f"{trainer.algo.updates} upd" in line and "step       40/40" in line


@pytest.mark.slow
def test_checkpoint_holds_the_whole_state_and_is_replaced_by_rename(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=40")
    trainer = SerialTrainer(cfg, paths_of(cfg), out=io.StringIO())
    trainer.run()
    ckpt = paths_of(cfg).checkpoint
    state = load_checkpoint(ckpt)
    assert state["kind"] == "scenaug-serial" and "replay" not in state  # the replay is beside it, not in it
    sac = state["algorithm"]
    for key in ("policy", "v", "v_targ", "q", "optim", "log_alpha", "gen", "act_gen"):
        assert key in sac, key
    assert sac["optim"]["state"], "optimiser moments are saved"
    assert (state["env_steps"], state["episodes"], sac["updates"]) == (40, trainer.episodes, trainer.algo.updates)
    assert state["schedule"] == trainer.schedule.state_dict()
    assert state["config"]["train"]["steps"] == 40
    assert state_equal(sac, trainer.algo.state_dict())
    # Atomic: every save writes a fresh file and renames it over the old one
    # (a new inode each time, never an in-place rewrite), leaving no temp file.
    inode = ckpt.stat().st_ino
    trainer.save()
    assert ckpt.stat().st_ino != inode
    # The file it replaced is kept as the fallback for a damaged newest one.
    assert ckpt.with_name("checkpoint.prev.pt").stat().st_ino == inode
    assert sorted(p.name for p in ckpt.parent.iterdir()) == [
        "best.pt", "checkpoint.prev.pt", "checkpoint.pt", "checkpoint.replay.prev.pt", "checkpoint.replay.pt",
        "eval.csv", "eval.jsonl", "summary.json",
    ]  # the replay beside the checkpoint (replay.persist; tests/deploy/test_replay_resume.py)


@pytest.mark.slow
def test_resume_restores_counters_and_weights_and_updates_bit_identically(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=60", "replay.save_with_checkpoint=true")
    first = SerialTrainer(cfg, paths_of(cfg), out=io.StringIO())
    first.run()
    assert "replay" in load_checkpoint(paths_of(cfg).checkpoint)
    again = SerialTrainer(cfg, paths_of(cfg), resume=True, out=io.StringIO())
    counters = lambda t: (t.env_steps, t.episodes, t.algo.updates, t.algo.policy_version, len(t.replay))  # noqa: E731
    assert counters(again) == counters(first)
    assert again.schedule.state_dict() == first.schedule.state_dict()
    assert again.evals == first.evals
    assert state_equal(again.algo.state_dict(), first.algo.state_dict())
    assert state_equal(again.replay.state_dict(), first.replay.state_dict())
    # The next update: same sampled batch, same metrics, same weights, bit for bit.
    b1, b2 = first.replay.sample(16), again.replay.sample(16)
    assert all(torch.equal(x, y) for x, y in zip(b1.transitions, b2.transitions))
    assert first.algo.update(b1) == again.algo.update(b2)
    assert first.algo.update(b1) == again.algo.update(b2)  # a policy step too (policy_delay 2)
    assert state_equal(again.algo.state_dict(), first.algo.state_dict())
    # Resuming a finished run with a larger budget continues from 60 to 100.
    longer = SerialTrainer(tiny(tmp_path, "train.steps=100"), paths_of(cfg), resume=True, out=io.StringIO())
    assert longer.run() == Status.SUCCESS
    assert longer.env_steps == 100 and longer.episodes >= first.episodes
    steps = [json.loads(x)["env_steps"] for x in paths_of(cfg).eval_log.read_text().splitlines()]
    assert steps == [40, 60, 80, 100]


def test_resuming_a_finished_run_changes_nothing(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=40")
    SerialTrainer(cfg, paths_of(cfg), out=io.StringIO()).run()
    log = paths_of(cfg).eval_log.read_text()
    again = SerialTrainer(cfg, paths_of(cfg), resume=True, out=io.StringIO())
    assert again.run() == Status.SUCCESS and again.env_steps == 40
    assert paths_of(cfg).eval_log.read_text() == log  # no second evaluation at step 40


def _pret(tmp_path: Path, *extra: str) -> Config:
    """SAC_PreT with a 30-step stage 1 of a 60-step run (one world: one env step per loop.step())."""
    return tiny(tmp_path, "pretrain.steps=30", "train.steps=60", *extra, preset="sac_pret")


def test_sac_pret_switches_at_the_configured_step_as_one_event(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    cfg = _pret(tmp_path)
    assert cfg.pretrain.map == "env4" and cfg.env.map == "env1"
    monitor = Monitor.open(MonitorConfig(rerun="save"), "r", paths_of(cfg).root, "trainer", "trainer")
    trainer = SerialTrainer(cfg, paths_of(cfg), monitor=monitor, out=io.StringIO())
    maps = []
    with caplog.at_level("INFO", "scenaug.stages"):
        while trainer.env_steps < 60:
            maps.append(trainer.rollout.envs.map_spec.name)
            trainer.loop.step()
    monitor.close()
    assert maps == ["env4"] * 30 + ["env1"] * 30  # transitions 0..29 on Env4, 30.. on Env1
    assert trainer.current_map == "env1" and trainer.stages.switches == 1
    [line] = [r.getMessage() for r in caplog.records]
    assert line.startswith("stage 2/2 (main, env1) at 30 env steps")
    rows = read_recording(paths_of(cfg).root / "rerun" / "trainer.rrd").rows
    assert [r["TextLog:text"] for r in rows["/learner/log"]] == [[line]]
    assert [r["Scalars:scalars"] for r in rows["/learner/stage"]] == [[1.0]]


def test_networks_optimisers_and_counters_carry_over_the_switch(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = _pret(tmp_path, "pretrain.steps=45", "train.steps=70")
    trainer = SerialTrainer(cfg, paths_of(cfg), out=io.StringIO())
    algo, replay = trainer.algo, trainer.replay
    seen: dict[str, object] = {}
    advance = trainer.stages.advance

    def spy(env_steps: int, learner_step: int) -> object:  # the state just before the switch
        if env_steps == 45:
            seen["state"] = copy.deepcopy(trainer.algo.state_dict())
            seen["counters"] = (trainer.env_steps, trainer.episodes, algo.updates, algo.policy_version, len(replay))
        return advance(env_steps, learner_step)

    monkeypatch.setattr(trainer.stages, "advance", spy)
    while trainer.env_steps < 45:
        trainer.loop.step()
    assert trainer.current_map == "env1" and trainer.algo is algo and trainer.replay is replay
    assert algo.updates > 0 and seen["state"]["optim"]["state"], "stage 1 trained (moments to carry)"  # type: ignore[index]
    assert state_equal(seen["state"], algo.state_dict())  # weights, targets, optimisers, alpha, RNGs
    counters = (trainer.env_steps, trainer.episodes, algo.updates, algo.policy_version, len(replay))
    assert counters == seen["counters"]
    # The rebuilt agent acts with the trained policy (not fresh weights).
    loaded = make_agent(cfg, trainer.layout, seed=0)
    loaded.load_weights(algo.policy_weights())
    obs = trainer.rollout.obs
    assert np.array_equal(trainer.agent.act(obs, deterministic=True), loaded.act(obs, deterministic=True))
    updates = algo.updates
    while trainer.env_steps < 70:
        assert not trainer.warmup()  # the PID warm-up is not repeated
        trainer.loop.step()
    assert algo.updates > updates


@pytest.mark.parametrize("keep", [True, False])
def test_replay_is_kept_or_emptied_at_the_switch(keep: bool, tmp_path: Path) -> None:
    cfg = _pret(tmp_path, f"pretrain.keep_replay={str(keep).lower()}")
    trainer = SerialTrainer(cfg, paths_of(cfg), out=io.StringIO())
    while trainer.env_steps < 30:
        trainer.loop.step()
    assert len(trainer.replay) == (30 if keep else 0)
    updates = trainer.algo.updates
    while trainer.env_steps < 45:
        trainer.loop.step()
    assert len(trainer.replay) == (45 if keep else 15)
    if not keep:  # below replay.min_size = 16: no update until Env1 refills it
        assert trainer.algo.updates == updates


@pytest.mark.parametrize(("at", "stage"), [(15, 0), (30, 1), (45, 1)])
def test_resume_in_stage_one_at_the_boundary_and_in_stage_two(at: int, stage: int, tmp_path: Path) -> None:
    cfg = _pret(tmp_path, "replay.save_with_checkpoint=true")
    first = SerialTrainer(cfg, paths_of(cfg), out=io.StringIO())
    while first.env_steps < at:
        first.loop.step()
    first.save()
    again = SerialTrainer(cfg, paths_of(cfg), resume=True, out=io.StringIO())
    assert again.env_steps == at and again.stages.current.index == stage
    assert again.rollout.envs.map_spec.name == ("env4", "env1")[stage] == again.current_map
    assert len(again.replay) == len(first.replay) and state_equal(again.algo.state_dict(), first.algo.state_dict())
    maps = []
    while again.env_steps < 60:
        maps.append(again.rollout.envs.map_spec.name)
        again.loop.step()
    assert maps == ["env4"] * max(0, 30 - at) + ["env1"] * (60 - max(at, 30))
    assert again.stages.switches == (1 if at < 30 else 0)  # a resume in stage 2 switches nothing


def test_interrupted_run_saves_a_resumable_checkpoint(tmp_path: Path) -> None:
    import threading

    cfg = tiny(tmp_path, "train.steps=40")
    stop = threading.Event()
    stop.set()
    out = io.StringIO()
    assert SerialTrainer(cfg, paths_of(cfg), out=out).run(stop) == Status.INTERRUPTED
    assert f"resume with --resume {paths_of(cfg).root}" in out.getvalue()
    assert SerialTrainer(cfg, paths_of(cfg), resume=True).env_steps == 0


def _cli(cwd: Path, *args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "scenaug.deploy.cli", "train", *args],
        cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _one_error_line(stderr: str, needle: str) -> None:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("scenaug train: error: ") and needle in lines[0], lines


@pytest.mark.slow
def test_cli_missing_checkpoint_and_bad_key_are_one_line_errors(tmp_path: Path) -> None:
    """Through a real `python -m scenaug.deploy.cli` (both processes side by side)."""
    missing = _cli(tmp_path, "--resume", "--run-id", "nope", "--run-dir", "tmp")
    bad_key = _cli(tmp_path, "--set", "augment.bogus=1", "--run-dir", "tmp")
    for proc, needle in ((missing, "tmp/nope/checkpoint.pt"), (bad_key, "augment.bogus")):
        _, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 2, stderr
        _one_error_line(stderr, needle)
    assert not (tmp_path / "tmp").exists()  # neither a failed resume nor a bad config makes a run folder


@pytest.mark.parametrize("case", ["corrupt", "alien", "no run id"])
def test_cli_bad_checkpoint_is_one_line_error(
    case: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The same entry point in-process (no interpreter start-up per case)."""
    from scenaug.deploy import cli

    ckpt = tmp_path / "tmp" / "r" / "checkpoint.pt"
    ckpt.parent.mkdir(parents=True)
    if case == "corrupt":
        ckpt.write_bytes(b"not a checkpoint at all")
    else:
        torch.save({"weights": torch.zeros(2)}, ckpt)  # a loadable dict, but not a trainer's
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [sys.argv[0]])  # main() rewrites sys.argv
    args = ["train", "--resume", "--run-dir", "tmp"] + ([] if case == "no run id" else ["--run-id", "r"])
    assert cli.main(args) == 2
    _one_error_line(capsys.readouterr().err, "--run-id" if case == "no run id" else "tmp/r/checkpoint.pt")


def test_stale_checkpoint_temp_files_are_removed_at_start(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    cfg = tiny(tmp_path)
    root = paths_of(cfg).root
    root.mkdir(parents=True)
    stale = [root / ".checkpoint.pt.abcd1234.tmp", root / ".best.pt.zz.tmp"]
    for p in stale:
        p.write_bytes(b"half a checkpoint")
    with caplog.at_level("INFO", "scenaug.common.checkpoint"):
        SerialTrainer(cfg, paths_of(cfg), out=io.StringIO())
    assert not any(p.exists() for p in stale)
    assert f"removed 2 stale temporary checkpoint file(s) in {root}" in caplog.text


# ---- model selection on the validation suite (deploy/train/evaluation.py) ----------------------------


class RecordingTrainer(SerialTrainer):
    """Keeps the policy weights each evaluation scored, to compare best.pt against."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.scored: list[dict[str, np.ndarray]] = []

    def evaluate(self):  # type: ignore[no-untyped-def]
        report = super().evaluate()
        self.scored.append({k: v.copy() for k, v in self.algo.policy_weights().items()})
        return report


@pytest.mark.slow
def test_every_eval_scores_the_validation_suite_and_best_pt_holds_its_best(tmp_path: Path) -> None:
    # Short validation tasks that a 40-step cap can reach, so that the scores can differ.
    cfg = tiny(tmp_path, "train.steps=160", "env.eval_max_steps=40", "validation.min_distance_m=0.5",
               "validation.max_distance_m=1.5")  # fmt: skip
    out = io.StringIO()
    trainer = RecordingTrainer(cfg, paths_of(cfg), out=out)
    assert trainer.run() == Status.SUCCESS
    records = [json.loads(line) for line in paths_of(cfg).eval_log.read_text().splitlines()]
    assert len(records) == len(trainer.scored) == 4
    for rec in records:
        assert list(rec["scores"]) == TASK_KEYS  # the test tasks keep their keys
        assert list(rec["validation_scores"]) == [f"val/{i:02d}" for i in range(16)]
        assert rec["validation"] == pytest.approx(np.mean(list(rec["validation_scores"].values())))
        for prefix, keys in (("", TASK_KEYS), ("validation_", list(rec["validation_scores"]))):
            outcomes, steps = rec[f"{prefix}outcomes"], rec[f"{prefix}steps"]
            scores = rec["scores" if not prefix else "validation_scores"]
            assert list(outcomes) == list(steps) == keys  # a study's table needs both per task
            for key in keys:  # a score is -1 exactly when the outcome is not "reached"
                assert (outcomes[key] == "reached") == (scores[key] > -1.0) and 1 <= steps[key] <= 40
    i = max(range(4), key=lambda k: (records[k]["validation"], -k))  # the first of the best on validation
    best = load_checkpoint(paths_of(cfg).best_checkpoint)
    assert best["kind"] == "scenaug-policy" and best["selected_on"] == "validation"
    assert best["validation_mean"] == pytest.approx(records[i]["validation"])
    assert best["mean_score"] == pytest.approx(records[i]["mean"]) and best["env_steps"] == records[i]["env_steps"]
    assert state_equal({k: np.asarray(v) for k, v in best["policy"].items()}, trainer.scored[i])
    summary = json.loads((paths_of(cfg).root / "summary.json").read_text())
    assert summary["final_test_mean"] == pytest.approx(records[-1]["mean"])
    assert summary["last5_test_mean"] == pytest.approx(np.mean([r["mean"] for r in records]))
    assert summary["best_validation_env_steps"] == records[i]["env_steps"]
    text = out.getvalue()
    assert "mean test S of the last 4 evaluations" in text and "best.pt (chosen on validation)" in text


@pytest.mark.slow
def test_selection_follows_validation_when_the_test_tasks_disagree(tmp_path: Path) -> None:
    """Scripted policies: stop (-1 everywhere), the PID guide (some short validation
    tasks reached), stop again. Only the PID evaluation may write best.pt."""
    from scenaug.common.algorithms.pid import pid_action
    from scenaug.common.augment import ObsLayout
    from scenaug.deploy.train.evaluation import SerialSelection

    cfg = tiny(tmp_path, "env.eval_max_steps=60", "validation.min_distance_m=0.5", "validation.max_distance_m=1.5")
    sel = SerialSelection(cfg, paths_of(cfg).ensure())
    layout = ObsLayout.from_env(cfg.env)
    stop = lambda obs: np.array([-1.0, 0.0], np.float32)  # noqa: E731
    guide = lambda obs: pid_action(obs, layout, cfg.warmup)  # noqa: E731
    weights = [{"w": np.full(2, float(k), np.float32)} for k in range(3)]
    recs = [sel.evaluate(act, 100 * k, k, k, lambda k=k: weights[k])[2] for k, act in enumerate([stop, guide, stop])]
    assert recs[0]["validation"] == recs[2]["validation"] == -1.0 < recs[1]["validation"]  # type: ignore[operator]
    best = load_checkpoint(paths_of(cfg).best_checkpoint)
    assert best["policy_version"] == 1 and np.array_equal(np.asarray(best["policy"]["w"]), weights[1]["w"])
    again = SerialSelection(cfg, paths_of(cfg))
    again.restore(recs)  # a resumed run does not overwrite best.pt with a worse policy
    assert again.best_validation == recs[1]["validation"]
