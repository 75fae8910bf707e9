"""Compiled kernels of GridDrive: step and reset N environments in one call (N = 1 for
``GridDriveEnv``), drawing road cells lazily and updating the observation rows incrementally.

A map is a pure function of its episode key, so a kernel draws only the cells it needs:
the 4 neighbours of the vehicle (what the observation shows and where the next step can
go). A reset draws the vehicle, the start cell and 4 cells; a step reuses the cell it left
and draws at most 3. The 450 map floats of an observation row are touched only where they
change: the visited and position channels of the cells the episode went through.

Draws give exactly ``xaer.rng.draw_property_code``'s bits with half its hashing:
``draw_bits(key, stream, i) = mix64(key ^ counter_hash(stream, i))`` and the counter hash
does not depend on the key, so it is tabulated once per index (``DrawTables``), and
``uniform < p`` is tested as the integer comparison ``bits >> 11 < ceil(p * 2**53)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from xaer.cultures import Culture
from xaer.envs.griddrive.layout import (
    MAX_SPEED,
    MAX_STEPS,
    MOVING_FORWARD_MASK,
    N_CELLS,
    N_DIRECTIONS,
    N_SPEEDS,
    NOT_VISITING_NEW_ROADS_MASK,
    SIZE,
    SPEED_STEP,
    STREAM_ROADS,
    STREAM_START,
    STREAM_VEHICLE,
    explanation_labels,
    observation_layout,
)
from xaer.envs.labels import ticket_label
from xaer.rng import counter_hash, mix64

_S11 = np.uint64(11)
_TO_UNIT = 2.0**-53


def neighbour_table() -> np.ndarray:
    """(225, 4) cell index of the N, S, E, W neighbour of each cell (toroidal)."""
    cells = np.arange(N_CELLS)
    x, y = cells // SIZE, cells % SIZE
    table = np.empty((N_CELLS, 4), dtype=np.int64)
    table[:, 0] = x * SIZE + (y + 1) % SIZE
    table[:, 1] = x * SIZE + (y - 1) % SIZE
    table[:, 2] = ((x + 1) % SIZE) * SIZE + y
    table[:, 3] = ((x - 1) % SIZE) * SIZE + y
    return table


@nb.njit(cache=True, inline="always")
def episode_key_of(seed_key: np.uint64, episode: np.int64) -> np.uint64:
    """The key of one (seed key, episode number) pair, as ``xaer.rng.episode_keys``."""
    return mix64(seed_key ^ mix64(np.uint64(episode)))


def inner_hashes(stream: int, count: int) -> np.ndarray:
    """``xaer.rng.counter_hash(stream, i)`` for i < count: the key-independent half of
    ``draw_bits``."""
    return _inner_hashes(np.uint64(stream), count)


@nb.njit(cache=True)
def _inner_hashes(stream, count):
    out = np.empty(count, dtype=np.uint64)
    for i in range(count):
        out[i] = counter_hash(stream, np.uint64(i))
    return out


def thresholds(probs: np.ndarray) -> np.ndarray:
    """``ceil(p * 2**53)``: ``draw_uniform < p`` exactly when ``bits >> 11`` is below it."""
    return np.ceil(np.asarray(probs, dtype=np.float64) * 2.0**53).astype(np.uint64)


class DrawTables:
    """Tabulated inner hashes and integer thresholds of one culture's GridDrive draws."""

    def __init__(self, road_probs: np.ndarray, road_unless: np.ndarray,
                 vehicle_probs: np.ndarray, vehicle_unless: np.ndarray) -> None:
        self.road_inner = inner_hashes(STREAM_ROADS, N_CELLS * len(road_probs))
        self.road_thresholds = thresholds(road_probs)
        self.road_unless = np.asarray(road_unless, dtype=np.int64)
        self.vehicle_inner = inner_hashes(STREAM_VEHICLE, len(vehicle_probs))
        self.vehicle_thresholds = thresholds(vehicle_probs)
        self.vehicle_unless = np.asarray(vehicle_unless, dtype=np.int64)
        self.start_inner = inner_hashes(STREAM_START, 1)


#: Columns of the int64 ``state`` rows: the vehicle's cell, its speed level (action speed /
#: 10), steps taken, cells in the trail, vehicle bits shifted above the road bits (the high
#: part of a culture combo), the road code of the vehicle's cell, and the start cell.
POSITION, LEVEL, STEPS, TRAIL, COMBO, CELL_CODE, START = range(7)
N_STATE = 7


class Rules(NamedTuple):
    """What the kernels know of one culture and the observation layout, read-only: the
    verdict table and label masks, the draw tables, the road-bit rows, the neighbour table
    and the layout's sizes and offsets (a named tuple of arrays and numbers, as the replay
    engine's state, which numba types once and caches)."""

    verdict_id: np.ndarray      # [combo, speed level] -> -1 (legal) or explanation id
    id_masks: np.ndarray        # explanation id -> label bit mask
    road_inner: np.ndarray
    road_limits: np.ndarray
    road_unless: np.ndarray
    vehicle_inner: np.ndarray
    vehicle_limits: np.ndarray
    vehicle_unless: np.ndarray
    start_inner: np.ndarray
    road_bits: np.ndarray       # road code -> its bits as floats
    neighbours: np.ndarray      # [cell, direction] -> cell
    n_road: int
    n_vehicle: int
    roads_off: int
    map_off: int
    pos_off: int


class EnvArrays(NamedTuple):
    """The arrays holding N GridDrive environments, changed in place by the kernels: seed
    keys and episode numbers, ``state`` rows (columns ``POSITION`` ... ``START``), visited
    cells, the trail of visited cells (to clear them at the next reset), the road codes of
    the 4 neighbours, observation rows."""

    seed_keys: np.ndarray
    episodes: np.ndarray
    state: np.ndarray
    visited: np.ndarray
    trail: np.ndarray
    nb_codes: np.ndarray
    obs: np.ndarray

    @classmethod
    def zeros(cls, n: int, obs_size: int) -> EnvArrays:
        """The arrays of ``n`` environments before their first reset."""
        return cls(np.zeros(n, dtype=np.uint64), np.zeros(n, dtype=np.int64),
                   np.zeros((n, N_STATE), dtype=np.int64),
                   np.zeros((n, N_CELLS), dtype=np.bool_),
                   np.zeros((n, MAX_STEPS + 1), dtype=np.int64),
                   np.zeros((n, N_DIRECTIONS), dtype=np.int64),
                   np.zeros((n, obs_size), dtype=np.float32))


class StepOutputs(NamedTuple):
    """What one vector step writes besides the env arrays: the envs waiting for a reset (next
    step), rewards, terminated, truncated, label masks, whether each has an explanation, and
    (same-step autoreset) final observations and their flags."""

    needs_reset: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    masks: np.ndarray
    has_explanation: np.ndarray
    final_obs: np.ndarray
    has_final: np.ndarray


class GridDriveTables:
    """What the kernels need to know about one culture, built once per environment: its
    :class:`Rules`, the explanation labels and the observation layout."""

    def __init__(self, culture: Culture) -> None:
        compiled = culture.compiled
        self.n_road, self.n_vehicle = compiled.n_road, compiled.n_vehicle
        self.labels: tuple[str, ...] = explanation_labels(culture)
        self.layout = observation_layout(self.n_road, self.n_vehicle)
        levels = compiled.speed_intervals(SPEED_STEP * np.arange(N_SPEEDS))
        ok = compiled.ok[:, levels]
        verdict_id = np.where(ok, -1, compiled.explanation_id[:, levels]).astype(np.int32)
        bit = {label: i for i, label in enumerate(self.labels)}
        tickets = [tuple(ticket_label(a) for a in e) for e in compiled.explanations]
        id_masks = np.array(
            [sum(1 << bit[x] for x in e) if set(e) <= bit.keys() else 0 for e in tickets],
            dtype=np.uint64,
        )
        draw = DrawTables(*culture.road_draw_tables, *culture.vehicle_draw_tables)
        road_bits = (
            (np.arange(1 << self.n_road)[:, None] >> np.arange(self.n_road)) & 1
        ).astype(np.float32)
        lay = self.layout
        self.rules = Rules(
            verdict_id, id_masks, draw.road_inner, draw.road_thresholds, draw.road_unless,
            draw.vehicle_inner, draw.vehicle_thresholds, draw.vehicle_unless, draw.start_inner,
            road_bits, neighbour_table(), self.n_road, self.n_vehicle, lay["roads"].start,
            lay["map"].start, lay["position"].start)

    @property
    def obs_size(self) -> int:
        """Length of the flat observation."""
        return self.layout["position"].stop


@nb.njit(cache=True, inline="always")
def _draw_code(key, inner, index, limits, unless):
    """``draw_property_code(key, stream, index, probs, unless)`` from tabulated hashes."""
    n = limits.shape[0]
    base = index * n
    code = np.int64(0)
    for j in range(n):
        if (mix64(key ^ inner[base + j]) >> _S11) < limits[j]:
            code |= np.int64(1) << j
    for j in range(n):
        if code & unless[j]:
            code &= ~(np.int64(1) << j)
    return code


@nb.njit(cache=True, inline="always")
def _cell_code(key, cell, start, inner, limits, unless):
    if cell == start:
        return np.int64(0)
    return _draw_code(key, inner, cell, limits, unless)


@nb.njit(cache=True, inline="always")
def _write_roads(obs, i, roads_off, n_road, codes_row, road_bits):
    for d in range(4):
        code = codes_row[d]
        base = roads_off + d * n_road
        for j in range(n_road):
            obs[i, base + j] = road_bits[code, j]


@nb.njit(cache=True, inline="always")
def _draw_episode(key, vehicle_inner, vehicle_limits, vehicle_unless, start_inner):
    """(vehicle code, start cell) of the episode of ``key``."""
    vcode = _draw_code(key, vehicle_inner, 0, vehicle_limits, vehicle_unless)
    uniform = float(mix64(key ^ start_inner[0]) >> _S11) * _TO_UNIT
    start = np.int64(uniform * N_CELLS)
    if start >= N_CELLS:
        start = N_CELLS - 1
    return vcode, start


@nb.njit(cache=True)
def episode_draws(seed_keys, episodes, rules):
    """(vehicle codes, start cells) of each env's current episode (to check a loaded state
    against what its episode keys give)."""
    n = seed_keys.shape[0]
    vcodes = np.empty(n, dtype=np.int64)
    starts = np.empty(n, dtype=np.int64)
    for i in range(n):
        key = episode_key_of(seed_keys[i], episodes[i])
        vcodes[i], starts[i] = _draw_episode(key, rules.vehicle_inner, rules.vehicle_limits,
                                             rules.vehicle_unless, rules.start_inner)
    return vcodes, starts


@nb.njit(cache=True, inline="always")
def reset_env(i, env, rules):
    """Start episode ``env.episodes[i]`` of env ``i``: clear the last episode's map floats,
    draw vehicle, start cell and its 4 neighbours, and write the observation row."""
    state, visited, trail, obs = env.state, env.visited, env.trail, env.obs
    map_off = rules.map_off
    pos = state[i, POSITION]
    for k in range(state[i, TRAIL]):
        c = trail[i, k]
        visited[i, c] = False
        obs[i, map_off + 2 * c] = 0.0
    obs[i, map_off + 2 * pos + 1] = 0.0

    key = episode_key_of(env.seed_keys[i], env.episodes[i])
    vcode, start = _draw_episode(key, rules.vehicle_inner, rules.vehicle_limits,
                                 rules.vehicle_unless, rules.start_inner)
    state[i, POSITION] = start
    state[i, LEVEL] = 0
    state[i, STEPS] = 0
    state[i, TRAIL] = 1
    state[i, COMBO] = vcode << rules.n_road
    state[i, CELL_CODE] = 0
    state[i, START] = start
    trail[i, 0] = start
    visited[i, start] = True
    obs[i, map_off + 2 * start] = 1.0
    obs[i, map_off + 2 * start + 1] = 1.0
    for j in range(rules.n_vehicle):
        obs[i, j] = np.float32((vcode >> j) & 1)
    obs[i, rules.n_vehicle] = 0.0
    for d in range(4):
        env.nb_codes[i, d] = _cell_code(key, rules.neighbours[start, d], start,
                                        rules.road_inner, rules.road_limits, rules.road_unless)
    _write_roads(obs, i, rules.roads_off, rules.n_road, env.nb_codes[i], rules.road_bits)
    obs[i, rules.pos_off] = np.float32((start // SIZE) / (SIZE - 1))
    obs[i, rules.pos_off + 1] = np.float32((start % SIZE) / (SIZE - 1))


@nb.njit(cache=True)
def reset_all(env, rules):
    """Reset every env to its episode ``env.episodes[i]``."""
    for i in range(env.seed_keys.shape[0]):
        reset_env(i, env, rules)


@nb.njit(cache=True)
def reset_one(seed_key, episode, env, rules):
    """Start episode ``episode`` of ``seed_key`` in env 0; returns the episode key."""
    env.seed_keys[0] = seed_key
    env.episodes[0] = episode
    reset_env(0, env, rules)
    return episode_key_of(seed_key, episode)


@nb.njit(cache=True)
def step_one(a, env, rules):
    """Step env 0 (no autoreset): :func:`step_all` with N = 1; returns (reward, terminated,
    truncated, label mask)."""
    flags = np.zeros(3, dtype=np.bool_)  # needs_reset, has_explanation, has_final
    out = StepOutputs(flags[0:1], np.zeros(1), np.zeros(1, dtype=np.bool_),
                      np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.uint64), flags[1:2],
                      np.zeros((1, 0), dtype=env.obs.dtype), flags[2:3])
    step_all(np.array([a]), False, env, out, rules)
    return out.rewards[0], out.terminated[0], out.truncated[0], out.masks[0]


@nb.njit(cache=True)
def step_all(actions, same_step, env, out, rules):
    """Step every env once (actions already validated).

    With ``same_step`` a finished env's last observation goes to ``out.final_obs`` and it
    resets at once; otherwise it is flagged in ``out.needs_reset`` and resets at its next
    step (which then ignores its action).
    """
    state, visited, trail, nb_codes, obs = (env.state, env.visited, env.trail, env.nb_codes,
                                            env.obs)
    rewards, terminated, truncated, masks = out.rewards, out.terminated, out.truncated, out.masks
    neighbours, map_off, pos_off = rules.neighbours, rules.map_off, rules.pos_off
    n_obs = obs.shape[1]
    for i in range(actions.shape[0]):
        if out.needs_reset[i]:
            out.needs_reset[i] = False
            env.episodes[i] += 1
            reset_env(i, env, rules)
            rewards[i] = 0.0
            terminated[i] = False
            truncated[i] = False
            masks[i] = 0
            out.has_explanation[i] = False
            continue
        a = actions[i]
        direction = a // N_SPEEDS
        level = a % N_SPEEDS
        prev = state[i, POSITION]
        cell = neighbours[prev, direction]
        code = nb_codes[i, direction]
        v = rules.verdict_id[code | state[i, COMBO], level]
        obs[i, map_off + 2 * prev + 1] = 0.0
        steps = state[i, STEPS] + 1
        state[i, POSITION] = cell
        state[i, LEVEL] = level
        state[i, STEPS] = steps
        if v >= 0:
            rewards[i] = -1.0
            terminated[i] = True
            masks[i] = rules.id_masks[v]
        elif visited[i, cell]:
            rewards[i] = 0.0
            terminated[i] = False
            masks[i] = NOT_VISITING_NEW_ROADS_MASK
        else:
            rewards[i] = (SPEED_STEP * level + 1) / MAX_SPEED
            terminated[i] = False
            masks[i] = MOVING_FORWARD_MASK
        if not visited[i, cell]:
            visited[i, cell] = True
            trail[i, state[i, TRAIL]] = cell
            state[i, TRAIL] += 1
            obs[i, map_off + 2 * cell] = 1.0
        obs[i, map_off + 2 * cell + 1] = 1.0
        truncated[i] = (not terminated[i]) and steps >= MAX_STEPS

        prev_code = state[i, CELL_CODE]
        state[i, CELL_CODE] = code
        key = episode_key_of(env.seed_keys[i], env.episodes[i])
        start = state[i, START]
        for d in range(4):
            other = neighbours[cell, d]
            if other == prev:
                nb_codes[i, d] = prev_code
            else:
                nb_codes[i, d] = _cell_code(key, other, start, rules.road_inner,
                                            rules.road_limits, rules.road_unless)
        _write_roads(obs, i, rules.roads_off, rules.n_road, nb_codes[i], rules.road_bits)
        obs[i, rules.n_vehicle] = np.float32(SPEED_STEP * level / MAX_SPEED)
        obs[i, pos_off] = np.float32((cell // SIZE) / (SIZE - 1))
        obs[i, pos_off + 1] = np.float32((cell % SIZE) / (SIZE - 1))
        out.has_explanation[i] = True
        if terminated[i] or truncated[i]:
            if same_step:
                for k in range(n_obs):
                    out.final_obs[i, k] = obs[i, k]
                out.has_final[i] = True
                env.episodes[i] += 1
                reset_env(i, env, rules)
            else:
                out.needs_reset[i] = True
