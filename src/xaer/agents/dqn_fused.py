"""The fused DQN learner: a faster way to compute the gradient that ``DQNAgent``'s autograd
learner computes, on the networks it covers.

It takes the weights of the network's own modules, by name, each step, and needs facts about
the network that it checks on those modules (``unsupported``): the torso is ``Linear, act,
…, Linear, act`` with one activation (ReLU or tanh) throughout, and each stream is
``Linear, ReLU`` pairs (none by default) then one ``Linear`` output. Then

- the dueling combination ``V + A − mean_a A`` is linear in the streams' last hidden layers,
  so it folds into the output weights (``fold_head``): with no stream hidden layers, one
  linear head of the torso's output (one matrix product instead of two plus a reduction and
  a broadcast); with them, the advantage output centred over the actions plus the value
  output added per atom;
- the first hidden layers of the two streams read the same features, so they run as one
  matrix product of their stacked weights;
- the online network evaluates ``obs`` and ``next_obs`` (double Q) in one batched pass, and
  only the ``obs`` half is back-propagated;
- the backward pass is written out (``FusedLearner.backward``): the loss gradient of the
  taken actions' logits, through the folded head, the streams, the activations' derivatives
  (ReLU: the output's sign; tanh: 1 − y²) and the torso's layers, then the fold's chain rule
  back onto the advantage and value parameters.

Tests pin it to the autograd learner (losses, TD errors, gradients and parameters after
several steps) on every network both accept. A network it does not cover (another activation,
a ``QNetwork`` subclass, a module swapped for another kind) is refused, never computed as
another one: ``learner="auto"`` then uses autograd and ``learner="fused"`` raises.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import cast

import torch
from torch import nn

from xaer.agents.networks import QNetwork

TORSO_ACTIVATIONS: dict[type[nn.Module], str] = {nn.ReLU: "relu", nn.Tanh: "tanh"}
Layer = tuple[torch.Tensor, torch.Tensor]  # a Linear layer's weight and bias


def _pairs_problem(layers: list[nn.Module], where: str, width: int | None,
                   activations: tuple[type[nn.Module], ...]) -> tuple[str | None, int | None]:
    """Why ``layers`` are not ``Linear, act`` pairs of one activation in ``activations``
    reading ``width`` features (None if they are), and the width they give."""
    if len(layers) % 2:
        names = "/".join(a.__name__ for a in activations)
        return f"the {where} has {len(layers)} modules, not pairs of Linear and {names}", width
    first_activation = None
    for i in range(0, len(layers), 2):
        linear, activation = layers[i], layers[i + 1]
        if type(linear) is not nn.Linear or linear.bias is None:
            return f"{where}.{i} is {linear!r}, not a Linear layer with a bias", width
        if type(activation) not in activations:
            names = " or ".join(a.__name__ for a in activations)
            return f"{where}.{i + 1} is {type(activation).__name__}, not {names}", width
        if first_activation is None:
            first_activation = type(activation)
        elif type(activation) is not first_activation:
            return (f"{where}.{i + 1} is {type(activation).__name__}, the layers before "
                    f"use {first_activation.__name__}"), width
        if linear.in_features != width:
            return (f"{where}.{i} takes {linear.in_features} features, the layer before "
                    f"gives {width}"), width
        width = linear.out_features
    return None, width


def unsupported(net: nn.Module) -> str | None:
    """Why the fused learner does not cover ``net``, or None if it does: read off the modules
    (their types and shapes), not off the options the network was built with."""
    if type(net) is not QNetwork:
        return f"the network is a {type(net).__name__}, not a QNetwork"
    layers = list(net.torso)
    if not layers:
        return "the torso has no layers"
    first = layers[0]
    width = first.in_features if isinstance(first, nn.Linear) else None
    reason, width = _pairs_problem(layers, "torso", width, tuple(TORSO_ACTIVATIONS))
    if reason is not None:
        return reason
    streams = [("advantage", net.n_actions * net.num_atoms)]
    if net.value is not None or net.value_hidden is not None:
        streams.append(("value", net.num_atoms))
    for name, out_features in streams:
        hidden, output = getattr(net, f"{name}_hidden"), getattr(net, name)
        if not isinstance(hidden, nn.Sequential):
            return f"{name}_hidden is {type(hidden).__name__}, not a Sequential"
        reason, stream_width = _pairs_problem(list(hidden), f"{name}_hidden", width, (nn.ReLU,))
        if reason is not None:
            return reason
        if type(output) is not nn.Linear or output.bias is None:
            return f"{name} is {output!r}, not a Linear layer with a bias"
        if (output.in_features, output.out_features) != (stream_width, out_features):
            return (f"{name} maps {output.in_features} → {output.out_features} features, "
                    f"not {stream_width} → {out_features}")
    # both streams' hidden layers are Sequentials here (checked above)
    if len(streams) == 2 and bool(len(net.advantage_hidden)) != bool(
            len(cast(nn.Sequential, net.value_hidden))):
        return "one stream has hidden layers and the other has none"
    return None


def _require_supported(net: nn.Module) -> None:
    reason = unsupported(net)
    if reason is not None:
        raise ValueError(f"the fused DQN learner does not cover this network: {reason}")


def _has_stream_layers(net: QNetwork) -> bool:
    return len(net.advantage_hidden) > 0


def _fold(advantage: torch.Tensor, value: torch.Tensor, n_actions: int) -> torch.Tensor:
    """``A_a + V − mean_b A_b`` for one head parameter: ``advantage`` (n_actions·K, …) and
    ``value`` (K, …)."""
    per_action = advantage.view(n_actions, *value.shape)
    return (per_action + (value - per_action.mean(dim=0)).unsqueeze(0)).view(advantage.shape)


def _centre(advantage: torch.Tensor, n_actions: int) -> torch.Tensor:
    """``A_a − mean_b A_b`` for one advantage parameter (n_actions·K, …)."""
    per_action = advantage.view(n_actions, -1, *advantage.shape[1:])
    return (per_action - per_action.mean(dim=0, keepdim=True)).view(advantage.shape)


def fold_head(net: QNetwork) -> tuple[torch.Tensor, torch.Tensor]:
    """Weight (n_actions·num_atoms, width) and bias of the advantage output as the fused
    passes use it, differentiable in the parameters. Dueling without stream hidden layers:
    ``A_a + V − mean_b A_b`` folded into one linear map of the torso's output; dueling with
    them: ``A_a − mean_b A_b`` (V is added per atom from its own stream); else A's own."""
    _require_supported(net)
    weight, bias = net.advantage.weight, net.advantage.bias
    if net.value is None:
        return weight, bias
    if _has_stream_layers(net):
        return _centre(weight, net.n_actions), _centre(bias, net.n_actions)
    return (_fold(weight, net.value.weight, net.n_actions),
            _fold(bias, net.value.bias, net.n_actions))


def head_gradient(
    net: QNetwork, weight_grad: torch.Tensor, bias_grad: torch.Tensor
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Each parameter that ``fold_head`` reads, with its gradient (float32), from the
    gradients of ``fold_head``'s weight and bias: the fold's chain rule (the value's
    gradient is the sum over actions, the advantage's the deviation from their mean)."""
    _require_supported(net)
    if net.value is None:
        return [(net.advantage.weight, weight_grad.float()),
                (net.advantage.bias, bias_grad.float())]
    pairs = []
    for name, grad in (("weight", weight_grad), ("bias", bias_grad)):
        per_action = grad.float().view(net.n_actions, net.num_atoms, *grad.shape[1:])
        total = per_action.sum(dim=0)
        pairs.append((getattr(net.advantage, name), (per_action - total / net.n_actions)
                      .view(grad.shape)))
        if not _has_stream_layers(net):
            pairs.append((getattr(net.value, name), total))
    return pairs


def _layers(modules: Iterable[nn.Module], dtype: torch.dtype) -> tuple[Layer, ...]:
    linears = cast(list[nn.Linear], list(modules)[::2])  # Linear, act pairs (unsupported)
    return tuple((m.weight.detach().to(dtype), m.bias.detach().to(dtype)) for m in linears)


@dataclass(frozen=True)
class Activations:
    """The outputs of every hidden layer of one fused pass, kept for the backward pass:
    ``torso`` is ``[x, h1, …]``; ``streams`` the stream hidden layers' outputs after the
    first, per stream; ``first`` the first stream layers' stacked output (None without
    stream hidden layers)."""

    torso: list[torch.Tensor]
    first: torch.Tensor | None
    streams: tuple[list[torch.Tensor], ...]

    def rows(self, size: int) -> Activations:
        """The same activations of the first ``size`` rows."""
        return Activations([a[:size] for a in self.torso],
                           None if self.first is None else self.first[:size],
                           tuple([a[:size] for a in s] for s in self.streams))


@dataclass(frozen=True)
class FoldedWeights:
    """A covered ``QNetwork``'s weights as the fused passes use them, detached, in one dtype:
    each torso ``Linear``'s weight and bias and its activation; the streams' hidden layers
    (the first ones stacked into one layer, ``first``); the advantage output folded
    (``fold_head``), and the value output where it is not folded in (stream hidden layers)."""

    torso: tuple[Layer, ...]
    activation: str
    first: Layer | None
    first_widths: tuple[int, ...]
    streams: tuple[tuple[Layer, ...], ...]
    head_weight: torch.Tensor
    head_bias: torch.Tensor
    value: Layer | None
    n_actions: int
    num_atoms: int

    @classmethod
    def of(cls, net: QNetwork, dtype: torch.dtype = torch.float32) -> FoldedWeights:
        """Read ``net``'s weights now (a network the fused learner does not cover raises)."""
        with torch.no_grad():
            head_weight, head_bias = fold_head(net)
            activation = TORSO_ACTIVATIONS[type(net.torso[1])]
            first: Layer | None = None
            widths: tuple[int, ...] = ()
            streams: tuple[tuple[Layer, ...], ...] = ()
            value: Layer | None = None
            if _has_stream_layers(net):
                hidden = [net.advantage_hidden]
                if net.value is not None:
                    hidden.append(cast(nn.Sequential, net.value_hidden))  # set with value
                    value = (net.value.weight.detach().to(dtype),
                             net.value.bias.detach().to(dtype))
                firsts = [cast(nn.Linear, h[0]) for h in hidden]
                first = (torch.cat([m.weight.detach() for m in firsts]).to(dtype),
                         torch.cat([m.bias.detach() for m in firsts]).to(dtype))
                widths = tuple(m.out_features for m in firsts)
                streams = tuple(_layers(list(h)[2:], dtype) for h in hidden)
            return cls(_layers(net.torso, dtype), activation, first, widths, streams,
                       head_weight.detach().to(dtype), head_bias.detach().to(dtype), value,
                       net.n_actions, net.num_atoms)

    def forward(self, x: torch.Tensor) -> tuple[Activations, torch.Tensor]:
        """Every hidden layer's output (kept for the backward pass) and the logits
        (N, n_actions, num_atoms): the network's forward on these weights, outside autograd."""
        torso = [x]
        for weight, bias in self.torso:
            out = torch.addmm(bias, torso[-1], weight.t())
            torso.append(out.relu_() if self.activation == "relu" else out.tanh_())
        if self.first is None:
            logits = torch.addmm(self.head_bias, torso[-1], self.head_weight.t())
            return (Activations(torso, None, ()),
                    logits.view(len(x), self.n_actions, self.num_atoms))
        first = torch.addmm(self.first[1], torso[-1], self.first[0].t()).relu_()
        streams = []
        for part, layers in zip(first.split(self.first_widths, dim=1), self.streams,
                                strict=True):
            outputs = [part]
            for weight, bias in layers:
                outputs.append(torch.addmm(bias, outputs[-1], weight.t()).relu_())
            streams.append(outputs)
        logits = torch.addmm(self.head_bias, streams[0][-1], self.head_weight.t())
        logits = logits.view(len(x), self.n_actions, self.num_atoms)
        if self.value is not None:
            value = torch.addmm(self.value[1], streams[1][-1], self.value[0].t())
            logits += value.unsqueeze(1)
        return Activations(torso, first, tuple(s[1:] for s in streams)), logits


@dataclass(frozen=True)
class FusedPasses:
    """What one step's forward passes give: the online weights and activations of the
    ``obs`` rows (for the backward pass), the online logits of ``obs``, the logits that choose
    the next action (online under double Q, else the target's) and the target logits."""

    weights: FoldedWeights
    activations: Activations
    logits: torch.Tensor
    chooser: torch.Tensor
    target_logits: torch.Tensor


class FusedLearner:
    """The fused passes and backward pass of a DQN's online and target ``QNetwork``s.

    Built once per agent; refuses (``ValueError`` naming the module) a network it does not
    cover. ``dtype`` is the precision of the matrix products (bfloat16 copies of the weights
    under ``precision="bf16"``); gradients are float32.
    """

    def __init__(
        self, q_net: QNetwork, target_net: QNetwork, *, double_q: bool, dtype: torch.dtype
    ) -> None:
        for net in (q_net, target_net):
            _require_supported(net)
        self.q_net, self.target_net = q_net, target_net
        self.double_q = double_q
        self.dtype = dtype
        self._folded: dict[tuple[QNetwork, torch.dtype],
                           tuple[tuple[int, ...], FoldedWeights]] = {}

    def folded(self, net: QNetwork, dtype: torch.dtype | None = None) -> FoldedWeights:
        """``net``'s folded weights in ``dtype`` (default: the learner's), cached until one of
        its parameters is written in place.

        Folding costs about 4% of an fp32 step and 9% of a bf16 one, and the target network
        changes only every ``target_update_interval`` steps, so the fold is kept. What tells
        a write is ``Tensor._version``, a private counter but the one autograd itself checks
        to detect in-place writes: every in-place op bumps it (target copies,
        ``load_state_dict``, edits by hand; ``tests/agents/test_dqn_fused.py`` fails if that
        stops). The fused Adam step does not bump it, hence ``optimizer_stepped``. The modules
        are checked on every call, so one swapped under a running agent raises.
        """
        _require_supported(net)
        versions = tuple(p._version for p in net.parameters())
        key = (net, self.dtype if dtype is None else dtype)
        cached = self._folded.get(key)
        if cached is None or cached[0] != versions:
            cached = (versions, FoldedWeights.of(net, key[1]))
            self._folded[key] = cached
        return cached[1]

    def optimizer_stepped(self) -> None:
        """Forget the online network's folded weights: the optimiser has just written them
        (a fused Adam step leaves the version counters as they were)."""
        for key in [key for key in self._folded if key[0] is self.q_net]:
            del self._folded[key]

    def passes(self, obs: torch.Tensor, next_obs: torch.Tensor) -> FusedPasses:
        """Both networks' logits on their current weights: the online network over ``obs``
        (and, under double Q, ``next_obs`` in the same pass), the target over ``next_obs``."""
        size = obs.shape[0]
        weights = self.folded(self.q_net)
        both = torch.cat([obs, next_obs]) if self.double_q else obs
        activations, logits = weights.forward(both.to(self.dtype))
        _, target_logits = self.folded(self.target_net).forward(next_obs.to(self.dtype))
        chooser = logits[size:] if self.double_q else target_logits
        return FusedPasses(weights, activations, logits[:size], chooser, target_logits)

    def backward(
        self, passes: FusedPasses, grad_out: torch.Tensor, action: torch.Tensor
    ) -> None:
        """Set each online parameter's ``.grad`` by back-propagating ``grad_out`` (B, K), the
        loss gradient of the taken actions' logits, through the ``obs`` rows of ``passes``."""
        size, dtype, weights, net = grad_out.shape[0], self.dtype, passes.weights, self.q_net
        acts = passes.activations.rows(size)
        grad_logits = grad_out.new_zeros(size, net.n_actions, grad_out.shape[1], dtype=dtype)
        grad_logits[torch.arange(size, device=grad_out.device), action] = grad_out.to(dtype)
        grad = grad_logits.view(size, -1)
        head_bias_grad = grad_out.new_zeros(net.n_actions, grad_out.shape[1])
        head_bias_grad.index_add_(0, action, grad_out)
        if weights.first is None:
            head_weight_grad = grad.t() @ acts.torso[-1]
            grad = grad @ weights.head_weight
        else:
            grad, head_weight_grad = self._streams_backward(weights, acts, grad,
                                                            grad_out.to(dtype))
        for i in reversed(range(len(weights.torso))):
            output = acts.torso[i + 1]
            if weights.activation == "relu":
                # ReLU's derivative is 1 where its output is positive, else 0: the output's
                # sign. (A boolean mask, with torch.where or a multiply, is 10-50× slower.)
                grad = grad * output.sign()
            else:
                grad = grad * (1.0 - output * output)
            layer = net.torso[2 * i]
            layer.weight.grad = (grad.t() @ acts.torso[i]).float()
            layer.bias.grad = grad.sum(dim=0, dtype=torch.float32)
            if i > 0:
                grad = grad @ weights.torso[i][0]
        for param, value in head_gradient(net, head_weight_grad, head_bias_grad.view(-1)):
            param.grad = value

    def _streams_backward(self, weights: FoldedWeights, acts: Activations,
                          grad_logits: torch.Tensor, grad_out: torch.Tensor
                          ) -> tuple[torch.Tensor, torch.Tensor]:
        """Back-propagate the logits' gradient through the stream hidden layers: set their and
        the value output's ``.grad``; return the gradient of the torso's output and that of
        the folded advantage weight."""
        net = self.q_net
        assert acts.first is not None and weights.first is not None  # stream hidden layers
        hidden = [net.advantage_hidden]
        tops = [grad_logits @ weights.head_weight]
        head_weight_grad = grad_logits.t() @ _last(acts, 0, weights)
        if weights.value is not None:
            hidden.append(cast(nn.Sequential, net.value_hidden))  # dueling: both are set
            value_input = _last(acts, 1, weights)
            value_out = cast(nn.Linear, net.value)
            value_out.weight.grad = (grad_out.t() @ value_input).float()
            value_out.bias.grad = grad_out.sum(dim=0, dtype=torch.float32)
            tops.append(grad_out @ weights.value[0])
        firsts = acts.first.split(weights.first_widths, dim=1)
        first_grads = []
        for s, grad in enumerate(tops):
            outputs = [firsts[s], *acts.streams[s]]
            for i in reversed(range(1, len(outputs))):
                grad = grad * outputs[i].sign()
                layer = hidden[s][2 * i]
                layer.weight.grad = (grad.t() @ outputs[i - 1]).float()
                layer.bias.grad = grad.sum(dim=0, dtype=torch.float32)
                grad = grad @ weights.streams[s][i - 1][0]
            first_grads.append(grad)
        grad = torch.cat(first_grads, dim=1) * acts.first.sign()
        weight_grad = (grad.t() @ acts.torso[-1]).float()
        bias_grad = grad.sum(dim=0, dtype=torch.float32)
        offset = 0
        for s, width in enumerate(weights.first_widths):
            layer = hidden[s][0]
            layer.weight.grad = weight_grad[offset:offset + width]
            layer.bias.grad = bias_grad[offset:offset + width]
            offset += width
        return grad @ weights.first[0], head_weight_grad


def _last(acts: Activations, stream: int, weights: FoldedWeights) -> torch.Tensor:
    """The last hidden layer's output of ``stream`` (the first layer's part if it has one)."""
    if acts.streams[stream]:
        return acts.streams[stream][-1]
    assert acts.first is not None  # the streams have hidden layers
    return acts.first.split(weights.first_widths, dim=1)[stream]
