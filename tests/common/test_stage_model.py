"""The stage model (common/stages.py) and the stage Control announces."""

from __future__ import annotations

import pytest

from scenaug.common.config.sections import PRESETS, load_config
from scenaug.common.runs import config_fingerprint
from scenaug.common.seeding import derive_seed
from scenaug.common.stages import Stage, Stages, stage_seed
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import Control, MessageError, Reason


def test_one_stage_for_every_preset_but_sac_pret() -> None:
    for name in PRESETS:
        stages = Stages.from_config(load_config(name))
        if name == "sac_pret":
            assert [(s.index, s.name, s.map, s.start_step) for s in stages] == [
                (0, "pretrain", "env4", 0), (1, "main", "env1", 200_000),
            ]  # fmt: skip
            assert stages.staged and stages.keep_replay
        else:
            assert list(stages) == [Stage(0, "main", load_config(name).env.map, 0)], name
            assert not stages.staged


@pytest.mark.parametrize("steps", [1, 30, 200_000])
def test_the_step_at_the_boundary_is_the_first_of_stage_two(steps: int) -> None:
    stages = Stages.from_config(load_config("sac_pret", [f"pretrain.steps={steps}"]))
    assert stages.at(0).index == 0 and stages.at(steps - 1).index == 0
    assert stages.at(steps).index == 1 and stages.at(10 * steps).index == 1
    assert stages.at(steps).map == "env1"


def test_bad_indices_and_steps_are_refused() -> None:
    stages = Stages.from_config(load_config("sac_pret"))
    with pytest.raises(IndexError, match=r"stage 2: this config has stages 0\.\.1"):
        stages[2]
    with pytest.raises(ValueError, match="env_steps must be >= 0"):
        stages.at(-1)


def test_keep_replay_is_read_from_the_config() -> None:
    assert not Stages.from_config(load_config("sac_pret", ["pretrain.keep_replay=false"])).keep_replay


def test_a_stage_changes_only_the_map_of_the_env_config() -> None:
    cfg = load_config("sac_pret", ["env.max_steps=77"])
    pre = Stages.from_config(cfg)[0].env_config(cfg.env)
    assert pre.map == "env4" and pre.max_steps == 77 and pre.reward == cfg.env.reward
    assert Stages.from_config(cfg)[1].env_config(cfg.env) is cfg.env


def test_stage_seeds_are_distinct_per_stage_and_stable() -> None:
    first, second = Stages.from_config(load_config("sac_pret"))
    assert stage_seed(3, first, "actor", "a0") == derive_seed(3, "actor", "a0")  # one-stage runs unchanged
    assert stage_seed(3, second, "actor", "a0") == stage_seed(3, second, "actor", "a0")
    assert len({stage_seed(3, s, "actor", a) for s in (first, second) for a in ("a0", "a1")}) == 4


def test_pretrain_is_part_of_the_fingerprint() -> None:
    """Control names a stage by index, so both sides must have the same stages."""
    base = config_fingerprint(load_config("sac_pret"))
    assert config_fingerprint(load_config("sac_pret", ["pretrain.steps=10"])) != base
    assert config_fingerprint(load_config("sac_pret", ['pretrain.map="env2"'])) != base


def _control(**extra: object) -> Control:
    fields: dict[str, object] = dict(
        learner_generation="g", learner_session="s", policy_version=-1, warmup=True, stop=False, final=False,
        config_fingerprint="f",
    )
    return Control(**{**fields, **extra})  # type: ignore[arg-type]


def test_control_carries_the_stage_and_validates_it() -> None:
    codec = Codec(obs_dim=34, act_dim=2)
    assert codec.decode(codec.encode(_control(stage=1)), Control).stage == 1
    assert _control().stage == 0
    for bad, reason in ((-1, Reason.VALUE), (256, Reason.VALUE), ("1", Reason.FIELD), (True, Reason.FIELD)):
        with pytest.raises(MessageError, match="stage") as err:
            _control(stage=bad)
        assert err.value.reason == reason
