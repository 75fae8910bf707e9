"""GridDrive vectorised: N environments stepped at once by one compiled kernel.

Sub-environment ``i`` of ``reset(seed=s)`` plays episodes 0, 1, 2, ... of seed ``s + i``,
exactly as a ``GridDriveEnv`` reset with ``seed=s + i`` and then reset without a seed after
each episode, so trajectories are identical step for step. Explanations come as uint64 bit
masks over ``explanation_labels`` (decode with ``xaer.envs.labels.decode_masks``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from xaer.cultures import Culture
from xaer.envs.array_state import require
from xaer.envs.episodes import step_outputs
from xaer.envs.griddrive import kernels as k
from xaer.envs.griddrive.env import GridDriveEnv
from xaer.envs.griddrive.layout import (
    MAX_STEPS,
    N_ACTIONS,
    N_DIRECTIONS,
    N_SPEEDS,
    OBS_MODES,
    SIZE,
)
from xaer.envs.labels import MAX_LABELS
from xaer.envs.specialise import specialised
from xaer.envs.vector_base import DriveVectorEnv


# Its docstring alike GraphDriveVectorEnv's on purpose: each vector env documents its own
# constructor in full (obs_mode here; sparse and render_mode there).
class GridDriveVectorEnv(DriveVectorEnv):
    """``num_envs`` GridDrive environments with Gymnasium's vector API.

    Args:
        num_envs: number of sub-environments.
        culture: ``"easy"``, ``"medium"``, ``"hard"``, a culture file path, or a ``Culture``.
        obs_mode: ``"flat"`` (float32 rows) or ``"dict"`` (a dict of batched arrays), as
            ``GridDriveEnv``.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default: the step after an episode ends
            resets that env, ignores its action and returns reward 0) or ``SAME_STEP`` (the
            env resets in the step that ends it; its last observation is in
            ``infos["final_obs"]``, valid where ``infos["_final_obs"]``).
        copy: return a copy of the observation buffer (default); ``False`` returns the
            internal buffer itself, which the next ``step`` overwrites.

    ``infos["explanation"]`` is the uint64 label mask of each env's transition this step
    (0 with ``infos["_explanation"]`` False for an env that was reset instead of stepped).
    """

    def __init__(
        self,
        num_envs: int = 1,
        culture: str | Culture = "hard",
        obs_mode: str = "flat",
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        copy: bool = True,
        render_mode: str | None = None,
    ) -> None:
        self._setup(num_envs, culture, autoreset_mode, copy)
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        if render_mode is not None:
            raise ValueError("GridDriveVectorEnv does not render; use GridDriveEnv")
        self.obs_mode = obs_mode
        self.metadata = {"autoreset_mode": self.autoreset_mode}
        single = GridDriveEnv(self.culture, obs_mode=obs_mode)
        self.explanation_labels: tuple[str, ...] = single.explanation_labels
        if len(self.explanation_labels) > MAX_LABELS:
            raise ValueError(f"culture {self.culture.name!r} has more than {MAX_LABELS} labels")
        self.layout = single.layout
        self.n_road, self.n_vehicle = single.n_road, single.n_vehicle
        self._set_spaces(single.observation_space, single.action_space)
        self._build_tables(single.tables)
        self._allocate()

    def _build_tables(self, t: k.GridDriveTables) -> None:
        self._rules = t.rules

    def _allocate(self) -> None:
        n = self.num_envs
        # One record of the envs' arrays for the kernels; the attributes (what a saved state
        # holds, by name) are the same arrays, and a loaded state is written into them.
        self._arrays = k.EnvArrays.zeros(n, self.layout["position"].stop)
        (self._seed_keys, self._episodes, self._state, self._visited, self._trail,
         self._nb_codes, self._obs) = self._arrays
        self._needs_reset = np.zeros(n, dtype=np.bool_)
        self._reset_all = specialised(k.reset_all, self._arrays, self._rules)
        example = self._outputs(True)[0]
        self._step_all = specialised(k.step_all, np.zeros(n, np.int64), True, self._arrays,
                                     example, self._rules)

    def _outputs(self, same_step: bool) -> tuple[k.StepOutputs, np.ndarray]:
        """Fresh output arrays of one step, and its has-explanation flags."""
        rewards, terminated, truncated, masks, final_obs, has_final = step_outputs(
            self._obs, same_step)
        has_explanation = np.empty(self.num_envs, dtype=np.bool_)
        return k.StepOutputs(self._needs_reset, rewards, terminated, truncated, masks,
                             has_explanation, final_obs, has_final), has_explanation

    # -- the kernels (DriveVectorEnv runs the API) ------------------------------------------

    def _reset_envs(self, which: np.ndarray | None) -> None:
        self._needs_reset[:] = False
        self._reset_all(self._arrays, self._rules)

    def _step_envs(self, actions: np.ndarray, same_step: bool
                   ) -> tuple[k.StepOutputs, np.ndarray]:
        out, has_explanation = self._outputs(same_step)
        self._step_all(actions, same_step, self._arrays, out, self._rules)
        return out, has_explanation

    def _check_actions(self, actions: Any) -> np.ndarray:
        """The actions as an int64 array, or a clear error (nothing is stepped)."""
        arr = np.asarray(actions)
        if arr.shape != (self.num_envs,):
            raise ValueError(
                f"actions must have shape ({self.num_envs},), got {arr.shape}"
            )
        if arr.dtype.kind not in "iu":
            raise TypeError(f"actions must be integers in Discrete({N_ACTIONS}), got dtype "
                            f"{arr.dtype}")
        low, high = arr.min(), arr.max()
        if low < 0 or high >= N_ACTIONS:
            bad = int(np.flatnonzero((arr < 0) | (arr >= N_ACTIONS))[0])
            raise ValueError(
                f"action {arr[bad]} of env {bad} is outside Discrete({N_ACTIONS}) "
                f"(0..{N_ACTIONS - 1})"
            )
        return np.ascontiguousarray(arr, dtype=np.int64)  # the kernel's entry takes C int64

    def _observations(self, flat: np.ndarray, copy: bool | None = None) -> Any:
        copy = self.copy if copy is None else copy
        if self.obs_mode == "flat":
            return flat.copy() if copy else flat
        n, lay = flat.shape[0], self.layout
        return {
            "vehicle": flat[:, lay["vehicle"]].copy(),
            "roads": flat[:, lay["roads"]].reshape(n, N_DIRECTIONS, self.n_road).astype(np.int8),
            "map": flat[:, lay["map"]].reshape(n, SIZE, SIZE, 2).astype(np.int8),
            "position": flat[:, lay["position"]].copy(),
        }

    # -- state for tests and rule-aware policies -------------------------------------------

    @property
    def positions(self) -> np.ndarray:
        """(num_envs, 2) current (x, y) of every vehicle."""
        cells = self._state[:, 0]
        return np.stack([cells // SIZE, cells % SIZE], axis=1)

    # -- checkpoints -----------------------------------------------------------------------

    def _check_state(self, arrays: dict[str, np.ndarray], started: bool) -> None:
        state, trail, visited = arrays["_state"], arrays["_trail"], arrays["_visited"]
        n_road, n_vehicle = self._rules.n_road, self._rules.n_vehicle
        position, level, steps, length, combo, cell_code, start = state.T
        cells = k.N_CELLS
        require(((position >= 0) & (position < cells) & (start >= 0) & (start < cells)).all(),
                "_state", f"holds cells outside [0, {cells})")
        require(((level >= 0) & (level < N_SPEEDS)).all(), "_state",
                f"holds speed levels outside [0, {N_SPEEDS})")
        require(((steps >= 0) & (steps <= MAX_STEPS)
                 & ((steps < MAX_STEPS) | arrays["_needs_reset"])).all(), "_state",
                f"holds step counts outside [0, {MAX_STEPS}) in running episodes")
        require(((length >= 0) & (length <= steps + 1)).all(), "_state",
                "holds trail lengths outside [0, steps + 1]")
        in_trail = np.arange(trail.shape[1]) < length[:, None]
        require((((trail >= 0) & (trail < cells)) | ~in_trail).all(), "_trail",
                f"holds cells outside [0, {cells})")
        marked = np.zeros_like(visited)
        marked[np.nonzero(in_trail)[0], trail[in_trail]] = True
        require(np.array_equal(marked, visited) and (visited.sum(axis=1) == length).all(),
                "_visited", "does not mark exactly the trail's cells, once each")
        roads = 1 << n_road
        codes = arrays["_nb_codes"]
        require(((cell_code >= 0) & (cell_code < roads)).all()
                and ((codes >= 0) & (codes < roads)).all(), "_nb_codes",
                f"and the cell codes must lie in [0, {roads})")
        require(((combo >= 0) & (combo & (roads - 1) == 0)
                 & (combo >> n_road < 1 << n_vehicle)).all(), "_state",
                "holds vehicle codes that are not a vehicle combination")
        require(np.isfinite(arrays["_obs"]).all(), "_obs", "holds non-finite values")
        require(self.autoreset_mode != AutoresetMode.SAME_STEP or not arrays["_needs_reset"].any(),
                "_needs_reset", "marks envs waiting for a reset, which same-step autoreset "
                "never leaves")
        if started:
            vcodes, starts = k.episode_draws(arrays["_seed_keys"], arrays["_episodes"],
                                             self._rules)
            require(np.array_equal(start, starts) and np.array_equal(combo, vcodes << n_road),
                    "_state", "holds start cells or vehicles other than the episode keys draw")

    def _state_arrays(self) -> dict[str, np.ndarray]:
        """The arrays that change as the envs step (for :class:`ArrayStateMixin`)."""
        return {name: getattr(self, name) for name in (
            "_seed_keys", "_episodes", "_state", "_visited", "_trail", "_nb_codes", "_obs",
            "_needs_reset")}
