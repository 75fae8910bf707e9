"""Checkpoint state of xaer's vector envs as arrays and plain values, never pickled code."""

from __future__ import annotations

from typing import Any

import numpy as np


class ArrayStateMixin:
    """``state_dict`` / ``load_state_dict`` for a vector env whose changing state is the arrays
    of :meth:`_state_arrays` plus gymnasium's ``_np_random`` and ``_started``."""

    def _state_arrays(self) -> dict[str, np.ndarray]:
        """The arrays that change as the envs step, by name (written in place on load)."""
        raise NotImplementedError

    def _check_state(self, arrays: dict[str, np.ndarray], started: bool) -> None:
        """Raise ``ValueError`` naming the array of a state to load that the compiled kernels
        cannot take (indices out of range, counts that disagree, non-finite values), before
        anything is written: they index with these arrays unchecked."""
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        """Every copy's episode state and the env's RNG as arrays and plain values, for
        checkpoints that hold no code; :meth:`load_state_dict` puts it into an env built with
        the same arguments."""
        rng = self._np_random
        return {
            "arrays": {name: array.copy() for name, array in self._state_arrays().items()},
            "started": self._started,
            "np_random": None if rng is None else rng.bit_generator.state,
            "np_random_seed": self._np_random_seed,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue exactly where the env that gave ``state`` (:meth:`state_dict`) was."""
        own = self._state_arrays()
        arrays = state["arrays"]
        if set(arrays) != set(own):
            raise ValueError(f"state arrays {sorted(arrays)} are not {sorted(own)}")
        values = {}
        for name, target in own.items():
            value = np.asarray(arrays[name])
            if value.shape != target.shape or value.dtype != target.dtype:
                raise ValueError(f"state array {name} is {value.dtype}{list(value.shape)}, "
                                 f"this env's is {target.dtype}{list(target.shape)}")
            values[name] = value
        started = state["started"]
        if not isinstance(started, bool):
            raise ValueError(f"state 'started' must be true or false, got {started!r}")
        self._check_state(values, started)
        for name, target in own.items():
            target[...] = values[name]
        self._started = started
        if state["np_random"] is None:
            self._np_random = None
        else:
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = state["np_random"]
            self._np_random = rng
        self._np_random_seed = state["np_random_seed"]


def require(condition: Any, array: str, problem: str) -> None:
    """Raise the ``ValueError`` of :meth:`ArrayStateMixin._check_state` unless ``condition``."""
    if not condition:
        raise ValueError(f"state array {array} {problem}")
