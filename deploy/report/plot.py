"""`scenaug plot RUN`: PNG learning curves of a run, for papers and issues.

Rerun stays the live view; these are static files drawn from the run's tables
(``eval.csv``, ``metrics.csv``, see :mod:`scenaug.common.monitor.eval_csv` and
:mod:`scenaug.common.monitor.metrics_csv`), all over env steps::

    runs/<run>/plots/eval_score.png     test S per task (thin), their mean, the validation mean
    runs/<run>/plots/success_rate.png   training success rate per actor (the serial trainer: "trainer")
    runs/<run>/plots/losses.png         one panel per learner/loss/* metric

A multi-seed run (``scenaug train --seeds K``: ``members.json`` and one
``seed-<s>/`` per member, :mod:`scenaug.deploy.train.members`) gets each member's
figures in ``plots/seed-<s>/`` and, across members::

    runs/<run>/plots/eval_score.png     each member's test mean (thin), their mean over seeds
                                        with its 95% bootstrap CI (shaded), the same for validation

A figure whose data the run lacks (e.g. no evaluation yet) is skipped with a
line saying so. Each curve keeps its metric's name as its label. What is drawn
is computed apart from the drawing (:func:`eval_curves`, :func:`success_curves`,
:func:`loss_curves`), so tests compare it with the tables.

    scenaug plot 20260101-120000-ab12            # a run id under --run-dir (default runs)
    scenaug plot runs/20260101-120000-ab12 --out figs
"""

from __future__ import annotations

import argparse
import csv
import io
import math
from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from scenaug.common.errors import ScenaugError
from scenaug.common.monitor.eval_csv import EVAL_CSV_FILE, SCORE, TEST_MEAN, VALIDATION_MEAN, eval_csv_text
from scenaug.common.monitor.metrics_csv import METRICS_FILE
from scenaug.deploy.train.members import MEMBERS_FILE, member_dir_name
from scenaug.learner.selection import read_eval_log
from scenaug.common.wire.vocabulary import Role

SUCCESS_RATES = ("actor/episode/success_rate", "actor/success_rate")
"""The first that a run's metrics.csv holds is plotted: the trainer logs episodes itself, a
distributed run has the actors' windowed rate from their stats."""
LOSS_PREFIX = "learner/loss/"
INSERTED = "learner/inserted"
"""The learner's transitions taken in: the env-step axis of its own rows, which carry none."""


class Curve(NamedTuple):
    """One line of a figure: ``y`` over env steps ``x``, labelled with its metric's name."""

    label: str
    x: np.ndarray
    y: np.ndarray


class PlotError(ScenaugError):
    """The run cannot be plotted (no such run, or nothing in it to draw)."""


# ---- the run's tables -------------------------------------------------------------------------------
def _has_tables(root: Path) -> bool:
    return root.is_dir() and any((root / f).is_file() for f in (EVAL_CSV_FILE, "eval.jsonl", METRICS_FILE))


def members_of(root: Path) -> list[tuple[int, Path]]:
    """(seed, directory) of a multi-seed run's members that have tables, in seed order; [] for a single run."""
    if not root.is_dir() or (_has_tables(root) and not (root / MEMBERS_FILE).is_file()):
        return []  # a single run (one that happens to hold a seed-<s>/ folder is still one)
    found = []
    for member in root.iterdir():
        tail = member.name.rpartition("-")[2]
        if tail.isdigit() and member.name == member_dir_name(int(tail)) and _has_tables(member):
            found.append((int(tail), member))
    return sorted(found)


def find_run(run: str, run_dir: str = "runs") -> Path:
    """``RUN`` as a run directory (a single run, or a multi-seed root), or as a run id under ``run_dir``."""
    for candidate in (Path(run), Path(run_dir) / run):
        if _has_tables(candidate) or (candidate.is_dir() and members_of(candidate)):
            return candidate
    raise PlotError(
        f"run {run!r}: no run directory with eval.csv, eval.jsonl or metrics.csv, nor a multi-seed run"
        f" with seed-<s>/ members (looked in . and {run_dir}/)"
    )


def read_eval_table(root: Path) -> dict[str, np.ndarray]:
    """eval.csv by column (NaN where empty); built from eval.jsonl for runs older than eval.csv."""
    path = root / EVAL_CSV_FILE
    text = path.read_text() if path.is_file() else eval_csv_text(read_eval_log(root / "eval.jsonl"))
    rows = list(csv.DictReader(io.StringIO(text)))
    columns = list(rows[0]) if rows else []
    return {c: np.array([float(r[c]) if r[c] else math.nan for r in rows]) for c in columns}


Series = dict[tuple[str, str, str], list[tuple[float, float, float]]]
"""metrics.csv rows by (role, id, name): (learner_step, env_step, value), NaN where empty."""


def read_metrics(root: Path) -> Series:
    path = root / METRICS_FILE
    series: Series = defaultdict(list)
    if not path.is_file():
        return series
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            steps = [float(row[k]) if row[k] else math.nan for k in ("learner_step", "env_step")]
            series[(row["role"], row["id"], row["name"])].append((steps[0], steps[1], float(row["value"])))
    return series


def _env_axis(series: Series, key: tuple[str, str, str]) -> Curve:
    """One series over env steps; rows without one (the learner's) get it from learner/inserted at their learner step."""
    data = np.array(series[key], dtype=np.float64).reshape(-1, 3)
    x = data[:, 1].copy()
    missing = np.isnan(x)
    inserted = np.array(series.get((key[0], key[1], INSERTED), []), dtype=np.float64).reshape(-1, 3)
    if missing.any() and len(inserted):
        x[missing] = np.interp(data[missing, 0], inserted[:, 0], inserted[:, 2])
    keep = ~np.isnan(x)
    return Curve(key[2], x[keep], data[keep, 2])


# ---- what is drawn ------------------------------------------------------------------------------------
def eval_curves(table: Mapping[str, np.ndarray]) -> list[Curve]:
    """Every task's test S, then the test mean, then the validation mean, over env steps."""
    if not table or not len(table["env_step"]):
        return []
    x = table["env_step"]
    tasks = [c for c in table if c.startswith(SCORE) and c != TEST_MEAN]
    return [Curve(c, x, table[c]) for c in [*tasks, TEST_MEAN, VALIDATION_MEAN] if c in table]


def success_curves(series: Series) -> list[Curve]:
    """The training success rate of each actor (the first name of :data:`SUCCESS_RATES` the run has)."""
    for name in SUCCESS_RATES:
        keys = sorted(k for k in series if k[2] == name)
        if keys:
            return [_env_axis(series, k)._replace(label=f"{name} ({k[1]})") for k in keys]
    return []


def loss_curves(series: Series) -> list[Curve]:
    """Every ``learner/loss/*`` metric of the learner (or the serial trainer) over env steps."""
    keys = sorted(k for k in series if k[0] == Role.LEARNER and k[2].startswith(LOSS_PREFIX))
    return [_env_axis(series, k) for k in keys]


class Band(NamedTuple):
    """Members' curves of one metric on their common env steps: per seed, mean and its 95% CI."""

    label: str
    x: np.ndarray
    per_seed: dict[int, np.ndarray]
    mean: np.ndarray
    low: np.ndarray
    """NaN with a single member (no interval over seeds)."""
    high: np.ndarray


def seed_bands(tables: Mapping[int, Mapping[str, np.ndarray]]) -> list[Band]:
    """The test and validation means across members: each seed's curve, their mean and its 95%
    bootstrap CI over seeds (the report's interval, :func:`scenaug.deploy.report.stats.mean_ci`)
    at the env steps every member has evaluated (lockstep members share them)."""
    from scenaug.deploy.report.stats import BAND_RESAMPLES, mean_ci

    present = {s: t for s, t in tables.items() if t and len(t["env_step"])}
    if not present:
        return []
    common = sorted(set.intersection(*(set(t["env_step"].tolist()) for t in present.values())))
    if not common:
        return []
    x = np.array(common, dtype=np.float64)
    bands = []
    for column in (TEST_MEAN, VALIDATION_MEAN):
        if not all(column in t for t in present.values()):
            continue
        per_seed = {s: t[column][np.searchsorted(t["env_step"], x)] for s, t in sorted(present.items())}
        values = np.stack(list(per_seed.values()))
        low, high = mean_ci(values, n_resamples=BAND_RESAMPLES)
        bands.append(Band(column, x, per_seed, values.mean(axis=0), low, high))
    return bands


# ---- drawing ---------------------------------------------------------------------------------------------
def _figure(curves: list[Curve], title: str, ylabel: str, path: Path, *, panels: bool = False) -> Path:
    import matplotlib

    matplotlib.use("Agg")  # files only: no display needed, none opened
    import matplotlib.pyplot as plt

    rows = len(curves) if panels else 1
    fig, axes = plt.subplots(rows, 1, figsize=(7.0, 2.2 * rows + 1.6 if panels else 4.5), sharex=True, squeeze=False)
    for i, curve in enumerate(curves):
        ax = axes[i if panels else 0][0]
        style = _style(curve.label)
        ax.plot(curve.x, curve.y, label=curve.label, **style)
        ax.set_ylabel(curve.label if panels else ylabel)
        ax.grid(alpha=0.3)
    if not panels:
        _legend_outside(axes[0][0])
    axes[-1][0].set_xlabel("env steps")
    fig.suptitle(title)
    return _save(fig, path)


def _legend_outside(ax: Any) -> Any:
    """The legend beside the axes, in as many columns as keep it about as tall as the axes, so
    that it covers no curve and shows every entry however many tasks the suite has (an imported
    map has 20). The figure is saved with ``bbox_inches="tight"``, which grows it to hold the legend."""
    ncol = max(1, math.ceil(len(ax.get_legend_handles_labels()[1]) / 16))
    return ax.legend(fontsize="x-small", ncol=ncol, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                     borderaxespad=0.0, frameon=False)  # fmt: skip


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def _band_figure(bands: list[Band], title: str, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.5))
    colours = {TEST_MEAN: "tab:blue", VALIDATION_MEAN: "tab:orange"}
    for band in bands:
        colour = colours.get(band.label, "black")
        for seed, y in band.per_seed.items():  # past 5 seeds, the thin lines go unnamed
            ax.plot(band.x, y, color=colour, lw=0.8, alpha=0.45, marker=".",
                    label=f"{band.label} (seed {seed})" if len(band.per_seed) <= 5 else None)  # fmt: skip
        name = f"{band.label}: mean over {len(band.per_seed)} seed{'s' if len(band.per_seed) != 1 else ''}"
        ax.plot(band.x, band.mean, color=colour, lw=2.4, marker="o" if band.x.size == 1 else None, label=name)
        if np.isfinite(band.low).all():
            ax.fill_between(band.x, band.low, band.high, color=colour, alpha=0.2, lw=0, label=f"{band.label}: 95% CI")
    ax.set_ylim(-1.05, 1.05)
    ax.set_ylabel("S (−1 … 1)")
    ax.set_xlabel("env steps")
    ax.grid(alpha=0.3)
    _legend_outside(ax)
    fig.suptitle(title)
    return _save(fig, path)


def _style(label: str) -> dict[str, object]:
    """Means stand out over the per-task lines."""
    if label == TEST_MEAN:
        return {"color": "black", "linewidth": 2.4}
    if label == VALIDATION_MEAN:
        return {"color": "black", "linewidth": 2.0, "linestyle": "--"}
    return {"linewidth": 1.0, "alpha": 0.8, "marker": "."}


def plot_run(root: Path, out: Path) -> list[Path]:
    """Draw every figure the run has data for into ``out``; return the files written."""
    out.mkdir(parents=True, exist_ok=True)
    series = read_metrics(root)
    figures = [
        ("eval_score", eval_curves(read_eval_table(root)), "evaluation score S (test tasks, validation)", "S", False),
        ("success_rate", success_curves(series), "training success rate", "success rate", False),
        ("losses", loss_curves(series), "learner losses", "loss", True),
    ]
    written: list[Path] = []
    for name, curves, title, ylabel, panels in figures:
        if curves:
            written.append(_figure(curves, f"{root.name}: {title}", ylabel, out / f"{name}.png", panels=panels))
        else:
            print(f"{name}.png: skipped, the run has no data for it yet")
    if not written:
        raise PlotError(f"run {root}: nothing to plot yet (no evaluations, no metrics)")
    return written


def plot_multiseed(root: Path, members: list[tuple[int, Path]], out: Path) -> list[Path]:
    """Each member's figures in ``out/seed-<s>/`` (:func:`plot_run`), then the members' test and
    validation means in one figure; return the files written."""
    written: list[Path] = []
    tables: dict[int, dict[str, np.ndarray]] = {}
    for seed, member in members:
        print(f"{member.name}:")
        try:
            written += plot_run(member, out / member.name)
        except PlotError as exc:
            print(f"{member.name}: skipped: {exc}")
        tables[seed] = read_eval_table(member)
    bands = seed_bands(tables)
    if bands:
        out.mkdir(parents=True, exist_ok=True)
        title = f"{root.name}: evaluation score S over {len(members)} seeds (mean, 95% bootstrap CI)"
        written.append(_band_figure(bands, title, out / "eval_score.png"))
    else:
        print("eval_score.png: skipped, the members share no evaluation yet")
    if not written:
        raise PlotError(f"run {root}: nothing to plot yet in its {len(members)} members (no evaluations, no metrics)")
    return written


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", metavar="RUN", help="a run directory, or a run id under --run-dir")
    parser.add_argument("--run-dir", default="runs", help="where runs live (default runs)")
    parser.add_argument("--out", default=None, help="where to write the PNGs (default RUN/plots)")


def run(args: argparse.Namespace) -> int:
    root = find_run(args.run, args.run_dir)
    out = Path(args.out) if args.out else root / "plots"
    members = members_of(root)
    for path in plot_multiseed(root, members, out) if members else plot_run(root, out):
        print(path)
    return 0
