"""A serial run's artefacts (config.toml, metrics.csv, eval.csv) and `scenaug plot`, through the real CLI."""

from __future__ import annotations

import csv
import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.config.sections import load_config
from scenaug.common.monitor.eval_csv import eval_csv_text
from scenaug.deploy.report.plot import (
    eval_curves, find_run, loss_curves, plot_run, read_eval_table, read_metrics, seed_bands, success_curves,
)  # fmt: skip

CLI = [sys.executable, "-m", "scenaug.deploy.cli"]
STEPS = 160
SETS = [
    "env.max_steps=20", "env.scale_max_steps_with_rho=false", "env.eval_max_steps=20", "warmup.pid_episodes=1",
    "replay.min_size=16", "sac.batch_size=16", "network.hidden_units=16", "train.eval_interval=40",
    "train.checkpoint_interval=40", "validation.tasks=2",
]  # fmt: skip
"""tests/deploy/train/test_train.py's tiny run, with a smaller validation suite."""


@pytest.fixture(scope="module")
def run_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    argv = ["train", "--run-dir", str(runs), "--run-id", "r", "--steps", str(STEPS)]
    subprocess.run([*CLI, *argv, *(a for s in SETS for a in ("--set", s))], check=True, capture_output=True, timeout=300)
    return runs / "r"


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_config_toml_is_the_resolved_config(run_root: Path) -> None:
    expected = load_config("sac_saug", [*SETS, f"train.run_dir={run_root.parent}", "train.run_id=r", f"train.steps={STEPS}"])
    assert load_config(run_root / "config.toml") == expected


@pytest.mark.slow
def test_eval_csv_has_one_row_per_eval_jsonl_record(run_root: Path) -> None:
    records = [json.loads(line) for line in (run_root / "eval.jsonl").read_text().splitlines()]
    rows = _csv(run_root / "eval.csv")
    assert [int(r["env_step"]) for r in rows] == [r["env_steps"] for r in records] == [40, 80, 120, 160]
    for row, rec in zip(rows, records):
        assert int(row["learner_step"]) == rec["updates"]
        assert float(row["evaluator/score/mean"]) == rec["mean"]
        assert float(row["evaluator/validation/mean"]) == rec["validation"]
        assert {k: float(row[f"evaluator/score/{k}"]) for k in rec["scores"]} == rec["scores"]


@pytest.mark.slow
def test_metrics_csv_holds_the_scalars_under_their_rerun_names(run_root: Path) -> None:
    rows = _csv(run_root / "metrics.csv")
    names = {(r["role"], r["id"], r["name"]) for r in rows}
    for role, name in [("learner", "learner/loss/q1"), ("learner", "learner/alpha"), ("actor", "actor/episode/return"),
                       ("actor", "actor/episode/success_rate"), ("evaluator", "evaluator/score/env1/task1")]:  # fmt: skip
        assert (role, "trainer", name) in names
    means = [float(r["value"]) for r in rows if r["name"] == "evaluator/score/mean"]
    records = [json.loads(line) for line in (run_root / "eval.jsonl").read_text().splitlines()]
    assert means == [r["mean"] for r in records]  # flushed on exit: nothing lost
    assert all(r["env_step"] for r in rows if r["role"] == "actor")


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR", path
    width, height = struct.unpack(">II", head[16:24])
    return width, height


@pytest.mark.slow
def test_plot_writes_the_curves_of_the_run(run_root: Path) -> None:
    out = subprocess.run([*CLI, "plot", str(run_root)], check=True, capture_output=True, text=True, timeout=120).stdout
    written = [Path(line) for line in out.splitlines() if line.endswith(".png")]
    assert [p.name for p in written] == ["eval_score.png", "success_rate.png", "losses.png"]
    for path in written:
        assert path.parent == run_root / "plots"
        width, height = _png_size(path)
        assert width >= 600 and height >= 400 and path.stat().st_size > 10_000
    curves = {c.label: c for c in eval_curves(read_eval_table(run_root))}
    rows = _csv(run_root / "eval.csv")
    for column in ("evaluator/score/mean", "evaluator/validation/mean", "evaluator/score/env4/task2"):
        np.testing.assert_array_equal(curves[column].x, [float(r["env_step"]) for r in rows])
        np.testing.assert_array_equal(curves[column].y, [float(r[column]) for r in rows])
    series = read_metrics(run_root)
    assert [c.label for c in loss_curves(series)] == ["learner/loss/policy", "learner/loss/q1", "learner/loss/q2", "learner/loss/v"]
    (success,) = success_curves(series)
    assert success.label == "actor/episode/success_rate (trainer)" and len(success.x) > 3


@pytest.mark.slow
def test_plot_of_a_missing_run_is_one_line_error(tmp_path: Path) -> None:
    proc = subprocess.run([*CLI, "plot", "nope", "--run-dir", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0, proc.stderr
    assert "run 'nope'" in proc.stderr


def test_learner_rows_take_their_env_step_from_learner_inserted() -> None:
    """The learner's own rows carry no env step: loss curves map its updates through learner/inserted."""
    nan = float("nan")
    series = {
        ("learner", "learner", "learner/inserted"): [(0.0, nan, 100.0), (10.0, nan, 300.0)],
        ("learner", "learner", "learner/loss/q1"): [(5.0, nan, 0.5), (10.0, nan, 0.25)],
        ("actor", "actor-0", "actor/success_rate"): [(1.0, 50.0, 0.0), (2.0, 90.0, 0.5)],
    }
    (loss,) = loss_curves(series)
    np.testing.assert_array_equal(loss.x, [200.0, 300.0])
    np.testing.assert_array_equal(loss.y, [0.5, 0.25])
    (success,) = success_curves(series)
    assert success.label == "actor/success_rate (actor-0)" and success.x.tolist() == [50.0, 90.0]


def _records(n_tasks: int, steps: tuple[int, ...] = (40, 80, 120)) -> list[dict[str, object]]:
    tasks = [f"lab/task{j + 1}" for j in range(n_tasks)]
    return [{"env_steps": e, "updates": e // 2, "mean": 0.1 * k, "validation": 0.05 * k,
             "scores": {t: 0.1 * k - 0.01 * j for j, t in enumerate(tasks)}} for k, e in enumerate(steps)]  # fmt: skip


@pytest.mark.slow
def test_the_eval_legend_shows_every_task_of_a_20_task_map_inside_the_saved_figure(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 23: a legend inside the axes ran off the figure after 5 to 13 of 20 tasks. Each figure
    is checked as it is saved: its legend's entries, and that the legend lies within the saved area."""
    from matplotlib.figure import Figure
    from matplotlib.transforms import Bbox

    root = tmp_path / "own-map"
    root.mkdir()
    (root / "eval.csv").write_text(eval_csv_text(_records(20)))
    seen: list[tuple[int, Bbox, list[Bbox], Bbox]] = []
    real_savefig = Figure.savefig

    def savefig(fig: Figure, path: object, **kw: object) -> None:
        real_savefig(fig, path, **kw)
        fig.canvas.draw()  # lay the texts out again at the figure's own dpi, then measure
        renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
        legend = fig.axes[0].get_legend()
        if legend is None:
            return
        saved = fig.get_tightbbox(renderer).transformed(fig.dpi_scale_trans) if kw.get("bbox_inches") == "tight" else fig.bbox
        texts = [t.get_window_extent(renderer) for t in legend.get_texts()]
        seen.append((len(texts), legend.get_window_extent(renderer), texts, saved))

    monkeypatch.setattr(Figure, "savefig", savefig)
    written = plot_run(root, root / "plots")
    assert [p.name for p in written] == ["eval_score.png"]
    (entries, box, texts, saved) = seen[0]
    assert entries == 20 + 2  # every task, the test mean and the validation mean
    for b in [box, *texts]:
        assert saved.x0 - 1 <= b.x0 and b.x1 <= saved.x1 + 1 and saved.y0 - 1 <= b.y0 and b.y1 <= saved.y1 + 1, (b, saved)


@pytest.fixture(scope="module")
def multiseed_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A `scenaug train --seeds 2` run of the tiny config: members.json and seed-0/, seed-1/."""
    runs = tmp_path_factory.mktemp("runs")
    argv = ["train", "--run-dir", str(runs), "--run-id", "m", "--steps", "80", "--seeds", "2"]
    subprocess.run([*CLI, *argv, *(a for s in SETS for a in ("--set", s))], check=True, capture_output=True, timeout=300)
    return runs / "m"


@pytest.mark.slow
def test_plot_of_a_multiseed_root_draws_each_member_and_their_mean(multiseed_root: Path) -> None:
    # Issue 23: `scenaug plot` refused a `train --seeds K` root (it holds seed-<s>/, no tables of its own).
    proc = subprocess.run([*CLI, "plot", str(multiseed_root)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    written = [Path(line) for line in proc.stdout.splitlines() if line.endswith(".png")]
    plots = multiseed_root / "plots"
    assert plots / "eval_score.png" in written
    for seed in (0, 1):
        assert {plots / f"seed-{seed}" / n for n in ("eval_score.png", "success_rate.png")} <= set(written)
    for path in written:
        width, height = _png_size(path)
        assert width >= 600 and height >= 400
    # what the across-seeds figure draws: each member's eval.csv, and their mean
    tables = {s: read_eval_table(multiseed_root / f"seed-{s}") for s in (0, 1)}
    test_band, validation_band = seed_bands(tables)
    assert (test_band.label, validation_band.label) == ("evaluator/score/mean", "evaluator/validation/mean")
    assert test_band.x.tolist() == [40.0, 80.0]
    for s in (0, 1):
        np.testing.assert_array_equal(test_band.per_seed[s], tables[s]["evaluator/score/mean"])
    np.testing.assert_allclose(test_band.mean, (tables[0]["evaluator/score/mean"] + tables[1]["evaluator/score/mean"]) / 2)
    assert find_run("m", str(multiseed_root.parent)) == multiseed_root  # by run id too
