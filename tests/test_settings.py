"""The one override mechanism: dotted keys, typed values, ranges, one-line errors."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import pytest

from kgm3po.agents import AGENTS, agent_config
from kgm3po.knowledge.config import kg_config
from kgm3po.settings import SettingError, override, parse_pairs, parse_value, validate


@dataclass(frozen=True)
class Inner:
    horizon: int = 5
    temperature: float = 0.5
    bounds: ClassVar = {"horizon": (1, 10)}


@dataclass(frozen=True)
class Outer:
    name: str = "a"
    flag: bool = True
    size: tuple[float, float] = (1.0, 2.0)
    maybe: float | None = None
    inner: Inner = field(default_factory=Inner)
    choices: ClassVar = {"name": ("a", "b")}


def test_dotted_keys_reach_nested_configs_and_strings_are_typed():
    cfg = override(Outer(), {"inner.horizon": "3", "flag": "false", "size": "[0.5, 1]", "maybe": "0.1"})
    assert cfg.inner.horizon == 3 and cfg.flag is False and cfg.size == (0.5, 1.0) and cfg.maybe == 0.1
    assert override(Outer(), {"inner": {"temperature": 2}}).inner.temperature == 2.0
    assert Outer().inner.horizon == 5  # the default is untouched


@pytest.mark.parametrize(
    "overrides,message",
    [
        ({"inner.horizon": "abc"}, "inner.horizon: expected an integer, got 'abc'"),
        ({"inner.horizon": 11}, "inner.horizon = 11 is out of range; allowed 1..10"),
        ({"inner.depth": 1}, "unknown setting 'inner.depth'; valid under inner: horizon, temperature"),
        ({"nope": 1}, "unknown setting 'nope'; valid: flag, inner, maybe, name, size"),
        ({"inner": 3}, "inner is a group of settings"),
        ({"flag.x": 1}, "flag has no sub-settings"),
        ({"name": "c"}, "name = 'c' is not allowed; valid: a, b"),
        ({"flag": "yes"}, "flag: expected true or false, got 'yes'"),
        ({"size": "[1]"}, "size: expected a list"),
    ],
)
def test_bad_settings_name_the_key_and_what_is_allowed(overrides, message):
    with pytest.raises(SettingError) as err:
        override(Outer(), overrides)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_validate_checks_values_built_in_code():
    with pytest.raises(SettingError, match=r"inner\.horizon = 0 is out of range"):
        validate(Outer(inner=Inner(horizon=0)))


def test_parse_helpers():
    assert parse_value("True") is True and parse_value("none") is None and parse_value("3") == 3
    assert parse_value("5m") == "5m" and parse_value("[1, 2]") == [1, 2]
    assert parse_pairs(["a.b=1", "c= x"]) == {"a.b": "1", "c": " x"}
    with pytest.raises(SettingError, match="KEY=VALUE"):
        parse_pairs(["novalue"])


def test_every_agent_config_validates_its_defaults_and_refuses_out_of_range_values():
    for name in AGENTS:
        agent_config(name)
        with pytest.raises(SettingError, match=r"gamma = 1\.5 is out of range"):
            agent_config(name, {"gamma": 1.5})
        with pytest.raises(SettingError, match="rollout = 0 is out of range"):
            agent_config(name, {"rollout": 0})
    assert agent_config("kg-m3po", {"plan.horizon": "3"}).plan.horizon == 3
    with pytest.raises(SettingError, match="size = 'huge' is not allowed"):
        agent_config("m3po", {"size": "huge"})


def test_graph_settings_take_dotted_keys():
    assert kg_config({"noise": "high", "relations.near_max_distance": 0.2}).relations.near_max_distance == 0.2
    with pytest.raises(ValueError, match=r"unknown graph setting 'relations\.nearest'"):
        kg_config({"relations.nearest": 0.2})


def test_field_docs_read_each_fields_docstring_and_the_train_cli_is_built_from_them():
    from kgm3po.cli.main import build_parser
    from kgm3po.settings import field_docs
    from kgm3po.train.trainer import TrainConfig

    docs = field_docs(TrainConfig)
    assert docs["steps"] == "Env-step budget (all envs together)."
    assert "task_slots" in docs and "bounds" not in docs
    train = build_parser()._subparsers._group_actions[0].choices["train"]
    opts = {a.dest: a for a in train._actions}
    for name in ("steps", "num_envs", "eval_every", "seed", "update_threads"):
        assert opts[name].default == getattr(TrainConfig, name)
        assert opts[name].help.startswith(" ".join(docs[name].split())[:30])
