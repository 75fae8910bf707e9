"""GraphDrive (single env): kinematics, road tracking, every reward row and label in
constructed situations, the observation layout, seeding, bad input, rendering."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import xaer  # noqa: F401  (registers the ids)
from xaer.cultures import load_culture
from xaer.envs.graphdrive.env import GraphDriveEnv, observation_layout
from xaer.envs.graphdrive.render import IMPASSABLE, LEGAL, _limits, road_legality
from xaer.envs.graphdrive.roadnet import RoadNetwork, draw_network
from xaer.rng import episode_keys, seed_key

MOTORWAY, STOP = 1, 2  # Easy road property bits
IDS = [
    f"xaer/GraphDrive-{lvl}{s}-v0" for lvl in ("Easy", "Medium", "Hard") for s in ("", "-Sparse")
]


def _network(codes=(0, 0, 0)):
    """J0 (5, 5) with roads to J1 (10, 5) and J2 (5, 10); J1 with a road on to J3 (15, 5)."""
    return RoadNetwork([[5, 5], [10, 5], [5, 10], [15, 5]], [[0, 1], [0, 2], [1, 3]], codes)


def _env(culture="easy", sparse=False, codes=(0, 0, 0), heading=0.0, network=None, **options):
    env = GraphDriveEnv(culture, sparse=sparse)
    network = network if network is not None else _network(codes)
    env.reset(seed=0, options={"network": network, "start": 0, "heading": heading, "road": 0,
                               **options})
    return env


def _drive(env, actions):
    """Step through ``actions``; stop at the end of the episode. Returns a list of
    (reward, terminated, truncated, explanation)."""
    out = []
    for a in actions:
        _, r, te, tr, info = env.step(np.asarray(a, dtype=np.float32))
        out.append((r, te, tr, info["explanation"]))
        if te or tr:
            break
    return out


def _until(env, action, stop, limit=600):
    """Repeat ``action`` until ``stop(step_result)``; returns every result."""
    out = []
    for _ in range(limit):
        (res,) = _drive(env, [action])
        out.append(res)
        if stop(res) or res[1] or res[2]:
            return out
    raise AssertionError("condition never reached")


def _kinematics(x, y, theta, v, actions):
    for steer_a, acc_a in actions:
        acc = acc_a * 1.0 if acc_a >= 0 else acc_a * 7.0
        v = min(1.2, max(0.2, v + acc * 0.25))
        theta += v * math.tan(steer_a * math.pi / 4) / 0.35 * 0.25
        theta = (theta + math.pi) % (2 * math.pi) - math.pi
        x += v * 0.25 * math.cos(theta)
        y += v * 0.25 * math.sin(theta)
    return x, y, theta, v


# -- registration and API ------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped)
    assert env.unwrapped.sparse == env_id.endswith("Sparse-v0")


def test_spaces_and_labels():
    env = GraphDriveEnv("easy")
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    assert env.observation_space.shape == (9 * 7 + 5,)
    assert env.explanation_labels == (
        "is_in_junction", "u_turning_outside_junction", "not_staying_on_the_road",
        "not_following_regulation:is_motorway", "not_following_regulation:has_stop_sign",
        "not_visiting_new_roads", "moving_forward",
    )
    sparse = GraphDriveEnv("easy", sparse=True)
    assert sparse.explanation_labels == (
        "is_in_new_junction", "is_in_old_junction", "u_turning_outside_junction",
        "not_staying_on_the_road", "not_following_regulation:is_motorway",
        "not_following_regulation:has_stop_sign", "moving_forward",
    )
    hard = GraphDriveEnv("hard")
    assert hard.observation_space.shape == (9 * 14 + 5 + 5,)
    assert len(hard.explanation_labels) == 3 + 11 + 2


def test_random_rollouts_stay_in_the_space():
    env = gym.make("xaer/GraphDrive-Hard-v0")
    env.reset(seed=1)
    env.action_space.seed(1)
    labels = set(env.unwrapped.explanation_labels)
    for _ in range(2000):
        obs, r, te, tr, info = env.step(env.action_space.sample())
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        assert info["explanation"] and set(info["explanation"]) <= labels
        assert r in (-1.0, 0.0) or 0.2 / 1.2 <= r <= 1.0
        if te or tr:
            env.reset()


# -- seeding ---------------------------------------------------------------------------------


def test_seed_gives_episode_zero_and_reset_the_next_episode():
    env = GraphDriveEnv("hard")
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    assert np.array_equal(a, b)
    env.reset()
    keys = episode_keys(np.array([seed_key(3)] * 2, dtype=np.uint64), np.array([0, 1]))
    assert env.episode == 1 and env.episode_key == keys[1]
    net = draw_network(keys[1], env.culture)
    assert np.array_equal(env.network.junctions, net.junctions)
    assert np.array_equal(env.network.roads, net.roads)
    assert np.array_equal(env.network.road_codes, net.road_codes)


def test_first_reset_without_seed_draws_the_seed_key_from_np_random():
    obs = []
    for s in (5, 5, 6):
        env = GraphDriveEnv("medium")
        env.np_random = np.random.default_rng(s)
        obs.append(env.reset()[0])
    assert np.array_equal(obs[0], obs[1])
    assert not np.array_equal(obs[0], obs[2])


def test_start_state():
    env = GraphDriveEnv("hard")
    env.reset(seed=4)
    net = env.network
    start = env.closest_junction
    assert np.allclose(env.pose[:2], net.junctions[start])
    assert -math.pi <= env.pose[2] < math.pi
    assert env.speed == 0.2 and env.culture_speed == 0.0 and env.steering == 0.0
    assert start in net.roads[env.current_road]
    assert env.visited_junctions.sum() == 1 and env.visited_junctions[start]
    assert not env.visited_roads.any()
    assert env.goal_junction is None and env.last_road is None and env.in_junction


# -- kinematics ------------------------------------------------------------------------------


def test_known_actions_give_known_pose():
    env = _env()
    _drive(env, [(0, 1), (0, 1)])
    x, y, theta = env.pose
    assert (x, y, theta, env.speed) == (5.0 + 0.1125 + 0.175, 5.0, 0.0, 0.7)
    _drive(env, [(1, 0)])
    x, y, theta = env.pose
    assert env.steering == math.pi / 4
    assert theta == pytest.approx(0.5, abs=1e-15)
    assert x == pytest.approx(5.2875 + 0.175 * math.cos(0.5), abs=1e-12)
    assert y == pytest.approx(5.0 + 0.175 * math.sin(0.5), abs=1e-12)


def test_kinematics_match_the_bicycle_model():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(40, 2)).astype(np.float32)
    actions[:, 0] *= 0.02  # gentle steering: the car stays near the road long enough
    actions[:, 1] = np.abs(actions[:, 1])
    env = _env(heading=0.0)
    done = _drive(env, actions)
    x, y, theta, v = _kinematics(5.0, 5.0, 0.0, 0.2, actions[: len(done)].astype(np.float64))
    assert env.pose == pytest.approx((x, y, theta), abs=1e-12)
    assert env.speed == pytest.approx(v, abs=1e-15)


def test_speed_is_clipped_and_minimum_speed_is_exactly_zero_for_the_culture():
    env = _env()
    _drive(env, [(0, 1)] * 6)
    assert env.speed == 1.2 and env.culture_speed == pytest.approx(120.0)
    env = _env()
    _drive(env, [(0, 1), (0, -1)])
    assert env.speed == 0.2 and env.culture_speed == 0.0


# -- road tracking and the dense reward rows -------------------------------------------------


def test_driving_along_roads_junctions_and_visits():
    env = _env()
    res = _drive(env, [(0, 0.5)])
    assert res == [(0.0, False, False, ("is_in_junction",))]
    res = _until(env, (0, 0), lambda r: r[3] != ("is_in_junction",))
    assert res[-1] == (pytest.approx(0.325 / 1.2), False, False, ("moving_forward",))
    assert env.goal_junction == 1 and env.last_road == 0 and env.current_road == 0
    res = _until(env, (0, 0), lambda r: r[3] == ("is_in_junction",))
    assert all(r[3] == ("moving_forward",) and r[0] == pytest.approx(0.325 / 1.2)
               for r in res[:-1])
    assert env.closest_junction == 1 and env.goal_junction is None
    assert env.visited_roads.tolist() == [True, False, False]
    assert env.visited_junctions.tolist() == [True, True, False, False]
    res = _until(env, (0, 0), lambda r: r[3] != ("is_in_junction",))
    assert res[-1][3] == ("moving_forward",)
    assert env.current_road == 2 and env.goal_junction == 3 and env.last_road == 2


def test_visited_road_gives_nothing():
    env = _env(visited_roads=[0])
    res = _until(env, (0, 0), lambda r: r[3] != ("is_in_junction",))
    assert res[-1] == (0.0, False, False, ("not_visiting_new_roads",))


def test_leaving_the_road_terminates():
    env = _env(heading=0.3)
    res = _until(env, (0, 0), lambda r: r[1])
    assert res[-1] == (-1.0, True, False, ("not_staying_on_the_road",))
    assert env.distance_to_road >= 0.5
    assert {r[3] for r in res[:-1]} == {("is_in_junction",), ("moving_forward",)}
    x, y, _ = env.pose
    assert abs(y - 5.0) == pytest.approx(env.distance_to_road)


def test_turning_back_outside_a_junction_terminates():
    env = _env()
    _until(env, (0, 0), lambda r: r[3] != ("is_in_junction",))
    before = np.hypot(*(np.array(env.pose[:2]) - [10, 5]))
    res = _until(env, (1, 0), lambda r: r[1])
    assert res[-1] == (-1.0, True, False, ("u_turning_outside_junction",))
    assert env.distance_to_road < 0.5
    assert np.hypot(*(np.array(env.pose[:2]) - [10, 5])) > before - 0.5


def test_leaving_a_junction_back_along_the_arrival_road_is_a_u_turn():
    line = RoadNetwork([[5, 5], [10, 5]], [[0, 1]], [0])
    env = _env(network=line)
    _drive(env, [(0, 0)] * 100)  # to the centre of J1 at 0.05 m per step
    assert env.pose[0] == pytest.approx(10.0) and env.in_junction
    res = _drive(env, [(1, 0)] * 22)  # turn around inside J1
    assert all(r[3] == ("is_in_junction",) for r in res)
    assert abs(env.pose[2]) > 3.0
    res = _until(env, (0, 0), lambda r: r[1])
    assert res[-1] == (-1.0, True, False, ("u_turning_outside_junction",))
    assert env.goal_junction is None and env.current_road == 0 == env.last_road


def test_ticket_at_a_stop_sign():
    env = _env(codes=(STOP, 0, 0))
    res = _until(env, (0, 0), lambda r: r[3] != ("is_in_junction",))
    assert res[-1][3] == ("moving_forward",)  # stopped (speed 0) at the stop sign: legal
    res = _drive(env, [(0, 0.2)])
    assert res == [(-1.0, True, False, ("not_following_regulation:has_stop_sign",))]


def test_ticket_on_a_motorway_above_70():
    env = _env(codes=(MOTORWAY, 0, 0))
    res = _until(env, (0, 1), lambda r: r[3] != ("is_in_junction",))
    assert env.culture_speed > 70
    assert res[-1] == (-1.0, True, False, ("not_following_regulation:is_motorway",))


def test_ticket_with_two_reasons_in_label_order():
    medium = load_culture("medium")
    code = 1 | 8  # Motorway | Single Lane
    env = _env("medium", codes=(code, 0, 0))
    _drive(env, [(0, 1), (0, 1), (0, 0.1)])
    assert env.culture_speed == pytest.approx(63.0)
    res = _until(env, (0, 0), lambda r: r[3] != ("is_in_junction",))
    verdict = medium.judge({"Motorway": True, "Single Lane": True}, {}, env.culture_speed)
    assert not verdict.ok and set(verdict.explanation) == {"is_motorway", "single_lane"}
    assert res[-1] == (-1.0, True, False, ("not_following_regulation:is_motorway",
                                           "not_following_regulation:single_lane"))


def test_truncation_after_512_steps():
    env = _env()
    res = _drive(env, [(1, 0)] * 600)  # circling inside the start junction
    assert len(res) == 512
    assert all(r[:3] == (0.0, False, False) for r in res[:-1])
    assert res[-1] == (0.0, False, True, ("is_in_junction",))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))


# -- sparse rows -----------------------------------------------------------------------------


def test_sparse_rewards_new_junctions_only():
    env = _env(sparse=True, visited_roads=[0])
    res = _until(env, (0, 0), lambda r: r[3] != ("is_in_old_junction",))
    assert all(r[0] == 0.0 for r in res)
    assert res[-1] == (0.0, False, False, ("moving_forward",))  # visited roads do not matter
    res = _until(env, (0, 0), lambda r: r[3] != ("moving_forward",))
    assert res[-1] == (1.0, False, False, ("is_in_new_junction",))
    assert _drive(env, [(0, 0)]) == [(0.0, False, False, ("is_in_old_junction",))]


def test_sparse_terminal_rows():
    env = _env(sparse=True, heading=0.3)
    assert _until(env, (0, 0), lambda r: r[1])[-1] == (-1.0, True, False,
                                                       ("not_staying_on_the_road",))
    env = _env(sparse=True, codes=(STOP, 0, 0))
    _until(env, (0, 0), lambda r: r[3] == ("moving_forward",))
    assert _drive(env, [(0, 0.2)]) == [(-1.0, True, False,
                                         ("not_following_regulation:has_stop_sign",))]
    env = _env(sparse=True)
    _until(env, (0, 0), lambda r: r[3] == ("moving_forward",))
    assert _until(env, (1, 0), lambda r: r[1])[-1] == (-1.0, True, False,
                                                       ("u_turning_outside_junction",))


# -- observation -----------------------------------------------------------------------------


def test_observation_layout_at_the_start():
    env = GraphDriveEnv("easy")
    obs, _ = env.reset(seed=0, options={"network": _network((MOTORWAY, STOP, 0)), "start": 0,
                                        "heading": 0.0, "road": 0})
    lay = env.layout
    assert lay == observation_layout(2, 0)
    pad = [-1.0] * 7
    np.testing.assert_array_equal(obs[lay["road"]], np.float32([0, 0, 0.2, 0, 1, 0, 0]))
    np.testing.assert_array_equal(
        obs[lay["junctions"]].reshape(2, 4, 7),
        np.array([
            # J0 (nearer): the road to J2 (far end x = 0) sorts before the road to J1
            [[0, 0, 0, 0.2, 0, 1, 0], [0, 0, 0.2, 0, 1, 0, 0], pad, pad],
            # J1: back to J0, then on to J3
            [[0.2, 0, 0, 0, 1, 0, 0], [0.2, 0, 0.4, 0, 0, 0, 0], pad, pad],
        ], dtype=np.float32),
    )
    np.testing.assert_array_equal(obs[lay["car"]], np.float32([0, 0.2 / 1.2, 0, 1, 0.25]))


def test_observation_is_in_the_car_frame_and_clipped():
    far = RoadNetwork([[5, 5], [10, 5], [5, 45]], [[0, 1], [0, 2]], [0, 0])
    env = GraphDriveEnv("hard")
    vehicle = {"Heavy Vehicle": True, "Paid Charge": True}
    obs, _ = env.reset(seed=0, options={"network": far, "start": 0, "heading": math.pi / 2,
                                        "road": 0, "vehicle": vehicle})
    lay = env.layout
    road = obs[lay["road"]]
    # J1 lies 5 m to the right of a car heading north
    np.testing.assert_allclose(road[:4], [0, 0, 0, -0.2], atol=1e-7)
    rows = obs[lay["junctions"]].reshape(2, 4, 14)
    # J2 lies 40 m ahead: 1.6 map sizes, clipped to 1; it sorts after J1's row (x ties)
    np.testing.assert_allclose(rows[0, 0, :4], [0, 0, 0, -0.2], atol=1e-7)
    np.testing.assert_allclose(rows[0, 1, :4], [0, 0, 1, 0], atol=1e-7)
    assert (rows[0, 2:] == -1).all()
    np.testing.assert_array_equal(obs[lay["car"]][5:], [0, 1, 0, 0, 1])
    assert env.vehicle.tolist() == [False, True, False, False, True]


def test_observation_tracks_steering_distance_and_visits():
    env = _env()
    _drive(env, [(0.5, 0)])
    obs, *_ = env.step(np.float32([-0.25, 0]))
    car = obs[env.layout["car"]]
    assert car[0] == np.float32(-0.25)
    assert car[2] == np.float32(min(1.0, env.distance_to_road / 0.5))
    assert car[3] == 1.0 and car[4] == 0.25


# -- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "action", [[0.0, 0.0, 0.0], [[0.0, 0.0]], [np.nan, 0.0], [0.0, np.inf], [1.5, 0], [0, -1.01]]
)
def test_bad_actions_are_rejected_and_change_nothing(action):
    env = _env()
    _drive(env, [(0.3, 0.4)])
    before = (env.pose, env.speed, env.steps, env.current_road)
    with pytest.raises(ValueError, match="action"):
        env.step(np.asarray(action, dtype=np.float64))
    assert (env.pose, env.speed, env.steps, env.current_road) == before


def test_step_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match="reset"):
        GraphDriveEnv("easy").step(np.zeros(2, np.float32))


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"bogus": 1}, "unknown reset options"),
        ({"network": "map"}, "RoadNetwork"),
        ({"network": _network((4, 0, 0))}, "road properties"),
        ({"start": 16}, "junction"),
        ({"road": 0}, "needs"),
        ({"network": _network(), "start": 0, "road": 2}, "road of junction 0"),
        ({"heading": np.nan}, "finite"),
        ({"vehicle": [True]}, "vehicle"),
        ({"network": _network(), "visited_roads": [5]}, "road indices"),
    ],
)
def test_bad_options_are_rejected_and_change_nothing(options, match):
    env = GraphDriveEnv("easy")
    obs, _ = env.reset(seed=2)
    with pytest.raises((ValueError, TypeError), match=match):
        env.reset(options=options)
    assert env.episode == 0
    again, _ = env.reset(seed=2)
    assert np.array_equal(obs, again)


def test_unknown_vehicle_property_is_rejected():
    env = GraphDriveEnv("hard")
    with pytest.raises(ValueError, match="unknown vehicle properties"):
        env.reset(seed=0, options={"vehicle": {"Flying": True}})


# -- rendering -------------------------------------------------------------------------------


def test_road_legality_colours():
    env = _env(codes=(MOTORWAY, STOP, 0))
    assert road_legality(env.tables, env.state, 0) == ["legal", "legal", "legal"]
    _drive(env, [(0, 1)])  # speed 30: a stop sign now needs stopping
    assert road_legality(env.tables, env.state, 0) == ["legal", "wrong_speed", "legal"]
    hard = GraphDriveEnv("hard", render_mode="rgb_array")
    roadworks = 1 << hard.culture.road_properties.index("Roadworks")
    hard.reset(seed=0, options={"network": _network((roadworks, 0, 0)), "start": 0, "road": 0,
                                "vehicle": {}})
    assert road_legality(hard.tables, hard.state, 0)[0] == "impassable"
    frame = hard.render()
    assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8
    colours = {tuple(c) for c in frame.reshape(-1, 3)}
    assert IMPASSABLE in colours and LEGAL in colours


def test_render_without_mode_warns_and_returns_none():
    env = GraphDriveEnv("easy")
    env.reset(seed=0)
    with pytest.warns(UserWarning):
        assert env.render() is None


def test_rendered_speed_limits_equal_the_dialogue_game():
    for name in ("easy", "medium", "hard"):
        culture = load_culture(name)
        n_road, n_vehicle = len(culture.road_properties), len(culture.vehicle_properties)
        for combo in range(0, 1 << (n_road + n_vehicle), 37 if name == "hard" else 1):
            road = culture.road_dict((combo >> np.arange(n_road)) & 1 == 1)
            vehicle = culture.vehicle_dict((combo >> (n_road + np.arange(n_vehicle))) & 1 == 1)
            assert _limits(culture, combo) == culture.speed_limits(road, vehicle)
