"""`scenaug study`: methods × seeds at one budget, packed into processes, resumable, one table.

    scenaug study --methods sac_sr,sac_saug --seeds 5 --steps 1000000 --out studies/sr-vs-saug
    scenaug study --preset small                   # deploy/study/presets/small.toml, into studies/small
    scenaug study --preset small                   # again, after Ctrl-C or a crash: goes on where it was

What it does, in order (deploy/study/plan.py, deploy/study/runner.py, deploy/study/collect.py):

1. plan: every method (a preset or a TOML file, plus its ``--set`` overrides and the
   study's) × seeds S … S+K−1 at ``--steps``; pack each delayed-SAC method's seeds into
   ``scenaug train --seeds K`` processes (``--pack``), others one process per seed;
2. write ``<out>/study.json`` (or check that the one there has the same plan:
   one line and exit 2 if not, unless ``--force``);
3. run at most ``--jobs`` processes at once; skip finished groups, resume unfinished
   ones from their checkpoints, start the rest; one progress line;
4. score each member's snapshots (every ``--suite-interval`` env steps) on the broad
   ``--suites``, once (cached beside the snapshot), and write ``<out>/results.csv``.

Layout::

    studies/<name>/
        study.json                 the plan, and every (method, seed) with its run directory
        results.csv                one row per evaluated episode (deploy/study/results.py)
        logs/<group>.log           each process's output
        runs/<method>-s<a>-<b>/    a packed group (runs/<method>-s<a> for one seed): the
                                   multi-seed layout, seed-<s>/ per member (deploy/train/members.py)
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from scenaug.common.config.sections import load_config
from scenaug.common.errors import ConfigError
from scenaug.common.lifecycle import install_stop_handlers
from scenaug.deploy.train.members import check_stackable
from scenaug.deploy.study.plan import (
    MethodSpec, RunGroup, StudyPlan, check_same_plan, pack, read_study, runs_json, write_study,
)  # fmt: skip
from scenaug.deploy.study.runner import StudyRunner, method_specs


DEFAULT_SUITES = "env1-50,env2-50,env3-50,env4-50,generated-100"
STUDY_PRESETS = ("paper", "small", "ablations")


def preset_data(name: str) -> dict[str, Any]:
    """A study preset (``deploy/study/presets/<name>.toml``) or a TOML file of the same form."""
    if name in STUDY_PRESETS:
        path = Path(str(resources.files("scenaug.deploy.study") / "presets" / f"{name}.toml"))
    else:
        path = Path(name)
    if not path.is_file():
        raise ConfigError(f"--preset {name!r}: no such study preset or file; presets: {', '.join(STUDY_PRESETS)}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"study preset {path}: invalid TOML: {exc}") from exc
    if not isinstance(data.get("methods"), dict) or not data["methods"]:
        raise ConfigError(f"study preset {path}: needs a [methods.<name>] table per method")
    return data


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--methods", default=None, help="comma-separated presets (or TOML files): sac_sr,sac_saug")
    parser.add_argument("--preset", default=None, help=f"study preset ({', '.join(STUDY_PRESETS)}) or its TOML file")
    parser.add_argument("--seeds", type=int, default=None, metavar="K", help="seeds per method (preset's, else 3)")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="first seed (default 0): seeds S..S+K-1")
    parser.add_argument("--steps", type=int, default=None, help="env steps per run (preset's, else 100000)")
    parser.add_argument("--out", type=Path, default=None, help="study directory (default studies/<preset>)")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
        help="override for every run (repeatable; after each method's own)",
    )  # fmt: skip
    parser.add_argument("--jobs", type=int, default=None, help="processes at once (default: the usable cores)")
    parser.add_argument("--pack", type=int, default=None, metavar="K", help="seeds per multi-seed process (default all)")
    parser.add_argument("--force", action="store_true", help="replace the plan of an existing study in --out")
    parser.add_argument(
        "--suite-interval", type=int, default=20_000, metavar="STEPS",
        help="keep a policy snapshot every STEPS env steps for the broad suites (train.snapshot_interval; 0 = off)",
    )  # fmt: skip
    parser.add_argument("--suites", default=DEFAULT_SUITES, help=f"broad suites for the snapshots (default {DEFAULT_SUITES}; '' = none)")  # fmt: skip


def _methods(args: argparse.Namespace, preset: dict[str, Any] | None) -> dict[str, MethodSpec]:
    if args.methods:
        items = [m.strip() for m in str(args.methods).split(",") if m.strip()]
        specs = {Path(m).stem: MethodSpec(m) for m in items}
    elif preset is not None:
        specs = method_specs(preset["methods"])
    else:
        raise ConfigError("no methods: give --methods a,b,... or --preset NAME")
    return {m: MethodSpec(s.config, (*s.overrides, *args.overrides)) for m, s in specs.items()}


def build_plan(args: argparse.Namespace) -> StudyPlan:
    preset = preset_data(args.preset) if args.preset else None
    p = preset or {}
    count = args.seeds if args.seeds is not None else int(p.get("seeds", 3))
    if count < 1:
        raise ConfigError(f"--seeds {count}: must be >= 1")
    steps = args.steps if args.steps is not None else int(p.get("steps", 100_000))
    out = args.out or Path("studies") / (Path(args.preset).stem if args.preset else "study")
    preset_name = Path(args.preset).stem if args.preset else None
    return StudyPlan.make(out.name, preset_name, steps, [args.seed + k for k in range(count)], _methods(args, preset))


def stackable(plan: StudyPlan) -> dict[str, bool]:
    """Which methods the multi-seed trainer takes; every method's config is loaded (and so checked) here."""
    out = {}
    for method, spec in plan.methods.items():
        cfg = load_config(spec.config, list(spec.overrides))
        try:
            check_stackable(cfg)
            out[method] = True
        except ConfigError:
            out[method] = False
    return out


def prepare(args: argparse.Namespace, out: Path, plan: StudyPlan, groups: list[RunGroup]) -> dict[str, Any]:
    """Check ``out`` against the plan (or replace it with ``--force``); write study.json; return it."""
    suites = [s.strip() for s in str(args.suites).split(",") if s.strip()] if args.suite_interval > 0 else []
    extra = {"suites": suites, "suite_interval": args.suite_interval}
    saved = read_study(out)
    if saved is not None and not args.force:
        check_same_plan(out, saved, plan)
        if saved.get("runs") != runs_json(groups):
            raise ConfigError(f"{out} holds a study packed otherwise (--pack or --seed); use the same, or --force")
    if saved is not None and args.force:
        _restart_changed(out, saved, plan, groups)
    write_study(out, plan, groups, extra)
    study = read_study(out)
    assert study is not None
    return study


def _restart_changed(out: Path, saved: dict[str, Any], plan: StudyPlan, groups: list[RunGroup]) -> None:
    """``--force``: the runs of a method whose config or overrides changed start over."""
    old = saved.get("methods") or {}
    for g in groups:
        if g.method in old and old[g.method] != plan.methods[g.method].as_json() and (out / g.dir).exists():
            print(f"--force: {g.method} changed; {out / g.dir} starts over", flush=True)
            shutil.rmtree(out / g.dir)


def run(args: argparse.Namespace) -> int:
    plan = build_plan(args)
    out = Path(args.out or Path("studies") / plan.name)
    jobs = args.jobs if args.jobs is not None else len(os.sched_getaffinity(0))
    if jobs < 1:
        raise ConfigError(f"--jobs {jobs}: must be >= 1")
    if args.suite_interval < 0:
        raise ConfigError(f"--suite-interval {args.suite_interval}: must be >= 0")
    groups = pack(plan, stackable(plan), args.pack)
    study = prepare(args, out, plan, groups)
    stop = install_stop_handlers()
    print(f"scenaug study {plan.name}: {len(plan.methods)} methods x {len(plan.seeds)} seeds x {plan.steps} steps "
          f"in {len(groups)} processes, {jobs} at once; {out}", flush=True)  # fmt: skip
    extra = [f"train.snapshot_interval={args.suite_interval}"]
    runner = StudyRunner(out, study, plan, groups, jobs, extra, str(args.log_level), sys.stdout)
    return int(runner.run(stop))
