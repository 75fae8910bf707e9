"""GraphDrive: drive a car with continuous steering and acceleration along a random planar
road network, visiting new roads without leaving the road, turning back, or getting a
ticket (docs/graphdrive.md).

The map, the vehicle and the start are pure functions of the episode key (``xaer.rng``);
the dynamics run in compiled kernels (``xaer.envs.graphdrive.kernels``) shared with the
vectorised version (``xaer.envs.graphdrive.vector``), so both produce identical episodes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from xaer.cultures import Culture, load_culture
from xaer.envs.episodes import next_episode
from xaer.envs.graphdrive import kernels as K
from xaer.envs.graphdrive.render import render_frame
from xaer.envs.graphdrive.roadnet import N_JUNCTIONS, RoadNetwork, fill_junction_roads
from xaer.envs.labels import decode
from xaer.envs.specialise import specialised

OPTION_KEYS = ("network", "vehicle", "start", "heading", "road", "visited_roads")



def observation_layout(n_road: int, n_vehicle: int) -> dict[str, slice]:
    """Where each part lies in the flat observation.

    ``road``: the current road (nearer end x, y, farther end x, y in the car's frame divided
    by the map size, its ``n_road`` properties, its visited flag); ``junctions``: 2×4 rows of
    the same width, the roads of the nearer then the farther end junction, padded with -1;
    ``car``: steering / 45°, speed / 1.2, min(1, distance to road / 0.5), in-junction flag,
    fraction of junctions visited, then the vehicle properties.
    """
    width = 4 + n_road + 1
    return {
        "road": slice(0, width),
        "junctions": slice(width, 9 * width),
        "car": slice(9 * width, 9 * width + 5 + n_vehicle),
    }


class GraphDriveEnv(gym.Env):
    """The GraphDrive task (docs/graphdrive.md) for one culture, dense or sparse reward.

    Args:
        culture: ``"easy"``, ``"medium"``, ``"hard"``, a culture file path, or a ``Culture``.
        sparse: the sparse reward table (+1 on reaching a new junction) instead of the dense.
        render_mode: ``None`` or ``"rgb_array"``.

    ``reset(options=...)`` builds a chosen situation (tests, demos): ``network`` (a
    ``RoadNetwork``), ``vehicle`` (bools over ``culture.vehicle_properties`` or a mapping),
    ``start`` (junction), ``heading`` (radians), ``road`` (a road of the start junction),
    ``visited_roads`` (road indices already visited); whatever is not given is drawn from
    the episode key.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self, culture: str | Culture = "hard", sparse: bool = False, render_mode: str | None = None
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.culture = load_culture(culture)
        self.sparse = bool(sparse)
        self.render_mode = render_mode
        self.tables = K.GraphDriveTables.build(self.culture, self.sparse)
        self.explanation_labels: tuple[str, ...] = self.tables.labels
        self.layout = observation_layout(self.tables.n_road, self.tables.n_vehicle)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(
            -1.0, 1.0, shape=(self.tables.obs_size,), dtype=np.float32
        )
        self.state = K.EnvArrays.zeros(1)
        self._obs = np.zeros((1, self.tables.obs_size), dtype=np.float32)
        self._rules = self.tables.rules
        self._reset_one = specialised(K.reset_one, np.uint64(0), self._obs[0], self.state,
                                      self._rules)
        self._step_one = specialised(K.step_one, 0.0, 0.0, self._obs[0], self.state, self._rules)
        self._explanations: dict[int, tuple[str, ...]] = {}
        self._seed_key: np.uint64 | None = None
        self.episode = -1
        self.episode_key: np.uint64 | None = None
        self._done = True

    # -- Gymnasium API -------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: ``seed=s`` gives episode 0 of seed ``s``; without a seed, the
        next episode of the current seed (the first seed key comes from ``self.np_random``)."""
        overrides = self._check_options(options) if options else {}
        super().reset(seed=seed)
        self._seed_key, self.episode = next_episode(seed, self._seed_key, self.episode,
                                                    self.np_random)
        self.episode_key = np.uint64(K.episode_key(self._seed_key, self.episode))
        self._reset_one(self.episode_key, self._obs[0], self.state, self._rules)
        if overrides:
            self._apply(overrides)
        self._done = False
        return self._obs[0].copy(), {}

    def step(
        self, action: Any
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Steer (a₀·45°) and accelerate (a₁·1 m/s², or a₁·7 m/s² when braking) for 0.25 s."""
        if self._done:
            raise RuntimeError("the episode is over (or never started): call reset() first")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) (steering, acceleration), got {a.shape}")
        steer, acc = float(a[0]), float(a[1])
        if not (-1.0 <= steer <= 1.0 and -1.0 <= acc <= 1.0):
            raise ValueError(f"action must be finite and within [-1, 1], got {a.tolist()}")
        reward, terminated, truncated, mask = self._step_one(steer, acc, self._obs[0], self.state,
                                                             self._rules)
        self._done = terminated or truncated
        explanation = self._explanations.get(mask)
        if explanation is None:
            explanation = self._explanations[mask] = decode(mask, self.explanation_labels)
        return self._obs[0].copy(), reward, terminated, truncated, {"explanation": explanation}

    def render(self) -> np.ndarray | None:
        """An RGB frame of the map (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        if self.episode_key is None:
            raise RuntimeError("call reset() before render()")
        return render_frame(self.tables, self.state, 0)

    # -- the current situation -----------------------------------------------------------

    @property
    def network(self) -> RoadNetwork:
        """The road network of the current episode."""
        s, nj, nr = self.state, int(self.state.stat[0, K.NJ]), int(self.state.stat[0, K.NR])
        return RoadNetwork(s.jxy[0, :nj], s.ends[0, :nr], s.codes[0, :nr])

    @property
    def vehicle(self) -> np.ndarray:
        """The vehicle's properties (bool over ``culture.vehicle_properties``)."""
        return (int(self.state.stat[0, K.VEHICLE]) >> np.arange(self.tables.n_vehicle)) & 1 == 1

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, heading) of the car in metres and radians."""
        car = self.state.car[0]
        return float(car[K.X]), float(car[K.Y]), float(car[K.HEADING])

    @property
    def speed(self) -> float:
        """The car's speed in m/s."""
        return float(self.state.car[0, K.SPEED])

    @property
    def culture_speed(self) -> float:
        """The car's speed on the culture's 0-120 scale."""
        return K.CULTURE_MAX_SPEED * (self.speed - K.MIN_SPEED) / K.SPEED_RANGE

    # Read-only views of the state arrays, one slot each (K.STEER, K.ROAD, ...): alike by design.
    @property
    def steering(self) -> float:
        """The current steering angle in radians."""
        return float(self.state.car[0, K.STEER])

    @property
    def current_road(self) -> int:
        """Index of the current road in ``network.roads``."""
        return int(self.state.stat[0, K.ROAD])

    @property
    def last_road(self) -> int | None:
        """The road the car last drove out of a junction on (None before the first)."""
        r = int(self.state.stat[0, K.LAST])
        return None if r < 0 else r

    @property
    def goal_junction(self) -> int | None:
        """The junction the car is heading to (None in a junction or before the first road)."""
        g = int(self.state.stat[0, K.GOAL])
        return None if g < 0 else g

    @property
    def closest_junction(self) -> int:
        """The nearer end junction of the current road."""
        return int(self.state.stat[0, K.CLOSEST])

    @property
    def in_junction(self) -> bool:
        """Whether the car is within 1 m of its closest junction."""
        return bool(self.state.stat[0, K.INJ])

    @property
    def distance_to_road(self) -> float:
        """Distance (m) from the car to the current road."""
        return float(self.state.car[0, K.DIST])

    @property
    def visited_roads(self) -> np.ndarray:
        """Bool per road of ``network``: driven from junction to junction."""
        return self.state.vroad[0, : int(self.state.stat[0, K.NR])].copy()

    @property
    def visited_junctions(self) -> np.ndarray:
        """Bool per junction of ``network``: reached at least once."""
        return self.state.vjunc[0, : int(self.state.stat[0, K.NJ])].copy()

    @property
    def steps(self) -> int:
        """Steps taken in this episode."""
        return int(self.state.stat[0, K.STEPS])

    # -- constructed situations ----------------------------------------------------------

    def _check_options(self, options: Mapping[str, Any]) -> dict[str, Any]:
        unknown = set(options) - set(OPTION_KEYS)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; known: {OPTION_KEYS}")
        out: dict[str, Any] = {}
        network = options.get("network")
        if network is not None:
            if not isinstance(network, RoadNetwork):
                raise TypeError(f"options['network'] must be a RoadNetwork, got {type(network)}")
            n = self.tables.n_road
            if network.road_codes.max() >> n:
                raise ValueError(f"road codes use more than the {n} road properties of "
                                 f"culture {self.culture.name!r}")
            out["network"] = network
        if options.get("vehicle") is not None:
            out["vehicle"] = self._vehicle_code(options["vehicle"])
        n_j = network.n_junctions if network is not None else N_JUNCTIONS
        if options.get("start") is not None:
            start = int(options["start"])
            if not 0 <= start < n_j:
                raise ValueError(f"options['start'] must be a junction in [0, {n_j}), got {start}")
            if network is not None and network.degrees()[start] == 0:
                raise ValueError(f"start junction {start} has no road")
            out["start"] = start
        if options.get("heading") is not None:
            heading = float(options["heading"])
            if not math.isfinite(heading):
                raise ValueError(f"options['heading'] must be finite, got {heading}")
            out["heading"] = heading
        if options.get("road") is not None:
            if "start" not in out or network is None:
                raise ValueError("options['road'] needs options['network'] and options['start']")
            road = int(options["road"])
            if not (0 <= road < network.n_roads and out["start"] in network.roads[road]):
                raise ValueError(f"options['road'] must be a road of junction {out['start']}, "
                                 f"got {road}")
            out["road"] = road
        if options.get("visited_roads") is not None:
            if network is None:
                raise ValueError("options['visited_roads'] needs options['network']")
            visited = np.asarray(options["visited_roads"], dtype=np.int64).reshape(-1)
            if visited.size and (visited.min() < 0 or visited.max() >= network.n_roads):
                raise ValueError(f"options['visited_roads'] must be road indices in "
                                 f"[0, {network.n_roads}), got {visited.tolist()}")
            out["visited_roads"] = visited
        if network is not None and "start" not in out:
            isolated = np.flatnonzero(network.degrees() == 0)
            if isolated.size:
                raise ValueError(f"junctions {isolated.tolist()} have no road; pass "
                                 "options['start'] to choose a start junction")
        return out

    def _vehicle_code(self, vehicle: Any) -> int:
        names = self.culture.vehicle_properties
        if isinstance(vehicle, Mapping):
            unknown = set(vehicle) - set(names)
            if unknown:
                raise ValueError(f"unknown vehicle properties {sorted(unknown)}; known: {names}")
            bits = [bool(vehicle.get(p, False)) for p in names]
        else:
            arr = np.asarray(vehicle, dtype=bool).reshape(-1)
            if arr.shape != (len(names),):
                raise ValueError(f"options['vehicle'] needs {len(names)} bools {names}, "
                                 f"got shape {arr.shape}")
            bits = arr.tolist()
        return sum(1 << j for j, b in enumerate(bits) if b)

    def _apply(self, overrides: dict[str, Any]) -> None:
        s = self.state
        network = overrides.get("network")
        if network is not None:
            nj, nr = network.n_junctions, network.n_roads
            s.jxy[0] = 0.0
            s.jxy[0, :nj] = network.junctions
            s.ends[0] = -1
            s.ends[0, :nr] = network.roads
            s.codes[0] = 0
            s.codes[0, :nr] = network.road_codes
            fill_junction_roads(nj, s.ends[0], nr, s.jroads[0], s.jdeg[0])
            s.jroads[0, nj:] = -1
            s.jdeg[0, nj:] = 0
            s.stat[0, K.NJ] = nj
            s.stat[0, K.NR] = nr
        if "vehicle" in overrides:
            s.stat[0, K.VEHICLE] = overrides["vehicle"]
        K.place_car(0, self.episode_key, overrides.get("start", -1),
                    overrides.get("heading", np.nan), overrides.get("road", -1), self.state)
        if "visited_roads" in overrides:
            s.vroad[0, overrides["visited_roads"]] = True
        K.observe_env(0, self._obs[0], self.state, self._rules)

