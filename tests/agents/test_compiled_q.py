"""The compiled batch-of-one greedy kernel: the values of the network's forward to float32
rounding, torch's argmax rule, the same random draws as the batched path, and fresh weights
after every write."""

import numpy as np
import pytest
import torch
from gymnasium import spaces

from xaer.agents import make_agent
from xaer.agents.compiled_q import GreedyWeights, covers
from xaer.agents.dqn_fused import FoldedWeights
from xaer.agents.networks import QNetwork

NETWORKS = [  # (hidden_sizes, activation, head_hidden, dueling, atoms)
    ((16,), "relu", (), True, 7), ((32, 16), "relu", (), False, 1),
    ((32, 16), "tanh", (12,), True, 21), ((16,), "tanh", (8,), False, 5),
    ((16, 16, 8), "tanh", (), True, 1)]


@pytest.mark.parametrize(("hidden", "activation", "head_hidden", "dueling", "atoms"), NETWORKS)
def test_kernel_values_equal_the_network_forward(hidden, activation, head_hidden, dueling,
                                                 atoms) -> None:
    torch.manual_seed(0)
    net = QNetwork(9, 5, hidden, dueling=dueling, num_atoms=atoms, activation=activation,
                   head_hidden=head_hidden)
    support = torch.linspace(-2.0, 3.0, atoms) if atoms > 1 else None
    kernel = GreedyWeights.of(FoldedWeights.of(net), support)
    rng = np.random.default_rng(1)
    for _ in range(20):
        obs = rng.normal(size=9).astype(np.float32) * (rng.random(9) < 0.5)  # zeros skipped
        with torch.no_grad():
            logits = net(torch.from_numpy(obs)[None])[0]
        want = (torch.softmax(logits, -1) @ support if support is not None
                else logits[:, 0]).numpy()
        np.testing.assert_allclose(kernel.q_values(obs), want, rtol=1e-5, atol=1e-6)
        assert kernel.greedy(obs) == int(np.argmax(want)) or np.isclose(
            np.sort(want)[-1], np.sort(want)[-2], rtol=1e-5)


def test_ties_go_to_the_first_action_as_in_torch() -> None:
    net = QNetwork(3, 4, (4,), dueling=False, num_atoms=1)
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
    kernel = GreedyWeights.of(FoldedWeights.of(net), None)
    assert kernel.greedy(np.ones(3, np.float32)) == 0 == int(torch.zeros(4).argmax())


def test_deeper_streams_are_left_to_the_batched_pass() -> None:
    net = QNetwork(3, 4, (8,), dueling=True, num_atoms=3, head_hidden=(6, 4))
    assert not covers(FoldedWeights.of(net))
    with pytest.raises(ValueError, match="at most one hidden layer per stream"):
        GreedyWeights.of(FoldedWeights.of(net), None)
    agent = make_agent("dqn", spaces.Box(-1, 1, (3,), np.float32), spaces.Discrete(4),
                       hidden_sizes=(8,), head_hidden=(6, 4), compiled_acting=True)
    assert agent._greedy_weights() is None
    assert agent.act(np.zeros((1, 3), np.float32), step=10**6).shape == (1,)


@pytest.mark.parametrize("options", [{}, {"activation": "tanh", "head_hidden": (16,)},
                                     {"distributional": False}])
def test_acting_on_one_env_matches_the_batched_path(options: dict) -> None:
    """Two agents of one seed, one acting through the kernel (``compiled_acting``) and one
    through the batched torch pass: the same actions and the same random stream, across a
    learning step."""
    obs_space, act_space = spaces.Box(-1, 1, (6,), np.float32), spaces.Discrete(5)
    one = make_agent("dqn", obs_space, act_space, seed=3, hidden_sizes=(32, 32),
                     compiled_acting=True, **options)
    two = make_agent("dqn", obs_space, act_space, seed=3, hidden_sizes=(32, 32), **options)
    assert one._greedy_weights() is not None and two._greedy_weights() is None
    rng = np.random.default_rng(0)
    batch = {"obs": rng.uniform(-1, 1, (32, 6)).astype(np.float32),
             "action": rng.integers(0, 5, 32), "reward": rng.random(32).astype(np.float32),
             "next_obs": rng.uniform(-1, 1, (32, 6)).astype(np.float32),
             "terminated": np.zeros(32, np.float32), "weights": np.ones(32, np.float32)}
    for t in range(200):
        if t == 100:
            one.learn(batch, step=t)
            two.learn(batch, step=t)
        obs = rng.uniform(-1, 1, (1, 6)).astype(np.float32)
        step = 5 * t  # ε falls from 1 to 0.02 over these steps
        got = one.act(obs, step)
        state = two.np_random.bit_generator.state  # peek at the coin act will draw
        explore = two.np_random.random(1)[0] < two.epsilon(step)
        two.np_random.bit_generator.state = state
        want = two.act(obs, step)
        assert got.dtype == want.dtype == np.int64 and got.shape == (1,)
        assert got[0] == want[0] or not explore and np.isclose(*np.sort(
            two.q_values(obs)[0])[-2:], rtol=1e-5)
        assert one.np_random.bit_generator.state == two.np_random.bit_generator.state
    assert one.act(obs, 10**6, deterministic=True)[0] == int(np.argmax(one.q_values(obs)[0]))


def test_kernel_follows_writes_to_the_weights() -> None:
    agent = make_agent("dqn", spaces.Box(-1, 1, (4,), np.float32), spaces.Discrete(3),
                       hidden_sizes=(16,), compiled_acting=True)
    obs = np.ones((1, 4), np.float32)
    before = agent._greedy_weights()
    with torch.no_grad():
        agent.q_net.advantage.bias[3 * 21 - 1] += 50.0  # action 2's top atom: its mass
    after = agent._greedy_weights()
    assert after is not before
    assert agent.act(obs, 10**6, deterministic=True)[0] == 2
    agent.load_state_dict(make_agent("dqn", spaces.Box(-1, 1, (4,), np.float32),
                                     spaces.Discrete(3), hidden_sizes=(16,),
                                     compiled_acting=True).state_dict())
    np.testing.assert_allclose(agent._greedy_weights().q_values(obs[0]),
                               agent.q_values(obs)[0], rtol=1e-5, atol=1e-6)


def test_bad_observation_shape() -> None:
    agent = make_agent("dqn", spaces.Box(-1, 1, (4,), np.float32), spaces.Discrete(3),
                       compiled_acting=True)
    with pytest.raises(ValueError, match=r"obs must have shape \(N, 4\), got \(1, 5\)"):
        agent.act(np.zeros((1, 5), np.float32), step=0)


def test_off_by_default_and_on_in_the_paper_preset() -> None:
    from xaer.agents import DEFAULTS
    from xaer.training.config import TrainConfig, resolve

    assert DEFAULTS["dqn"]["compiled_acting"] is False
    paper = resolve(TrainConfig(env_id="xaer/GridDrive-Medium-v0", preset="paper"), "dqn",
                    warn=False)
    assert paper.agent["compiled_acting"] is True and paper.num_envs == 1
