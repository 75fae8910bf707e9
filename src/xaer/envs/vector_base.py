"""What the GridDrive and GraphDrive vector envs share: Gymnasium's vector API over compiled
reset and step kernels, one seed per sub-environment, both autoreset modes, the observation
buffer returned as a copy or as itself, and array checkpoints (``ArrayStateMixin``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from xaer.cultures import Culture, load_culture
from xaer.envs.array_state import ArrayStateMixin
from xaer.envs.episodes import check_vector_options, expand_seeds, start_episodes


class DriveVectorEnv(ArrayStateMixin, VectorEnv):
    """The base of the driving tasks' vector envs. A subclass sets up its kernels and
    ``_seed_keys``, ``_episodes``, ``_obs`` (the flat observation rows), and implements
    ``_check_actions``, ``_reset_envs`` and ``_step_envs``."""

    _seed_keys: np.ndarray
    _episodes: np.ndarray
    _obs: np.ndarray

    def _setup(self, num_envs: int, culture: str | Culture,
               autoreset_mode: AutoresetMode | str, copy: bool) -> None:
        """The options every driving vector env takes, checked and set."""
        self.num_envs, self.autoreset_mode = check_vector_options(
            type(self).__name__, num_envs, autoreset_mode)
        self.culture = load_culture(culture)
        self.copy = bool(copy)
        self._started = False

    def _set_spaces(self, single_observation: spaces.Space, single_action: spaces.Space
                    ) -> None:
        self.single_observation_space = single_observation
        self.single_action_space = single_action
        self.observation_space = batch_space(single_observation, self.num_envs)
        self.action_space = batch_space(single_action, self.num_envs)

    # -- API -----------------------------------------------------------------------------

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the envs (all, or those of ``options["reset_mask"]`` where the env takes
        one): ``seed=s`` gives env ``i`` episode 0 of seed ``s + i`` (a list gives one seed
        per env); without a seed, every env starts its next episode (the first seed keys then
        come from ``self.np_random``)."""
        which = self._reset_mask(dict(options or {}))
        seeds = None if seed is None else expand_seeds(seed, self.num_envs)
        super().reset(seed=None if seeds is None else seeds[0])
        start_episodes(self._seed_keys, self._episodes, seeds, self.np_random,
                       first=not self._started, which=which)
        self._reset_envs(which)
        self._started = True
        return self._observations(self._obs), {}

    def step(
        self, actions: Any
    ) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every env with ``actions`` (one row per env, checked by ``_check_actions``);
        ``infos["explanation"]`` holds each env's uint64 label mask."""
        actions = self._check_actions(actions)
        if not self._started:
            raise RuntimeError("call reset() before step()")
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        out, has_explanation = self._step_envs(actions, same_step)
        infos: dict[str, Any] = {"explanation": out.masks, "_explanation": has_explanation}
        if same_step:
            infos["final_obs"] = self._observations(out.final_obs, copy=False)
            infos["_final_obs"] = out.has_final
        return self._observations(self._obs), out.rewards, out.terminated, out.truncated, infos

    @property
    def episodes(self) -> np.ndarray:
        """(num_envs,) episode number each env is playing (counting from its seed)."""
        return self._episodes.copy()

    # -- what a subclass provides ----------------------------------------------------------

    def _reset_mask(self, options: dict[str, Any]) -> np.ndarray | None:
        """The envs a reset resets (None: all) from its options; by default none is known."""
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; "
                             f"{type(self).__name__} takes none")
        return None

    def _check_actions(self, actions: Any) -> np.ndarray:
        """The actions as the step kernel takes them, or a clear error (nothing moves)."""
        raise NotImplementedError

    def _reset_envs(self, which: np.ndarray | None) -> None:
        """Run the reset kernel on the envs of ``which`` (None: all), whose counters are set."""
        raise NotImplementedError

    def _step_envs(self, actions: np.ndarray, same_step: bool) -> tuple[Any, np.ndarray]:
        """Run the step kernel; its outputs (``masks``, ``rewards``, ``terminated``,
        ``truncated``, ``final_obs``, ``has_final``) and which envs stepped (not reset)."""
        raise NotImplementedError

    def _observations(self, flat: np.ndarray, copy: bool | None = None) -> Any:
        """The observations of the flat rows ``flat`` as the env returns them."""
        copy = self.copy if copy is None else copy
        return flat.copy() if copy else flat
