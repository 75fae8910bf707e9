"""A vector env's state as arrays: xaer's own envs, Gymnasium's, and envs that cannot be."""

import collections

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.classic_control import CartPoleEnv
from gymnasium.vector import AutoresetMode

from xaer.training.env_state import EnvStateError, env_state, load_env_state
from xaer.training.vector_envs import make_envs


def steps(envs, n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    space = envs.single_action_space
    for _ in range(n):
        if isinstance(space, gym.spaces.Discrete):
            actions = rng.integers(space.n, size=envs.num_envs)
        else:
            actions = rng.uniform(-1, 1, size=(envs.num_envs, *space.shape)).astype(np.float32)
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        out.append((obs.copy(), rewards.copy(), terminated.copy(), truncated.copy(),
                    np.array(infos.get("explanation", ()), copy=True)))
    return out


@pytest.mark.parametrize("env_id", ["xaer/GridDrive-Hard-v0", "xaer/GraphDrive-Hard-v0",
                                    "CartPole-v1", "Pendulum-v1"])
def test_a_fresh_env_given_the_state_steps_the_same(env_id):
    envs = make_envs(env_id, 3)
    envs.reset(seed=5)
    steps(envs, 40, seed=1)
    state = env_state(envs)
    copy = make_envs(env_id, 3)
    load_env_state(copy, state)
    for a, b in zip(steps(envs, 80, seed=2), steps(copy, 80, seed=2), strict=True):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)


def test_xaer_envs_state_is_arrays_and_plain_values():
    envs = make_envs("xaer/GridDrive-Hard-v0", 2)
    envs.reset(seed=0)
    state = envs.unwrapped.state_dict()
    assert set(state) == {"arrays", "started", "np_random", "np_random_seed"}
    assert all(isinstance(a, np.ndarray) for a in state["arrays"].values())
    assert state["np_random"]["bit_generator"] == "PCG64"
    other = make_envs("xaer/GridDrive-Hard-v0", 3)
    with pytest.raises(ValueError, match="state array _seed_keys"):
        other.unwrapped.load_state_dict(state)


class DequeCartPole(CartPoleEnv):
    """CartPole remembering its last actions in a deque: not plain data."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.last_actions = collections.deque(maxlen=4)

    def step(self, action):
        self.last_actions.append(int(action))
        return super().step(action)


def test_an_env_holding_other_objects_is_refused():
    envs = gym.vector.SyncVectorEnv([DequeCartPole, DequeCartPole],
                                    autoreset_mode=AutoresetMode.SAME_STEP)
    with pytest.raises(EnvStateError, match=r"envs\.envs\[0\]\.last_actions is a "
                                            r"collections\.deque"):
        env_state(envs)


def test_a_state_of_another_env_does_not_fit():
    state = env_state(make_envs("CartPole-v1", 2))
    with pytest.raises(EnvStateError, match="2 items"):
        load_env_state(make_envs("CartPole-v1", 3), state)
    with pytest.raises(EnvStateError, match="the state is of a"):
        load_env_state(make_envs("Pendulum-v1", 2), state)


def test_an_exhausted_generator_is_rebuilt_and_a_live_one_refused():
    """Gymnasium before 1.4 keeps make_vec's spent generator of env constructors as
    SyncVectorEnv.env_fns: it holds no state. A generator that can still yield does."""
    envs = gym.vector.SyncVectorEnv(iter([CartPoleEnv, CartPoleEnv]),
                                    autoreset_mode=AutoresetMode.SAME_STEP)
    envs.env_fns = (f for f in [CartPoleEnv, CartPoleEnv])
    with pytest.raises(EnvStateError, match=r"envs\.env_fns is a builtins\.generator"):
        env_state(envs)
    list(envs.env_fns)  # spent, as make_vec leaves it
    state = env_state(envs)
    assert state["attributes"]["env_fns"] == {"rebuilt": True}
    load_env_state(envs, state)
