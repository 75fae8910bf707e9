"""Config values typed on the command line: read as YAML, numbers written as text too."""

import pytest

from xaer.commands.config_options import parse_key_value, parse_value
from xaer.training.config import ConfigError


@pytest.mark.parametrize(("text", "value"), [
    ("2e6", 2_000_000), ("1e-3", 1e-3), ("1_000", 1000), ("true", True), ("null", None),
    ("[16, 16]", [16, 16]), ("how+why", "how+why"), ("2.0", 2.0)])
def test_values_read_as_yaml(text, value):
    assert parse_value(text, "x") == value and type(parse_value(text, "x")) is type(value)


def test_key_value_pairs():
    assert parse_key_value("learning_rate=1e-3", "agent") == ("learning_rate", 1e-3)
    assert parse_key_value("culture=a=b.yaml", "env_kwargs") == ("culture", "a=b.yaml")
    with pytest.raises(ConfigError, match="--env-kwargs expects KEY=VALUE, got 'culture'"):
        parse_key_value("culture", "env_kwargs")
    with pytest.raises(ConfigError, match="cannot read the value '\\[1' of hidden_sizes"):
        parse_key_value("hidden_sizes=[1", "agent")
