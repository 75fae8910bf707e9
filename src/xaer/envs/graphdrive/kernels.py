"""Compiled GraphDrive dynamics shared by the single and the vectorised environment.

The state of a batch of N environments lives in a few NumPy arrays (``EnvArrays``);
every kernel works on env ``i`` of those arrays, so a single environment is the batch of
size one and both versions run exactly the same arithmetic. Everything random in an
episode is a function of its episode key (``xaer.rng``): the map (``roadnet``), the vehicle
and the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from xaer.cultures import Culture
from xaer.envs.graphdrive.roadnet import (
    MAP_SIZE,
    MAX_DEGREE,
    MAX_ROADS,
    N_JUNCTIONS,
    draw_network_into,
)
from xaer.envs.labels import (
    IS_IN_JUNCTION,
    IS_IN_NEW_JUNCTION,
    IS_IN_OLD_JUNCTION,
    MOVING_FORWARD,
    NOT_VISITING_NEW_ROADS,
    OFF_ROAD,
    U_TURNING,
    ticket_label,
)
from xaer.rng import draw_property_code, draw_uniform, mix64

WHEELBASE = 0.35
DT = 0.25
MIN_SPEED = 0.2
MAX_SPEED = 1.2
SPEED_RANGE = 1.0  # MAX_SPEED - MIN_SPEED, written exactly so the minimum speed maps to 0
MAX_STEER = math.pi / 4.0  # 45 degrees
MAX_ACCELERATION = 1.0
MAX_DECELERATION = 7.0
JUNCTION_RADIUS = 1.0
MAX_DISTANCE_TO_ROAD = 0.5
MAX_STEPS = 512
CULTURE_MAX_SPEED = 120.0

STREAM_VEHICLE = 4
STREAM_START = 5

# columns of ``car`` (float64) and ``stat`` (int64)
X, Y, HEADING, SPEED, STEER, DIST = range(6)
ROAD, LAST, GOAL, STEPS, VEHICLE, NJ, NR, NVISITED, CLOSEST, INJ = range(10)
# entries of ``bits`` (label bit of each fixed row; -1 where the version has none)
B_JUNCTION, B_NEW, B_OLD, B_UTURN, B_OFFROAD, B_VISITED, B_FORWARD = range(7)


class Rules(NamedTuple):
    """What the kernels know of one culture and reward version, read-only: legal moves and
    ticket masks per (combo, speed interval), the speed thresholds, the bits of the fixed
    labels, the draw tables and the property counts."""

    ok: np.ndarray
    ticket_masks: np.ndarray
    thresholds: np.ndarray
    bits: np.ndarray
    road_probs: np.ndarray
    road_unless: np.ndarray
    vehicle_probs: np.ndarray
    vehicle_unless: np.ndarray
    n_road: int
    n_vehicle: int
    sparse: bool


@dataclass(frozen=True)
class GraphDriveTables:
    """Everything a kernel needs to know about the culture and the reward version: the
    kernels' :class:`Rules`, and the culture and labels they came from."""

    culture: Culture
    labels: tuple[str, ...]
    rules: Rules

    @property
    def n_road(self) -> int:
        """Road properties of the culture."""
        return self.rules.n_road

    @property
    def n_vehicle(self) -> int:
        """Vehicle properties of the culture."""
        return self.rules.n_vehicle

    @property
    def road_width(self) -> int:
        """Floats per road row of the observation: 2 end points, properties, visited."""
        return 4 + self.n_road + 1

    @property
    def obs_size(self) -> int:
        """Length of the flat observation."""
        return 9 * self.road_width + 5 + self.n_vehicle

    @classmethod
    def build(cls, culture: Culture, sparse: bool) -> GraphDriveTables:
        """Compile the tables of ``culture`` for the dense or sparse reward version."""
        compiled = culture.compiled
        tickets = [ticket_label(k) for k in compiled.ticket_arguments]
        if sparse:
            labels = (IS_IN_NEW_JUNCTION, IS_IN_OLD_JUNCTION, U_TURNING, OFF_ROAD, *tickets,
                      MOVING_FORWARD)
        else:
            labels = (IS_IN_JUNCTION, U_TURNING, OFF_ROAD, *tickets, NOT_VISITING_NEW_ROADS,
                      MOVING_FORWARD)
        if len(labels) > 64:
            raise ValueError(f"culture {culture.name!r} needs {len(labels)} labels; at most 64")
        index = {label: i for i, label in enumerate(labels)}
        fixed = (IS_IN_JUNCTION, IS_IN_NEW_JUNCTION, IS_IN_OLD_JUNCTION, U_TURNING, OFF_ROAD,
                 NOT_VISITING_NEW_ROADS, MOVING_FORWARD)
        bits = np.array([index.get(label, -1) for label in fixed], dtype=np.int64)
        arg_bit = {k: index[ticket_label(k)] for k in compiled.ticket_arguments}
        expl_masks = np.array(
            [sum(1 << arg_bit[k] for k in e if k in arg_bit) for e in compiled.explanations],
            dtype=np.uint64,
        )
        ticket_masks = np.where(compiled.ok, np.uint64(0), expl_masks[compiled.explanation_id])
        rp, ru = culture.road_draw_tables
        vp, vu = culture.vehicle_draw_tables
        rules = Rules(
            ok=np.ascontiguousarray(compiled.ok),
            ticket_masks=np.ascontiguousarray(ticket_masks.astype(np.uint64)),
            thresholds=np.ascontiguousarray(compiled.speed_thresholds, dtype=np.float64),
            bits=bits, road_probs=rp, road_unless=ru, vehicle_probs=vp, vehicle_unless=vu,
            n_road=compiled.n_road, n_vehicle=compiled.n_vehicle, sparse=sparse)
        return cls(culture=culture, labels=labels, rules=rules)


class EnvArrays(NamedTuple):
    """The arrays holding N GraphDrive environments, changed in place by the kernels: each
    map (junction positions, road ends and property codes, the roads at each junction and
    their number), the roads and junctions visited, the car (``X`` ... ``DIST``) and its
    tracking counters (``NJ`` ... ``INJ``)."""

    jxy: np.ndarray
    ends: np.ndarray
    codes: np.ndarray
    jroads: np.ndarray
    jdeg: np.ndarray
    vroad: np.ndarray
    vjunc: np.ndarray
    car: np.ndarray
    stat: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> EnvArrays:
        """The arrays of ``n`` environments before their first reset."""
        return cls(np.zeros((n, N_JUNCTIONS, 2)),
                   np.full((n, MAX_ROADS, 2), -1, dtype=np.int64),
                   np.zeros((n, MAX_ROADS), dtype=np.int64),
                   np.full((n, N_JUNCTIONS, MAX_DEGREE), -1, dtype=np.int64),
                   np.zeros((n, N_JUNCTIONS), dtype=np.int64),
                   np.zeros((n, MAX_ROADS), dtype=np.bool_),
                   np.zeros((n, N_JUNCTIONS), dtype=np.bool_), np.zeros((n, 6)),
                   np.zeros((n, 10), dtype=np.int64))


class StepOutputs(NamedTuple):
    """What one vector step writes besides the env arrays: the envs waiting for a reset (next
    step), rewards, terminated, truncated, label masks and (same-step autoreset) final
    observations and their flags."""

    pending: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    masks: np.ndarray
    final_obs: np.ndarray
    has_final: np.ndarray


@nb.njit(cache=True, inline="always")
def episode_key(seed_key: np.uint64, episode: int) -> np.uint64:
    """The key of episode ``episode`` of a seed key (as ``xaer.rng.episode_keys``)."""
    return mix64(seed_key ^ mix64(np.uint64(episode)))


@nb.njit(cache=True, inline="always")
def segment_distance(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from point p to the segment a-b."""
    dx = bx - ax
    dy = by - ay
    t = ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)
    if t < 0.0:
        t = 0.0
    elif t > 1.0:
        t = 1.0
    qx = ax + t * dx - px
    qy = ay + t * dy - py
    return math.sqrt(qx * qx + qy * qy)


@nb.njit(cache=True)
def _road_distance(
    i: int, r: int, x: float, y: float, jxy: np.ndarray, ends: np.ndarray,
) -> float:
    a = ends[i, r, 0]
    b = ends[i, r, 1]
    return segment_distance(x, y, jxy[i, a, 0], jxy[i, a, 1], jxy[i, b, 0], jxy[i, b, 1])


@nb.njit(cache=True)
def place_car(i: int, key: np.uint64, start: int, heading: float, road: int,
              env: EnvArrays) -> None:
    """Put the car of env ``i`` on its start junction; negative ``start``/``road`` and a NaN
    ``heading`` are drawn from the episode ``key``."""
    jxy, ends, codes, jroads, jdeg, vroad, vjunc, car, stat = env
    nj = stat[i, NJ]
    if start < 0:
        start = min(int(draw_uniform(key, STREAM_START, 0) * nj), nj - 1)
    if math.isnan(heading):
        heading = -math.pi + 2.0 * math.pi * draw_uniform(key, STREAM_START, 1)
    if road < 0:
        deg = jdeg[i, start]
        road = jroads[i, start, min(int(draw_uniform(key, STREAM_START, 2) * deg), deg - 1)]
    x = jxy[i, start, 0]
    y = jxy[i, start, 1]
    car[i, X] = x
    car[i, Y] = y
    car[i, HEADING] = heading
    car[i, SPEED] = MIN_SPEED
    car[i, STEER] = 0.0
    car[i, DIST] = _road_distance(i, road, x, y, jxy, ends)
    stat[i, ROAD] = road
    stat[i, LAST] = -1
    stat[i, GOAL] = -1
    stat[i, STEPS] = 0
    stat[i, NVISITED] = 1
    stat[i, CLOSEST] = start
    stat[i, INJ] = 1
    for r in range(MAX_ROADS):
        vroad[i, r] = False
    for j in range(N_JUNCTIONS):
        vjunc[i, j] = False
    vjunc[i, start] = True


@nb.njit(cache=True)
def reset_env(i: int, key: np.uint64, env: EnvArrays, rules: Rules) -> None:
    """Draw episode ``key`` (map, vehicle, start) into env ``i``."""
    jxy, ends, codes, jroads, jdeg, stat = (env.jxy, env.ends, env.codes, env.jroads, env.jdeg,
                                            env.stat)
    road_probs, road_unless = rules.road_probs, rules.road_unless
    n_roads, _ = draw_network_into(key, road_probs, road_unless, jxy[i], ends[i], codes[i],
                                   jroads[i], jdeg[i])
    for r in range(n_roads, MAX_ROADS):
        ends[i, r, 0] = -1
        ends[i, r, 1] = -1
        codes[i, r] = 0
    stat[i, NJ] = N_JUNCTIONS
    stat[i, NR] = n_roads
    stat[i, VEHICLE] = draw_property_code(key, STREAM_VEHICLE, 0, rules.vehicle_probs,
                                          rules.vehicle_unless)
    place_car(i, key, -1, np.nan, -1, env)


@nb.njit(cache=True)
def step_env(i: int, steer_action: float, acc_action: float, env: EnvArrays,
             rules: Rules) -> tuple[float, bool, bool, np.uint64]:
    """Advance env ``i`` by one step; returns (reward, terminated, truncated, label mask).

    One function on purpose: the step is one pass of compiled code over one env's arrays
    (kinematics, road and junction bookkeeping, the culture's verdict, the reward row), and
    splitting it into calls that hand these locals back and forth would cost each step."""
    jxy, ends, codes, jroads, jdeg, vroad, vjunc, car, stat = env
    ok, ticket_masks, thresholds = rules.ok, rules.ticket_masks, rules.thresholds
    bits = rules.bits
    n_road, sparse = rules.n_road, rules.sparse
    # kinematics: speed first (clipped), then heading, then position
    acc = acc_action * MAX_ACCELERATION if acc_action >= 0.0 else acc_action * MAX_DECELERATION
    v = car[i, SPEED] + acc * DT
    if v < MIN_SPEED:
        v = MIN_SPEED
    elif v > MAX_SPEED:
        v = MAX_SPEED
    steer = steer_action * MAX_STEER
    theta = car[i, HEADING] + v * math.tan(steer) / WHEELBASE * DT
    theta -= 2.0 * math.pi * math.floor((theta + math.pi) / (2.0 * math.pi))
    px = car[i, X]
    py = car[i, Y]
    x = px + v * DT * math.cos(theta)
    y = py + v * DT * math.sin(theta)
    car[i, X] = x
    car[i, Y] = y
    car[i, HEADING] = theta
    car[i, SPEED] = v
    car[i, STEER] = steer

    # road tracking
    road = stat[i, ROAD]
    goal = stat[i, GOAL]
    if goal < 0:
        best = road
        best_d = np.inf
        for s in range(2):
            jj = ends[i, road, s]
            for k in range(jdeg[i, jj]):
                r = jroads[i, jj, k]
                d = _road_distance(i, r, x, y, jxy, ends)
                if d < best_d:
                    best_d = d
                    best = r
        road = best
        dist = best_d
    else:
        dist = _road_distance(i, road, x, y, jxy, ends)
    a = ends[i, road, 0]
    b = ends[i, road, 1]
    dax = x - jxy[i, a, 0]
    day = y - jxy[i, a, 1]
    dbx = x - jxy[i, b, 0]
    dby = y - jxy[i, b, 1]
    da = math.sqrt(dax * dax + day * day)
    db = math.sqrt(dbx * dbx + dby * dby)
    if da <= db:
        closest, other, dc = a, b, da
    else:
        closest, other, dc = b, a, db
    in_junction = dc <= JUNCTION_RADIUS
    acquired = False
    last = stat[i, LAST]
    if in_junction:
        if not vjunc[i, closest]:
            vjunc[i, closest] = True
            stat[i, NVISITED] += 1
            acquired = True
        goal = -1
        if last >= 0:
            vroad[i, last] = True
    elif road != last:
        last = road
        goal = other
    stat[i, ROAD] = road
    stat[i, LAST] = last
    stat[i, GOAL] = goal
    stat[i, CLOSEST] = closest
    stat[i, INJ] = 1 if in_junction else 0
    car[i, DIST] = dist
    stat[i, STEPS] += 1

    # reward: first matching row wins
    reward = 0.0
    terminated = False
    mask = np.uint64(0)
    if in_junction:
        if sparse:
            if acquired:
                reward = 1.0
                mask = np.uint64(1) << np.uint64(bits[B_NEW])
            else:
                mask = np.uint64(1) << np.uint64(bits[B_OLD])
        else:
            mask = np.uint64(1) << np.uint64(bits[B_JUNCTION])
    else:
        closer = False
        if goal >= 0:
            gx = jxy[i, goal, 0]
            gy = jxy[i, goal, 1]
            before = math.sqrt((gx - px) * (gx - px) + (gy - py) * (gy - py))
            after = math.sqrt((gx - x) * (gx - x) + (gy - y) * (gy - y))
            closer = before - after > 0.0
        if not closer:
            reward = -1.0
            terminated = True
            mask = np.uint64(1) << np.uint64(bits[B_UTURN])
        elif dist >= MAX_DISTANCE_TO_ROAD:
            reward = -1.0
            terminated = True
            mask = np.uint64(1) << np.uint64(bits[B_OFFROAD])
        else:
            speed = CULTURE_MAX_SPEED * (v - MIN_SPEED) / SPEED_RANGE
            interval = 0
            for t in range(thresholds.shape[0]):
                if thresholds[t] < speed:
                    interval += 1
            combo = codes[i, road] | (stat[i, VEHICLE] << n_road)
            if not ok[combo, interval]:
                reward = -1.0
                terminated = True
                mask = ticket_masks[combo, interval]
            elif sparse:
                mask = np.uint64(1) << np.uint64(bits[B_FORWARD])
            elif vroad[i, road]:
                mask = np.uint64(1) << np.uint64(bits[B_VISITED])
            else:
                reward = v / MAX_SPEED
                mask = np.uint64(1) << np.uint64(bits[B_FORWARD])
    truncated = (not terminated) and stat[i, STEPS] >= MAX_STEPS
    return reward, terminated, truncated, mask


@nb.njit(cache=True, inline="always")
def _to_car_frame(
    px: float, py: float, x: float, y: float, cos_t: float, sin_t: float,
) -> tuple[float, float]:
    dx = px - x
    dy = py - y
    lx = (dx * cos_t + dy * sin_t) / MAP_SIZE
    ly = (-dx * sin_t + dy * cos_t) / MAP_SIZE
    return min(1.0, max(-1.0, lx)), min(1.0, max(-1.0, ly))


@nb.njit(cache=True, inline="always")  # inlined: a call would refcount the env's arrays
def _write_road(
    out: np.ndarray, base: int, i: int, r: int, first: int, env: EnvArrays, n_road: int,
    x: float, y: float, cos_t: float, sin_t: float,
) -> None:
    jxy, ends, codes, vroad = env.jxy, env.ends, env.codes, env.vroad
    second = ends[i, r, 1] if ends[i, r, 0] == first else ends[i, r, 0]
    ax, ay = _to_car_frame(jxy[i, first, 0], jxy[i, first, 1], x, y, cos_t, sin_t)
    bx, by = _to_car_frame(jxy[i, second, 0], jxy[i, second, 1], x, y, cos_t, sin_t)
    out[base] = ax
    out[base + 1] = ay
    out[base + 2] = bx
    out[base + 3] = by
    code = codes[i, r]
    for p in range(n_road):
        out[base + 4 + p] = (code >> p) & 1
    out[base + 4 + n_road] = 1.0 if vroad[i, r] else 0.0


@nb.njit(cache=True)
def observe_env(i: int, out: np.ndarray, env: EnvArrays, rules: Rules) -> None:
    """Write the flat observation of env ``i`` into ``out`` (float32, obs_size)."""
    jxy, ends, codes, jroads, jdeg, vroad, vjunc, car, stat = env
    n_road, n_vehicle = rules.n_road, rules.n_vehicle
    x = car[i, X]
    y = car[i, Y]
    cos_t = math.cos(car[i, HEADING])
    sin_t = math.sin(car[i, HEADING])
    width = 4 + n_road + 1
    road = stat[i, ROAD]
    closest = stat[i, CLOSEST]
    other = ends[i, road, 1] if ends[i, road, 0] == closest else ends[i, road, 0]
    _write_road(out, 0, i, road, closest, env, n_road, x, y, cos_t, sin_t)
    sort_keys = np.empty((MAX_DEGREE, 4))
    order = np.empty(MAX_DEGREE, dtype=np.int64)
    for blk in range(2):
        jj = closest if blk == 0 else other
        base = width * (1 + MAX_DEGREE * blk)
        deg = jdeg[i, jj]
        jx, jy = _to_car_frame(jxy[i, jj, 0], jxy[i, jj, 1], x, y, cos_t, sin_t)
        for k in range(deg):
            r = jroads[i, jj, k]
            far = ends[i, r, 1] if ends[i, r, 0] == jj else ends[i, r, 0]
            fx, fy = _to_car_frame(jxy[i, far, 0], jxy[i, far, 1], x, y, cos_t, sin_t)
            sort_keys[k, 0] = jx
            sort_keys[k, 1] = jy
            sort_keys[k, 2] = fx
            sort_keys[k, 3] = fy
            # stable insertion by lexicographic order of the end points
            pos = k
            while pos > 0:
                prev = order[pos - 1]
                less = False
                for c in range(4):
                    if sort_keys[k, c] != sort_keys[prev, c]:
                        less = sort_keys[k, c] < sort_keys[prev, c]
                        break
                if not less:
                    break
                order[pos] = prev
                pos -= 1
            order[pos] = k
        for k in range(deg):
            _write_road(out, base + width * k, i, jroads[i, jj, order[k]], jj, env, n_road, x,
                        y, cos_t, sin_t)
        for q in range(base + width * deg, base + width * MAX_DEGREE):
            out[q] = -1.0
    base = 9 * width
    out[base] = car[i, STEER] / MAX_STEER
    out[base + 1] = car[i, SPEED] / MAX_SPEED
    out[base + 2] = min(1.0, car[i, DIST] / MAX_DISTANCE_TO_ROAD)
    out[base + 3] = stat[i, INJ]
    out[base + 4] = stat[i, NVISITED] / stat[i, NJ]
    vehicle = stat[i, VEHICLE]
    for p in range(n_vehicle):
        out[base + 5 + p] = (vehicle >> p) & 1


@nb.njit(cache=True)
def reset_one(key: np.uint64, obs: np.ndarray, env: EnvArrays, rules: Rules) -> None:
    """Reset env 0 to episode ``key`` and write its observation."""
    reset_env(0, key, env, rules)
    observe_env(0, obs, env, rules)


@nb.njit(cache=True)
def step_one(steer_action: float, acc_action: float, obs: np.ndarray, env: EnvArrays,
             rules: Rules) -> tuple[float, bool, bool, np.uint64]:
    """Step env 0 and write its observation; returns (reward, terminated, truncated, mask)."""
    result = step_env(0, steer_action, acc_action, env, rules)
    observe_env(0, obs, env, rules)
    return result


@nb.njit(cache=True, inline="always")
def start_episode(i: int, seed_keys: np.ndarray, episodes: np.ndarray, obs: np.ndarray,
                  env: EnvArrays, rules: Rules) -> None:
    """Draw env ``i``'s episode ``episodes[i]`` of ``seed_keys[i]`` and write its first
    observation."""
    reset_env(i, episode_key(seed_keys[i], episodes[i]), env, rules)
    observe_env(i, obs[i], env, rules)


@nb.njit(cache=True)
def reset_batch(indices: np.ndarray, seed_keys: np.ndarray, episodes: np.ndarray,
                obs: np.ndarray, env: EnvArrays, rules: Rules) -> None:
    """Reset the envs ``indices`` to episode ``episodes[i]`` of ``seed_keys[i]``."""
    for q in range(indices.shape[0]):
        start_episode(indices[q], seed_keys, episodes, obs, env, rules)


@nb.njit(cache=True)
def step_batch(actions: np.ndarray, same_step: bool, seed_keys: np.ndarray,
               episodes: np.ndarray, obs: np.ndarray, env: EnvArrays, out: StepOutputs,
               rules: Rules) -> None:
    """Step every env with auto-reset (NEXT_STEP, or SAME_STEP when ``same_step``)."""
    pending, rewards, terminated, truncated, masks = (out.pending, out.rewards, out.terminated,
                                                      out.truncated, out.masks)
    for i in range(actions.shape[0]):
        if pending[i]:
            episodes[i] += 1
            start_episode(i, seed_keys, episodes, obs, env, rules)
            rewards[i] = 0.0
            terminated[i] = False
            truncated[i] = False
            masks[i] = 0
            pending[i] = False
            continue
        r, te, tr, m = step_env(i, actions[i, 0], actions[i, 1], env, rules)
        rewards[i] = r
        terminated[i] = te
        truncated[i] = tr
        masks[i] = m
        observe_env(i, obs[i], env, rules)
        if te or tr:
            if same_step:
                out.final_obs[i, :] = obs[i, :]
                out.has_final[i] = True
                episodes[i] += 1
                start_episode(i, seed_keys, episodes, obs, env, rules)
            else:
                pending[i] = True
