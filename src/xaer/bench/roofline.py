"""The matrix products of one gradient step, counted from an agent's networks, and the rate at
which this machine multiplies matrices of exactly those shapes.

A learner's gradient step is, in FLOPs, almost all matrix products: each linear layer runs
forward over its rows, and backward once for its weight's gradient and once for its input's
(none for a layer whose input needs no gradient, such as the first layer on observations).
:func:`step_products` lists them per algorithm, as the xaer learners run them; the FLOPs per
step are ``Σ 2·m·k·n``. :func:`matmul_rate` times the same products as bare ``torch.mm``
calls on preallocated tensors, in the same thread count: the roofline a learner at these
shapes can reach. ``learner GFLOP/s ÷ that rate`` is the learner's efficiency.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from xaer.agents import Agent, DQNAgent, SACAgent, TD3Agent
from xaer.agents.networks import EnsembleLinear, TwinCritic


@dataclass(frozen=True)
class Product:
    """One matrix product (m × k) @ (k × n), done ``count`` times per gradient step (TD3's
    delayed actor update: a fraction)."""

    m: int
    k: int
    n: int
    count: float = 1.0

    @property
    def flop(self) -> float:
        return 2.0 * self.m * self.k * self.n * self.count


Layers = list[tuple[int, int]]  # (in_features, out_features) of linear layers


def _linear_shapes(modules: Sequence[nn.Module]) -> Layers:
    return [(m.in_features, m.out_features) for m in modules if isinstance(m, nn.Linear)]


def forward(layers: Layers, rows: int, count: float = 1.0) -> list[Product]:
    """Each layer's forward product over ``rows`` rows."""
    return [Product(rows, i, o, count) for i, o in layers]


def backward(layers: Layers, rows: int, *, weights: bool = True, first_input: bool = False,
             count: float = 1.0) -> list[Product]:
    """The backward products over ``rows`` rows: each layer's weight gradient (unless
    ``weights`` is False: a frozen network) and its input's gradient (the first layer's only
    with ``first_input``: when its input needs one, such as an action fed to a critic)."""
    products = [Product(o, rows, i, count) for i, o in layers] if weights else []
    inputs = layers if first_input else layers[1:]
    return products + [Product(rows, o, i, count) for i, o in inputs]


def _critic_layers(critic: TwinCritic) -> Layers:
    """One critic's layers (``TwinCritic`` holds ``n`` as batched weights (n, in, out))."""
    return [(layer.weight.shape[1], layer.weight.shape[2]) for layer in critic.layers
            if isinstance(layer, EnsembleLinear)]


def step_products(agent: Agent) -> list[Product]:
    """The matrix products of one ``agent.learn`` call at its batch size, as it runs them."""
    batch = agent.config["batch_size"]
    if isinstance(agent, DQNAgent):
        net = agent.q_net
        layers = _linear_shapes([*net.torso, *net.advantage_hidden, net.advantage])
        if net.value_hidden is not None and net.value is not None:  # dueling: both or none
            layers += _linear_shapes([*net.value_hidden, net.value])
        online_rows = 2 * batch if agent.config["double_q"] else batch
        return (forward(layers, online_rows) + forward(layers, batch)
                + backward(layers, batch))
    if isinstance(agent, SACAgent):
        actor = _linear_shapes([*agent.actor.torso, agent.actor.mean, agent.actor.log_std])
        critics = _critic_layers(agent.critic)
        n = float(agent.critic.n)
        return (forward(actor, batch, 2.0)  # π(s) for α and the actor, π(s′) for the target
                + forward(critics, batch, n)  # the target critics on (s′, a′)
                + forward(critics, batch, n) + backward(critics, batch, count=n)
                + forward(critics, batch, n)  # the actor loss through the frozen critics
                + backward(critics, batch, weights=False, first_input=True, count=n)
                + backward(actor, batch))
    if isinstance(agent, TD3Agent):
        actor = _linear_shapes([*agent.actor.torso, agent.actor.out])
        critics = _critic_layers(agent.critic)
        n = float(agent.critic.n)
        every = 1.0 / agent.config["policy_delay"]
        return (forward(actor, batch)  # the target actor on s′
                + forward(critics, batch, n)  # the target critics
                + forward(critics, batch, n) + backward(critics, batch, count=n)
                + forward(actor, batch, every) + forward(critics, batch, n * every)
                + backward(critics, batch, weights=False, first_input=True, count=n * every)
                + backward(actor, batch, count=every))
    raise TypeError(f"no product count for {type(agent).__name__}")


def gflop_per_step(products: Sequence[Product]) -> float:
    """Billions of floating-point operations of one gradient step."""
    return sum(p.flop for p in products) / 1e9


def matmul_rate(products: Sequence[Product], dtype: torch.dtype = torch.float32,
                repeats: int = 5, calls: int = 20) -> float:
    """GFLOP/s of bare ``torch.mm`` on exactly these shapes in this process's thread count:
    each distinct shape timed ``calls`` times in a row, the fastest of ``repeats``, weighted
    by how often a step does it."""
    seconds: dict[tuple[int, int, int], float] = {}
    weight: dict[tuple[int, int, int], float] = {}
    for p in products:
        weight[(p.m, p.k, p.n)] = weight.get((p.m, p.k, p.n), 0.0) + p.count
    generator = torch.Generator().manual_seed(0)
    for (m, k, n) in weight:
        a = torch.randn(m, k, generator=generator).to(dtype)
        b = torch.randn(k, n, generator=generator).to(dtype)
        out = torch.empty(m, n, dtype=dtype)
        torch.mm(a, b, out=out)
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(calls):
                torch.mm(a, b, out=out)
            best = min(best, (time.perf_counter() - start) / calls)
        seconds[(m, k, n)] = best
    total_time = sum(weight[s] * seconds[s] for s in weight)
    return sum(p.flop for p in products) / total_time / 1e9
