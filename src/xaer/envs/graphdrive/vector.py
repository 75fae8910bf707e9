"""GraphDrive vectorised: N environments stepped at once by one compiled kernel.

Sub-environment ``i`` of ``reset(seed=s)`` plays episodes 0, 1, 2, ... of seed ``s + i``,
exactly as a ``GraphDriveEnv`` reset with ``seed=s + i`` and then reset without a seed after
each episode: both run the same kernels (``xaer.envs.graphdrive.kernels``) on the same
episode keys, so trajectories are identical step for step. Explanations come as uint64 bit
masks over ``explanation_labels`` (decode with ``xaer.envs.labels.decode_masks``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from xaer.cultures import Culture
from xaer.envs.array_state import require
from xaer.envs.episodes import step_outputs
from xaer.envs.graphdrive import kernels as K
from xaer.envs.graphdrive.env import observation_layout
from xaer.envs.graphdrive.render import render_frame
from xaer.envs.specialise import specialised
from xaer.envs.vector_base import DriveVectorEnv


class GraphDriveVectorEnv(DriveVectorEnv):
    """``num_envs`` GraphDrive environments with Gymnasium's vector API.

    Args:
        num_envs: number of sub-environments.
        culture: ``"easy"``, ``"medium"``, ``"hard"``, a culture file path, or a ``Culture``.
        sparse: the sparse reward table instead of the dense one.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default: the step after an episode ends
            resets that env, ignores its action and returns reward 0) or ``SAME_STEP`` (the
            env resets in the step that ends it; its last observation is in
            ``infos["final_obs"]``, valid where ``infos["_final_obs"]``).
        copy: return a copy of the observation buffer (default); ``False`` returns the
            internal buffer itself, which the next ``step`` overwrites.
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` gives one frame per env).

    ``infos["explanation"]`` is the uint64 label mask of each env's transition this step
    (also for the step that ends an episode under SAME_STEP; 0 with
    ``infos["_explanation"]`` False for an env that was reset instead of stepped).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        num_envs: int = 1,
        culture: str | Culture = "hard",
        sparse: bool = False,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        copy: bool = True,
        render_mode: str | None = None,
    ) -> None:
        self._setup(num_envs, culture, autoreset_mode, copy)
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.sparse = bool(sparse)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.tables = K.GraphDriveTables.build(self.culture, self.sparse)
        self.explanation_labels: tuple[str, ...] = self.tables.labels
        self.layout = observation_layout(self.tables.n_road, self.tables.n_vehicle)
        self._set_spaces(spaces.Box(-1.0, 1.0, shape=(self.tables.obs_size,), dtype=np.float32),
                         spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32))

        n = self.num_envs
        self.state = K.EnvArrays.zeros(n)
        self._rules = self.tables.rules
        self._seed_keys = np.zeros(n, dtype=np.uint64)
        self._episodes = np.zeros(n, dtype=np.int64)
        self._obs = np.zeros((n, self.tables.obs_size), dtype=np.float32)
        self._pending = np.zeros(n, dtype=np.bool_)
        # the kernels' compiled entries (the arrays are allocated once; a loaded state is
        # written into them), and an example step output for their types
        lanes = (self._seed_keys, self._episodes, self._obs, self.state)
        self._reset_batch = specialised(K.reset_batch, np.zeros(n, np.int64), *lanes,
                                        self._rules)
        self._step_batch = specialised(K.step_batch, np.zeros((n, 2)), True, *lanes,
                                       self._outputs(True), self._rules)

    def _outputs(self, same_step: bool) -> K.StepOutputs:
        """Fresh output arrays of one step."""
        return K.StepOutputs(self._pending, *step_outputs(self._obs, same_step))

    # -- the kernels (DriveVectorEnv runs the API) ------------------------------------------

    def _reset_mask(self, options: dict[str, Any]) -> np.ndarray | None:
        """``options={"reset_mask": m}`` (bool, num_envs) resets only the envs where ``m`` is
        True, as Gymnasium's ``SyncVectorEnv`` does; the others keep their state."""
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; known: ['reset_mask']")
        if mask is None:
            return None
        mask = np.asarray(mask)
        if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
            raise ValueError(f"reset_mask must be a bool array of shape ({self.num_envs},), "
                             f"got {mask.dtype} {mask.shape}")
        if not self._started:
            raise RuntimeError("the first reset() must reset every env (no reset_mask)")
        return mask

    def _reset_envs(self, which: np.ndarray | None) -> None:
        rows = (np.arange(self.num_envs, dtype=np.int64) if which is None
                else np.flatnonzero(which).astype(np.int64))
        self._pending[rows] = False
        self._reset_batch(rows, self._seed_keys, self._episodes, self._obs, self.state,
                          self._rules)

    def _step_envs(self, actions: np.ndarray, same_step: bool
                   ) -> tuple[K.StepOutputs, np.ndarray]:
        has_explanation = ~self._pending
        out = self._outputs(same_step)
        self._step_batch(actions, same_step, self._seed_keys, self._episodes, self._obs,
                         self.state, out, self._rules)
        return out, has_explanation

    def _check_actions(self, actions: Any) -> np.ndarray:
        """The actions as a float64 (num_envs, 2) array, or a clear error (nothing moves)."""
        arr = np.asarray(actions, dtype=np.float64)
        if arr.shape != (self.num_envs, 2):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, 2) (steering, acceleration), "
                f"got {arr.shape}"
            )
        bad = ~(np.abs(arr) <= 1.0)
        if bad.any():
            i = int(np.flatnonzero(bad.any(axis=1))[0])
            raise ValueError(
                f"actions must be finite and within [-1, 1]; env {i} got {arr[i].tolist()}"
            )
        return np.ascontiguousarray(arr)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB frame per env (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        if not self._started:
            raise RuntimeError("call reset() before render()")
        return tuple(render_frame(self.tables, self.state, i) for i in range(self.num_envs))

    # -- state for tests and analysis ----------------------------------------------------

    @property
    def poses(self) -> np.ndarray:
        """(num_envs, 3) x, y, heading of every car."""
        return self.state.car[:, [K.X, K.Y, K.HEADING]].copy()

    # -- checkpoints -----------------------------------------------------------------------

    def _check_state(self, arrays: dict[str, np.ndarray], started: bool) -> None:
        require(self.autoreset_mode != AutoresetMode.SAME_STEP or not arrays["_pending"].any(),
                "_pending", "marks envs waiting for a reset, which same-step autoreset never "
                "leaves")
        if not started:
            return  # the first reset() draws every array the kernels read
        # a map is a pure function of its episode key: draw each env's again and compare
        drawn = K.EnvArrays.zeros(self.num_envs)
        for i in range(self.num_envs):
            key = np.uint64(K.episode_key(arrays["_seed_keys"][i], arrays["_episodes"][i]))
            K.reset_env(i, key, drawn, self._rules)
        for name in ("jxy", "ends", "codes", "jroads", "jdeg"):
            require(np.array_equal(arrays[f"state.{name}"], getattr(drawn, name)),
                    f"state.{name}", "differs from the map its episode key draws")
        stat = arrays["state.stat"]
        fixed = [K.NJ, K.NR, K.VEHICLE]
        require(np.array_equal(stat[:, fixed], drawn.stat[:, fixed]), "state.stat",
                "holds junction or road counts or vehicles other than the episode keys draw")
        roads, junctions = stat[:, K.NR], stat[:, K.NJ]
        road, last, goal, closest = (stat[:, c] for c in (K.ROAD, K.LAST, K.GOAL, K.CLOSEST))
        require(((road >= 0) & (road < roads) & (last >= -1) & (last < roads)).all(),
                "state.stat", "holds roads outside the map")
        require(((goal >= -1) & (goal < junctions) & (closest >= 0)
                 & (closest < junctions)).all(), "state.stat", "holds junctions outside the map")
        require(np.isin(stat[:, K.INJ], (0, 1)).all() and (stat[:, K.STEPS] >= 0).all(),
                "state.stat", "holds a junction flag other than 0/1 or a negative step count")
        require(np.array_equal(stat[:, K.NVISITED], arrays["state.vjunc"].sum(axis=1)),
                "state.stat", "does not count the visited junctions of state.vjunc")
        require(np.isfinite(arrays["state.car"]).all() and np.isfinite(arrays["_obs"]).all(),
                "state.car", "or _obs holds non-finite values")

    def _state_arrays(self) -> dict[str, np.ndarray]:
        """The arrays that change as the envs step (the kernels' state and this env's own)."""
        kernel = ("jxy", "ends", "codes", "jroads", "jdeg", "vroad", "vjunc", "car", "stat")
        return {**{f"state.{name}": getattr(self.state, name) for name in kernel},
                "_seed_keys": self._seed_keys, "_episodes": self._episodes, "_obs": self._obs,
                "_pending": self._pending}
