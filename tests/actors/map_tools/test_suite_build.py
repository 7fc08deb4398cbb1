"""The suite builder: shipped files are its seeded output, and the validation file is the trainers' suite."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from scenaug.actors.map_tools.suite_build import SHIPPED, build_map_suite, build_shipped
from scenaug.actors.evaluation.validation import validation_tasks
from scenaug.common.config.sections import EnvConfig, ValidationConfig
from scenaug.common.maps.suite_pairs import near_pair
from scenaug.common.maps.eval_suites import load_suite, suites_dir


@pytest.mark.slow
def test_rebuilding_every_shipped_suite_gives_the_same_bytes(tmp_path: Path) -> None:
    build_shipped(tmp_path)
    for name in SHIPPED:
        assert (tmp_path / f"{name}.json").read_bytes() == (suites_dir() / f"{name}.json").read_bytes(), name


def test_the_validation_file_is_the_trainers_validation_suite() -> None:
    trainers = validation_tasks(EnvConfig(), ValidationConfig())
    stored = load_suite("validation").tasks()
    assert [(m, t.name, t.start_xy, t.goal_xy) for m, t in stored] == [(m, t.name, t.start_xy, t.goal_xy) for m, t in trainers]
    for (_, a), (_, b) in zip(stored, trainers):
        assert math.isclose(a.start_yaw, b.start_yaw, abs_tol=1e-9)


def test_env1_pairs_are_disjoint_from_the_validation_pairs() -> None:
    validation = [t for _, t in load_suite("validation").tasks()]
    for ep in load_suite("env1-50").episodes:
        assert not any(near_pair(ep.task, v, 0.5) for v in validation), ep.task.name


def test_a_user_suite_is_deterministic_per_seed(tmp_path: Path) -> None:
    a = build_map_suite("env3", "mine", 8, 5, tmp_path / "a.json")
    b = build_map_suite("env3", "mine", 8, 5, tmp_path / "b.json")
    c = build_map_suite("env3", "mine", 8, 6, tmp_path / "c.json")
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    assert a.episodes == b.episodes and a.episodes != c.episodes


def test_unknown_suite_to_build_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no builder for suite 'generated-100'"):
        build_shipped(tmp_path, ["generated-100"])
