"""DQN with the paper's Rainbow parts, each switchable: dueling head, double Q, distributional
(C51) values. With an XAER buffer this is XADQN; with ``PrioritizedReplayBuffer`` DQN-PER."""

from __future__ import annotations

from types import MappingProxyType
from typing import Any, cast

import numpy as np
import torch
from gymnasium import spaces
from torch import nn
from torch.nn import functional as F

from xaer.agents.base import Agent, hard_update, require
from xaer.agents.compiled_q import GreedyWeights, covers
from xaer.agents.dqn_fused import FusedLearner, unsupported
from xaer.agents.networks import ACTIVATIONS, QNetwork

DQN_DEFAULTS = MappingProxyType(
    {
        "hidden_sizes": (256, 256),
        "activation": "relu",
        "head_hidden": (),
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
        "learner": "auto",
        "compiled_acting": False,
    }
)
LEARNERS = ("auto", "fused", "autograd")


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
    The network: a torso of ``hidden_sizes`` with ``activation`` ("relu" or "tanh"), then
    ReLU layers of widths ``head_hidden`` in each head stream (none by default).

    ``learner`` picks how the gradient is computed: "autograd" (the modules' forward and
    ``loss.backward()``, any network), "fused" (``xaer.agents.dqn_fused``: the same gradient
    written out by hand, faster, for the networks it covers: a ReLU or tanh torso, ReLU
    stream layers; any other network is refused at construction), or "auto" (fused where it
    covers the network, else autograd); ``self.learner`` is the one in use. Acting and
    ``q_values`` run through the fused learner's float32 folded weights where it is in use,
    else through the network's forward; ``compiled_acting`` acts on a single observation
    through a compiled kernel instead (``xaer.agents.compiled_q``: several times faster for one
    env, equal to float32 rounding; off by default, on in the paper preset, whose one env
    acts every step). ``precision="bf16"`` runs the learner's matrix
    products in bfloat16 with float32 accumulation (fused: on bfloat16 copies of the
    weights; autograd: under ``torch.autocast``; about 1.4× more env steps/s on a CPU with
    AMX); the weights, gradients, Adam's state, the losses, the TD errors and ``act`` stay
    float32.
    """

    algo = "dqn"
    defaults = DQN_DEFAULTS

    # Alike ContinuousAgent's check in shape, for the other kind of space (Discrete from 0).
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
        require(config["activation"] in ACTIVATIONS, f"dqn activation must be one of "
                f"{', '.join(ACTIVATIONS)}, got {config['activation']!r}")
        require(config["learner"] in LEARNERS, f"dqn learner must be one of "
                f"{', '.join(LEARNERS)}, got {config['learner']!r}")
        for name in ("epsilon_start", "epsilon_end"):
            require(0.0 <= config[name] <= 1.0, f"dqn {name} must be in [0, 1]")

    def _build(self) -> None:
        c = self.config
        self.n_actions = int(cast(spaces.Discrete, self.action_space).n)
        atoms = c["num_atoms"] if c["distributional"] else 1
        shape = {"dueling": c["dueling"], "num_atoms": atoms, "activation": c["activation"],
                 "head_hidden": c["head_hidden"]}
        self.q_net = QNetwork(self.obs_dim, self.n_actions, c["hidden_sizes"], **shape)
        self.target_net = QNetwork(self.obs_dim, self.n_actions, c["hidden_sizes"], **shape)
        self.target_net.load_state_dict(self.q_net.state_dict())
        self.target_net.requires_grad_(False)
        self._target_period = 0
        self._compute_dtype = torch.bfloat16 if c["precision"] == "bf16" else torch.float32
        gap = unsupported(self.q_net)
        require(c["learner"] != "fused" or gap is None,
                "dqn learner 'fused' does not cover this network; use learner 'autograd' "
                f"or 'auto' ({gap})")
        self._fused: FusedLearner | None = None
        if c["learner"] != "autograd" and gap is None:
            self._fused = FusedLearner(self.q_net, self.target_net, double_q=c["double_q"],
                                       dtype=self._compute_dtype)
        self.learner = "autograd" if self._fused is None else "fused"
        self._greedy: tuple[list[int], GreedyWeights] | None = None
        self._act_params = list(self.q_net.parameters())

    def _optimizers_built(self) -> None:
        c = self.config
        self.support = torch.linspace(c["v_min"], c["v_max"], c["num_atoms"], device=self.device)
        self.optimizer = torch.optim.Adam(
            self.q_net.parameters(), lr=c["learning_rate"], fused=True
        )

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
        the learner's precision: a bfloat16 logit near 5 is only good to ±0.02, enough to flip
        the greedy choice between close action values. Under the fused learner through its
        cached float32 folded weights (the network's forward up to rounding, checked on the
        same modules; it keeps runs bit-identical across versions), else through ``forward``.
        """
        if self._fused is None:
            return self._expected(self.q_net(obs))
        return self._expected(self._fused.folded(self.q_net, torch.float32).forward(obs)[1])

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Expected Q values (N, n_actions) of the online network, for inspection and logging."""
        with torch.no_grad():
            return self._q_values(self._obs_tensor(obs)).cpu().numpy()

    def _greedy_weights(self) -> GreedyWeights | None:
        """The compiled batch-of-one kernel's weights (``xaer.agents.compiled_q``), under the
        fused learner on the CPU where the kernel covers the network, else None. Rebuilt after
        each gradient step and whenever a parameter is written in place (its ``_version``);
        a module swapped under the agent is caught at its next gradient step."""
        if not self.config["compiled_acting"] or self._fused is None or \
                self.device.type != "cpu":
            return None
        versions = [p._version for p in self._act_params]
        if self._greedy is None or self._greedy[0] != versions:
            folded = self._fused.folded(self.q_net, torch.float32)
            if not covers(folded):
                return None
            support = self.support if self.config["distributional"] else None
            self._greedy = (versions, GreedyWeights.of(folded, support))
        return self._greedy[1]

    def act(self, obs: np.ndarray, step: int, deterministic: bool = False) -> np.ndarray:
        """ε-greedy actions (N,) int64; ``deterministic`` is greedy and draws no random numbers.

        Greedy actions come from :meth:`_q_values`, or, with ``compiled_acting`` (the paper
        preset sets it), for a batch of one observation under the fused learner from the
        compiled kernel of ``xaer.agents.compiled_q`` (the same values to float32 rounding,
        several times faster; another rounding, so runs differ from the batched path's).
        Exploration draws the same random numbers every call (a coin and a random action per
        environment), whatever ε is, so a resumed run continues the same random sequence.
        """
        greedy_one = self._greedy_weights() if len(obs) == 1 else None
        if greedy_one is not None:
            return self._act_one(greedy_one, obs, step, deterministic)
        obs_t = self._obs_tensor(obs)
        n = obs_t.shape[0]
        if deterministic:
            explore, random_actions = np.zeros(n, dtype=bool), None
        else:
            explore = self.np_random.random(n) < self.epsilon(step)
            random_actions = self.np_random.integers(self.n_actions, size=n)
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        if random_actions is not None and explore.all():
            return random_actions
        with torch.no_grad():
            greedy = self._q_values(obs_t).argmax(dim=1).cpu().numpy()
        if random_actions is None:
            return greedy
        return np.where(explore, random_actions, greedy)

    def _act_one(self, kernel: GreedyWeights, obs: np.ndarray, step: int,
                 deterministic: bool) -> np.ndarray:
        """``act`` on one observation through the compiled kernel: the same random draws."""
        array = np.asarray(obs)
        if array.shape[1:] != self.obs_shape:
            self._obs_tensor(obs)  # raises the shape error act gives
        if not deterministic:
            explore = self.np_random.random(1)[0] < self.epsilon(step)
            random_action = self.np_random.integers(self.n_actions, size=1)
            if explore:
                return random_action
        return np.array([kernel.greedy(array)], dtype=np.int64)

    def _batch_tensors(self, batch: Any) -> tuple[torch.Tensor, ...]:
        """obs, action (int64), reward, next_obs, discount γ·(1 − terminated), weights."""
        obs, action, reward, next_obs, not_done, weights = self._common_tensors(batch)
        size = obs.shape[0]
        action = np.asarray(action)
        if action.shape != (size,) or not np.issubdtype(action.dtype, np.integer):
            raise ValueError(f"batch action must be integers of shape ({size},), got "
                             f"{action.dtype} {action.shape}")
        if size and (action.min() < 0 or action.max() >= self.n_actions):
            raise ValueError(f"batch action outside Discrete({self.n_actions})")
        action_t = torch.from_numpy(action).to(self.device, torch.int64)
        return obs, action_t, reward, next_obs, self.config["gamma"] * not_done, weights

    def learn(self, batch: Any, step: int) -> np.ndarray:
        """One gradient step; returns |TD error| (or the cross-entropy if distributional).

        The gradient of the importance-weighted loss comes from ``_autograd_step`` or, as
        ``self.learner`` says, ``_fused_step`` (the same loss, its gradient written out); then
        the gradient norm is clipped, Adam steps, and the target network is copied when the
        global ``step`` crosses a multiple of ``target_update_interval``.
        """
        c = self.config
        tensors = self._batch_tensors(batch)
        if self._fused is None:
            loss, td_error, q_taken = self._autograd_step(*tensors)
        else:
            with torch.no_grad():
                loss, td_error, q_taken = self._fused_step(*tensors)
        if c["max_grad_norm"] > 0:
            nn.utils.clip_grad_norm_(self.q_net.parameters(), c["max_grad_norm"], foreach=True)
        self.optimizer.step()
        if self._fused is not None:
            self._fused.optimizer_stepped()
        self._greedy = None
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

    def td_errors(self, batch: Any) -> np.ndarray:
        """What ``learn`` would return for ``batch`` now (|TD error|, or the cross-entropy if
        distributional), through the same passes of the same learner, without a gradient or
        an optimiser step; DQN draws no random numbers here."""
        obs, action, reward, next_obs, discount, _ = self._batch_tensors(batch)
        rows = torch.arange(obs.shape[0], device=obs.device)
        with torch.no_grad():
            if self._fused is None:
                target = self._target(next_obs, reward, discount)
                with self._autocast():
                    out = self.q_net(obs)[rows, action].float()
            else:
                passes = self._fused.passes(obs, next_obs)
                target = self._bootstrap(passes.chooser, passes.target_logits, reward, discount)
                out = passes.logits[rows, action].float()
            return self._td_errors(self._losses(out, target)[1])

    # ---- the loss, shared by both learners --------------------------------------------------
    def _bootstrap(
        self,
        chooser: torch.Tensor,
        target_logits: torch.Tensor,
        reward: torch.Tensor,
        discount: torch.Tensor,
    ) -> torch.Tensor:
        """The regression target from the next observations' logits: ``chooser``'s (the online
        network's under double Q, else the target network's) greedy action a*, valued by the
        target network. The projected distribution of ``r + γZ(s′, a*)`` (B, K) if
        distributional, else ``r + γQ(s′, a*)`` (B,)."""
        rows = torch.arange(chooser.shape[0], device=chooser.device)
        next_action = self._expected(chooser.float()).argmax(dim=1)
        target_out = target_logits[rows, next_action].float()
        if self.config["distributional"]:
            return project_distribution(
                torch.softmax(target_out, dim=-1), reward, discount, self.support
            )
        return reward + discount * target_out.squeeze(-1)

    def _losses(
        self, out: torch.Tensor, target: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-sample loss and TD error of the taken actions' logits ``out`` (B, K): both the
        cross-entropy to the target distribution, or the Huber loss and |Q − target|."""
        if self.config["distributional"]:
            cross_entropy = -(target * F.log_softmax(out, dim=-1)).sum(dim=-1)
            return cross_entropy, cross_entropy
        td = out.squeeze(-1) - target
        return F.smooth_l1_loss(td, torch.zeros_like(td), reduction="none"), td.abs()

    def _taken_losses(self, logits: torch.Tensor, action: torch.Tensor, target: torch.Tensor,
                      weights: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The taken actions' logits (float32), the importance-weighted mean loss and the
        per-sample TD errors, as both learners compute them."""
        out = logits[torch.arange(logits.shape[0], device=logits.device), action].float()
        per_sample, td_error = self._losses(out, target)
        return out, (weights * per_sample).mean(), td_error

    # ---- the autograd learner: any network --------------------------------------------------
    def _target(
        self, next_obs: torch.Tensor, reward: torch.Tensor, discount: torch.Tensor
    ) -> torch.Tensor:
        """The bootstrap target through the networks' forward (call under ``no_grad``)."""
        with self._autocast():
            target_logits = self.target_net(next_obs)
            chooser = self.q_net(next_obs) if self.config["double_q"] else target_logits
        return self._bootstrap(chooser, target_logits, reward, discount)

    def _autograd_step(
        self,
        obs: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        next_obs: torch.Tensor,
        discount: torch.Tensor,
        weights: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Set the online network's ``.grad`` by ``loss.backward()``; return the loss, the
        per-sample TD errors and the taken actions' expected values."""
        with torch.no_grad():
            target = self._target(next_obs, reward, discount)
        with self._autocast():
            logits = self.q_net(obs)
        out, loss, td_error = self._taken_losses(logits, action, target, weights)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        return loss.detach(), td_error.detach(), self._expected(out.detach())

    # _autograd_step's signature on purpose: train calls one or the other, as self.learner says.
    # ---- the fused learner: the same loss, its gradient written out (dqn_fused) -------------
    def _fused_step(
        self,
        obs: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        next_obs: torch.Tensor,
        discount: torch.Tensor,
        weights: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """What ``_autograd_step`` does, with the passes and the backward pass of
        ``self._fused``; the loss gradient of the taken actions' logits is written out."""
        size = obs.shape[0]
        fused = self._fused
        assert fused is not None, "_fused_step runs under the fused learner only"
        passes = fused.passes(obs, next_obs)
        target = self._bootstrap(passes.chooser, passes.target_logits, reward, discount)
        out, loss, td_error = self._taken_losses(passes.logits, action, target, weights)
        if self.config["distributional"]:
            probs = torch.softmax(out, dim=-1)
            q_taken = probs @ self.support
            # d/d logits of −Σ t·log softmax(logits) = softmax·Σt − t
            grad_out = probs * target.sum(dim=-1, keepdim=True) - target
            grad_out *= (weights / size)[:, None]
        else:
            q_taken = out.squeeze(-1)
            # d/dq of the Huber loss of q − target = (q − target) clipped to [−1, 1]
            grad_out = ((q_taken - target).clamp(-1.0, 1.0) * weights / size)[:, None]
        fused.backward(passes, grad_out, action)
        return loss, td_error, q_taken
