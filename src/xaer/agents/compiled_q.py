"""The greedy action of one observation under a folded Q-network, in one compiled call.

Acting on a single environment (``num_envs=1``, as the authors' setup runs) asks for one
forward pass per step. Through torch that is a chain of matrix products of a batch of one,
each a dispatch, a weight packing and a pass over weights that no longer fit the core's cache
(the authors' network holds 0.6 M floats): about 160 µs a step on a 2-core Xeon, most of a
step's cost. Here the same weights (``FoldedWeights``, float32) are read once in a numba
kernel: the first layer as rows of its transpose, skipping the observation's zeros (most of
a GridDrive observation is the visited-cells grid), the other layers as dot products, then
the expected value of each action's return distribution and its argmax.

It computes the function of ``FoldedWeights.forward`` with another summation order, so its
values equal the network's to float32 rounding, not bit for bit (tested); a greedy choice
between two actions whose values differ by less than that rounding may differ. Where it is
used (``DQNAgent.act`` on a batch of one) is documented in docs/agents.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np
import torch
from numba.typed import List

from xaer.agents.dqn_fused import FoldedWeights

RELU, TANH = 0, 1
_CODES = {"relu": RELU, "tanh": TANH}


def covers(weights: FoldedWeights) -> bool:
    """Whether the kernel evaluates ``weights``: at most one hidden layer per stream (deeper
    streams run through ``FoldedWeights.forward``)."""
    return all(len(layers) == 0 for layers in weights.streams)


class _Net(NamedTuple):
    """The kernel's arrays: the first torso layer transposed; the dense chain after it (the
    other torso layers, then the streams' stacked first layer, as numba typed lists) with
    their activation codes; the head; the value output (empty without one) and where its
    input starts in the chain's output; the atoms (empty: expected-value logits)."""

    first_t: np.ndarray
    first_b: np.ndarray
    first_act: int
    chain_w: List
    chain_b: List
    chain_act: np.ndarray
    head_w: np.ndarray
    head_b: np.ndarray
    value_w: np.ndarray
    value_b: np.ndarray
    value_from: int
    support: np.ndarray
    n_actions: int


@dataclass(frozen=True)
class GreedyWeights:
    """The kernel's arrays of one ``FoldedWeights`` (float32, views where the layout fits),
    as one record, ``net`` (:class:`_Net`)."""

    net: _Net

    @classmethod
    def of(cls, weights: FoldedWeights, support: torch.Tensor | None) -> GreedyWeights:
        """The arrays of ``weights`` (float32, on the CPU); ``support`` is the atoms of a
        distributional head, None for expected-value logits."""
        if not covers(weights):
            raise ValueError("the greedy kernel covers at most one hidden layer per stream")

        def array(t: torch.Tensor) -> np.ndarray:
            return np.ascontiguousarray(t.detach().to("cpu", torch.float32).numpy())

        (w0, b0), rest = weights.torso[0], weights.torso[1:]
        act = _CODES[weights.activation]
        chain = [(array(w), array(b), act) for w, b in rest]
        value_from = 0
        if weights.first is not None:
            chain.append((array(weights.first[0]), array(weights.first[1]), RELU))
            value_from = weights.first_widths[0]
        if weights.value is None:
            value_w, value_b = np.zeros((0, 0), np.float32), np.zeros(0, np.float32)
        else:
            value_w, value_b = array(weights.value[0]), array(weights.value[1])
        atoms = (np.zeros(0, np.float32) if support is None
                 else array(support.reshape(-1)))
        chain_w = List.empty_list(nb.types.float32[:, ::1])
        chain_b = List.empty_list(nb.types.float32[::1])
        for w, b, _ in chain:
            chain_w.append(w)
            chain_b.append(b)
        return cls(_Net(array(w0.t()), array(b0), act, chain_w, chain_b,
                        np.array([c[2] for c in chain], np.int64), array(weights.head_weight),
                        array(weights.head_bias), value_w, value_b, value_from, atoms,
                        weights.n_actions))

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Expected action values (n_actions,) float32 of one flat observation."""
        return _q_values(self._input(obs), self.net)

    def greedy(self, obs: np.ndarray) -> int:
        """The first action of largest expected value (torch's argmax rule)."""
        return int(np.argmax(_q_values(self._input(obs), self.net)))

    def _input(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32).reshape(-1)
        if x.shape[0] != self.net.first_t.shape[0]:
            raise ValueError(f"observation of {x.shape[0]} floats, the network takes "
                             f"{self.net.first_t.shape[0]}")
        return x


@nb.njit(cache=True, fastmath=True)
def _q_values(x: np.ndarray, net: _Net) -> np.ndarray:
    features = _first_layer(x, net.first_t, net.first_b, net.first_act)
    for i in range(len(net.chain_w)):
        features = _dense(features, net.chain_w[i], net.chain_b[i], net.chain_act[i])
    return _values(features, net)


@nb.njit(cache=True, fastmath=True)
def _activate(value: np.float32, code: int) -> np.float32:
    if code == RELU:
        return value if value > 0 else np.float32(0.0)
    return np.tanh(value)


@nb.njit(cache=True, fastmath=True)
def _first_layer(x: np.ndarray, weight_t: np.ndarray, bias: np.ndarray, code: int
                 ) -> np.ndarray:
    out = bias.copy()
    for i in range(x.shape[0]):
        xi = x[i]
        if xi != 0:
            row = weight_t[i]
            for j in range(out.shape[0]):
                out[j] += xi * row[j]
    for j in range(out.shape[0]):
        out[j] = _activate(out[j], code)
    return out


@nb.njit(cache=True, fastmath=True)
def _dense(x: np.ndarray, weight: np.ndarray, bias: np.ndarray, code: int) -> np.ndarray:
    out = np.empty(weight.shape[0], np.float32)
    for o in range(weight.shape[0]):
        row = weight[o]
        total = np.float32(0.0)
        for i in range(x.shape[0]):
            total += row[i] * x[i]
        out[o] = _activate(total + bias[o], code)
    return out


@nb.njit(cache=True, fastmath=True)
def _values(features: np.ndarray, net: _Net) -> np.ndarray:
    """Expected values per action: logits from the head (advantage part of ``features``)
    plus the value output (its part), then softmax · support per action."""
    head_w, head_b, value_w, value_b = net.head_w, net.head_b, net.value_w, net.value_b
    value_from, support, n_actions = net.value_from, net.support, net.n_actions
    width = head_w.shape[1]
    atoms = head_w.shape[0] // n_actions
    value = np.zeros(atoms, np.float32)
    for k in range(value_w.shape[0]):
        total = np.float32(0.0)
        for i in range(value_w.shape[1]):
            total += value_w[k, i] * features[value_from + i]
        value[k] = total + value_b[k]
    q = np.empty(n_actions, np.float32)
    logits = np.empty(atoms, np.float32)
    for a in range(n_actions):
        for k in range(atoms):
            row = head_w[a * atoms + k]
            total = np.float32(0.0)
            for i in range(width):
                total += row[i] * features[i]
            logits[k] = total + head_b[a * atoms + k] + value[k]
        if support.shape[0] == 0:
            q[a] = logits[0]
            continue
        top = logits.max()
        mass = np.float32(0.0)
        weighted = np.float32(0.0)
        for k in range(atoms):
            p = np.exp(logits[k] - top)
            mass += p
            weighted += p * support[k]
        q[a] = weighted / mass
    return q
