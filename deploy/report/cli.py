"""`scenaug report STUDY --out DIR`: a study's figures, table and headline, from its tidy table.

STUDY is a study directory (``study.json`` + ``results.csv`` or ``results.parquet``,
written by ``scenaug study``) or a results table itself. The table is read
only through :func:`scenaug.deploy.study.results.read_table`. Into DIR go::

    fig5_paper8.png        S over env steps per paper8 task and their mean, 95% bootstrap CI over seeds
    suites.png             the late average per suite and per family, with CIs
    trajectories-<m>.png   method m's final policy on Env1-Env4 (a study directory with checkpoints)
    report.md              the headline, then per suite and method: final S, late average, success,
                           SPL, collision and timeout shares, each mean ± 95% CI half-width over seeds

The number to compare is the late average (the mean of the last 5
evaluations, :mod:`scenaug.deploy.report.data`), never a best checkpoint
chosen on reported tasks. The headline is A − B (``--compare A,B``; default
sac_saug − sac_sr) on the unseen suites: every episode off the training map
(``--train-map``, env1: not ``validation``, not ``env1-50``, not paper8's env1
tasks). For each seed, every unseen task's late average, pooled with equal
weight per task; then the difference of the methods' means with a
two-sample bootstrap CI (:mod:`scenaug.deploy.report.stats`)::

    scenaug report studies/small --out studies/small/report
    scenaug report studies/small/results.csv --out /tmp/r --compare sac_saug,sac_dr --no-trajectories
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from scenaug.common.errors import ScenaugError
from scenaug.common.maps.catalog import BUILTIN_MAPS, load_map
from scenaug.deploy.report.data import Table
from scenaug.deploy.report.figures import learning_curves, suite_summary, trajectories
from scenaug.deploy.report.stats import Comparison, compare, mean_ci
from scenaug.deploy.report.trajectories import STUDY_FILE, find_policies, policy_paths, read_study
from scenaug.deploy.study.results import read_table
from scenaug.common.wire.vocabulary import Outcome

DEFAULT_COMPARE = ("sac_saug", "sac_sr")
TABLE_FILES = ("results.csv", "results.parquet")


class Headline(NamedTuple):
    """The comparison on the unseen suites and what was pooled into it."""

    comparison: Comparison | None
    pooled: str
    """Which suites and how many tasks each (or why there is no headline)."""


def find_table(study: Path) -> Path:
    """The results table of a study directory, or the path itself if it is a file."""
    if study.is_file():
        return study
    if not study.is_dir():
        raise ScenaugError(f"{study}: no such study directory or results table")
    for name in TABLE_FILES:
        if (study / name).is_file():
            return study / name
    raise ScenaugError(f"{study}: a study directory needs {' or '.join(TABLE_FILES)}; found neither")


def headline(table: Table, a: str, b: str, train_map: str, seed: int = 0) -> Headline:
    """A − B on every task off ``train_map``: per seed, the mean of its tasks' late averages."""
    for m in (a, b):
        if m not in table.methods:
            return Headline(None, f"no headline: method {m} is not in the table (methods: {', '.join(table.methods)})")
    unseen = {s: table.unseen_tasks(s, train_map) for s in table.suites}
    per_seed: dict[str, list[dict[tuple[str, str], float]]] = {}
    for m in (a, b):
        per_seed[m] = []
        for s in table.seeds(m):
            tasks: dict[tuple[str, str], float] = {}
            for suite, names in unseen.items():
                late = table.late(m, s, suite) if names else None
                if late is not None:
                    tasks.update({(suite, t): v for t, v in late.tasks.items() if t in names})
            if tasks:
                per_seed[m].append(tasks)
    runs = per_seed[a] + per_seed[b]
    common = set.intersection(*(set(r) for r in runs)) if per_seed[a] and per_seed[b] else set()
    if not common:
        return Headline(None, f"no headline: {a} and {b} share no evaluated task off {train_map}")
    keys = sorted(common)
    values = {m: np.array([np.mean([r[k] for k in keys]) for r in per_seed[m]]) for m in (a, b)}
    counts: dict[str, int] = {}
    for suite, _task in keys:
        counts[suite] = counts.get(suite, 0) + 1
    pooled = ", ".join(f"{s} ({n} task{'s' if n != 1 else ''})" for s, n in sorted(counts.items()))
    left = {s: len(table.tasks(s)) - counts.get(s, 0) for s in table.suites}
    note = f"pooled {len(keys)} tasks off {train_map}, each weighted equally: {pooled}"
    if any(left.values()):
        out = ", ".join(f"{s} ({n} task{'s' if n != 1 else ''})" for s, n in left.items() if n)
        note += f"; left out (on {train_map}, or not evaluated for every seed of both): {out}"
    return Headline(compare(values[a], values[b], a, b, "unseen suites", seed), note)


def _cell(values: list[float], seed: int, fmt: str = "{:+.3f}") -> str:
    values = [v for v in values if np.isfinite(v)]  # an SPL that older records cannot give is NaN
    if not values:
        return "–"
    mean = float(np.mean(values))
    low, high = mean_ci(np.array(values), seed=seed)
    if not np.isfinite(low):  # a single seed: there is no interval over seeds to give
        return f"{fmt.format(mean)} (n=1, no CI)"
    return f"{fmt.format(mean)} ± {(float(high) - float(low)) / 2:.3f}"


def suite_markdown(table: Table, suite: str, seed: int = 0) -> str:
    """One suite's table: per method, each figure as mean over seeds ± 95% CI half-width."""
    lines = [
        f"### {suite} ({len(table.tasks(suite))} tasks)",
        "",
        "| method | seeds | evals | final S | late S (last 5) | success | SPL | collided | timeout |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for method in table.methods:
        lates = [x for s in table.seeds(method, suite) if (x := table.late(method, s, suite)) is not None]
        if not lates:
            continue
        evals = min(x.evaluations for x in lates)
        cells = [_cell([getattr(x, f) for x in lates], seed, "{:+.3f}" if f in ("final", "late") else "{:.3f}")
                 for f in ("final", "late", "success", "spl", Outcome.COLLIDED, Outcome.TIMEOUT)]  # fmt: skip
        lines.append(f"| {method} | {len(lates)} | {evals} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _welch_line(comp: Comparison) -> str:
    if not np.isfinite(comp.welch_low):
        return ("- Welch's t 95% interval of the same difference: none (it needs 2 or more seeds per method"
                " and some spread over seeds).")  # fmt: skip
    return (f"- Welch's t 95% interval of the same difference (a cross-check; the bootstrap over "
            f"{min(comp.n_a, comp.n_b)} seeds runs narrow): [{comp.welch_low:+.3f}, {comp.welch_high:+.3f}].")  # fmt: skip


def markdown(name: str, table: Table, head: Headline, figures: list[Path], notes: list[str], seed: int = 0) -> str:
    comp = head.comparison
    lines = [f"# Study report: {name}", ""]
    lines += [f"**{comp.sentence}**" if comp else f"**{head.pooled}**", ""]
    if comp:
        lines += [
            f"- {head.pooled}.",
            f"- IQM of the per-seed values: {comp.a} {comp.iqm_a:+.3f}, {comp.b} {comp.iqm_b:+.3f}; "
            f"probability that a seed of {comp.a} beats a seed of {comp.b}: {comp.p_improvement:.2f}.",
            _welch_line(comp),
            "- Seeds are the unit: a CI resamples seeds (BCa bootstrap, scipy.stats.bootstrap), never episodes;"
            " with 5 or fewer seeds such intervals cover the truth less often than their nominal 95%"
            " (about 87% at 5 seeds in a 100-draw simulation).",
            "",
        ]
    lines += [f"![{p.stem}]({p.name})" for p in figures] + [""]
    lines += [f"- {n}" for n in notes] + ([""] if notes else [])
    lines += [
        "## Per suite",
        "",
        "Each cell: mean over seeds ± 95% bootstrap CI half-width. *final S*: the last evaluation;"
        " *late S*: the mean of the last 5 evaluations (the number to compare); success, SPL and the"
        " collision and timeout shares are over the same last 5 evaluations; *evals*: the fewest"
        " evaluations any seed has; *n=1, no CI*: a single seed, which gives no interval.",
        "",
    ]
    for suite in table.suites:
        lines += [suite_markdown(table, suite, seed), ""]
    return "\n".join(lines)


def _trajectory_figures(study: Path, out: Path, all_seeds: bool) -> tuple[list[Path], list[str]]:
    if not (study / STUDY_FILE).is_file():
        return [], [f"trajectory figures skipped: {study} is not a study directory (no {STUDY_FILE})"]
    policies, missing = find_policies(study, all_seeds)
    notes = [f"trajectories: {line}" for line in missing]
    if not policies:
        return [], [f"trajectory figures skipped: no run in {study / STUDY_FILE} has a checkpoint"] + notes
    maps = [load_map(m) for m in BUILTIN_MAPS]
    figures = [trajectories(maps, paths, method, out / f"trajectories-{method}.png")
               for method, paths in sorted(policy_paths(policies).items())]  # fmt: skip
    return figures, notes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", type=Path, help="a study directory (study.json + results.csv) or a results table")
    parser.add_argument("--out", type=Path, required=True, help="directory for the PNGs and report.md")
    parser.add_argument("--compare", default=None, metavar="A,B",
                        help="the headline's methods, A − B (default sac_saug,sac_sr)")  # fmt: skip
    parser.add_argument("--train-map", default="env1", help="the training map: its episodes are not 'unseen'")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap resampling")
    parser.add_argument("--all-seeds", action="store_true", help="trajectories of every seed, overlaid (default: the lowest)")
    parser.add_argument("--no-trajectories", action="store_true", help="skip the trajectory figures (no evaluation)")


def parse_compare(text: str | None) -> tuple[str, str]:
    if text is None:
        return DEFAULT_COMPARE
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts) or parts[0] == parts[1]:
        raise ScenaugError(f"--compare {text!r}: expected two different method names, A,B")
    return parts[0], parts[1]


def run(args: argparse.Namespace) -> int:
    t0 = time.monotonic()
    a, b = parse_compare(args.compare)
    path = find_table(args.study)
    table = Table.of(read_table(path))
    if not table.groups:
        raise ScenaugError(f"{path}: the results table has no rows")
    if args.compare is not None and not {a, b} <= set(table.methods):
        raise ScenaugError(f"{path}: --compare {a},{b}: the table has methods {', '.join(table.methods)}")
    has_study = (args.study / STUDY_FILE).is_file()
    name = str(read_study(args.study).get("name", args.study.name)) if has_study else path.parent.name
    args.out.mkdir(parents=True, exist_ok=True)
    head = headline(table, a, b, args.train_map, args.seed)
    figures = [f for f in (learning_curves(table, args.out / "fig5_paper8.png", args.seed),) if f is not None]
    notes = [] if figures else ["Fig. 5 skipped: the table has no paper8 rows"]
    figures.append(suite_summary(table, args.out / "suites.png", args.seed))
    if args.no_trajectories:
        notes.append("trajectory figures skipped (--no-trajectories)")
    else:
        traj, traj_notes = _trajectory_figures(args.study, args.out, args.all_seeds)
        figures += traj
        notes += traj_notes
    report = args.out / "report.md"
    report.write_text(markdown(name, table, head, figures, notes, args.seed))
    print(head.comparison.sentence if head.comparison else head.pooled)
    for note in notes:
        print(note)
    print(f"wrote {report} and {len(figures)} figure(s) in {time.monotonic() - t0:.1f} s")
    return 0
