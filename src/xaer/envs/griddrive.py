"""GridDrive: drive a vehicle over a 15x15 toroidal grid of roads without getting a ticket.

Every cell is a road drawn by a culture (docs/cultures.md); each step moves one cell in one of
4 directions at one of 12 speeds, and the culture judges the destination. The map, the
vehicle and the start cell are pure functions of the episode key (``xaer.rng``), so the
vectorised version (``xaer.envs.griddrive_vector``) draws exactly the same episodes.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, SupportsFloat

import gymnasium as gym
import numba as nb
import numpy as np
from gymnasium import spaces

from xaer.cultures import Culture, Verdict, load_culture
from xaer.envs.episodes import next_episode
from xaer.envs.labels import MOVING_FORWARD, NOT_VISITING_NEW_ROADS, ticket_label
from xaer.rng import (
    draw_property_code,
    draw_property_codes,
    draw_uniform,
    episode_keys,
    mix64,
)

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



def action_to_move(action: int) -> tuple[int, int]:
    """(direction index, speed on the culture scale) of an action."""
    return action // N_SPEEDS, SPEED_STEP * (action % N_SPEEDS)


class GridDriveEnv(gym.Env):
    """The GridDrive task (docs/design.md section 4) for one culture.

    Args:
        culture: ``"easy"``, ``"medium"``, ``"hard"``, a culture file path, or a ``Culture``.
        obs_mode: ``"flat"`` (a float32 ``Box``, for MLP agents) or ``"dict"`` (a ``Dict``
            with ``vehicle``, ``roads``, ``map`` and ``position``).
        render_mode: ``None`` or ``"rgb_array"``.

    ``info["explanation"]`` is a tuple of labels in ``explanation_labels`` order. Public
    state for rule-aware policies and tests (valid after ``reset``): ``vehicle`` (bool
    vector over ``culture.vehicle_properties``), ``position`` ((x, y)), ``speed``,
    ``visited`` (15x15 bool, ``[x, y]``), ``roads`` (15x15xn_road bool), ``steps``.

    Cells are drawn when first needed (the map is a pure function of the episode key), and
    the flat observation is updated in place where it changes, so a reset costs a few cells
    rather than 225.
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
        compiled = self.culture.compiled
        self.n_road = compiled.n_road
        self.n_vehicle = compiled.n_vehicle
        self.explanation_labels: tuple[str, ...] = explanation_labels(self.culture)
        self.layout = observation_layout(self.n_road, self.n_vehicle)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = self._make_observation_space()

        self._road_tables = self.culture.road_draw_tables
        self._vehicle_tables = self.culture.vehicle_draw_tables
        levels = compiled.speed_intervals(SPEED_STEP * np.arange(N_SPEEDS))
        # verdict[combo, speed level]: -1 when legal, else the compact explanation id
        self._verdict = np.where(
            compiled.ok[:, levels], -1, compiled.explanation_id[:, levels]
        ).astype(np.int64)
        # ticket labels in ``explanation_labels`` order, so a tuple equals its decoded mask
        order = {label: i for i, label in enumerate(self.explanation_labels)}
        self._tickets = tuple(
            tuple(sorted((ticket_label(k) for k in e), key=lambda x: order.get(x, len(order))))
            for e in compiled.explanations
        )
        self._road_bits = (
            (np.arange(1 << self.n_road)[:, None] >> np.arange(self.n_road)) & 1
        ).astype(np.float32)
        vehicle_codes = np.arange(1 << self.n_vehicle)[:, None]
        self._vehicle_bits = (vehicle_codes >> np.arange(self.n_vehicle)) & 1 == 1
        self._vehicle_floats = self._vehicle_bits.astype(np.float32)
        self._obs = np.zeros(self.layout["position"].stop, dtype=np.float32)
        self._roads_at = self.layout["roads"].start
        self._map_at = self.layout["map"].start
        self._pos_at = self.layout["position"].start

        self._seed_key: np.uint64 | None = None
        self.episode = -1
        self._key: np.uint64 | None = None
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
        self._seed_key, self.episode = next_episode(seed, self._seed_key, self.episode,
                                                    self.np_random)
        key, start, vcode, *around = _episode_start(
            self._seed_key, self.episode, *self._road_tables, *self._vehicle_tables
        )
        self._key = np.uint64(key)
        self._start = start
        self._codes: list[int] = [-1] * N_CELLS
        self._codes[start] = 0
        x, y = divmod(start, SIZE)
        for (dx, dy), code in zip(_MOVES, around, strict=True):
            self._codes[((x + dx) % SIZE) * SIZE + (y + dy) % SIZE] = code
        self._vehicle_code = vcode
        self.vehicle = self._vehicle_bits[vcode].copy()
        self._combo_base = vcode << self.n_road
        self.position: tuple[int, int] = (x, y)
        self.visited = np.zeros((SIZE, SIZE), dtype=bool)
        self.visited[x, y] = True
        self.speed = 0
        self.steps = 0
        self._done = False
        self.__dict__.pop("roads", None)

        obs = self._obs
        obs.fill(0.0)
        obs[: self.n_vehicle] = self._vehicle_floats[vcode]
        self._write_cell(start, visited=True, here=True)
        self._write_surroundings()
        return self._observation(), {}

    def _code(self, cell: int) -> int:
        code = self._codes[cell]
        if code < 0:
            code = int(draw_property_code(self._key, STREAM_ROADS, cell, *self._road_tables))
            self._codes[cell] = code
        return code

    def road_codes(self) -> np.ndarray:
        """Packed road properties (bit j = ``culture.road_properties[j]``) of every cell,
        indexed ``x * 15 + y``; draws the cells not drawn yet."""
        if self._key is None:
            raise RuntimeError("call reset() before reading the map")
        codes = np.asarray(self._codes, dtype=np.int64)
        missing = codes < 0
        if missing.any():
            drawn = draw_property_codes(self._key, STREAM_ROADS, 0, N_CELLS, *self._road_tables)
            codes[missing] = drawn[missing]
            self._codes = codes.tolist()
        return codes

    @cached_property
    def roads(self) -> np.ndarray:
        """The whole map: road properties of every cell, bool array ``[x, y, property]``."""
        bits = (self.road_codes()[:, None] >> np.arange(self.n_road)) & 1
        return bits.astype(bool).reshape(SIZE, SIZE, self.n_road)

    def road_code(self, x: int, y: int) -> int:
        """The packed road properties (bit j = ``culture.road_properties[j]``) of cell (x, y)."""
        if self._key is None:
            raise RuntimeError("call reset() before reading the map")
        return self._code(cell_index(x % SIZE, y % SIZE))

    def neighbour(self, direction: int) -> tuple[int, int]:
        """The cell one step away from the vehicle in ``direction`` (0 N, 1 S, 2 E, 3 W)."""
        dx, dy = _MOVES[direction]
        x, y = self.position
        return (x + dx) % SIZE, (y + dy) % SIZE

    # -- the culture on this map ---------------------------------------------------------

    def is_legal(self, x: int, y: int, speed: int) -> bool:
        """Whether entering cell (x, y) at ``speed`` (0, 10, ..., 110) gets no ticket."""
        level = _speed_level(speed)
        return self._verdict.item(self.road_code(x, y) | self._combo_base, level) < 0

    def legal_speeds(self, x: int, y: int) -> tuple[int, ...]:
        """The action speeds (0, 10, ..., 110) at which entering cell (x, y) is legal."""
        row = self._verdict[self.road_code(x, y) | self._combo_base]
        return tuple(SPEED_STEP * s for s in range(N_SPEEDS) if row[s] < 0)

    def judge(self, x: int, y: int, speed: float) -> Verdict:
        """The culture's full verdict (with dialogue) on entering cell (x, y) at ``speed``."""
        road = self.culture.road_dict(self.roads[x % SIZE, y % SIZE])
        return self.culture.judge(road, self.culture.vehicle_dict(self.vehicle), speed)

    # -- stepping ------------------------------------------------------------------------

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Move one cell; reward and ``info["explanation"]`` as docs/design.md section 4."""
        a = _check_action(action)
        if self._key is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over (terminated or truncated); call reset()")
        direction, speed = action_to_move(a)
        level = a % N_SPEEDS
        self._write_cell(cell_index(*self.position), here=False)
        x, y = self.neighbour(direction)
        cell = cell_index(x, y)
        self.position = (x, y)
        self.speed = speed
        self.steps += 1
        verdict = self._verdict.item(self._code(cell) | self._combo_base, level)
        terminated = False
        if verdict >= 0:
            reward, terminated = -1.0, True
            explanation = self._tickets[verdict]
        elif self.visited[x, y]:
            reward, explanation = 0.0, (NOT_VISITING_NEW_ROADS,)
        else:
            reward, explanation = (speed + 1) / MAX_SPEED, (MOVING_FORWARD,)
        self.visited[x, y] = True
        self._write_cell(cell, visited=True, here=True)
        self._write_surroundings()
        truncated = not terminated and self.steps >= MAX_STEPS
        self._done = terminated or truncated
        return self._observation(), reward, terminated, truncated, {"explanation": explanation}

    def _write_cell(self, cell: int, here: bool, visited: bool | None = None) -> None:
        at = self._map_at + 2 * cell
        if visited is not None:
            self._obs[at] = visited
        self._obs[at + 1] = here

    def _write_surroundings(self) -> None:
        x, y = self.position
        cells = [((x + dx) % SIZE) * SIZE + (y + dy) % SIZE for dx, dy in _MOVES]
        _write_roads(self._obs, self._roads_at, self._road_bits, *[self._code(c) for c in cells])
        obs = self._obs
        obs[self.n_vehicle] = self.speed / MAX_SPEED
        obs[self._pos_at] = x / (SIZE - 1)
        obs[self._pos_at + 1] = y / (SIZE - 1)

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

    # -- rendering -----------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        """An RGB frame (``render_mode="rgb_array"``): cells coloured by legality for this
        vehicle with their legal speed range, visited cells, and the vehicle."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; returning None")
            return None
        if self._key is None:
            raise RuntimeError("call reset() before render()")
        from xaer.envs.griddrive_render import render_frame

        return render_frame(self)


_MOVES = tuple((int(dx), int(dy)) for dx, dy in MOVES)
_FAST_INTS = (int, np.int64, np.int32)


def _speed_level(speed: int) -> int:
    level, rest = divmod(int(speed), SPEED_STEP)
    if rest or not 0 <= level < N_SPEEDS:
        raise ValueError(f"speed must be one of 0, 10, ..., 110, got {speed}")
    return level


@nb.njit(cache=True)
def _episode_start(
    seed_key_: np.uint64, episode: int, road_probs: np.ndarray, road_unless: np.ndarray,
    vehicle_probs: np.ndarray, vehicle_unless: np.ndarray,
) -> tuple[np.uint64, int, int, int, int, int, int]:
    """(key, start cell, vehicle code, codes of the start's N, S, E, W neighbours) of an
    episode, drawn with ``xaer.rng`` in one compiled call."""
    key = mix64(seed_key_ ^ mix64(np.uint64(episode)))  # as xaer.rng.episode_keys
    start = min(int(draw_uniform(key, STREAM_START, 0) * N_CELLS), N_CELLS - 1)
    vcode = draw_property_code(key, STREAM_VEHICLE, 0, vehicle_probs, vehicle_unless)
    x, y = start // SIZE, start % SIZE
    n = draw_property_code(key, STREAM_ROADS, x * SIZE + (y + 1) % SIZE, road_probs, road_unless)
    s = draw_property_code(key, STREAM_ROADS, x * SIZE + (y - 1) % SIZE, road_probs, road_unless)
    e = draw_property_code(key, STREAM_ROADS, ((x + 1) % SIZE) * SIZE + y, road_probs, road_unless)
    w = draw_property_code(key, STREAM_ROADS, ((x - 1) % SIZE) * SIZE + y, road_probs, road_unless)
    return key, start, vcode, n, s, e, w


@nb.njit(cache=True)
def _write_roads(obs: np.ndarray, at: int, bits: np.ndarray, n: int, s: int, e: int, w: int):
    """Write the road properties of the N, S, E, W neighbours (codes) at ``obs[at:]``."""
    size = bits.shape[1]
    for j in range(size):
        obs[at + j] = bits[n, j]
        obs[at + size + j] = bits[s, j]
        obs[at + 2 * size + j] = bits[e, j]
        obs[at + 3 * size + j] = bits[w, j]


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
