"""Config values typed on the command line (``xaer train``'s options, ``xaer grid --set``):
read as YAML, so that ``2e6``, ``true``, ``null`` and ``[16]`` mean what they do in a config
file. The library takes a config as data or a YAML file
(:class:`~xaer.training.config.TrainConfig`); only the commands read values one by one."""

from __future__ import annotations

from typing import Any

import yaml

from xaer.training.config import ConfigError


def parse_value(text: str, name: str) -> Any:
    """A value typed on the command line, read as YAML (``2e6``, ``true``, ``null``, ``[16]``);
    numbers YAML 1.1 reads as text (``1e-3``) come back as numbers."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ConfigError(f"cannot read the value {text!r} of {name}") from None
    if isinstance(value, str):
        try:
            number = float(value.replace("_", ""))
        except ValueError:
            return value
        return int(number) if number.is_integer() and "." not in value else number
    return value


def parse_key_value(item: str, option: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of a repeatable command-line option (``--agent``, ``--set``) as a
    ``(key, value)`` pair, the value read by :func:`parse_value`."""
    key, sep, value = item.partition("=")
    if not sep or not key:
        raise ConfigError(f"--{option.replace('_', '-')} expects KEY=VALUE, got {item!r}")
    return key, parse_value(value, key)
