"""GridDrive vector env: identical trajectories to single envs, autoreset modes, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import xaer  # noqa: F401  (registers the ids)
from xaer.cultures import load_culture
from xaer.envs.griddrive.env import STREAM_ROADS, STREAM_VEHICLE, GridDriveEnv
from xaer.envs.griddrive.kernels import DrawTables, _draw_code, episode_key_of, thresholds
from xaer.envs.griddrive.vector import GridDriveVectorEnv
from xaer.envs.labels import decode_masks, encode
from xaer.rng import draw_property_code, episode_keys

CULTURES = ("easy", "medium", "hard")
MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


def _assert_obs_equal(a: object, b: object) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    else:
        np.testing.assert_array_equal(a, b)


def _row(obs: object, i: int) -> object:
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]


def _run_against_singles(
    culture: str, mode: AutoresetMode, obs_mode: str = "flat", n: int = 6, steps: int = 150
) -> int:
    """Step a vector env and n single envs side by side; return the number of episodes."""
    seed = 40
    vec = GridDriveVectorEnv(n, culture, obs_mode=obs_mode, autoreset_mode=mode)
    singles = [GridDriveEnv(culture, obs_mode=obs_mode) for _ in range(n)]
    obs, _ = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        single_obs, _ = env.reset(seed=seed + i)
        _assert_obs_equal(single_obs, _row(obs, i))
    labels = vec.explanation_labels
    assert labels == singles[0].explanation_labels
    rng = np.random.default_rng(7)
    pending = [False] * n
    episodes = 0
    for _ in range(steps):
        actions = rng.integers(0, 48, size=n)
        obs, rewards, terminated, truncated, infos = vec.step(actions)
        explanations = decode_masks(infos["explanation"], labels)
        for i, env in enumerate(singles):
            if pending[i]:  # NEXT_STEP: this step resets env i and ignores its action
                single_obs, _ = env.reset()
                pending[i] = False
                _assert_obs_equal(single_obs, _row(obs, i))
                assert (rewards[i], terminated[i], truncated[i]) == (0.0, False, False)
                assert explanations[i] == () and not infos["_explanation"][i]
                continue
            single_obs, reward, term, trunc, info = env.step(actions[i])
            assert rewards[i] == reward
            assert (terminated[i], truncated[i]) == (term, trunc)
            assert explanations[i] == info["explanation"] and infos["_explanation"][i]
            assert int(infos["explanation"][i]) == encode(info["explanation"], labels)
            done = term or trunc
            episodes += done
            if mode == AutoresetMode.SAME_STEP:
                assert infos["_final_obs"][i] == done
                if done:
                    _assert_obs_equal(single_obs, _row(infos["final_obs"], i))
                    single_obs, _ = env.reset()
                _assert_obs_equal(single_obs, _row(obs, i))
            else:
                assert "final_obs" not in infos
                _assert_obs_equal(single_obs, _row(obs, i))
                pending[i] = done
    return episodes


@pytest.mark.parametrize("culture", CULTURES)
@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
def test_same_trajectories_as_single_envs(culture: str, mode: AutoresetMode) -> None:
    episodes = _run_against_singles(culture, mode)
    assert episodes > 30  # many resets are exercised


def test_same_trajectories_dict_observations() -> None:
    _run_against_singles("medium", AutoresetMode.SAME_STEP, obs_mode="dict", n=3, steps=80)
    _run_against_singles("hard", AutoresetMode.NEXT_STEP, obs_mode="dict", n=3, steps=80)


def test_long_episodes_truncate_identically() -> None:
    """A legal shuttling policy reaches the 32-step truncation in both implementations."""
    n, seed = 8, 3
    vec = GridDriveVectorEnv(n, "medium")
    singles = [GridDriveEnv("medium") for _ in range(n)]
    obs, _ = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        env.reset(seed=seed + i)
    truncations = 0
    for t in range(70):
        # speed 0 is legal on every Medium road; alternate N and S
        actions = np.full(n, 0 if t % 2 == 0 else 12, dtype=np.int64)
        obs, rewards, terminated, truncated, _ = vec.step(actions)
        assert not terminated.any()
        truncations += int(truncated.sum())
        for i, env in enumerate(singles):
            if env._done:
                env.reset()
            else:
                single_obs, reward, *_ = env.step(actions[i])
                np.testing.assert_array_equal(single_obs, obs[i])
    assert truncations == 2 * n  # truncated at steps 32 and 65 (one reset step in between)


def test_make_vec_and_metadata() -> None:
    vec = gym.make_vec(
        "xaer/GridDrive-Hard-v0", num_envs=3, vectorization_mode="vector_entry_point"
    )
    assert isinstance(vec.unwrapped, GridDriveVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert vec.action_space == gym.spaces.MultiDiscrete([48, 48, 48])
    obs, _ = vec.reset(seed=0)
    assert vec.observation_space.contains(obs)
    same = gym.make_vec(
        "xaer/GridDrive-Easy-v0", num_envs=2, vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    assert same.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert same.unwrapped.culture.name == "easy"


def test_kernel_episode_key_equals_rng() -> None:
    seeds = np.array([1, 2**63 + 5, 77], dtype=np.uint64)
    eps = np.array([0, 3, 1000], dtype=np.int64)
    expected = episode_keys(seeds, eps)
    for s, e, key in zip(seeds, eps, expected, strict=True):
        assert episode_key_of(s, e) == key


@pytest.mark.parametrize("culture", CULTURES)
def test_tabulated_draws_equal_rng_draws(culture: str) -> None:
    c = load_culture(culture)
    tables = DrawTables(*c.road_draw_tables, *c.vehicle_draw_tables)
    keys = np.random.default_rng(0).integers(0, 2**64, size=50, dtype=np.uint64)
    for key in keys:
        for cell in (0, 1, 112, 224):
            assert _draw_code(
                key, tables.road_inner, cell, tables.road_thresholds, tables.road_unless
            ) == draw_property_code(key, STREAM_ROADS, cell, *c.road_draw_tables)
        assert _draw_code(
            key, tables.vehicle_inner, 0, tables.vehicle_thresholds, tables.vehicle_unless
        ) == draw_property_code(key, STREAM_VEHICLE, 0, *c.vehicle_draw_tables)


def test_integer_thresholds_are_exact() -> None:
    limits = thresholds(np.array([0.0, 1.0, 0.5, 1 / 3]))
    assert limits.tolist() == [0, 2**53, 2**52, int(np.ceil(2**53 / 3))]
    # m * 2**-53 < p  <=>  m < ceil(p * 2**53), checked around the 1/3 boundary
    m = np.arange(limits[3] - 3, limits[3] + 3, dtype=np.uint64)
    np.testing.assert_array_equal(m < limits[3], m.astype(np.float64) * 2.0**-53 < 1 / 3)


def test_reset_seed_list_and_unseeded_reset() -> None:
    vec = GridDriveVectorEnv(3, "hard")
    obs, _ = vec.reset(seed=[5, 9, 5])
    np.testing.assert_array_equal(obs[0], obs[2])
    single = GridDriveEnv("hard")
    np.testing.assert_array_equal(single.reset(seed=9)[0], obs[1])
    vec.reset()
    np.testing.assert_array_equal(vec.episodes, [1, 1, 1])
    np.testing.assert_array_equal(single.reset()[0], vec._obs[1])
    fresh = GridDriveVectorEnv(2, "hard")
    fresh.reset()
    np.testing.assert_array_equal(fresh.episodes, [0, 0])
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="non-negative"):
        vec.reset(seed=-4)


def test_copy_false_returns_the_live_buffer() -> None:
    vec = GridDriveVectorEnv(2, "easy", copy=False)
    obs, _ = vec.reset(seed=0)
    again, *_ = vec.step(np.zeros(2, dtype=np.int64))
    assert again is obs
    copied = GridDriveVectorEnv(2, "easy")
    first, _ = copied.reset(seed=0)
    second, *_ = copied.step(np.zeros(2, dtype=np.int64))
    assert second is not first


@pytest.mark.parametrize(
    ("actions", "error", "match"),
    [
        (np.zeros(3, dtype=np.int64), ValueError, "shape"),
        (np.zeros((4, 1), dtype=np.int64), ValueError, "shape"),
        (np.zeros(4, dtype=np.float32), TypeError, "dtype"),
        (np.zeros(4, dtype=bool), TypeError, "dtype"),
        (np.array([0, 48, 1, 2]), ValueError, "env 1 is outside"),
        (np.array([0, 1, -1, 2]), ValueError, "env 2 is outside"),
        ([0, 1, "x", 2], TypeError, "dtype"),
        (3, ValueError, "shape"),
    ],
)
def test_bad_action_batches_change_nothing(actions: object, error: type, match: str) -> None:
    vec, twin = GridDriveVectorEnv(4, "hard"), GridDriveVectorEnv(4, "hard")
    vec.reset(seed=1)
    twin.reset(seed=1)
    with pytest.raises(error, match=match):
        vec.step(actions)
    good = np.array([3, 15, 27, 40])
    for _ in range(5):
        a, b = vec.step(good), twin.step(good)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


def test_bad_construction_and_step_before_reset() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        GridDriveVectorEnv(0)
    with pytest.raises(TypeError, match="num_envs"):
        GridDriveVectorEnv(2.5)
    with pytest.raises(ValueError, match="autoreset_mode"):
        GridDriveVectorEnv(2, autoreset_mode="Sometimes")
    with pytest.raises(ValueError, match="NEXT_STEP and SAME_STEP"):
        GridDriveVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="obs_mode"):
        GridDriveVectorEnv(2, obs_mode="pixels")
    with pytest.raises(Exception, match="unknown culture"):
        GridDriveVectorEnv(2, culture="nightmare")
    with pytest.raises(RuntimeError, match="reset"):
        GridDriveVectorEnv(2).step(np.zeros(2, dtype=np.int64))


def test_hard_random_policy_statistics() -> None:
    """Under random actions Hard tickets about two thirds of steps and episodes last ~1.5
    steps (the reference implementation's figures in docs/design.md)."""
    n = 256
    vec = GridDriveVectorEnv(n, "hard")
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    stepped = tickets = episodes = 0
    for _ in range(200):
        _, _, terminated, truncated, infos = vec.step(rng.integers(0, 48, size=n))
        real = infos["_explanation"]
        stepped += int(real.sum())
        tickets += int(terminated[real].sum())
        episodes += int((terminated | truncated).sum())
    assert 0.63 < tickets / stepped < 0.70
    assert 1.4 < stepped / episodes < 1.6


def test_dict_observations_fit_the_batched_space() -> None:
    vec = GridDriveVectorEnv(5, "hard", obs_mode="dict")
    obs, _ = vec.reset(seed=2)
    assert vec.observation_space.contains(obs)
    obs, *_ = vec.step(np.arange(5) * 9)
    assert vec.observation_space.contains(obs)
    assert obs["map"].shape == (5, 15, 15, 2) and obs["roads"].shape == (5, 4, 9)


def test_start_cells_are_uniform() -> None:
    n = 4500
    vec = GridDriveVectorEnv(n, "easy")
    vec.reset(seed=0)
    cells = vec.positions[:, 0] * 15 + vec.positions[:, 1]
    counts = np.bincount(cells, minlength=225)
    chi2 = ((counts - n / 225) ** 2 / (n / 225)).sum()
    assert chi2 < 224 + 5 * np.sqrt(2 * 224)  # 224 degrees of freedom, ~5 sigma


@pytest.mark.slow
@pytest.mark.parametrize("culture", CULTURES)
@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
def test_same_trajectories_long_run(culture: str, mode: AutoresetMode) -> None:
    assert _run_against_singles(culture, mode, n=16, steps=2000) > 1000


def test_reset_options_are_refused_by_name() -> None:
    """GridDrive's vector env resets every env; a reset option is an error, not ignored."""
    venv = GridDriveVectorEnv(num_envs=2, culture="easy")
    with pytest.raises(ValueError, match=r"unknown reset options \['reset_mask'\]; "
                                         "GridDriveVectorEnv takes none"):
        venv.reset(seed=0, options={"reset_mask": np.array([True, False])})
    obs, _ = venv.reset(seed=0, options={})
    assert obs.shape == (2, venv.single_observation_space.shape[0])
