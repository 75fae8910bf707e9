"""The fused DQN learner: what it covers is read off the modules, its folded passes equal the
network's forward, and several learning steps equal the autograd learner's."""

import re

import numpy as np
import pytest
import torch
from gymnasium import spaces
from torch import nn

from xaer.agents import DQNAgent, make_agent
from xaer.agents.base import hard_update
from xaer.agents.dqn_fused import (
    FoldedWeights,
    FusedLearner,
    fold_head,
    head_gradient,
    unsupported,
)
from xaer.agents.networks import QNetwork

OBS = spaces.Box(-1.0, 1.0, (4,), np.float32)
ACT = spaces.Discrete(3)


def small(**kw) -> DQNAgent:
    kw.setdefault("hidden_sizes", (16, 16))
    return make_agent("dqn", OBS, ACT, seed=kw.pop("seed", 0), **kw)


def fixed_batch(n: int = 64, seed: int = 5) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.uniform(-1, 1, (n, 4)).astype(np.float32),
        "action": rng.integers(0, 3, n),
        "reward": rng.uniform(-1, 1, n).astype(np.float32),
        "next_obs": rng.uniform(-1, 1, (n, 4)).astype(np.float32),
        "terminated": np.arange(n) % 5 == 0,
        "weights": np.random.default_rng(4).uniform(0.1, 1.0, n).astype(np.float32),
    }


# ---- the folded passes ---------------------------------------------------------------------
@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("atoms", [1, 7])
@pytest.mark.parametrize(("hidden_sizes", "activation", "head_hidden"),
                         [((16,), "relu", ()), ((16, 8), "relu", ()), ((16, 8), "tanh", ()),
                          ((16, 8), "tanh", (12,)), ((16,), "relu", (8, 6))])
def test_folded_forward_equals_the_network_forward(dueling, atoms, hidden_sizes, activation,
                                                   head_hidden) -> None:
    torch.manual_seed(0)
    net = QNetwork(5, 4, hidden_sizes, dueling=dueling, num_atoms=atoms, activation=activation,
                   head_hidden=head_hidden)
    obs = torch.randn(12, 5)
    activations, logits = FoldedWeights.of(net).forward(obs)
    with torch.no_grad():
        torch.testing.assert_close(logits, net(obs), rtol=1e-6, atol=1e-6)
        assert len(activations.torso) == len(hidden_sizes) + 1
        torch.testing.assert_close(activations.torso[-1], net.torso(obs), rtol=0, atol=0)
        if head_hidden:
            features = net.torso(obs)
            width = head_hidden[0]
            torch.testing.assert_close(activations.first[:, :width],
                                       net.advantage_hidden[:2](features))
            torch.testing.assert_close(activations.streams[0][-1] if len(head_hidden) > 1
                                       else activations.first[:, :width],
                                       net.advantage_hidden(features))
        else:
            assert activations.first is None


def test_folded_weights_of_another_network_equal_that_network() -> None:
    torch.manual_seed(0)
    a = QNetwork(5, 4, (16, 8), dueling=True, num_atoms=3)
    b = QNetwork(5, 4, (16, 8), dueling=True, num_atoms=3)
    obs = torch.randn(6, 5)
    folded = FoldedWeights.of(b)
    assert folded.torso[1][0] is not a.torso[2].weight
    with torch.no_grad():
        torch.testing.assert_close(folded.forward(obs)[1], b(obs))
        assert not torch.allclose(folded.forward(obs)[1], a(obs))


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("head_hidden", [(), (8,)])
def test_head_gradient_is_the_chain_rule_of_the_fold(dueling: bool, head_hidden) -> None:
    torch.manual_seed(0)
    net = QNetwork(5, 4, (16,), dueling=dueling, num_atoms=7, head_hidden=head_hidden)
    weight, bias = fold_head(net)
    weight_grad, bias_grad = torch.randn_like(weight), torch.randn_like(bias)
    ((weight * weight_grad).sum() + (bias * bias_grad).sum()).backward()
    pairs = head_gradient(net, weight_grad, bias_grad)
    # With stream hidden layers V is not folded in: it has a layer of its own.
    heads = [net.advantage, net.value] if dueling and not head_hidden else [net.advantage]
    assert {id(param) for param, _ in pairs} == {id(p) for m in heads for p in m.parameters()}
    for param, grad in pairs:
        torch.testing.assert_close(grad, param.grad)


# ---- what it covers, read off the modules ---------------------------------------------------
class Subclass(QNetwork):
    pass


def relu_net(**kw) -> QNetwork:
    torch.manual_seed(0)
    return QNetwork(5, 4, (16, 8), dueling=kw.pop("dueling", True), num_atoms=3, **kw)


def swapped(edit) -> QNetwork:
    net = relu_net()
    edit(net)
    return net


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda: relu_net(), None),
        (lambda: relu_net(dueling=False), None),
        (lambda: relu_net(activation="tanh"), None),
        (lambda: relu_net(head_hidden=(8,)), None),
        (lambda: relu_net(activation="tanh", head_hidden=(8, 4)), None),
        # The option still says "relu"; the module that runs does not.
        (lambda: swapped(lambda n: n.torso.__setitem__(3, nn.Tanh())),
         r"torso\.3 is Tanh, the layers before use ReLU"),
        (lambda: swapped(lambda n: n.torso.__setitem__(1, nn.LeakyReLU())),
         r"torso\.1 is LeakyReLU, not ReLU or Tanh"),
        (lambda: swapped(lambda n: n.torso.append(nn.Dropout())),
         r"the torso has 5 modules, not pairs of Linear and ReLU/Tanh"),
        (lambda: swapped(lambda n: n.torso.__setitem__(2, nn.Linear(16, 8, bias=False))),
         r"torso\.2 is Linear\(in_features=16, out_features=8, bias=False\), not a Linear"),
        (lambda: swapped(lambda n: n.torso.__setitem__(2, nn.Linear(12, 8))),
         r"torso\.2 takes 12 features, the layer before gives 16"),
        (lambda: swapped(lambda n: n.value_hidden.append(nn.Linear(8, 8))),
         r"the value_hidden has 1 modules, not pairs of Linear and ReLU"),
        (lambda: swapped(lambda n: n.value_hidden.extend([nn.Linear(8, 8), nn.ReLU()])),
         r"one stream has hidden layers and the other has none"),
        (lambda: swapped(lambda n: n.value_hidden.extend([nn.Linear(8, 8), nn.Tanh()])),
         r"value_hidden\.1 is Tanh, not ReLU"),
        (lambda: swapped(lambda n: setattr(n, "value_hidden", None)),
         r"value_hidden is NoneType, not a Sequential"),
        (lambda: swapped(lambda n: setattr(n, "value", nn.Linear(8, 5))),
         r"value maps 8 → 5 features, not 8 → 3"),
        (lambda: swapped(lambda n: setattr(n, "advantage", nn.Identity())),
         r"advantage is Identity\(\), not a Linear layer with a bias"),
        (lambda: Subclass(5, 4, (16,), dueling=True, num_atoms=3),
         r"the network is a Subclass, not a QNetwork"),
    ],
)
def test_coverage_is_read_off_the_modules(make, reason) -> None:
    net = make()
    if reason is None:
        assert unsupported(net) is None
        FusedLearner(net, net, double_q=True, dtype=torch.float32)
        return
    assert unsupported(net) is not None
    assert re.search(reason, unsupported(net))
    message = "the fused DQN learner does not cover this network: " + reason
    for call in (lambda: FoldedWeights.of(net), lambda: fold_head(net),
                 lambda: head_gradient(net, torch.zeros(12, 8), torch.zeros(12)),
                 lambda: FusedLearner(net, net, double_q=True, dtype=torch.float32)):
        with pytest.raises(ValueError, match=message):
            call()


def test_fused_agent_refuses_a_module_swapped_after_construction() -> None:
    """The weights are read (and the modules checked) every time they are folded: a module
    changed under a running agent stops the fused learner instead of being ignored."""
    agent = small(learner="fused")
    agent.learn(fixed_batch(), step=0)
    agent.q_net.torso[1] = nn.SiLU()
    with pytest.raises(ValueError, match=r"torso\.1 is SiLU, not ReLU or Tanh"):
        agent.learn(fixed_batch(), step=1)
    agent.q_net.torso[1] = nn.ReLU()
    agent.learn(fixed_batch(), step=1)
    agent.target_net.torso[3] = nn.Tanh()  # its folded weights are cached: checked all the same
    with pytest.raises(ValueError, match=r"torso\.3 is Tanh, the layers before use ReLU"):
        agent.td_errors(fixed_batch())


# ---- the fused learner against the autograd learner ----------------------------------------
@pytest.mark.parametrize(("hidden_sizes", "activation", "head_hidden"),
                         [((16,), "relu", ()), ((32, 16, 8), "relu", ()),
                          ((32, 16), "tanh", (12,)), ((16,), "tanh", (8, 6))])
@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("double_q", [False, True])
@pytest.mark.parametrize("distributional", [False, True])
def test_several_steps_equal_the_autograd_learner(hidden_sizes, activation, head_hidden,
                                                  dueling, double_q, distributional) -> None:
    """Losses, TD errors and the parameters after each step (gradient clipping and target
    copies included) of the two learners agree to float32 rounding."""
    kw = {"dueling": dueling, "double_q": double_q, "distributional": distributional,
          "hidden_sizes": hidden_sizes, "activation": activation, "head_hidden": head_hidden,
          "v_min": -3.0, "v_max": 3.0, "max_grad_norm": 1.0, "target_update_interval": 3}
    fused, plain = small(learner="fused", **kw), small(learner="autograd", **kw)
    assert (fused.learner, plain.learner) == ("fused", "autograd")
    for step in range(6):
        b = fixed_batch(seed=10 + step)
        np.testing.assert_allclose(plain.learn(b, step=step), fused.learn(b, step=step),
                                   rtol=1e-5, atol=1e-7)
        assert plain.metrics["loss"] == pytest.approx(fused.metrics["loss"], rel=1e-5)
        for got, want in zip(plain.q_net.parameters(), fused.q_net.parameters(), strict=True):
            torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    for got, want in zip(plain.target_net.parameters(), fused.target_net.parameters(),
                         strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    ("options", "recorded"),
    [
        ({}, [1.9049460887908936, 1.9041554927825928, 1.9033690690994263, 1.9025193452835083,
              1.9017351865768433, 1.901003360748291, 1.9002739191055298, 1.8995473384857178,
              1.8988248109817505, 1.898093581199646, 1.8973808288574219, 1.8966758251190186,
              1.895806074142456, 1.8951022624969482, 1.894400715827942, 1.8937580585479736,
              1.8929784297943115, 1.8922749757766724, 1.891527771949768, 1.8908389806747437]),
        ({"distributional": False},
         [0.13778823614120483, 0.13715459406375885, 0.13659614324569702, 0.13597150146961212,
          0.13560552895069122, 0.13483433425426483, 0.13422907888889313, 0.13321208953857422,
          0.13225895166397095, 0.13023477792739868, 0.12962353229522705, 0.12902458012104034,
          0.12846530973911285, 0.12787507474422455, 0.1273139864206314, 0.1269524246454239,
          0.12638071179389954, 0.12454397976398468, 0.12397415190935135, 0.12341196835041046]),
    ],
)
def test_default_learner_reproduces_recorded_losses(options: dict, recorded: list) -> None:
    """20 updates of a fixed-seed default agent (fused) on a fixed batch, target copies every
    8 steps: the losses recorded before the fused learner moved to its own module (equal to
    the last bit on the machine that recorded them; the tolerance leaves room for another
    CPU's rounding of the matrix products)."""
    agent = small(target_update_interval=8, **options)
    assert agent.learner == "fused"
    b = fixed_batch()
    losses = []
    for step in range(20):
        agent.learn(b, step=step)
        losses.append(agent.metrics["loss"])
    np.testing.assert_allclose(losses, recorded, rtol=1e-6, atol=0)


# ---- the cache of folded weights (Tensor._version) -------------------------------------------
def test_version_counters_move_on_every_in_place_write() -> None:
    """The fused learner keeps folded weights until a parameter's ``_version`` moves (a private
    counter): this fails if a torch release stops bumping it on the writes that matter."""
    source, target = relu_net(), relu_net()
    with torch.no_grad():
        source.advantage.bias.add_(1.0)

    def versions(net: QNetwork) -> list[int]:
        return [p._version for p in net.parameters()]

    before = versions(target)
    hard_update(target, source)
    after_copy = versions(target)
    assert all(a > b for a, b in zip(after_copy, before, strict=True))
    target.load_state_dict(relu_net().state_dict())
    after_load = versions(target)
    assert all(a > b for a, b in zip(after_load, after_copy, strict=True))
    with torch.no_grad():
        target.value.weight.mul_(2.0)
    assert target.value.weight._version > after_load[-2]


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_folded_weights_follow_every_write_to_the_networks(precision: str) -> None:
    """After learning, target copies, loads and edits by hand, the fused TD errors are those
    of networks evaluated afresh: no stale folded weights."""
    agent = small(precision=precision, target_update_interval=2)
    fresh = small(precision=precision, target_update_interval=2)
    b = fixed_batch()

    def check() -> None:
        fresh.load_state_dict(agent.state_dict())
        np.testing.assert_array_equal(agent.td_errors(b), fresh.td_errors(b))

    for step in range(4):  # learning, with a target copy at steps 2
        agent.learn(fixed_batch(seed=step), step=step)
        check()
    with torch.no_grad():
        agent.target_net.value.bias.add_(0.5)
        agent.q_net.advantage.weight.mul_(0.5)
    check()
    agent.load_state_dict(small(precision=precision, target_update_interval=2, seed=1)
                          .state_dict())
    check()
