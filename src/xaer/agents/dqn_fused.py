"""The fused DQN learner: a faster way to compute the gradient that ``DQNAgent``'s autograd
learner computes, on the networks it covers.

It takes the weights of the network's own modules, by name, each step, and needs two facts
about the network that it checks on those modules (``unsupported``): the torso is
``Linear, ReLU, …, Linear, ReLU``, and each stream is one ``Linear`` layer. Then

- the dueling combination ``V + A − mean_a A`` is linear in the last hidden layer, so it is
  one linear head with folded weights (``fold_head``): one matrix product instead of two plus
  a reduction and a broadcast;
- the online network evaluates ``obs`` and ``next_obs`` (double Q) in one batched pass, and
  only the ``obs`` half is back-propagated;
- the backward pass is written out (``FusedLearner.backward``): the loss gradient of the
  taken actions' logits, through the folded head, ReLU's derivative and the torso's layers,
  then the fold's chain rule back onto the advantage and value parameters.

Tests pin it to the autograd learner (losses, TD errors, gradients and parameters after
several steps) on every network both accept. A network it does not cover (a tanh torso,
hidden layers in the streams, a ``QNetwork`` subclass) is refused, never computed as another
one: ``learner="auto"`` then uses autograd and ``learner="fused"`` raises.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from xaer.agents.networks import QNetwork


def unsupported(net: nn.Module) -> str | None:
    """Why the fused learner does not cover ``net``, or None if it does: read off the modules
    (their types and shapes), not off the options the network was built with."""
    if type(net) is not QNetwork:
        return f"the network is a {type(net).__name__}, not a QNetwork"
    layers = list(net.torso)
    if not layers or len(layers) % 2:
        return f"the torso has {len(layers)} modules, not pairs of Linear and ReLU"
    width = layers[0].in_features if isinstance(layers[0], nn.Linear) else None
    for i in range(0, len(layers), 2):
        linear, activation = layers[i], layers[i + 1]
        if type(linear) is not nn.Linear or linear.bias is None:
            return f"torso.{i} is {linear!r}, not a Linear layer with a bias"
        if type(activation) is not nn.ReLU:
            return f"torso.{i + 1} is {type(activation).__name__}, not ReLU"
        if linear.in_features != width:
            return f"torso.{i} takes {linear.in_features} features, the layer before gives {width}"
        width = linear.out_features
    streams = [("advantage", net.n_actions * net.num_atoms)]
    if net.value is not None or net.value_hidden is not None:
        streams.append(("value", net.num_atoms))
    for name, out_features in streams:
        hidden, output = getattr(net, f"{name}_hidden"), getattr(net, name)
        if not isinstance(hidden, nn.Sequential):
            return f"{name}_hidden is {type(hidden).__name__}, not an empty Sequential"
        if len(hidden) > 0:
            return f"the {name} stream has hidden layers ({name}_hidden holds {len(hidden)})"
        if type(output) is not nn.Linear or output.bias is None:
            return f"{name} is {output!r}, not a Linear layer with a bias"
        if (output.in_features, output.out_features) != (width, out_features):
            return (f"{name} maps {output.in_features} → {output.out_features} features, "
                    f"not {width} → {out_features}")
    return None


def _require_supported(net: nn.Module) -> None:
    reason = unsupported(net)
    if reason is not None:
        raise ValueError(f"the fused DQN learner does not cover this network: {reason}")


def _fold(advantage: torch.Tensor, value: torch.Tensor, n_actions: int) -> torch.Tensor:
    """``A_a + V − mean_b A_b`` for one head parameter: ``advantage`` (n_actions·K, …) and
    ``value`` (K, …)."""
    per_action = advantage.view(n_actions, *value.shape)
    return (per_action + (value - per_action.mean(dim=0)).unsqueeze(0)).view(advantage.shape)


def fold_head(net: QNetwork) -> tuple[torch.Tensor, torch.Tensor]:
    """Weight (n_actions·num_atoms, width) and bias of the logits as one linear map of the
    last hidden layer: ``A_a + V − mean_b A_b`` folded into the weights (dueling), else A's
    own parameters. Differentiable in the parameters."""
    _require_supported(net)
    weight, bias = net.advantage.weight, net.advantage.bias
    if net.value is None:
        return weight, bias
    return (_fold(weight, net.value.weight, net.n_actions),
            _fold(bias, net.value.bias, net.n_actions))


def head_gradient(
    net: QNetwork, weight_grad: torch.Tensor, bias_grad: torch.Tensor
) -> list[tuple[nn.Parameter, torch.Tensor]]:
    """Each head parameter of ``net`` with its gradient (float32), from the gradients of
    ``fold_head``'s weight and bias: the fold's chain rule (the value's gradient is the sum
    over actions, the advantage's the deviation from their mean)."""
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
        pairs.append((getattr(net.value, name), total))
    return pairs


@dataclass(frozen=True)
class FoldedWeights:
    """A covered ``QNetwork``'s weights as the fused passes use them, detached, in one dtype:
    each torso ``Linear``'s weight and bias, and the folded head (``fold_head``)."""

    torso: tuple[tuple[torch.Tensor, torch.Tensor], ...]
    head_weight: torch.Tensor
    head_bias: torch.Tensor
    n_actions: int
    num_atoms: int

    @classmethod
    def of(cls, net: QNetwork, dtype: torch.dtype = torch.float32) -> FoldedWeights:
        """Read ``net``'s weights now (a network the fused learner does not cover raises)."""
        with torch.no_grad():
            head_weight, head_bias = fold_head(net)
            torso = tuple((layer.weight.detach().to(dtype), layer.bias.detach().to(dtype))
                          for layer in net.torso[::2])
            return cls(torso, head_weight.detach().to(dtype), head_bias.detach().to(dtype),
                       net.n_actions, net.num_atoms)

    def forward(self, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """The torso's activations ``[x, h1, …]`` (kept for the backward pass) and the logits
        (N, n_actions, num_atoms): the network's forward on these weights, outside autograd."""
        activations = [x]
        for weight, bias in self.torso:
            activations.append(torch.addmm(bias, activations[-1], weight.t()).relu_())
        logits = torch.addmm(self.head_bias, activations[-1], self.head_weight.t())
        return activations, logits.view(len(x), self.n_actions, self.num_atoms)


@dataclass(frozen=True)
class FusedPasses:
    """What one step's forward passes give: the online weights and activations of the
    ``obs`` rows (for the backward pass), the online logits of ``obs``, the logits that choose
    the next action (online under double Q, else the target's) and the target logits."""

    weights: FoldedWeights
    activations: list[torch.Tensor]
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
        size, dtype, weights = grad_out.shape[0], self.dtype, passes.weights
        activations = [a[:size] for a in passes.activations]
        grad_logits = grad_out.new_zeros(size, self.q_net.n_actions, grad_out.shape[1],
                                         dtype=dtype)
        grad_logits[torch.arange(size, device=grad_out.device), action] = grad_out.to(dtype)
        grad = grad_logits.view(size, -1)
        head_bias_grad = grad_out.new_zeros(self.q_net.n_actions, grad_out.shape[1])
        head_bias_grad.index_add_(0, action, grad_out)
        head_weight_grad = grad.t() @ activations[-1]
        grad = grad @ weights.head_weight
        for i in reversed(range(len(weights.torso))):
            # ReLU's derivative is 1 where its output is positive, else 0: the output's sign.
            # (A boolean mask, with torch.where or a multiply, is 10-50× slower on CPU.)
            grad = grad * activations[i + 1].sign()
            layer = self.q_net.torso[2 * i]
            layer.weight.grad = (grad.t() @ activations[i]).float()
            layer.bias.grad = grad.sum(dim=0, dtype=torch.float32)
            if i > 0:
                grad = grad @ weights.torso[i][0]
        for param, value in head_gradient(self.q_net, head_weight_grad, head_bias_grad.view(-1)):
            param.grad = value
