"""Key expressions: building, parsing, id validation and wildcard intersection."""

from __future__ import annotations

import doctest

import pytest

from scenaug.common.wire import topics
from scenaug.common.errors import ConfigError
from scenaug.common.wire.topics import Topics, validate_id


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
    assert all(k.startswith("scenaug/r1/") for k in keys)
    assert t.all_transitions == "scenaug/r1/transitions/*" and t.everything == "scenaug/r1/**"
    assert t.all_alive("actor") == "scenaug/r1/alive/actor/*/*"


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


def test_config_keys_and_join_requests() -> None:
    t = Topics("r")
    assert (t.config, t.all_config_joins) == ("scenaug/r/config", "scenaug/r/config/join/*/*")
    assert t.parse_config_join(t.config_join("evaluator", "evaluator")) == ("evaluator", "evaluator")
    for bad in ["scenaug/r/config/join/*/*", "scenaug/r/config/join/actor/*", "scenaug/r/config/join/robot/a",
                "scenaug/r/config/join/actor", "scenaug/other/config/join/actor/a"]:  # fmt: skip
        with pytest.raises(ConfigError):
            t.parse_config_join(bad)
