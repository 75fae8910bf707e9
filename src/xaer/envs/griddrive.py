"""GridDrive: drive a vehicle over a 15x15 toroidal grid of roads without getting a ticket.

Every cell is a road drawn by a culture (CULTURES.md); each step moves one cell in one of
4 directions at one of 12 speeds, and the culture judges the destination. The map, the
vehicle and the start cell are pure functions of the episode key (``xaer.rng``), so the
vectorised version (``xaer.envs.griddrive_vector``) draws exactly the same episodes.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from xaer.cultures import Culture, Verdict, load_culture
from xaer.envs.labels import MOVING_FORWARD, NOT_VISITING_NEW_ROADS, ticket_label
from xaer.rng import draw_property_code, draw_property_codes, draw_uniform, episode_keys, seed_key

SIZE = 15
N_CELLS = SIZE * SIZE
N_DIRECTIONS = 4
N_SPEEDS = 12
N_ACTIONS = N_DIRECTIONS * N_SPEEDS
SPEED_STEP = 10
MAX_SPEED = 120.0
MAX_STEPS = 32
DIRECTIONS = ("N", "S", "E", "W")
#: (dx, dy) of each direction: N y+1, S y-1, E x+1, W x-1.
MOVES = np.array([(0, 1), (0, -1), (1, 0), (-1, 0)], dtype=np.int64)
#: Counter streams of ``xaer.rng`` for the parts of an episode.
STREAM_ROADS = 1
STREAM_VEHICLE = 2
STREAM_START = 3
OBS_MODES = ("flat", "dict")


def cell_index(x: int, y: int) -> int:
    """The index of cell (x, y) in row-major ``[x, y]`` order (the ``xaer.rng`` counter)."""
    return x * SIZE + y


def episode_key(seed_key_: np.uint64, episode: int) -> np.uint64:
    """The key of episode number ``episode`` of a seed key."""
    keys = episode_keys(np.array([seed_key_], dtype=np.uint64), np.array([episode], np.int64))
    return np.uint64(keys[0])


def start_cell(key: np.uint64) -> int:
    """The start cell index of the episode with this key (uniform over the grid)."""
    return min(int(draw_uniform(key, STREAM_START, 0) * N_CELLS), N_CELLS - 1)


def observation_layout(n_road: int, n_vehicle: int) -> dict[str, slice]:
    """Where each part lies in the flat observation: ``vehicle`` (properties, then speed /
    120), ``roads`` (the N, S, E, W neighbours' road properties), ``map`` (15x15x2 visited and
    current position, C order over ``[x, y, channel]``) and ``position`` (x / 14, y / 14)."""
    sizes = {
        "vehicle": n_vehicle + 1,
        "roads": N_DIRECTIONS * n_road,
        "map": N_CELLS * 2,
        "position": 2,
    }
    layout, start = {}, 0
    for name, size in sizes.items():
        layout[name] = slice(start, start + size)
        start += size
    return layout


def explanation_labels(culture: Culture) -> tuple[str, ...]:
    """Every label a GridDrive task with this culture can emit, in a fixed order."""
    tickets = tuple(ticket_label(k) for k in culture.compiled.ticket_arguments)
    return (MOVING_FORWARD, NOT_VISITING_NEW_ROADS, *tickets)


def resolve_culture(culture: str | Culture) -> Culture:
    """A culture object from a built-in name, a file path, or a ``Culture``."""
    return culture if isinstance(culture, Culture) else load_culture(culture)


def action_to_move(action: int) -> tuple[int, int]:
    """(direction index, speed on the culture scale) of an action."""
    return action // N_SPEEDS, SPEED_STEP * (action % N_SPEEDS)


class GridDriveEnv(gym.Env):
    """The GridDrive task (SPEC section 4) for one culture.

    Args:
        culture: ``"easy"``, ``"medium"``, ``"hard"``, a culture file path, or a ``Culture``.
        obs_mode: ``"flat"`` (a float32 ``Box``, for MLP agents) or ``"dict"`` (a ``Dict``
            with ``vehicle``, ``roads``, ``map`` and ``position``).
        render_mode: ``None`` or ``"rgb_array"``.

    Public state for rule-aware policies and tests (valid after ``reset``): ``vehicle``
    (bool vector over ``culture.vehicle_properties``), ``position`` ((x, y)), ``speed``,
    ``visited`` (15x15 bool, ``[x, y]``), ``roads`` (15x15xn_road bool), ``steps``.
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
        self.culture = resolve_culture(culture)
        self.obs_mode = obs_mode
        self.render_mode = render_mode
        compiled = self.culture.compiled
        self.n_road = compiled.n_road
        self.n_vehicle = compiled.n_vehicle
        self.explanation_labels: tuple[str, ...] = explanation_labels(self.culture)
        self.layout = observation_layout(self.n_road, self.n_vehicle)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = self._make_observation_space()

        self._road_tables = self.culture.road_draw_tables
        self._vehicle_tables = self.culture.vehicle_draw_tables
        speeds = SPEED_STEP * np.arange(N_SPEEDS)
        self._interval = compiled.speed_intervals(speeds).tolist()
        self._ok = compiled.ok
        self._explanation_id = compiled.explanation_id
        # ticket labels in ``explanation_labels`` order, so a tuple equals its decoded mask
        order = {label: i for i, label in enumerate(self.explanation_labels)}
        self._tickets = tuple(
            tuple(sorted((ticket_label(k) for k in e), key=lambda x: order.get(x, len(order))))
            for e in compiled.explanations
        )
        self._road_bits = (
            (np.arange(1 << self.n_road)[:, None] >> np.arange(self.n_road)) & 1
        ).astype(np.float32)

        self._seed_key: np.uint64 | None = None
        self.episode = -1
        self._codes: np.ndarray | None = None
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

    # -- episode state -------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode: ``seed=s`` gives episode 0 of seed ``s``; without a seed, the
        next episode of the current seed (the first seed key then comes from
        ``self.np_random``)."""
        super().reset(seed=seed)
        if seed is not None:
            self._seed_key = seed_key(seed)
            self.episode = 0
        elif self._seed_key is None:
            self._seed_key = np.uint64(self.np_random.integers(0, 2**64, dtype=np.uint64))
            self.episode = 0
        else:
            self.episode += 1
        key = episode_key(self._seed_key, self.episode)
        codes = draw_property_codes(key, STREAM_ROADS, 0, N_CELLS, *self._road_tables)
        start = start_cell(key)
        codes[start] = 0
        self._codes = codes
        self._vehicle_code = int(draw_property_code(key, STREAM_VEHICLE, 0, *self._vehicle_tables))
        self.vehicle = ((self._vehicle_code >> np.arange(self.n_vehicle)) & 1).astype(bool)
        self._combo_base = self._vehicle_code << self.n_road
        self.position: tuple[int, int] = divmod(start, SIZE)
        self.visited = np.zeros((SIZE, SIZE), dtype=bool)
        self.visited[self.position] = True
        self.speed = 0
        self.steps = 0
        self._done = False
        self.__dict__.pop("roads", None)
        return self._observation(), {}

    @cached_property
    def roads(self) -> np.ndarray:
        """The whole map: road properties of every cell, bool array ``[x, y, property]``."""
        if self._codes is None:
            raise RuntimeError("call reset() before reading the map")
        bits = (self._codes[:, None] >> np.arange(self.n_road)) & 1
        return bits.astype(bool).reshape(SIZE, SIZE, self.n_road)

    def road_code(self, x: int, y: int) -> int:
        """The packed road properties (bit j = ``culture.road_properties[j]``) of cell (x, y)."""
        return int(self._codes[cell_index(x % SIZE, y % SIZE)])

    def neighbour(self, direction: int) -> tuple[int, int]:
        """The cell one step away from the vehicle in ``direction`` (0 N, 1 S, 2 E, 3 W)."""
        dx, dy = MOVES[direction]
        return int((self.position[0] + dx) % SIZE), int((self.position[1] + dy) % SIZE)

    # -- the culture on this map ---------------------------------------------------------

    def is_legal(self, x: int, y: int, speed: int) -> bool:
        """Whether entering cell (x, y) at ``speed`` (0, 10, ..., 110) gets no ticket."""
        level = _speed_level(speed)
        combo = self.road_code(x, y) | self._combo_base
        return bool(self._ok[combo, self._interval[level]])

    def legal_speeds(self, x: int, y: int) -> tuple[int, ...]:
        """The action speeds (0, 10, ..., 110) at which entering cell (x, y) is legal."""
        combo = self.road_code(x, y) | self._combo_base
        row = self._ok[combo]
        return tuple(SPEED_STEP * s for s in range(N_SPEEDS) if row[self._interval[s]])

    def judge(self, x: int, y: int, speed: float) -> Verdict:
        """The culture's full verdict (with dialogue) on entering cell (x, y) at ``speed``."""
        road = self.culture.road_dict(self.roads[x % SIZE, y % SIZE])
        return self.culture.judge(road, self.culture.vehicle_dict(self.vehicle), speed)

    # -- stepping ------------------------------------------------------------------------

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Move one cell; reward and ``info["explanation"]`` as SPEC section 4."""
        a = _check_action(action)
        if self._codes is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over (terminated or truncated); call reset()")
        direction, speed = action_to_move(a)
        x, y = self.neighbour(direction)
        self.position = (x, y)
        self.speed = speed
        self.steps += 1
        combo = int(self._codes[cell_index(x, y)]) | self._combo_base
        interval = self._interval[a % N_SPEEDS]
        terminated = False
        if not self._ok[combo, interval]:
            reward, terminated = -1.0, True
            explanation = self._tickets[self._explanation_id[combo, interval]]
        elif self.visited[x, y]:
            reward, explanation = 0.0, (NOT_VISITING_NEW_ROADS,)
        else:
            reward, explanation = (speed + 1) / MAX_SPEED, (MOVING_FORWARD,)
        self.visited[x, y] = True
        truncated = not terminated and self.steps >= MAX_STEPS
        self._done = terminated or truncated
        return self._observation(), reward, terminated, truncated, {"explanation": explanation}

    def _observation(self) -> Any:
        x, y = self.position
        vehicle = np.empty(self.n_vehicle + 1, dtype=np.float32)
        vehicle[:-1] = self.vehicle
        vehicle[-1] = self.speed / MAX_SPEED
        cells = [cell_index(*self.neighbour(d)) for d in range(N_DIRECTIONS)]
        roads = self._road_bits[self._codes[cells]]
        grid = np.zeros((SIZE, SIZE, 2), dtype=np.float32)
        grid[..., 0] = self.visited
        grid[x, y, 1] = 1.0
        position = np.array([x, y], dtype=np.float32) / (SIZE - 1)
        if self.obs_mode == "dict":
            return {
                "vehicle": vehicle,
                "roads": roads.astype(np.int8),
                "map": grid.astype(np.int8),
                "position": position,
            }
        return np.concatenate([vehicle, roads.ravel(), grid.ravel(), position])

    # -- rendering -----------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        """An RGB frame (``render_mode="rgb_array"``): cells coloured by legality for this
        vehicle with their legal speed range, visited cells, and the vehicle."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; returning None")
            return None
        if self._codes is None:
            raise RuntimeError("call reset() before render()")
        from xaer.envs.griddrive_render import render_frame

        return render_frame(self)


def _speed_level(speed: int) -> int:
    level, rest = divmod(int(speed), SPEED_STEP)
    if rest or not 0 <= level < N_SPEEDS:
        raise ValueError(f"speed must be one of 0, 10, ..., 110, got {speed}")
    return level


def _check_action(action: Any) -> int:
    """The action as an int, or a clear error for anything outside ``Discrete(48)``."""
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
