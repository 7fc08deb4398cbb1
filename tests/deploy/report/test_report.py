"""`scenaug report`: the headline on tables with and without an effect, the Markdown table by
hand, the figures as real images, the trajectories of a real policy, and one-line errors."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from report_tables import synthetic_rows
from scenaug.common.lifecycle import Status
from scenaug.common.maps.catalog import eval_tasks
from scenaug.deploy.cli import main
from scenaug.deploy.report.cli import headline
from scenaug.deploy.report.data import Table
from scenaug.deploy.report.trajectories import find_policies, policy_paths
from scenaug.deploy.study.results import ResultRow, read_table, write_table

POLICY = Path(__file__).resolve().parents[1] / "data" / "env3_sac_sr.pt"


def _table(tmp_path: Path, levels: dict[str, float], table_seed: int = 0, **kw: float) -> Path:
    path = tmp_path / f"results-{table_seed}.csv"
    write_table(path, synthetic_rows(levels, range(5), table_seed=table_seed, **kw))  # type: ignore[arg-type]
    return path


@pytest.mark.slow
def test_a_known_effect_is_covered_and_the_headline_says_the_ci_excludes_zero(tmp_path: Path) -> None:
    out = tmp_path / "out"
    path = _table(tmp_path, {"sac_saug": 0.5, "sac_sr": 0.2})
    assert main(["report", str(path), "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "over 5 seeds each: sac_saug is ahead (CI excludes 0)" in text
    # what was pooled: paper8's 6 tasks off env1, env2-50 and generated-100; never validation or env1-50
    h = headline(Table.of(read_table(path)), "sac_saug", "sac_sr", "env1")
    assert h.pooled.startswith("pooled 16 tasks off env1, each weighted equally: env2-50 (4 tasks), generated-100 (6 tasks), paper8 (6 tasks)")
    assert "env1-50 (4 tasks), paper8 (2 tasks), validation (3 tasks)" in h.pooled


@pytest.mark.slow
def test_the_table_headline_covers_the_true_effect_in_most_studies(tmp_path: Path) -> None:
    # One study's 95% interval may miss (with 5 seeds about 1 in 8 do); over 20 studies most cover.
    covered = []
    for table_seed in range(20):
        table = Table.of(read_table(_table(tmp_path, {"sac_saug": 0.5, "sac_sr": 0.2}, table_seed)))
        c = headline(table, "sac_saug", "sac_sr", "env1", seed=table_seed).comparison
        assert c is not None and c.excludes_zero
        covered.append(c.low <= 0.3 <= c.high)
    assert np.mean(covered) >= 0.75


@pytest.mark.slow
def test_no_effect_says_no_detectable_difference(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _table(tmp_path, {"sac_saug": 0.3, "sac_sr": 0.3})
    assert main(["report", str(path), "--out", str(tmp_path / "out"), "--no-trajectories"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("sac_saug − sac_sr on unseen suites: ")
    assert first.endswith("over 5 seeds each: no detectable difference (CI includes 0)")


def _row(method: str, seed: int, steps: int, task: str, score: float, outcome: str) -> ResultRow:
    ok = outcome == "reached"
    return ResultRow("tiny", method, seed, steps, 1.0, "paper8", task.split("/")[0], task, score, ok, outcome,
                     0.5 if ok else 0.0, 10.0)  # fmt: skip


@pytest.mark.slow
def test_markdown_late_average_and_shares_equal_a_hand_computation(tmp_path: Path) -> None:
    # 1 method, 2 seeds, 2 tasks, 6 evaluations; the late window is evaluations 2..6.
    scores = {0: [[-1, -1], [0.2, -1], [0.4, 0.2], [0.6, -1], [0.4, 0.4], [0.8, 0.6]],
              1: [[-1, -1], [-1, -1], [0.2, 0.2], [0.4, -1], [-1, 0.6], [0.6, 0.8]]}  # fmt: skip
    rows = []
    for seed, evals in scores.items():
        for e, pair in enumerate(evals):
            for task, s in zip(("env2/task1", "env3/task1"), pair):
                outcome = "reached" if s > -1 else ("timeout" if task == "env2/task1" else "collided")
                rows.append(_row("sac_sr", seed, 1000 * (e + 1), task, s, outcome))
    path = write_table(tmp_path / "tiny.csv", rows)
    assert main(["report", str(path), "--out", str(tmp_path / "out")]) == 0
    line = next(x for x in (tmp_path / "out" / "report.md").read_text().splitlines() if x.startswith("| sac_sr |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    # seed 0: eval means (-0.4, 0.3, -0.2, 0.4, 0.7) -> late 0.16, final 0.7
    # seed 1: eval means (-1, 0.2, -0.3, -0.2, 0.7)  -> late -0.12, final 0.7
    assert cells[:3] == ["sac_sr", "2", "6"]
    assert cells[3].startswith("+0.700")  # final
    assert cells[4].startswith(f"{(0.16 - 0.12) / 2:+.3f}")  # late
    # late window (evaluations 2..6), 10 episodes per seed; -1 on env2/task1 is a timeout, on env3/task1 a collision
    # seed 0: env3 at -1 in evals 2 and 4             -> success 8/10, collided 2/10, timeout 0
    # seed 1: env2 at -1 in evals 2 and 5, env3 in 2, 4 -> success 6/10, collided 2/10, timeout 2/10
    assert cells[5].startswith(f"{(0.8 + 0.6) / 2:.3f} ± ")
    assert cells[6].startswith(f"{(0.8 + 0.6) / 2 * 0.5:.3f} ± ")  # SPL 0.5 on every success
    assert cells[7].startswith(f"{(0.2 + 0.2) / 2:.3f}")
    assert cells[8].startswith(f"{(0.0 + 0.2) / 2:.3f} ± ")


def test_curves_align_seeds_on_their_common_range_with_the_latest_evaluation(tmp_path: Path) -> None:
    rows = [_row("m", 0, t, "env2/task1", s, "reached") for t, s in ((1000, 0.1), (3000, 0.3), (5000, 0.5))]
    rows += [_row("m", 1, t, "env2/task1", s, "reached") for t, s in ((2000, 0.2), (4000, 0.4), (6000, 0.6))]
    grid, values, seeds = Table.of(read_table(write_table(tmp_path / "t.csv", rows))).curves("m", "paper8")
    assert seeds == [0, 1]
    assert grid.tolist() == [2000, 3000, 4000, 5000]  # inside [max first, min last]
    assert values.tolist() == [[0.1, 0.3, 0.3, 0.5], [0.2, 0.2, 0.4, 0.4]]


def _valid_png(path: Path, min_size: tuple[int, int]) -> None:
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.size[0] >= min_size[0] and im.size[1] >= min_size[1]
        px = np.asarray(im.convert("L"), dtype=np.float64)
    assert np.mean(px < 200) > 0.01  # lines, text and markers, not a blank page


@pytest.mark.slow
def test_figures_are_written_and_are_real_images(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["report", str(_table(tmp_path, {"sac_saug": 0.5, "sac_sr": 0.2})), "--out", str(out)]) == 0
    _valid_png(out / "fig5_paper8.png", (1000, 800))
    _valid_png(out / "suites.png", (800, 300))
    text = (out / "report.md").read_text()
    assert "![fig5_paper8](fig5_paper8.png)" in text and "![suites](suites.png)" in text


def _study(tmp_path: Path, with_checkpoints: bool) -> Path:
    root = tmp_path / "study"
    runs = []
    for method in ("sac_saug", "sac_sr"):
        for seed in (0, 1):
            run = root / "runs" / method / f"seed-{seed}"
            run.mkdir(parents=True)
            if with_checkpoints and seed == 0:
                shutil.copy(POLICY, run / "checkpoint.pt")
            runs.append({"method": method, "seed": seed, "dir": str(run.relative_to(root))})
    (root / "study.json").write_text(json.dumps({"name": "tiny", "runs": runs}))
    write_table(root / "results.csv", synthetic_rows({"sac_saug": 0.5, "sac_sr": 0.2}, (0, 1), evals=3))
    return root


@pytest.mark.slow
def test_trajectories_of_each_methods_final_policy_are_drawn(tmp_path: Path) -> None:
    root = _study(tmp_path, with_checkpoints=True)
    policies, missing = find_policies(root)
    assert [(p.method, p.seed) for p in policies] == [("sac_saug", 0), ("sac_sr", 0)] and not missing
    paths = policy_paths(policies[:1])["sac_saug"]
    tasks = eval_tasks()
    assert [(p.map_name, p.task) for p in paths] == [(m, t.name) for m, t in tasks]
    for p, (_m, task) in zip(paths, tasks):
        assert np.allclose(p.xy[0], task.start_xy) and p.xy.shape[0] >= 2
    assert main(["report", str(root), "--out", str(root / "report")]) == 0
    for method in ("sac_saug", "sac_sr"):
        _valid_png(root / "report" / f"trajectories-{method}.png", (1000, 300))
    _policies, missing = find_policies(root, all_seeds=True)
    assert missing == [f"{m} seed 1: no checkpoint.pt or snapshot in {root}/runs/{m}/seed-1" for m in ("sac_saug", "sac_sr")]


@pytest.mark.slow
def test_missing_checkpoints_skip_the_trajectories_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = _study(tmp_path, with_checkpoints=False)
    assert main(["report", str(root), "--out", str(root / "report")]) == 0
    out = capsys.readouterr().out
    assert f"trajectory figures skipped: no run in {root / 'study.json'} has a checkpoint" in out
    assert not list((root / "report").glob("trajectories-*.png"))
    shutil.copy(POLICY, root / "runs" / "sac_sr" / "seed-1" / "checkpoint.pt")  # only a higher seed has one
    policies, missing = find_policies(root)
    assert [(p.method, p.seed) for p in policies] == [("sac_sr", 1)]
    assert missing == [f"sac_saug: no seed has a checkpoint.pt or snapshot (looked in {root}/runs/sac_saug)"]


def test_a_table_missing_a_column_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    full = _table(tmp_path, {"sac_sr": 0.2})
    with full.open(newline="") as f:
        rows = [r[:-2] + r[-1:] for r in csv.reader(f)]  # drop the spl column
    bad = tmp_path / "bad.csv"
    with bad.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    assert main(["report", str(bad), "--out", str(tmp_path / "out")]) == int(Status.USER_ERROR)
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert err.startswith(f"scenaug report: error: {bad}: missing column(s) spl")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--compare", "sac_saug"], "--compare 'sac_saug': expected two different method names, A,B"),
        (["--compare", "sac_saug,sac_dr"], "--compare sac_saug,sac_dr: the table has methods sac_saug, sac_sr"),
    ],
)
def test_bad_compare_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str) -> None:
    path = _table(tmp_path, {"sac_saug": 0.5, "sac_sr": 0.2})
    assert main(["report", str(path), "--out", str(tmp_path / "out"), *args]) == int(Status.USER_ERROR)
    assert message in capsys.readouterr().err


def _colour_pixels(monkeypatch: pytest.MonkeyPatch, colour: tuple[float, ...]) -> list[int]:
    """Patch Figure.savefig to count, in each axes of every figure saved, the pixels of ``colour``
    (the figure drawn for real at its own dpi, as it is saved); returns the list it fills."""
    from matplotlib.figure import Figure

    counts: list[int] = []
    real_savefig = Figure.savefig
    target = np.array(colour[:3]) * 255

    def savefig(fig: Figure, *args: object, **kw: object) -> None:
        real_savefig(fig, *args, **kw)
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].astype(np.float64)  # type: ignore[attr-defined]
        height = image.shape[0]
        for ax in fig.axes:
            if not ax.get_visible():
                continue
            b = ax.get_window_extent()
            crop = image[int(height - b.y1) : int(height - b.y0), int(b.x0) : int(b.x1)]
            counts.append(int((np.abs(crop - target).max(axis=2) < 30).sum()))

    monkeypatch.setattr(Figure, "savefig", savefig)
    return counts


@pytest.mark.slow
def test_fig5_draws_a_method_with_a_single_evaluation(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Issue 23: a method evaluated once was a one-point line, which draws nothing, in every panel.
    from scenaug.deploy.report.figures import learning_curves, method_colours

    rows = [_row("sac_sr", s, t, "env2/task1", 0.1 * k, "reached") for s in (0, 1) for k, t in enumerate((1000, 2000, 3000))]
    rows += [_row("sac_saug", s, 1000, "env2/task1", 0.5, "reached") for s in (0, 1)]  # one evaluation so far
    table = Table.of(read_table(write_table(tmp_path / "t.csv", rows)))
    counts = _colour_pixels(monkeypatch, method_colours(table.methods)["sac_saug"])
    assert learning_curves(table, tmp_path / "fig5.png") is not None
    assert len(counts) == 2  # the task's panel and the mean's
    assert all(n >= 20 for n in counts), counts  # sac_saug's marker is in each panel


@pytest.mark.slow
def test_report_on_degenerate_seeds_warns_nothing_and_says_where_there_is_no_interval(tmp_path: Path) -> None:
    # Issue 23: `scenaug report` leaked scipy's raw RuntimeWarning ("catastrophic cancellation")
    # when every seed of a method scored the same (here: sac_sr failed everything, S = -1).
    rows = synthetic_rows({"sac_saug": 0.4}, (0, 1), evals=3)
    rows += synthetic_rows({"sac_sr": -1.0}, (0, 1), evals=3, seed_sd=0.0, task_sd=0.0)
    rows += synthetic_rows({"sac_dr": 0.1}, (0,), evals=3)  # a single seed: no interval over seeds
    path = write_table(tmp_path / "degenerate.csv", rows)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m", "scenaug.deploy.cli", "report", str(path),
                           "--out", str(out), "--no-trajectories"], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "Warning" not in proc.stderr, proc.stderr
    text = (out / "report.md").read_text()
    assert "sac_saug − sac_sr on unseen suites: +1.4" in text and "over 2 seeds each" in text
    line = next(x for x in text.splitlines() if x.startswith("| sac_dr | 1 |"))
    assert "(n=1, no CI)" in line


@pytest.mark.slow
def test_fig5_draws_a_method_whose_seeds_share_no_evaluation_step(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # seed 0 evaluated at 1000 only, seed 1 at 2000 only: no common range, no mean; still drawn, per seed
    from scenaug.deploy.report.figures import learning_curves, method_colours

    rows = [_row("sac_sr", s, t, "env2/task1", 0.1 * k, "reached") for s in (0, 1) for k, t in enumerate((1000, 2000, 3000))]
    rows += [_row("sac_saug", s, 1000 * (s + 1), "env2/task1", 0.5, "reached") for s in (0, 1)]
    table = Table.of(read_table(write_table(tmp_path / "t.csv", rows)))
    counts = _colour_pixels(monkeypatch, method_colours(table.methods)["sac_saug"])
    assert learning_curves(table, tmp_path / "fig5.png") is not None
    assert len(counts) == 2 and all(n >= 20 for n in counts), counts
