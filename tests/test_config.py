"""The typed config base (coghp_core/config.py): every agent's and the expert's config coerces and checks
values by its dataclass field types, with one-line errors and a "did you mean" for misspelt keys."""
from __future__ import annotations

import json

import pytest

from coghp_core.agents import AGENTS, get_agent
from coghp_core.cli import main as cli
from coghp_core.errors import ConfigError
from coghp_core.expert.sac import SACConfig

ENV = "pointmaze-medium-navigate-v0"


@pytest.mark.parametrize("item, fragment", [
    ("num_subgoals=two", "config key num_subgoals must be an integer, got 'two'"),
    ("num_subgoals=2.5", "config key num_subgoals must be an integer, got 2.5"),
    ("lr=abc", "config key lr must be a finite number, got 'abc'"),
    ("hidden_dims=512", "config key hidden_dims must be a list of integers, got 512"),
    ("hidden_dims=[64,\"x\"]", "config key hidden_dims must be a list of integers"),
    ("teacher_forcing=1", "config key teacher_forcing must be true or false, got 1"),
    ("backbone=3", "config key backbone must be a string, got 3"),
    ("num_subgoal=2", "unknown CoGHPConfig key 'num_subgoal'; did you mean num_subgoals?"),
])
def test_set_values_are_type_checked_with_one_line_errors(item, fragment, capsys):
    assert cli(["train", "--env", ENV, "--print-config", "--set", item]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1 and "Traceback" not in err


def test_values_are_coerced_to_the_field_types(capsys):
    assert cli(["train", "--env", ENV, "--print-config", "--set", "lr=1", "--set", "hidden_dims=[64,64]",
                "--set", "num_subgoals=2.0"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["lr"] == 1.0 and isinstance(cfg["lr"], float)
    assert cfg["hidden_dims"] == [64, 64] and cfg["num_subgoals"] == 2 and isinstance(cfg["num_subgoals"], int)


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_every_agent_config_round_trips_and_checks_types(name):
    _, cfg_cls = get_agent(name)
    cfg = cfg_cls.from_dict(json.loads(json.dumps(cfg_cls().to_dict())))  # lists back to tuples
    assert cfg == cfg_cls()
    with pytest.raises(ConfigError, match="config key batch_size must be an integer"):
        cfg_cls.from_dict({"batch_size": "big"})
    with pytest.raises(ConfigError, match="did you mean batch_size"):
        cfg_cls.from_dict({"batch_sise": 64})


def test_the_expert_config_uses_the_same_base():
    cfg = SACConfig.from_dict({"actor_hidden_dims": [64, 64], "lr": 1})
    assert cfg.actor_hidden_dims == (64, 64) and cfg.lr == 1.0
    with pytest.raises(ConfigError, match="config key num_critics must be an integer, got 'two'"):
        SACConfig.from_dict({"num_critics": "two"})
    with pytest.raises(ConfigError, match="did you mean tau"):
        SACConfig.from_dict({"tua": 0.1})


@pytest.mark.parametrize("item, fragment", [
    ("lr=-1", "config key lr must be in (0, 1], got -1.0"),
    ("lr=0", "config key lr must be in (0, 1], got 0.0"),
    ("discount=1.5", "config key discount must be in (0, 1), got 1.5"),
    ("discount=1", "config key discount must be in (0, 1), got 1.0"),
    ("batch_size=100000000", "config key batch_size must be in [1, 65536], got 100000000"),
    ("batch_size=0", "config key batch_size must be in [1, 65536], got 0"),
    ("expectile=2", "config key expectile must be in [0.5, 1), got 2.0"),
    ("expectile=0.4", "config key expectile must be in [0.5, 1), got 0.4"),
    ("tau=-1", "config key tau must be in (0, 1], got -1.0"),
    ("tau=0", "config key tau must be in (0, 1], got 0.0"),
    ("hidden_dims=[64,0]", "config key hidden_dims must be in [1, 65536], got (64, 0)"),
    ("subgoal_alpha=-0.5", "config key subgoal_alpha must be in [0, inf), got -0.5"),
    ("value_p_curgoal=1.2", "config key value_p_curgoal must be in [0, 1], got 1.2"),
])
def test_set_values_out_of_range_are_one_line_errors(item, fragment, capsys):
    assert cli(["train", "--env", ENV, "--print-config", "--set", item]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1 and "Traceback" not in err


def test_range_bounds_themselves_are_allowed_where_closed(capsys):
    assert cli(["train", "--env", ENV, "--print-config", "--set", "tau=1", "--set", "expectile=0.5",
                "--set", "batch_size=65536", "--set", "lr=1"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert (cfg["tau"], cfg["expectile"], cfg["batch_size"]) == (1.0, 0.5, 65536)


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_every_agents_defaults_are_in_range_and_its_shared_fields_checked(name):
    _, cfg_cls = get_agent(name)
    defaults = cfg_cls().to_dict()
    assert cfg_cls.from_dict(defaults) == cfg_cls()
    for key, bad in (("lr", -1.0), ("batch_size", 0), ("discount", 1.0)):
        if key in defaults:
            with pytest.raises(ConfigError, match=f"config key {key} must be in"):
                cfg_cls.from_dict({key: bad})


def test_the_expert_config_is_range_checked_too():
    with pytest.raises(ConfigError, match=r"config key tau must be in \(0, 1\], got 2.0"):
        SACConfig.from_dict({"tau": 2})
    with pytest.raises(ConfigError, match=r"config key num_critics must be in \[1, 64\], got 0"):
        SACConfig.from_dict({"num_critics": 0})
