"""Key expressions: building, parsing, id validation and wildcard intersection."""

from __future__ import annotations

import doctest

import pytest

from scenaug.common.wire import topics
from scenaug.common.errors import ConfigError
from scenaug.common.wire.topics import Topics, intersects, validate_id


def test_doctests() -> None:
    assert doctest.testmod(topics).failed == 0


def test_every_key_is_under_the_run() -> None:
    t = Topics("r1")
    keys = [t.transitions("a"), t.policy, t.policy_latest, t.control, t.stats("learner", "l"),
            t.eval, t.alive("evaluator", "e", "t1")]  # fmt: skip
    assert keys == [
        "scenaug/r1/transitions/a", "scenaug/r1/policy", "scenaug/r1/policy/latest",
        "scenaug/r1/control", "scenaug/r1/stats/learner/l", "scenaug/r1/eval",
        "scenaug/r1/alive/evaluator/e/t1",
    ]  # fmt: skip
    assert all(intersects(t.everything, k) for k in keys)
    assert intersects(t.all_transitions, t.transitions("a"))
    assert not intersects(t.all_transitions, t.policy)
    assert intersects(t.all_alive("actor"), t.alive("actor", "x", "t"))
    assert not intersects(t.all_alive("actor"), t.alive("learner", "x", "t"))


@pytest.mark.parametrize("bad", ["", "a*", "a/b", "$x", "a#", "what?", "a b", "tab\t", "@admin", "x" * 129])
def test_invalid_ids_are_refused_with_a_clear_error(bad: str) -> None:
    with pytest.raises(ConfigError, match="actor id|run id|must be"):
        validate_id(bad, "actor id")
    with pytest.raises(ConfigError):
        Topics(bad)


def test_unknown_role_is_refused() -> None:
    with pytest.raises(ConfigError, match="role 'robot'"):
        Topics("r").alive("robot", "x", "t")


def test_parsing() -> None:
    t = Topics("r")
    assert t.actor_from_transitions_key("scenaug/r/transitions/a-7") == "a-7"
    assert t.parse_alive("scenaug/r/alive/actor/lab:7/9f2c") == ("actor", "lab:7", "9f2c")
    assert t.parse_stats("scenaug/r/stats/learner/l") == ("learner", "l")
    assert t.sender("scenaug/r/transitions/a-7") == "transitions/a-7"
    for bad in ["scenaug/other/transitions/a", "scenaug/r/transitions/a/b", "scenaug/r/policy"]:
        with pytest.raises(ConfigError, match="not a transitions key"):
            t.actor_from_transitions_key(bad)


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        ("a/b", "a/b", True), ("a/*", "a/b", True), ("a/*", "a/b/c", False),
        ("a/**", "a", True), ("a/**", "a/b/c", True), ("**", "x/y", True),
        ("a/*/c", "a/**", True), ("a/b", "a/c", False), ("a/**/d", "a/b/c/d", True),
        ("a/**/d", "a/b/c", False),
    ],
)  # fmt: skip
def test_intersects(a: str, b: str, expected: bool) -> None:
    assert intersects(a, b) is expected and intersects(b, a) is expected
