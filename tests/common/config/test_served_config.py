"""The served config's rules: every key's class, the join plan, and the served reply's checks."""

from __future__ import annotations

import pytest

from scenaug.common.config.sections import Config, load_config
from scenaug.common.errors import ConfigError
from scenaug.common.runs import FINGERPRINT_SECTIONS
from scenaug.common.config.served import (
    KEY_CLASSES,
    KeyClass,
    flat_values,
    host_defaults,
    key_class,
    plan_join,
    refusal_line,
    run_config_message,
    served_config,
)
from scenaug.common.wire.messages import RunConfig

LEARNER = load_config("sac_saug", ["env.reward=dense", "train.steps=3000", "runtime.listen=\"tcp/0.0.0.0:7447\""])


def test_every_config_key_is_classified_by_an_entry_not_by_the_fallback() -> None:
    """A new key must be given a class on purpose (the fallback, MATCH, only makes a forgotten one safe)."""
    unnamed = [k for k in flat_values(Config()) if k not in KEY_CLASSES and k.split(".")[0] + "." not in KEY_CLASSES]
    assert unnamed == []
    assert key_class("newsection.key") is KeyClass.MATCH


def test_the_fingerprinted_sections_and_acting_keys_must_match() -> None:
    for key in flat_values(Config()):
        if key.split(".")[0] in FINGERPRINT_SECTIONS:
            assert key_class(key) is KeyClass.MATCH, key
    for key in ("algorithm.name", "warmup.pid_gain_x", "warmup.pid_episodes", "ddpg.ou_sigma", "train.seed",
                "validation.tasks", "train.eval_interval", "runtime.lockstep"):  # fmt: skip
        assert key_class(key) is KeyClass.MATCH, key
    for key in ("sac.lr", "ddpg.critic_lr", "replay.capacity", "limiter.credit_batch", "train.steps", "name"):
        assert key_class(key) is KeyClass.LEARNER, key


def test_a_data_changing_difference_is_refused_and_named_with_both_values() -> None:
    plan = plan_join(LEARNER, load_config("sac_saug", ["warmup.pid_gain_x=2.0"]))
    assert not plan.accepted
    assert plan.texts("actor-3") == (
        'env.reward: "dense" (learner) vs "sparse" (actor-3)',
        "warmup.pid_gain_x: 1.0 (learner) vs 2.0 (actor-3)",
    )
    line = refusal_line("actor", "actor-3", "r1", plan.texts("actor-3"))
    assert "\n" not in line and line.startswith("actor actor-3 refused by the learner of run r1: ")
    assert 'env.reward: "dense" (learner) vs "sparse" (actor-3); warmup.pid_gain_x' in line


def test_per_process_keys_are_kept_and_recorded_learner_keys_are_the_learners() -> None:
    own = load_config("sac_saug", [
        "env.reward=dense", "augment.max_scale=2.5", "runtime.worlds_per_actor=3", "sac.lr=0.5",
        "runtime.connect=\"tcp/10.0.0.1:7447\"", "monitor.rerun=\"save\"",
    ])  # fmt: skip
    plan = plan_join(LEARNER, own)
    assert plan.accepted
    assert plan.overrides == {"augment.max_scale": 2.5, "runtime.worlds_per_actor": 3}  # host keys are not recorded
    assert set(plan.ignored) == {"sac.lr", "train.steps"}
    cfg = plan.effective()
    assert (cfg.augment.max_scale, cfg.runtime.worlds_per_actor) == (2.5, 3)
    assert (cfg.runtime.connect, cfg.monitor.rerun) == ("tcp/10.0.0.1:7447", "save")
    assert (cfg.sac.lr, cfg.train.steps, cfg.env.reward) == (LEARNER.sac.lr, 3000, "dense")
    assert cfg.runtime.listen == Config().runtime.listen  # the joiner's own, not the learner's endpoint


def test_the_effective_config_is_validated_whole() -> None:
    own = load_config("sac_saug", ["env.reward=dense", "runtime.transition_batch=64", "limiter.credit_batch=64"])
    learner = load_config("sac_saug", ["env.reward=dense", "limiter.credit_batch=32", "runtime.transition_batch=32"])
    plan = plan_join(learner, own)
    assert plan.accepted and plan.overrides == {"runtime.transition_batch": 64}
    with pytest.raises(ConfigError, match="this process's own keys: runtime.transition_batch: must be <= limiter"):
        plan.effective()


def test_a_process_without_config_starts_from_the_learners_without_its_host_keys() -> None:
    learner = load_config("sac_saug", ["env.reward=dense", "monitor.rerun=\"spawn\"", "runtime.zenoh_config=\"r.json5\""])
    base = host_defaults(learner)
    assert base["env.reward"] == "dense" and base["monitor.rerun"] == "off" and base["runtime.zenoh_config"] == ""


def test_the_served_reply_is_checked_against_its_fingerprint() -> None:
    msg = run_config_message(LEARNER)
    assert served_config(msg, "r1") == LEARNER
    forged = RunConfig(fingerprint=msg.fingerprint, values={**msg.values, "env.reward": "sparse"})
    with pytest.raises(ConfigError, match="^the config served for run r1: fingerprint '[0-9a-f]+' is not its config's"):
        served_config(forged, "r1")
    unknown = RunConfig(fingerprint=msg.fingerprint, values={**msg.values, "env.rewrd": "sparse"})
    with pytest.raises(ConfigError, match="^the config served for run r1: .*env.rewrd"):
        served_config(unknown, "r1")
    wrong_type = RunConfig(fingerprint=msg.fingerprint, values={**msg.values, "env.max_steps": "many"})
    with pytest.raises(ConfigError, match="^the config served for run r1: .*env.max_steps"):
        served_config(wrong_type, "r1")
