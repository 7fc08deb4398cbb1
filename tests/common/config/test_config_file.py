"""The config written back out as TOML (runs/<run>/config.toml, `scenaug config show`)."""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from pathlib import Path

import pytest

from scenaug.common.config.sections import PRESETS, Config, load_config
from scenaug.common.config.toml_file import CONFIG_FILE, config_docs, config_toml, dumps_toml, field_docs, write_config_toml


@pytest.mark.parametrize("preset", PRESETS)
def test_every_preset_round_trips_through_the_written_file(preset: str, tmp_path: Path) -> None:
    cfg = load_config(preset, ['env.map="a \\"quoted\\" päth\\\\x.json"', "train.run_id=r-1"])
    path = write_config_toml(cfg, tmp_path)
    assert path == tmp_path / CONFIG_FILE
    assert load_config(path) == cfg
    assert load_config(tomllib.loads(config_toml(cfg, config_docs()))) == cfg  # comments change nothing


@pytest.mark.parametrize(
    "value",
    ["", "tab\there", "nl\nx", "quote\" back\\", "\x00\x1f\x7f", "ünï ☃ 😀", "#not a comment", "[x]",
     0, -3, 2**62, True, False, 0.1, -0.0, 1e-300, 5e-324, 1.7976931348623157e308, 1e16, 3.0],
)  # fmt: skip
def test_values_read_back_exactly(value: object) -> None:
    (back,) = tomllib.loads(dumps_toml({"k": value})).values()
    assert type(back) is type(value) and back == value
    if isinstance(value, float):
        assert math.copysign(1, back) == math.copysign(1, value)


def test_non_finite_floats_and_odd_keys() -> None:
    data = tomllib.loads(dumps_toml({"a b": math.inf, "c": {"d.e": -math.inf, "f": {"g": math.nan}}}))
    assert data["a b"] == math.inf and data["c"]["d.e"] == -math.inf and math.isnan(data["c"]["f"]["g"])


def test_every_field_of_every_section_has_its_docstring() -> None:
    docs = config_docs()
    documented = 0
    for section in dataclasses.fields(Config):
        cls = typing.get_type_hints(Config)[section.name]
        if not dataclasses.is_dataclass(cls):
            continue
        own = field_docs(typing.cast(type, cls))
        for f in dataclasses.fields(cls):
            assert docs.get(f"{section.name}.{f.name}") == own.get(f.name)
            documented += f.name in own
    assert docs["augment.max_scale"] == "M in Eq. 12: rho ~ U[1, M] for an augmented episode."
    assert docs["env"].startswith("The simulated navigation world")
    assert "warmup" not in docs  # no class docstring: not dataclass's generated signature either
    assert documented > 80
