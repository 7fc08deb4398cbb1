"""The figures of `scenaug report` (matplotlib, files only).

Each figure is readable without the report's text: a title saying what is
shown and over how many seeds, axis labels with units, and a legend naming
the methods. What is drawn comes from :mod:`scenaug.deploy.report.data`::

    learning_curves(table, out / "fig5_paper8.png")     # Fig. 5: one panel per paper8 task + the mean
    suite_summary(table, out / "suites.png")            # late average per suite and per family, CIs
    trajectories(maps, paths, out / "traj-sac_sr.png")  # Fig. 7: each map with its tasks' paths

Colours are fixed per method (in the table's sorted method order), so a method
keeps its colour across figures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from scenaug.common.maps.spec import MapSpec
from scenaug.common.maps.eval_suites import PAPER8
from scenaug.common.wire.vocabulary import Outcome
from scenaug.deploy.report.data import Table
from scenaug.deploy.report.stats import BAND_RESAMPLES, mean_ci

OUTCOME_COLOURS = {Outcome.REACHED.value: "tab:green", Outcome.COLLIDED.value: "tab:red", Outcome.TIMEOUT.value: "tab:orange"}


class Path2D(NamedTuple):
    """One robot path to draw: its map, task, seed, outcome and positions (T + 1, 2) in metres."""

    map_name: str
    task: str
    seed: int
    outcome: str
    xy: np.ndarray


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # files only: no display needed, none opened
    import matplotlib.pyplot as plt

    return plt


def method_colours(methods: Sequence[str]) -> dict[str, Any]:
    plt = _pyplot()
    cmap = plt.get_cmap("tab10")
    return {m: cmap(i % 10) for i, m in enumerate(sorted(methods))}


def seeds_phrase(counts: dict[str, int]) -> str:
    """'5 seeds per method', or each method's count when they differ."""
    values = set(counts.values())
    if len(values) == 1:
        n = values.pop()
        return f"{n} seed{'s' if n != 1 else ''} per method"
    return "seeds: " + ", ".join(f"{m} {n}" for m, n in sorted(counts.items()))


def learning_curves(table: Table, path: Path, seed: int = 0) -> Path | None:
    """Fig. 5 (:func:`learning_figure`) saved to ``path``; None if the table has no paper8 rows."""
    fig = learning_figure(table, seed)
    return None if fig is None else _save(fig, path)


def learning_figure(table: Table, seed: int = 0) -> Any:
    """Fig. 5: S over env steps per paper8 task and their mean; one line per method (mean over
    seeds), shaded with the 95% bootstrap CI over seeds. A method whose seeds share a single
    evaluation point (one evaluation so far) is a marker there: a one-point line draws nothing.
    None if the table has no paper8 rows."""
    tasks = table.tasks(PAPER8)
    if not tasks:
        return None
    plt = _pyplot()
    panels: list[tuple[str, str | None]] = [(t, t) for t in tasks] + [("mean of the paper8 tasks", None)]
    cols = 3
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows + 1.0), sharex=True, squeeze=False)
    colours = method_colours(table.methods)
    counts = {m: len(table.seeds(m, PAPER8)) for m in table.methods if table.seeds(m, PAPER8)}
    for ax, (title, task) in zip(axes.flat, panels):
        for method in counts:
            grid, values, _seeds = table.curves(method, PAPER8, task)
            if not grid.size:  # the seeds' evaluations share no range (e.g. one each, at other steps)
                _seed_points(ax, table, method, task, colours[method])
                continue
            mean = values.mean(axis=0)
            low, high = mean_ci(values, seed=seed, n_resamples=BAND_RESAMPLES)
            if grid.size == 1:  # one point: a marker, with its CI as an error bar
                err = np.abs(np.stack([mean - low, high - mean])) if np.isfinite(low).all() else None
                ax.errorbar(grid, mean, yerr=err, color=colours[method], marker="o", ms=5, lw=1.1, capsize=3,
                            label=method)  # fmt: skip
                continue
            ax.plot(grid, mean, color=colours[method], lw=1.1, label=method)
            if np.isfinite(low).any():
                ax.fill_between(grid, low, high, color=colours[method], alpha=0.2, lw=0)
        ax.set_title(title, fontsize=10)
        ax.set_ylim(-1.05, 1.05)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("env steps")
    for ax in axes[:, 0]:
        ax.set_ylabel("score S (−1 … 1)")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), frameon=False)
    fig.suptitle(f"paper8 score S over training: mean and 95% bootstrap CI over seeds ({seeds_phrase(counts)})")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.1, top=0.92, hspace=0.3, wspace=0.2)
    return fig


def _seed_points(ax: Any, table: Table, method: str, task: str | None, colour: Any) -> None:
    """Each seed's own scores, as square markers: no mean can be formed where the seeds' evaluation
    ranges do not overlap, but the method is not left out of the figure."""
    label: str | None = f"{method} (per seed: no common range)"
    for s in table.seeds(method, PAPER8):
        x, y = table.eval_scores(method, s, PAPER8, task)
        if x.size:
            ax.plot(x, y, ls=":", lw=0.8, marker="s", ms=5, color=colour, label=label)
            label = None


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


class Dots(NamedTuple):
    """One row of the suite figure: a label and, per method, (mean, low, high, n seeds)."""

    label: str
    per_method: dict[str, tuple[float, float, float, int]]


def suite_rows(table: Table, seed: int = 0) -> tuple[list[Dots], list[Dots]]:
    """Per suite and per (suite, family): each method's late average over seeds with its CI."""
    by_suite: list[Dots] = []
    by_family: list[Dots] = []
    for suite in table.suites:
        by_suite.append(Dots(suite, _dots(table, suite, None, seed)))
        families = table.families(suite)
        if len(families) > 1:
            by_family.extend(Dots(f"{suite}: {f}", _dots(table, suite, f, seed)) for f in families)
    return by_suite, by_family


def _dots(table: Table, suite: str, family: str | None, seed: int) -> dict[str, tuple[float, float, float, int]]:
    out: dict[str, tuple[float, float, float, int]] = {}
    for method in table.methods:
        values = []
        for s in table.seeds(method, suite):
            late = table.late(method, s, suite, family=family)
            if late is not None:
                values.append(late.late)
        if values:
            low, high = mean_ci(np.array(values), seed=seed)
            out[method] = (float(np.mean(values)), float(low), float(high), len(values))
    return out


def suite_summary(table: Table, path: Path, seed: int = 0) -> Path:
    """Final performance (the late average, mean over seeds with its 95% CI) per suite and family."""
    plt = _pyplot()
    by_suite, by_family = suite_rows(table, seed)
    groups = [("per suite", by_suite)] + ([("per family", by_family)] if by_family else [])
    height = max(3.5, max(0.45 * len(rows) * max(1, len(table.methods)) ** 0.5 for _, rows in groups) + 2.0)
    fig, axes = plt.subplots(1, len(groups), figsize=(6.5 * len(groups), height), squeeze=False)
    colours = method_colours(table.methods)
    methods = table.methods
    for ax, (title, rows) in zip(axes[0], groups):
        for k, method in enumerate(methods):
            offset = (k - (len(methods) - 1) / 2) * 0.7 / max(1, len(methods))
            for i, row in enumerate(rows):
                if method not in row.per_method:
                    continue
                mean, low, high, _n = row.per_method[method]
                y = i + offset
                if np.isfinite(low):
                    ax.plot([low, high], [y, y], color=colours[method], lw=2, alpha=0.6)
                ax.plot([mean], [y], "o", color=colours[method], ms=5, label=method if i == 0 else None)
        ax.set_yticks(range(len(rows)), [r.label for r in rows])
        ax.invert_yaxis()
        ax.set_xlim(-1.05, 1.05)
        ax.axvline(0.0, color="grey", lw=0.6)
        ax.set_xlabel("late average of score S (mean of the last 5 evaluations; −1 … 1)")
        ax.set_title(title)
        ax.grid(axis="x", alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), frameon=False)
    counts = {m: max((row.per_method.get(m, (0, 0, 0, 0))[3] for row in by_suite), default=0) for m in methods}
    fig.suptitle(f"Final performance: mean over seeds and 95% bootstrap CI ({seeds_phrase(counts)})")
    fig.subplots_adjust(left=0.16, right=0.98, bottom=1.1 / height, top=1 - 0.8 / height, wspace=0.45)
    return _save(fig, path)


def trajectories(maps: Sequence[MapSpec], paths: Sequence[Path2D], method: str, path: Path) -> Path:
    """Fig. 7: one panel per map, its obstacles and walls, and every path coloured by outcome."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(maps), figsize=(4.0 * len(maps), 4.6), squeeze=False)
    seeds = sorted({p.seed for p in paths})
    alpha = 0.9 if len(seeds) == 1 else max(0.25, 1.5 / len(seeds))
    for ax, spec in zip(axes[0], maps):
        xmin, ymin, xmax, ymax = spec.bounds
        ax.add_patch(plt.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, lw=2, ec="black"))
        for poly in spec.obstacles:
            ax.add_patch(plt.Polygon(np.asarray(poly), closed=True, fc="0.6", ec="0.3"))
        for p in (p for p in paths if p.map_name == spec.name):
            ax.plot(p.xy[:, 0], p.xy[:, 1], color=OUTCOME_COLOURS.get(p.outcome, "tab:blue"), lw=1.3, alpha=alpha)
            ax.plot(*p.xy[0], "o", color="black", ms=4)
        for task in spec.tasks:  # label start and goal alike, so each path's task is plain
            label = task.name.split("/")[-1]
            ax.plot(*task.goal_xy, "*", color="tab:blue", ms=11)
            ax.annotate(label, task.goal_xy, textcoords="offset points", xytext=(5, 5), fontsize=7)
            ax.annotate(label, task.start_xy, textcoords="offset points", xytext=(5, -10), fontsize=7)
        ax.set_xlim(xmin - 0.2, xmax + 0.2)
        ax.set_ylim(ymin - 0.2, ymax + 0.2)
        ax.set_aspect("equal")
        ax.set_title(spec.name)
        ax.set_xlabel("x (m)")
    axes[0, 0].set_ylabel("y (m)")
    legend = [plt.Line2D([], [], color=c, lw=2, label=o) for o, c in OUTCOME_COLOURS.items()]
    legend += [plt.Line2D([], [], marker="o", ls="", color="black", label="start"),
               plt.Line2D([], [], marker="*", ls="", color="tab:blue", ms=10, label="goal")]  # fmt: skip
    fig.legend(handles=legend, loc="lower center", ncol=len(legend), frameon=False)
    who = f"seed {seeds[0]}" if len(seeds) == 1 else f"{len(seeds)} seeds overlaid"
    fig.suptitle(f"{method}: final policy on the paper8 tasks ({who}), paths coloured by outcome")
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.2, top=0.88, wspace=0.15)
    return _save(fig, path)
