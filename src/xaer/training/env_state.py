"""A vector env's state as plain data (arrays, numbers, NumPy generator states) for checkpoints.

A checkpoint must not need code to be read back (see
:func:`xaer.training.checkpoints.load_checkpoint`), so a vector env is never pickled. Its
state is taken apart instead and put back into a freshly built copy of the same env:

* an object with ``state_dict()`` / ``load_state_dict()`` (xaer's ``GridDriveVectorEnv`` and
  ``GraphDriveVectorEnv``) says itself what its state is;
* any other object (a Gymnasium ``SyncVectorEnv``, its sub-envs and their wrappers, vector
  wrappers such as ``xaer.wrappers.ExplainVector``) is read attribute by attribute: numbers,
  strings, arrays and containers of them are stored, a ``numpy.random.Generator`` as its
  ``bit_generator.state``, a nested object by the same rule; what the constructor rebuilds
  identically (functions, classes, enums, spaces, ``EnvSpec``, NumPy dtypes, and exhausted
  generators, which hold no state: Gymnasium before 1.4 keeps the generator of env
  constructors that ``make_vec`` hands ``SyncVectorEnv`` as its ``env_fns``) is skipped.

An env holding anything else (highway-env's vehicles, a ``deque``, an object reached twice)
cannot be stored this way: :func:`env_state` raises :class:`EnvStateError` and the training
loop checkpoints no env state for it (a resumed run then starts new episodes, with a warning).
"""

from __future__ import annotations

import enum
import functools
import inspect
import types
from typing import Any

import gymnasium as gym
import numpy as np

from xaer.training import compat

# NumPy's bit generators a stored Generator state may name (built without any import).
BIT_GENERATORS = {name: getattr(np.random, name)
                  for name in ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")}
_PLAIN_LEAVES = (type(None), bool, int, float, str, bytes)
_REBUILT = (type, types.FunctionType, types.BuiltinFunctionType, types.MethodType,
            functools.partial, enum.Enum, gym.Space, gym.envs.registration.EnvSpec, np.dtype)


class EnvStateError(ValueError):
    """A vector env whose state is not plain data, or a stored state that does not fit."""


def env_state(envs: Any) -> dict[str, Any]:
    """The state of ``envs`` (a vector env and its wrappers) as nested plain data."""
    return _take(envs, "envs", set())


def load_env_state(envs: Any, state: dict[str, Any]) -> None:
    """Put a state from :func:`env_state` into ``envs``, a freshly built copy of that env."""
    _put(envs, state, "envs")


def _is_plain(value: Any) -> bool:
    if isinstance(value, _PLAIN_LEAVES):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype != object
    if isinstance(value, np.generic):
        return not isinstance(value, np.object_)
    if isinstance(value, list | tuple):
        return all(_is_plain(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and _is_plain(v) for k, v in value.items())
    return False


def _is_exhausted_generator(value: Any) -> bool:
    return (isinstance(value, types.GeneratorType)
            and inspect.getgeneratorstate(value) == inspect.GEN_CLOSED)


def _type_name(value: Any) -> str:
    return f"{type(value).__module__}.{type(value).__qualname__}"


def _take(value: Any, path: str, seen: set[int]) -> dict[str, Any]:
    """One node of the state: ``{"value": ...}``, ``{"generator": ...}``, ``{"rebuilt": True}``,
    ``{"items": [...]}``, ``{"entries": {...}}`` or an object's ``{"type", "state_dict" |
    "attributes"}``."""
    if _is_plain(value):
        return {"value": value}
    if isinstance(value, np.random.Generator):
        return {"generator": value.bit_generator.state}
    if isinstance(value, _REBUILT) or _is_exhausted_generator(value):
        return {"rebuilt": True}
    if id(value) in seen:
        raise EnvStateError(f"{path} is reached twice (shared or cyclic objects)")
    seen.add(id(value))
    if isinstance(value, list | tuple):
        return {"items": [_take(v, f"{path}[{i}]", seen) for i, v in enumerate(value)]}
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise EnvStateError(f"{path} is a dict with keys that are not strings")
        return {"entries": {k: _take(v, f"{path}[{k!r}]", seen) for k, v in value.items()}}
    if callable(getattr(value, "state_dict", None)) and callable(
            getattr(value, "load_state_dict", None)):
        return {"type": _type_name(value), "state_dict": value.state_dict()}
    attributes = getattr(value, "__dict__", None)
    if attributes is None or any(c.__dict__.get("__slots__") for c in type(value).__mro__):
        raise EnvStateError(f"{path} is a {_type_name(value)}, which is not plain data")
    return {"type": _type_name(value),
            "attributes": {k: _take(v, f"{path}.{k}", seen) for k, v in attributes.items()}}


def _put(target: Any, node: dict[str, Any], path: str) -> Any:
    """``target`` with ``node`` put into it: the value to store where ``target`` was (arrays
    and generators are written in place, so objects sharing them keep sharing)."""
    if "value" in node:
        return _restored_value(target, node["value"])
    if "generator" in node:
        return _restored_generator(target, node["generator"], path)
    if "rebuilt" in node:
        return target
    if "items" in node:
        if not isinstance(target, list | tuple) or len(target) != len(node["items"]):
            raise EnvStateError(f"{path}: the stored state has {len(node['items'])} items, "
                                f"the env {target!r:.60}")
        items = [_put(t, n, f"{path}[{i}]")
                 for i, (t, n) in enumerate(zip(target, node["items"], strict=True))]
        if isinstance(target, list):
            target[:] = items
            return target
        return type(target)(items)
    if "entries" in node:
        if not isinstance(target, dict) or set(target) != set(node["entries"]):
            raise EnvStateError(f"{path}: the stored entries do not match the env's")
        for key, child in node["entries"].items():
            target[key] = _put(target[key], child, f"{path}[{key!r}]")
        return target
    if _type_name(target) != compat.MOVED_CLASSES.get(node["type"], node["type"]):
        raise EnvStateError(f"{path}: the state is of a {node['type']}, the env has a "
                            f"{_type_name(target)}")
    if "state_dict" in node:
        target.load_state_dict(node["state_dict"])
        return target
    attributes = vars(target)
    missing = sorted(set(attributes) - set(node["attributes"]))
    if missing:
        raise EnvStateError(f"{path}: the stored state lacks the env's attributes {missing}")
    for key, child in node["attributes"].items():
        # an attribute set after construction (e.g. Gymnasium's _np_random on reset) starts
        # from the class's value
        if key not in attributes and "rebuilt" in child:
            raise EnvStateError(f"{path}.{key} was made after construction; cannot rebuild it")
        current = attributes[key] if key in attributes else getattr(type(target), key, None)
        attributes[key] = _put(current, child, f"{path}.{key}")
    return target


def _restored_value(target: Any, value: Any) -> Any:
    if (isinstance(target, np.ndarray) and isinstance(value, np.ndarray)
            and target.shape == value.shape and target.dtype == value.dtype
            and target.flags.writeable):
        target[...] = value
        return target
    return value


def _restored_generator(target: Any, state: dict[str, Any], path: str) -> np.random.Generator:
    if not isinstance(target, np.random.Generator):
        name = state.get("bit_generator") if isinstance(state, dict) else None
        if name not in BIT_GENERATORS:
            raise EnvStateError(f"{path}: unknown bit generator {name!r}")
        target = np.random.Generator(BIT_GENERATORS[name]())
    try:
        target.bit_generator.state = state
    except (TypeError, ValueError, KeyError) as exc:
        raise EnvStateError(f"{path}: the stored generator state does not fit: {exc}") from None
    return target
