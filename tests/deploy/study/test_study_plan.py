"""`scenaug study`'s pure parts: packing, resume decisions, plan mismatch, the table's history rule.

No process runs here (tests/deploy/study/test_study.py runs real ones).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from scenaug.common.errors import ConfigError
from scenaug.deploy.study.cli import add_arguments, build_plan, prepare, stackable
from scenaug.deploy.study.plan import (
    Action, GroupFacts, MemberFacts, MethodSpec, RunGroup, StudyPlan, decide, group_facts, pack, plan_differences,
)  # fmt: skip
from scenaug.deploy.study.collect import history


def plan_of(seeds: list[int], *methods: str, steps: int = 3000) -> StudyPlan:
    return StudyPlan.make("s", None, steps, seeds, {m: MethodSpec(m) for m in methods})


def test_stackable_methods_are_packed_by_pack_size_and_ddpg_gets_one_process_per_seed() -> None:
    plan = plan_of([3, 4, 5, 6, 7], "sac_sr", "ddpg_sg")
    groups = pack(plan, stackable(plan), pack_size=2)
    assert [(g.method, g.seeds, g.stacked) for g in groups] == [
        ("sac_sr", (3, 4), True), ("sac_sr", (5, 6), True), ("sac_sr", (7,), False),
        *[("ddpg_sg", (s,), False) for s in (3, 4, 5, 6, 7)],
    ]  # fmt: skip
    by_default = pack(plan, stackable(plan))
    assert [g.seeds for g in by_default if g.method == "sac_sr"] == [(3, 4, 5, 6, 7)]
    # Every (method, seed) has exactly one member directory, inside its group's.
    dirs = [g.member_dir(s) for g in groups for s in g.seeds]
    assert len(set(dirs)) == len(dirs) == 10
    assert RunGroup("sac_sr", (3, 4), True).member_dir(4) == "runs/sac_sr-s3-4/seed-4"
    assert RunGroup("sac_sr", (7,), False).member_dir(7) == "runs/sac_sr-s7"


@pytest.mark.parametrize(
    ("checkpoint", "members", "expected"),
    [
        (True, [(3000, True), (3000, True)], Action.DONE),
        (True, [(3008, True), (3004, True)], Action.DONE),  # W worlds overshoot the budget
        (True, [(3000, True), (2000, False)], Action.RESUME),
        (True, [(3000, False), (3000, False)], Action.RESUME),  # killed before the summary
        (True, [(None, False)], Action.RESUME),
        (False, [(None, False), (None, False)], Action.START),
        (False, [(1000, False)], Action.START),  # evaluated, never checkpointed: starts over
    ],
)
def test_resume_decision(checkpoint: bool, members: list[tuple[int | None, bool]], expected: Action) -> None:
    facts = GroupFacts(checkpoint, tuple(MemberFacts(s, summary) for s, summary in members))
    assert decide(facts, 3000) is expected


def test_group_facts_read_the_last_complete_record_and_the_files(tmp_path: Path) -> None:
    group = RunGroup("sac_sr", (0, 1), stacked=True)
    root = tmp_path / group.dir
    for seed, lines in ((0, ['{"env_steps": 1000}', '{"env_steps": 2000}', '{"env_st']), (1, [])):
        (root / f"seed-{seed}").mkdir(parents=True)
        (root / f"seed-{seed}" / "eval.jsonl").write_text("\n".join(lines))
    (root / "seed-0" / "summary.json").write_text("{}")
    (root / "checkpoint.pt").write_bytes(b"x")
    facts = group_facts(tmp_path, group)
    assert facts == GroupFacts(True, (MemberFacts(2000, True), MemberFacts(None, False)))
    assert decide(facts, 2000) is Action.RESUME


def args_of(tmp_path: Path, *argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(["--out", str(tmp_path / "st"), "--suites", "", *argv])


def test_a_study_with_another_plan_is_refused_in_one_line_unless_forced(tmp_path: Path) -> None:
    base = ["--methods", "sac_sr,sac_saug", "--seeds", "2", "--steps", "3000"]
    args = args_of(tmp_path, *base)
    plan = build_plan(args)
    groups = pack(plan, stackable(plan))
    prepare(args, tmp_path / "st", plan, groups)
    saved = json.loads((tmp_path / "st" / "study.json").read_text())
    assert saved["runs"] == [
        {"method": m, "seed": s, "dir": f"runs/{m}-s0-1/seed-{s}"} for m in ("sac_sr", "sac_saug") for s in (0, 1)
    ]
    prepare(args, tmp_path / "st", plan, groups)  # the same plan: accepted
    for change in (["--steps", "4000"], ["--seeds", "3"], ["--set", "augment.max_scale=2.0"]):
        other = args_of(tmp_path, *base, *change)
        other_plan = build_plan(other)
        with pytest.raises(ConfigError, match="different plan") as err:
            prepare(other, tmp_path / "st", other_plan, pack(other_plan, stackable(other_plan)))
        assert "\n" not in str(err.value)
    repacked = args_of(tmp_path, *base, "--pack", "1")
    with pytest.raises(ConfigError, match="packed otherwise"):
        prepare(repacked, tmp_path / "st", plan, pack(plan, stackable(plan), 1))
    forced = args_of(tmp_path, *base, "--steps", "4000", "--force")
    forced_plan = build_plan(forced)
    prepare(forced, tmp_path / "st", forced_plan, pack(forced_plan, stackable(forced_plan)))
    assert json.loads((tmp_path / "st" / "study.json").read_text())["steps"] == 4000


def test_plan_differences_name_what_changed() -> None:
    saved = plan_of([0, 1], "sac_sr", "sac_saug").as_json()
    assert plan_differences(saved, plan_of([0, 1], "sac_sr", "sac_saug")) == []
    assert plan_differences(saved, plan_of([0, 1], "sac_sr")) == ["methods sac_sr,sac_saug -> sac_sr"]
    changed = StudyPlan.make("s", None, 3000, [0, 1], {"sac_sr": MethodSpec("sac_sr", ("a.b=1",)),
                                                      "sac_saug": MethodSpec("sac_saug")})  # fmt: skip
    assert [d.split(" ")[0] for d in plan_differences(saved, changed)] == ["sac_sr"]


def test_bad_plans_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no methods"):
        build_plan(args_of(tmp_path))
    with pytest.raises(ConfigError, match="--seeds 0"):
        build_plan(args_of(tmp_path, "--methods", "sac_sr", "--seeds", "0"))
    with pytest.raises(ConfigError, match="no such study preset"):
        build_plan(args_of(tmp_path, "--preset", "nope"))
    with pytest.raises(ConfigError, match="--pack 0"):
        pack(plan_of([0], "sac_sr"), {"sac_sr": True}, 0)
    bad = build_plan(args_of(tmp_path, "--methods", "sac_sr", "--set", "augment.no_such_key=1"))
    with pytest.raises(ConfigError, match="no_such_key"):
        stackable(bad)


@pytest.mark.parametrize("preset", ["paper", "small", "ablations"])
def test_every_study_preset_plans(tmp_path: Path, preset: str) -> None:
    plan = build_plan(args_of(tmp_path, "--preset", preset))
    groups = pack(plan, stackable(plan))
    expected = {"paper": (7, 5, 1_000_000), "small": (2, 3, 100_000), "ablations": (8, 3, 100_000)}[preset]
    assert (len(plan.methods), len(plan.seeds), plan.steps) == expected
    assert sum(len(g.seeds) for g in groups) == expected[0] * expected[1]
    if preset == "paper":  # DDPG_SG: one serial process per seed, the 6 SAC methods one process each
        assert len(groups) == 6 + 5


def test_history_keeps_what_the_resumed_run_says() -> None:
    # Evaluated at 1000..4000, checkpointed at 2000, crashed; the resume re-evaluates 3000, 4000, 5000.
    records = [{"env_steps": s, "mean": 0.0} for s in (1000, 2000, 3000, 4000)]
    records += [{"env_steps": s, "mean": 1.0} for s in (3000, 4000, 5000)]
    kept = history(records)
    assert [(r["env_steps"], r["mean"]) for r in kept] == [(1000, 0.0), (2000, 0.0), (3000, 1.0), (4000, 1.0),
                                                          (5000, 1.0)]  # fmt: skip
    # While the resume is under way, the lost branch's later records are gone too.
    assert [r["env_steps"] for r in history(records[:5])] == [1000, 2000, 3000]
