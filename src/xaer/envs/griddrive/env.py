"""GridDrive: drive a vehicle over a 15x15 toroidal grid of roads without getting a ticket.

Every cell is a road drawn by a culture (docs/cultures.md); each step moves one cell in one of
4 directions at one of 12 speeds, and the culture judges the destination. The map, the
vehicle and the start cell are pure functions of the episode key (``xaer.rng``); the
dynamics run in compiled kernels (``xaer.envs.griddrive.kernels``) shared with the vectorised
version (``xaer.envs.griddrive.vector``), so both produce identical episodes.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from xaer.cultures import Culture, Verdict, load_culture
from xaer.envs.episodes import next_episode
from xaer.envs.griddrive import kernels as K
from xaer.envs.griddrive.layout import (
    DIRECTIONS,
    MAX_SPEED,
    MAX_STEPS,
    MOVES,
    N_ACTIONS,
    N_CELLS,
    N_DIRECTIONS,
    N_SPEEDS,
    OBS_MODES,
    SIZE,
    SPEED_STEP,
    STREAM_ROADS,
    STREAM_START,
    STREAM_VEHICLE,
    action_to_move,
    cell_index,
    explanation_labels,
    observation_layout,
)
from xaer.envs.griddrive.render import GridDriveRenderer
from xaer.envs.labels import decode
from xaer.envs.specialise import specialised
from xaer.rng import draw_property_codes, episode_keys

__all__ = [  # the layout's names are part of this module's API too
    "DIRECTIONS", "MAX_SPEED", "MAX_STEPS", "MOVES", "N_ACTIONS", "N_CELLS", "N_DIRECTIONS",
    "N_SPEEDS", "OBS_MODES", "SIZE", "SPEED_STEP", "STREAM_ROADS", "STREAM_START",
    "STREAM_VEHICLE", "GridDriveEnv", "action_to_move", "cell_index", "episode_key",
    "explanation_labels", "observation_layout",
]


def episode_key(seed_key_: np.uint64, episode: int) -> np.uint64:
    """The key of episode number ``episode`` of a seed key."""
    keys = episode_keys(np.array([seed_key_], dtype=np.uint64), np.array([episode], np.int64))
    return np.uint64(keys[0])


class GridDriveEnv(gym.Env):
    """The GridDrive task (docs/envs.md) for one culture.

    Args:
        culture: ``"easy"``, ``"medium"``, ``"hard"``, a culture file path, or a ``Culture``.
        obs_mode: ``"flat"`` (a float32 ``Box``, for MLP agents) or ``"dict"`` (a ``Dict``
            with ``vehicle``, ``roads``, ``map`` and ``position``).
        render_mode: ``None`` or ``"rgb_array"``.

    ``info["explanation"]`` is a tuple of labels in ``explanation_labels`` order. Public
    state for rule-aware policies and tests (valid after ``reset``): ``vehicle`` (bool
    vector over ``culture.vehicle_properties``), ``position`` ((x, y)), ``speed``,
    ``visited`` (15x15 bool, ``[x, y]``, read-only), ``roads`` (15x15xn_road bool),
    ``steps``.

    The episode lives in the arrays of a one-env ``xaer.envs.griddrive.kernels.EnvArrays``,
    stepped by the same compiled kernel as the vector env; the kernel draws only the cells
    next to the vehicle, and the whole map is drawn when first asked for.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        culture: str | Culture = "hard",
        obs_mode: str = "flat",
        render_mode: str | None = None,
    ) -> None:
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.culture = load_culture(culture)
        self.obs_mode = obs_mode
        self.render_mode = render_mode
        self.tables = K.GridDriveTables(self.culture)
        t = self.tables
        self.n_road, self.n_vehicle = t.n_road, t.n_vehicle
        self.explanation_labels: tuple[str, ...] = t.labels
        self.layout = t.layout
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = self._make_observation_space()

        self._state = K.EnvArrays.zeros(1, t.obs_size)
        self._rules = t.rules
        self._reset_one = specialised(K.reset_one, np.uint64(0), 0, self._state, t.rules)
        self._step_one = specialised(K.step_one, 0, self._state, t.rules)
        self._obs = self._state.obs[0]
        self._visited = self._state.visited[0].reshape(SIZE, SIZE)  # live view of the row
        self._visited.flags.writeable = False
        self._legal = t.rules.verdict_id < 0  # [combo, speed level]
        self._vehicle_bits = (
            (np.arange(1 << self.n_vehicle)[:, None] >> np.arange(self.n_vehicle)) & 1 == 1
        )
        self._explanations: dict[int, tuple[str, ...]] = {}
        self._renderer = GridDriveRenderer(self.culture) if render_mode else None

        self._seed_key: np.uint64 | None = None
        self.episode = -1
        self._key: np.uint64 | None = None
        self._map: np.ndarray | None = None
        self._done = True

    def _make_observation_space(self) -> spaces.Space:
        if self.obs_mode == "flat":
            size = self.layout["position"].stop
            return spaces.Box(0.0, 1.0, shape=(size,), dtype=np.float32)
        return spaces.Dict(
            {
                "vehicle": spaces.Box(0.0, 1.0, shape=(self.n_vehicle + 1,), dtype=np.float32),
                "roads": spaces.MultiBinary([N_DIRECTIONS, self.n_road]),
                "map": spaces.MultiBinary([SIZE, SIZE, 2]),
                "position": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32),
            }
        )

    # -- Gymnasium API -------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode: ``seed=s`` gives episode 0 of seed ``s``; without a seed, the
        next episode of the current seed (the first seed key then comes from
        ``self.np_random``)."""
        super().reset(seed=seed)
        self._seed_key, self.episode = next_episode(seed, self._seed_key, self.episode,
                                                    self.np_random)
        self._key = np.uint64(
            self._reset_one(self._seed_key, self.episode, self._state, self._rules)
        )
        self._map = None
        self._done = False
        self.__dict__.pop("roads", None)
        return self._observation(), {}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Move one cell; reward and ``info["explanation"]`` as docs/envs.md describes."""
        a = _check_action(action)
        if self._key is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over (terminated or truncated); call reset()")
        reward, terminated, truncated, mask = self._step_one(a, self._state, self._rules)
        self._done = terminated or truncated
        explanation = self._explanations.get(mask)
        if explanation is None:
            explanation = self._explanations[mask] = decode(mask, self.explanation_labels)
        return self._observation(), reward, terminated, truncated, {"explanation": explanation}

    def render(self) -> np.ndarray | None:
        """An RGB frame (``render_mode="rgb_array"``): cells coloured by legality for this
        vehicle with their legal speed range, visited cells, and the vehicle."""
        if self._renderer is None:
            gym.logger.warn("render() called without a render_mode; returning None")
            return None
        if self._key is None:
            raise RuntimeError("call reset() before render()")
        return self._renderer.frame(
            (self._seed_key, self.episode), self.road_codes(), self._vehicle_code,
            self.visited, self.position, self.steps, self.speed,
        )

    def _observation(self) -> Any:
        obs = self._obs
        if self.obs_mode == "flat":
            return obs.copy()
        lay = self.layout
        return {
            "vehicle": obs[lay["vehicle"]].copy(),
            "roads": obs[lay["roads"]].reshape(N_DIRECTIONS, self.n_road).astype(np.int8),
            "map": obs[lay["map"]].reshape(SIZE, SIZE, 2).astype(np.int8),
            "position": obs[lay["position"]].copy(),
        }

    # -- the current situation -----------------------------------------------------------

    @property
    def position(self) -> tuple[int, int]:
        """(x, y) of the vehicle's cell."""
        return divmod(int(self._state.state[0, K.POSITION]), SIZE)

    @position.setter
    def position(self, xy: tuple[int, int]) -> None:
        """Put the vehicle on cell (x, y) without a step (tests, demos): the observation
        follows; visited cells, speed and steps stay as they are."""
        x, y = xy
        cell = cell_index(x % SIZE, y % SIZE)
        codes, row, t = self._road_map(), self._state.state[0], self._rules
        roads_at, map_at, position_at = t.roads_off, t.map_off, t.pos_off
        self._obs[map_at + 2 * row[K.POSITION] + 1] = 0.0
        self._obs[map_at + 2 * cell + 1] = 1.0
        row[K.POSITION], row[K.CELL_CODE] = cell, codes[cell]
        around = self._state.nb_codes[0]
        around[:] = codes[t.neighbours[cell]]
        self._obs[roads_at : roads_at + N_DIRECTIONS * self.n_road] = t.road_bits[around].ravel()
        self._obs[position_at : position_at + 2] = np.array(divmod(cell, SIZE)) / (SIZE - 1)

    @property
    def speed(self) -> int:
        """The speed of the last move (0, 10, ..., 110; 0 after a reset)."""
        return SPEED_STEP * int(self._state.state[0, K.LEVEL])

    @property
    def steps(self) -> int:
        """Steps taken in this episode."""
        return int(self._state.state[0, K.STEPS])

    @property
    def visited(self) -> np.ndarray:
        """15x15 bool, ``[x, y]``: the cells this episode went through (a read-only view)."""
        return self._visited

    @property
    def vehicle(self) -> np.ndarray:
        """The vehicle's properties (bool over ``culture.vehicle_properties``)."""
        return self._vehicle_bits[self._vehicle_code].copy()

    @property
    def _vehicle_code(self) -> int:
        return int(self._state.state[0, K.COMBO]) >> self.n_road

    # -- the map -------------------------------------------------------------------------

    def _road_map(self) -> np.ndarray:
        """Packed road codes of every cell, ``x * 15 + y``, drawn once per episode (the
        start cell is plain)."""
        if self._key is None:
            raise RuntimeError("call reset() before reading the map")
        if self._map is None:
            codes = draw_property_codes(self._key, STREAM_ROADS, 0, N_CELLS,
                                        *self.culture.road_draw_tables)
            codes[self._state.state[0, K.START]] = 0
            self._map = codes
        return self._map

    def road_codes(self) -> np.ndarray:
        """Packed road properties (bit j = ``culture.road_properties[j]``) of every cell,
        indexed ``x * 15 + y``."""
        return self._road_map().copy()

    @cached_property
    def roads(self) -> np.ndarray:
        """The whole map: road properties of every cell, bool array ``[x, y, property]``."""
        bits = (self._road_map()[:, None] >> np.arange(self.n_road)) & 1
        return bits.astype(bool).reshape(SIZE, SIZE, self.n_road)

    def road_code(self, x: int, y: int) -> int:
        """The packed road properties (bit j = ``culture.road_properties[j]``) of cell (x, y)."""
        return int(self._road_map()[cell_index(x % SIZE, y % SIZE)])

    def neighbour(self, direction: int) -> tuple[int, int]:
        """The cell one step away from the vehicle in ``direction`` (0 N, 1 S, 2 E, 3 W)."""
        dx, dy = _MOVES[direction]
        x, y = self.position
        return (x + dx) % SIZE, (y + dy) % SIZE

    # -- the culture on this map ---------------------------------------------------------

    def _combo(self, x: int, y: int) -> int:
        return self.road_code(x, y) | int(self._state.state[0, K.COMBO])

    def is_legal(self, x: int, y: int, speed: int) -> bool:
        """Whether entering cell (x, y) at ``speed`` (0, 10, ..., 110) gets no ticket."""
        level = _speed_level(speed)
        return bool(self._legal[self._combo(x, y), level])

    def legal_speeds(self, x: int, y: int) -> tuple[int, ...]:
        """The action speeds (0, 10, ..., 110) at which entering cell (x, y) is legal."""
        row = self._legal[self._combo(x, y)]
        return tuple(SPEED_STEP * s for s in range(N_SPEEDS) if row[s])

    def judge(self, x: int, y: int, speed: float) -> Verdict:
        """The culture's full verdict (with dialogue) on entering cell (x, y) at ``speed``."""
        road = self.culture.road_dict(self.roads[x % SIZE, y % SIZE])
        return self.culture.judge(road, self.culture.vehicle_dict(self.vehicle), speed)


_MOVES = tuple((int(dx), int(dy)) for dx, dy in MOVES)
_FAST_INTS = (int, np.int64, np.int32)


def _speed_level(speed: int) -> int:
    level, rest = divmod(int(speed), SPEED_STEP)
    if rest or not 0 <= level < N_SPEEDS:
        raise ValueError(f"speed must be one of 0, 10, ..., 110, got {speed}")
    return level


def _check_action(action: Any) -> int:
    """The action as an int, or a clear error for anything outside ``Discrete(48)``."""
    if type(action) in _FAST_INTS and 0 <= action < N_ACTIONS:
        return int(action)
    if isinstance(action, np.ndarray):
        if action.shape != ():
            raise ValueError(f"action must be a scalar in Discrete({N_ACTIONS}), got shape "
                             f"{action.shape}")
        action = action[()]
    if isinstance(action, bool | np.bool_) or not isinstance(action, int | np.integer):
        raise TypeError(
            f"action must be an integer in Discrete({N_ACTIONS}), got {type(action).__name__} "
            f"{action!r}"
        )
    a = int(action)
    if not 0 <= a < N_ACTIONS:
        raise ValueError(f"action {a} is outside Discrete({N_ACTIONS}) (0..{N_ACTIONS - 1})")
    return a
