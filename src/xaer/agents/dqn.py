"""DQN with the paper's Rainbow parts, each switchable: dueling head, double Q, distributional
(C51) values. With an XAER buffer this is XADQN; with ``PrioritizedReplayBuffer`` DQN-PER."""

from __future__ import annotations

from types import MappingProxyType
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from torch import nn
from torch.nn import functional as F

from xaer.agents.base import PRECISIONS, Agent, hard_update, require
from xaer.agents.networks import QNetwork

DQN_DEFAULTS = MappingProxyType(
    {
        "hidden_sizes": (256, 256),
        "dueling": True,
        "double_q": True,
        "distributional": True,
        "num_atoms": 21,
        "v_min": -1.0,
        "v_max": 32.0,
        "gamma": 0.99,
        "learning_rate": 5e-4,
        "max_grad_norm": 40.0,
        "target_update_interval": 500,
        "epsilon_start": 1.0,
        "epsilon_end": 0.02,
        "epsilon_decay_steps": 10_000,
        "batch_size": 256,
        "precision": "fp32",
    }
)


def project_distribution(
    next_probs: torch.Tensor,
    reward: torch.Tensor,
    discount: torch.Tensor,
    support: torch.Tensor,
) -> torch.Tensor:
    """Project the distribution of ``reward + discount · Z`` back onto the fixed ``support``.

    ``next_probs`` (B, K) are the probabilities of Z on ``support`` (K,), evenly spaced;
    ``reward`` and ``discount`` are (B,). Each shifted atom is clipped into the support range and
    its mass split between the two nearest atoms in proportion to closeness (C51's projection):
    atom i receives ``Σ_j p_j · max(0, 1 − |b_j − i|)`` with b_j the shifted atom j in units of
    the atom spacing. A shifted atom that lands exactly on an atom gives it all its mass.
    """
    v_min, v_max = support[0], support[-1]
    k = support.numel()
    delta = (v_max - v_min) / (k - 1)
    shifted = (reward[:, None] + discount[:, None] * support[None, :]).clamp(v_min, v_max)
    position = (shifted - v_min) / delta  # (B, K) fractional atom index of each shifted atom
    # Only the two atoms around b_j have a positive share: scatter them, O(B·K) not O(B·K²).
    lower = position.floor().clamp_(max=k - 2)
    lower_share = (1.0 - (position - lower).abs()).clamp_(min=0.0)
    upper_share = (1.0 - (position - (lower + 1.0)).abs()).clamp_(min=0.0)
    rows = torch.arange(next_probs.shape[0], device=next_probs.device)
    index = (rows[:, None] * k + lower.long()).flatten()
    out = torch.zeros(next_probs.numel(), device=next_probs.device, dtype=next_probs.dtype)
    out.index_add_(0, index, (next_probs * lower_share).flatten())
    out.index_add_(0, index + 1, (next_probs * upper_share).flatten())
    return out.view_as(next_probs)


class DQNAgent(Agent):
    """Deep Q-learning on a ``Discrete`` action space.

    Options (see ``DQN_DEFAULTS``): ``dueling``, ``double_q`` (online network picks the next
    action, target network values it), ``distributional`` (``num_atoms`` atoms on
    [``v_min``, ``v_max``], per-sample cross-entropy loss; otherwise a Huber loss on Q), a hard
    target copy every ``target_update_interval`` environment steps, ε-greedy exploration from
    ``epsilon_start`` to ``epsilon_end`` linearly over ``epsilon_decay_steps`` steps, and
    gradient-norm clipping at ``max_grad_norm`` (0 disables it; 40 is RLlib's DQN default).
    ``precision="bf16"`` runs the learner's matrix products on bfloat16 copies of the weights,
    with float32 accumulation (about 1.4× more env steps/s on a CPU with AMX); the weights,
    gradients, Adam's state, the losses, the TD errors and ``act`` stay float32.
    """

    algo = "dqn"
    defaults = DQN_DEFAULTS

    def _check_action_space(self, action_space: spaces.Space) -> None:
        if not isinstance(action_space, spaces.Discrete):
            raise TypeError(
                f"dqn needs a Discrete action space, got {action_space}; use td3 or sac for Box"
            )
        if int(action_space.start) != 0:
            raise ValueError(f"dqn needs a Discrete space starting at 0, got {action_space}")

    def _check_config(self, config: dict[str, Any]) -> None:
        super()._check_config(config)
        require(config["num_atoms"] >= 2, "dqn num_atoms must be >= 2")
        require(config["v_min"] < config["v_max"], "dqn v_min must be < v_max")
        require(config["target_update_interval"] >= 1, "dqn target_update_interval must be >= 1")
        require(config["epsilon_decay_steps"] >= 0, "dqn epsilon_decay_steps must be >= 0")
        require(config["max_grad_norm"] >= 0, "dqn max_grad_norm must be >= 0")
        require(config["precision"] in PRECISIONS, f"dqn precision must be one of "
                f"{', '.join(PRECISIONS)}, got {config['precision']!r}")
        for name in ("epsilon_start", "epsilon_end"):
            require(0.0 <= config[name] <= 1.0, f"dqn {name} must be in [0, 1]")

    def _build(self) -> None:
        c = self.config
        self.n_actions = int(self.action_space.n)
        atoms = c["num_atoms"] if c["distributional"] else 1
        self.q_net = QNetwork(
            self.obs_dim, self.n_actions, c["hidden_sizes"], dueling=c["dueling"], num_atoms=atoms
        )
        self.target_net = QNetwork(
            self.obs_dim, self.n_actions, c["hidden_sizes"], dueling=c["dueling"], num_atoms=atoms
        )
        self.target_net.load_state_dict(self.q_net.state_dict())
        self.target_net.requires_grad_(False)
        self._target_period = 0
        self._compute_dtype = torch.bfloat16 if c["precision"] == "bf16" else torch.float32

    def _optimizers_built(self) -> None:
        c = self.config
        self.support = torch.linspace(c["v_min"], c["v_max"], c["num_atoms"], device=self.device)
        self.optimizer = torch.optim.Adam(
            self.q_net.parameters(), lr=c["learning_rate"], fused=True
        )
        self._compute: dict[tuple[QNetwork, torch.dtype],
                            tuple[tuple[int, ...], list[torch.Tensor]]] = {}

    def _modules(self) -> dict[str, nn.Module]:
        return {"q_net": self.q_net, "target_net": self.target_net}

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"optimizer": self.optimizer}

    def _counters(self) -> dict[str, int]:
        return {**super()._counters(), "target_period": self._target_period}

    def _set_counters(self, counters: Any) -> None:
        super()._set_counters(counters)
        self._target_period = int(counters["target_period"])

    def epsilon(self, step: int) -> float:
        """Exploration rate at environment step ``step`` (linear decay, then constant)."""
        c = self.config
        if c["epsilon_decay_steps"] == 0:
            return c["epsilon_end"]
        fraction = min(1.0, max(0, step) / c["epsilon_decay_steps"])
        return c["epsilon_start"] + fraction * (c["epsilon_end"] - c["epsilon_start"])

    def _expected(self, out: torch.Tensor) -> torch.Tensor:
        """Expected action values (B, n_actions) from the network's output (B, n_actions, K)."""
        if not self.config["distributional"]:
            return out.squeeze(-1)
        return torch.softmax(out, dim=-1) @ self.support

    def _q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Expected action values (B, n_actions) of the online network, in float32 whatever
        the learner's precision: a bfloat16 logit near 5 is only good to ±0.02, enough to
        flip the greedy choice between close action values."""
        weights = self._compute_weights(self.q_net, torch.float32)
        return self._expected(self.q_net.streams(obs, weights)[1])

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Expected Q values (N, n_actions) of the online network, for inspection and logging."""
        with torch.no_grad():
            return self._q_values(self._obs_tensor(obs)).cpu().numpy()

    def act(self, obs: np.ndarray, step: int, deterministic: bool = False) -> np.ndarray:
        """ε-greedy actions (N,) int64; ``deterministic`` is greedy and draws no random numbers.

        Exploration draws the same random numbers every call (a coin and a random action per
        environment), whatever ε is, so a resumed run continues the same random sequence.
        """
        obs_t = self._obs_tensor(obs)
        n = obs_t.shape[0]
        if deterministic:
            explore, random_actions = np.zeros(n, dtype=bool), None
        else:
            explore = self.np_random.random(n) < self.epsilon(step)
            random_actions = self.np_random.integers(self.n_actions, size=n)
        if explore.all():
            return random_actions
        with torch.no_grad():
            greedy = self._q_values(obs_t).argmax(dim=1).cpu().numpy()
        if random_actions is None:
            return greedy
        return np.where(explore, random_actions, greedy)

    def learn(self, batch: Any, step: int) -> np.ndarray:
        """One gradient step; returns |TD error| (or the cross-entropy if distributional).

        The passes and the gradient are written out by hand (``_gradient_step``) rather than
        taken through autograd: the online network sees ``obs`` and ``next_obs`` in one batched
        pass, and only the ``obs`` half is back-propagated. Tests pin it to autograd.
        """
        c = self.config
        obs, action, reward, next_obs, not_done, weights = self._common_tensors(batch)
        size = obs.shape[0]
        action = np.asarray(action)
        if action.shape != (size,) or not np.issubdtype(action.dtype, np.integer):
            raise ValueError(f"batch action must be integers of shape ({size},), got "
                             f"{action.dtype} {action.shape}")
        if size and (action.min() < 0 or action.max() >= self.n_actions):
            raise ValueError(f"batch action outside Discrete({self.n_actions})")
        action_t = torch.from_numpy(action).to(self.device, torch.int64)

        with torch.no_grad():
            loss, td_error, q_taken = self._gradient_step(
                obs, action_t, reward, next_obs, c["gamma"] * not_done, weights
            )
        if c["max_grad_norm"] > 0:
            nn.utils.clip_grad_norm_(self.q_net.parameters(), c["max_grad_norm"], foreach=True)
        self.optimizer.step()
        for key in [key for key in self._compute if key[0] is self.q_net]:
            del self._compute[key]
        self.gradient_steps += 1

        period = int(step) // c["target_update_interval"]
        if period > self._target_period:
            hard_update(self.target_net, self.q_net)
            self._target_period = period

        self.metrics = {
            "loss": loss.item(),
            "q_mean": q_taken.mean().item(),
            "td_error_mean": td_error.mean().item(),
            "epsilon": self.epsilon(step),
        }
        return self._td_errors(td_error)

    # ---- the learner's passes ---------------------------------------------------------------
    def _compute_weights(
        self, net: QNetwork, dtype: torch.dtype | None = None
    ) -> list[torch.Tensor]:
        """``net``'s weights with the head folded, in ``dtype`` (default the learner's
        precision), cached until a parameter changes: in-place writes (target copies,
        ``load_state_dict``, edits by hand) bump the version counters; the fused Adam step
        does not, so ``learn`` drops the online network's entries itself."""
        key = (net, dtype or self._compute_dtype)
        versions = tuple(p._version for p in net.parameters())
        cached = self._compute.get(key)
        if cached is None or cached[0] != versions:
            cached = (versions, net.compute_weights(key[1]))
            self._compute[key] = cached
        return cached[1]

    def _gradient_step(
        self,
        obs: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        next_obs: torch.Tensor,
        discount: torch.Tensor,
        weights: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Set the online network's ``.grad`` to the gradient of the weighted loss; return the
        loss, the per-sample TD errors and the chosen actions' expected values."""
        c = self.config
        size, dtype = obs.shape[0], self._compute_dtype
        rows = torch.arange(size, device=obs.device)
        online = self._compute_weights(self.q_net)
        both = torch.cat([obs, next_obs]) if c["double_q"] else obs
        activations, logits = self.q_net.streams(both.to(dtype), online)
        _, target_logits = self.target_net.streams(
            next_obs.to(dtype), self._compute_weights(self.target_net)
        )
        # Double Q: the online network picks the next action, the target network values it.
        chooser = logits[size:] if c["double_q"] else target_logits
        next_action = self._expected(chooser.float()).argmax(dim=1)
        target_out = target_logits[rows, next_action].float()

        out = logits[rows, action].float()  # (B, K): the first B rows are obs
        if c["distributional"]:
            target_dist = project_distribution(
                torch.softmax(target_out, dim=-1), reward, discount, self.support
            )
            log_probs = F.log_softmax(out, dim=-1)
            td_error = -(target_dist * log_probs).sum(dim=-1)
            loss = (weights * td_error).mean()
            probs = torch.softmax(out, dim=-1)
            q_taken = probs @ self.support
            # d/d logits of −Σ t·log softmax(logits) = softmax·Σt − t
            grad_out = probs * target_dist.sum(dim=-1, keepdim=True) - target_dist
            grad_out *= (weights / size)[:, None]
        else:
            q_taken = out.squeeze(-1)
            td = q_taken - (reward + discount * target_out.squeeze(-1))
            loss = (weights * F.smooth_l1_loss(td, torch.zeros_like(td), reduction="none")).mean()
            td_error = td.abs()
            grad_out = (td.clamp(-1.0, 1.0) * weights / size)[:, None]
        self._backward(online, activations, grad_out, action)
        return loss, td_error, q_taken

    def _backward(
        self,
        weights: list[torch.Tensor],
        activations: list[torch.Tensor],
        grad_out: torch.Tensor,
        action: torch.Tensor,
    ) -> None:
        """Back-propagate ``grad_out`` (B, K), the loss gradient of the taken actions' logits,
        through the first B rows of ``activations`` into the online parameters' ``.grad``."""
        size, dtype = grad_out.shape[0], self._compute_dtype
        grad_logits = grad_out.new_zeros(size, self.n_actions, grad_out.shape[1], dtype=dtype)
        grad_logits[torch.arange(size, device=grad_out.device), action] = grad_out.to(dtype)
        grad = grad_logits.view(size, -1)
        head_bias = grad_out.new_zeros(self.n_actions, grad_out.shape[1])
        head_bias.index_add_(0, action, grad_out)
        head = [grad.t() @ activations[-1][:size], head_bias.view(-1)]
        grad = grad @ weights[-2]
        torso: list[torch.Tensor] = []
        for i in reversed(range(len(activations) - 1)):
            grad = torch.ops.aten.threshold_backward(grad, activations[i + 1][:size], 0)
            torso[:0] = [grad.t() @ activations[i][:size], grad.sum(dim=0, dtype=torch.float32)]
            if i > 0:
                grad = grad @ weights[2 * i]
        head = self.q_net.head_gradient(*head)
        for param, value in zip(self.q_net.parameters(), torso + head, strict=True):
            param.grad = value.float()
