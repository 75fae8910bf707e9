"""Shapes and exact properties of the agents' networks."""

import math

import pytest
import torch
from torch import distributions as D

from xaer.agents.networks import (
    DeterministicActor,
    EnsembleLinear,
    GaussianActor,
    QNetwork,
    TwinCritic,
)


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("atoms", [1, 21])
def test_q_network_shape(dueling: bool, atoms: int) -> None:
    torch.manual_seed(0)
    net = QNetwork(7, 5, (16, 8), dueling=dueling, num_atoms=atoms)
    assert net(torch.randn(3, 7)).shape == (3, 5, atoms)
    assert (net.value is not None) == dueling
    assert net.torso[0].in_features == 7 and net.torso[2].out_features == 8


def test_dueling_head_is_value_plus_centred_advantage() -> None:
    torch.manual_seed(0)
    net = QNetwork(4, 6, (16,), dueling=True, num_atoms=3)
    obs = torch.randn(10, 4)
    out = net(obs)
    value = net.value(net.torso(obs))
    # The advantages are centred, so the mean over actions is the value stream, per atom.
    torch.testing.assert_close(out.mean(dim=1), value, rtol=0, atol=1e-6)


def test_ensemble_linear_equals_separate_layers() -> None:
    torch.manual_seed(0)
    layer = EnsembleLinear(3, 5, 4)
    x = torch.randn(3, 8, 5)
    out = layer(x)
    for e in range(3):
        expected = x[e] @ layer.weight[e] + layer.bias[e]
        torch.testing.assert_close(out[e], expected)
    bound = 1 / math.sqrt(5)
    assert layer.weight.abs().max() <= bound and layer.bias.abs().max() <= bound


def test_twin_critic_members_are_independent() -> None:
    torch.manual_seed(0)
    critic = TwinCritic(3, 2, (16, 16))
    obs, act = torch.randn(9, 3), torch.randn(9, 2)
    q = critic(obs, act)
    assert q.shape == (2, 9)
    assert not torch.allclose(q[0], q[1])
    # Member 0 computed by hand as a plain MLP.
    x = torch.cat([obs, act], dim=1)
    for i, layer in enumerate(critic.layers):
        x = x @ layer.weight[0] + layer.bias[0]
        if i < len(critic.layers) - 1:
            x = torch.relu(x)
    torch.testing.assert_close(q[0], x.squeeze(-1))


def test_deterministic_actor_in_unit_box() -> None:
    torch.manual_seed(0)
    actor = DeterministicActor(3, 2, (8,))
    a = actor(100 * torch.randn(50, 3))
    assert a.shape == (50, 2) and a.abs().max() <= 1.0


def test_gaussian_actor_log_prob_matches_torch_distributions() -> None:
    torch.manual_seed(0)
    actor = GaussianActor(3, 2, (16,))
    obs = torch.randn(64, 3)
    gen = torch.Generator().manual_seed(1)
    action, log_prob = actor.sample(obs, gen)
    assert action.shape == (64, 2) and log_prob.shape == (64,)
    assert action.abs().max() < 1.0
    mean, log_std = actor(obs)
    dist = D.TransformedDistribution(
        D.Independent(D.Normal(mean, log_std.exp()), 1), [D.TanhTransform()]
    )
    # Same pre-tanh sample from the same generator state.
    pre = mean + log_std.exp() * torch.randn(mean.shape, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(action, torch.tanh(pre))
    expected = D.Independent(D.Normal(mean, log_std.exp()), 1).log_prob(pre) - (
        torch.log1p(-torch.tanh(pre).square())
    ).sum(-1)
    torch.testing.assert_close(log_prob, expected, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(log_prob, dist.log_prob(action), rtol=1e-3, atol=1e-3)
    torch.testing.assert_close(actor.deterministic(obs), torch.tanh(mean))


@pytest.mark.parametrize("dueling", [False, True])
def test_forward_is_value_plus_centred_advantage_per_atom(dueling: bool) -> None:
    torch.manual_seed(0)
    net = QNetwork(5, 4, (16,), dueling=dueling, num_atoms=7)
    obs = torch.randn(12, 5)
    features = net.torso(obs)
    advantage = net.advantage(features).view(12, 4, 7)
    expected = advantage
    if dueling:
        expected = net.value(features)[:, None] + advantage - advantage.mean(1, keepdim=True)
    torch.testing.assert_close(net(obs), expected, rtol=1e-6, atol=1e-6)


def test_activation_is_taken_from_the_option() -> None:
    """Same seed, same parameters: only the torso's nonlinearity differs, and it is tanh."""
    torch.manual_seed(0)
    relu = QNetwork(5, 4, (16, 8), dueling=True, num_atoms=3)
    torch.manual_seed(0)
    tanh = QNetwork(5, 4, (16, 8), dueling=True, num_atoms=3, activation="tanh")
    for p, q in zip(relu.parameters(), tanh.parameters(), strict=True):
        assert torch.equal(p, q)
    obs = torch.randn(6, 5)
    assert not torch.allclose(relu(obs), tanh(obs))
    h = torch.tanh(tanh.torso[2](torch.tanh(tanh.torso[0](obs))))
    advantage = tanh.advantage(h).view(6, 4, 3)
    expected = tanh.value(h)[:, None] + advantage - advantage.mean(1, keepdim=True)
    torch.testing.assert_close(tanh(obs), expected)
    with pytest.raises(ValueError, match="activation must be one of relu, tanh, got 'sigmoid'"):
        QNetwork(5, 4, (16,), dueling=True, num_atoms=3, activation="sigmoid")


@pytest.mark.parametrize("dueling", [False, True])
def test_head_hidden_layers_are_per_stream_relu_layers(dueling: bool) -> None:
    torch.manual_seed(0)
    net = QNetwork(5, 4, (16,), dueling=dueling, num_atoms=3, activation="tanh",
                   head_hidden=(12, 10))
    obs = torch.randn(7, 5)
    h = torch.tanh(net.torso[0](obs))

    def stream(hidden: torch.nn.Sequential, out: torch.nn.Linear) -> torch.Tensor:
        x = h
        for layer in hidden[::2]:
            x = torch.relu(layer(x))
        return out(x)

    assert [m.out_features for m in net.advantage_hidden[::2]] == [12, 10]
    expected = stream(net.advantage_hidden, net.advantage).view(7, 4, 3)
    if dueling:
        assert net.value_hidden is not net.advantage_hidden
        assert [m.out_features for m in net.value_hidden[::2]] == [12, 10]
        value = stream(net.value_hidden, net.value)[:, None]
        expected = value + expected - expected.mean(1, keepdim=True)
    else:
        assert net.value_hidden is None and net.value is None
    torch.testing.assert_close(net(obs), expected)
    # Every declared parameter is used by forward (a plain sum would cancel the centred A).
    out = net(obs)
    (out * torch.randn_like(out)).sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())
