"""Config loading and validation (common/config/sections.py): errors name the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from scenaug.common.config.sections import PRESETS, Config, load_config, preset_path, to_dict
from scenaug.common.errors import ConfigError


@pytest.mark.parametrize("name", PRESETS)
def test_each_preset_loads(name: str) -> None:
    cfg = load_config(name)
    assert isinstance(cfg, Config) and cfg.name == name
    assert preset_path(name).is_file()


def test_presets_differ_where_the_paper_says() -> None:
    assert load_config("sac_sr_v2").network.policy_dropout == 0.0
    assert load_config("sac_sr").network.policy_dropout == 0.1
    assert load_config("sac_saug").augment.enabled and not load_config("sac_sr").augment.enabled
    assert load_config("sac_dr").env.reward == "dense"
    assert load_config("sac_pret").pretrain.map == "env4"


def test_defaults_are_the_authors_values() -> None:
    cfg = load_config()
    assert (cfg.sac.alpha, cfg.sac.lr, cfg.sac.batch_size, cfg.sac.gamma, cfg.sac.tau) == (0.01, 1e-4, 100, 0.99, 0.005)
    assert cfg.sac.policy_delay == 2 and cfg.replay.capacity == 500_000
    assert (cfg.network.hidden_units, cfg.network.hidden_layers) == (100, 3)


@pytest.mark.parametrize(
    "override, match",
    [
        ("sac.alpah=0.1", r"sac\.alpah: unknown key"),
        ("nosuch.key=1", r"^nosuch: unknown key"),
        ("sac.batch_size=1.5", r"sac\.batch_size: expected an integer"),
        ("sac.batch_size=true", r"sac\.batch_size: expected an integer"),
        ("sac.auto_alpha=1", r"sac\.auto_alpha: expected true or false"),
        ("sac.lr='fast'", r"sac\.lr: expected a number"),
        ("sac.lr=nan", r"sac\.lr: must be finite"),
        ("sac.device=tpu", r"sac\.device: 'tpu' is not one of"),
        ("schedule.mode=sometimes", r"schedule\.mode: 'sometimes' is not one of"),
        ("sac.gamma=1.0", r"sac\.gamma: must be in \[0, 1\)"),
        ("sac.tau=0", r"sac\.tau: must be in \(0, 1\]"),
        ("network.policy_dropout=1.0", r"network\.policy_dropout: must be in \[0, 1\)"),
        ("replay.min_size=600000", r"replay\.min_size: must be in \[0, capacity\]"),
        ("sac=3", r"sac: expected a table"),
        ("sac.lr", r"expected section\.key=value"),
        ("sac..lr=1", r"empty key"),
    ],
)
def test_errors_name_the_key(override: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        load_config("sac_sr", [override])
    assert "\n" not in str(info.value)


def test_override_parsing() -> None:
    cfg = load_config("sac_saug", ["augment.max_scale=2.5", "env.map=env2", "sac.auto_alpha=true", "sac.lr=3e-4", "sac.alpha=1"])
    assert cfg.augment.max_scale == 2.5
    assert cfg.env.map == "env2"  # a bare word is a string
    assert cfg.sac.auto_alpha is True and cfg.sac.lr == 3e-4
    assert cfg.sac.alpha == 1.0 and isinstance(cfg.sac.alpha, float)  # int accepted for a float
    assert load_config("sac_sr", ["env.map='env3'"]).env.map == "env3"
    assert to_dict(cfg)["augment"]["max_scale"] == 2.5


def test_toml_file_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_text('name = "mine"\n[sac]\nbatch_size = 64\n')
    assert load_config(path).sac.batch_size == 64
    with pytest.raises(ConfigError, match="no such file or preset"):
        load_config(tmp_path / "absent.toml")
    path.write_text("[sac\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config(path)
    with pytest.raises(ConfigError, match="unknown preset"):
        preset_path("sac_nope")


def test_cross_field_checks() -> None:
    with pytest.raises(ConfigError, match="pretrain.map"):
        load_config("sac_sr", ["pretrain.steps=10"])
    with pytest.raises(ConfigError, match="env.pooled_beams: must divide lidar_beams"):
        load_config("sac_sr", ["env.pooled_beams=7"])
