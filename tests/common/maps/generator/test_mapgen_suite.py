"""The generated-100 suite: rebuilt from the shipped worlds byte for byte (optimal
lengths recomputed by the planner), 20 episodes per family, one per world."""

from __future__ import annotations

import collections
import math
from pathlib import Path

import pytest

from scenaug.common.maps.generator.worlds import FAMILIES, WORLDS_PER_FAMILY, shipped, world_name
from scenaug.common.maps.generator.held_out import SUITE_NAME, build_generated_suite
from scenaug.common.maps.catalog import load_map

from scenaug.common.maps import eval_suites as suites


@pytest.mark.slow  # the planner on all 100 worlds: about 10 s of CPU
def test_generated_100_rebuilds_byte_for_byte(tmp_path: Path) -> None:
    out = tmp_path / f"{SUITE_NAME}.json"
    rebuilt = build_generated_suite(out)
    assert out.read_text() == (suites.suites_dir() / f"{SUITE_NAME}.json").read_text()
    assert len(rebuilt.episodes) == len(FAMILIES) * WORLDS_PER_FAMILY


@pytest.mark.slow
def test_generated_100_holds_each_shipped_world_once_with_its_task() -> None:
    suite = suites.load_suite(SUITE_NAME)
    assert collections.Counter(ep.family for ep in suite.episodes) == {f: WORLDS_PER_FAMILY for f in FAMILIES}
    for ep, (family, seed) in zip(suite.episodes, shipped(), strict=True):
        spec = load_map(f"generated/{world_name(family, seed)}.json")
        assert Path(ep.map_name).name == f"{spec.name}.json" and ep.family == family
        (task,) = spec.tasks
        assert (ep.task.start_xy, ep.task.goal_xy) == (task.start_xy, task.goal_xy)
        assert ep.task.start_yaw == pytest.approx(task.start_yaw, abs=1e-9)
        assert ep.optimal_length_m >= math.dist(task.start_xy, task.goal_xy) - 1e-5


@pytest.mark.slow
def test_stored_optimal_lengths_match_the_planner_on_one_world_per_family() -> None:
    suite = suites.load_suite(SUITE_NAME)
    for family in FAMILIES:
        for ep in [e for e in suite.episodes if e.family == family][:1]:
            spec = load_map(ep.map_name)
            assert suites.optimal_length(spec, ep.task) == pytest.approx(ep.optimal_length_m, abs=1e-5), ep.task.name
