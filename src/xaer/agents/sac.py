"""Soft actor-critic with a learned entropy coefficient. With an XAER buffer this is XASAC;
with ``PrioritizedReplayBuffer`` SAC-PER."""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Any

import numpy as np
import torch
from torch import nn

from xaer.agents.base import ContinuousAgent, frozen, require, soft_update
from xaer.agents.networks import GaussianActor

SAC_DEFAULTS = MappingProxyType(
    {
        "hidden_sizes": (256, 256),
        "gamma": 0.999,
        "actor_learning_rate": 3e-4,
        "critic_learning_rate": 3e-4,
        "alpha_learning_rate": 3e-4,
        "tau": 1e-4,
        "initial_alpha": 1.0,
        "target_entropy": "auto",
        "random_steps": 0,
        "batch_size": 256,
        "precision": "fp32",
    }
)


class SACAgent(ContinuousAgent):
    """SAC on a 1-d ``Box`` action space.

    A tanh-squashed Gaussian actor and twin critics, MLPs of ``hidden_sizes``. The entropy
    coefficient α starts at ``initial_alpha`` and is learned so that the policy's entropy tracks
    ``target_entropy`` ("auto" = −dim(A), or a number). Critics regress on
    ``r + γ·(1 − terminated)·(min(Q1', Q2')(s', a') − α·log π(a'|s'))`` with a' ~ π(s'),
    weighted by the importance weights; the targets follow by Polyak averaging with ``tau``
    after every gradient step. Actions are uniform random for the first ``random_steps`` steps
    (0 by default), then sampled from the policy. The |TD error| returned is the mean over the
    two critics. ``precision="bf16"`` runs the learner's matrix products in bfloat16 with
    float32 accumulation (``torch.autocast``); weights, gradients, Adam's state, losses, TD
    errors and ``act`` stay float32.
    """

    algo = "sac"
    loss_metric = "critic_loss"
    defaults = SAC_DEFAULTS
    actor: GaussianActor

    def _check_config(self, config: dict[str, Any]) -> None:
        super()._check_config(config)
        require(0.0 < config["tau"] <= 1.0, "sac tau must be in (0, 1]")
        require(config["initial_alpha"] > 0.0, "sac initial_alpha must be > 0")
        require(config["random_steps"] >= 0, "sac random_steps must be >= 0")
        entropy = config["target_entropy"]
        if entropy != "auto":
            if isinstance(entropy, bool) or not isinstance(entropy, int | float):
                raise TypeError(f"sac target_entropy must be 'auto' or a number, got {entropy!r}")
            require(math.isfinite(entropy), "sac target_entropy must be finite")
            config["target_entropy"] = float(entropy)

    def _build(self) -> None:
        hidden = self.config["hidden_sizes"]
        self.actor = GaussianActor(self.obs_dim, self.act_dim, hidden)
        self._build_critics(hidden)
        self.entropy = _LogAlpha(self.config["initial_alpha"])
        entropy = self.config["target_entropy"]
        self.target_entropy = -float(self.act_dim) if entropy == "auto" else float(entropy)

    def _optimizers_built(self) -> None:
        super()._optimizers_built()
        self.alpha_optimizer = torch.optim.Adam(
            self.entropy.parameters(), lr=self.config["alpha_learning_rate"], fused=True
        )

    def _modules(self) -> dict[str, nn.Module]:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "critic_target": self.critic_target,
            "entropy": self.entropy,
        }

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {
            "actor": self.actor_optimizer,
            "critic": self.critic_optimizer,
            "alpha": self.alpha_optimizer,
        }

    @property
    def alpha(self) -> float:
        """The current entropy coefficient α."""
        return float(self.entropy.log_alpha.detach().exp())

    def act(self, obs: np.ndarray, step: int, deterministic: bool = False) -> np.ndarray:
        """Actions (N, act_dim) float32 within the bounds, sampled from the policy;
        ``deterministic`` gives tanh(mean) and draws no random numbers."""
        obs_t = self._obs_tensor(obs)
        n = obs_t.shape[0]
        if not deterministic and step < self.config["random_steps"]:
            return self._to_env_action(self._random_unit_actions(n))
        with torch.inference_mode():
            if deterministic:
                unit = self.actor.deterministic(obs_t)
            else:
                unit = self.actor.sample(obs_t, self.torch_generator)[0]
        return self._to_env_action(unit.cpu().numpy())

    def _target(
        self,
        reward: torch.Tensor,
        next_obs: torch.Tensor,
        not_done: torch.Tensor,
        alpha: torch.Tensor,
        generator: torch.Generator,
    ) -> torch.Tensor:
        """The critics' soft regression target (B,), with a′ ~ π(s′) drawn from ``generator``."""
        with torch.no_grad(), self._autocast():
            next_action, next_log_prob = self.actor.sample(next_obs, generator)
            next_q = self.critic_target(next_obs, next_action).min(dim=0).values
            return reward + self.config["gamma"] * not_done * (next_q - alpha * next_log_prob)

    def td_errors(self, batch: Any) -> np.ndarray:
        """|Q − target| averaged over the two critics, as ``learn`` returns it. a′ is drawn
        from a copy of the agent's generator, after skipping the draws ``learn`` makes first
        (the new actions for ``obs``), so called just before ``learn`` on the same batch it
        gives exactly ``learn``'s values, and the agent's stream is untouched (every call until
        the next ``learn`` reuses the same draws)."""
        obs, action, reward, next_obs, not_done, _ = self._common_tensors(batch)
        action_t = self._unit_action_tensor(action, obs.shape[0])
        generator = self._generator_copy()
        torch.randn((obs.shape[0], self.act_dim), generator=generator, device=self.device)
        alpha = self.entropy.log_alpha.detach().exp()
        target = self._target(reward, next_obs, not_done, alpha, generator)
        return self._critic_td_errors(obs, action_t, target)

    def learn(self, batch: Any, step: int) -> np.ndarray:
        """One gradient step of α, the critics and the actor, then the soft target update."""
        c = self.config
        obs, action, reward, next_obs, not_done, weights = self._common_tensors(batch)
        action_t = self._unit_action_tensor(action, obs.shape[0])

        # α first, from the current policy's log-probabilities (as Stable-Baselines3 does); the
        # critic and actor losses below use the value of α from before this step.
        with self._autocast():
            new_action, log_prob = self.actor.sample(obs, self.torch_generator)
        log_alpha = self.entropy.log_alpha
        alpha = log_alpha.detach().exp()
        alpha_loss = -(log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        self.alpha_optimizer.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_optimizer.step()

        target = self._target(reward, next_obs, not_done, alpha, self.torch_generator)
        q, errors, critic_loss = self._critic_step(obs, action_t, target, weights, half=True)

        with frozen(self.critic):
            with self._autocast():
                q_new = self.critic(obs, new_action).min(dim=0).values
            actor_loss = (alpha * log_prob - q_new).mean()
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
        self.actor_optimizer.step()

        soft_update(self.critic_target, self.critic, c["tau"])
        self.gradient_steps += 1
        self.metrics = {
            "critic_loss": critic_loss.item(),
            "actor_loss": actor_loss.item(),
            "alpha_loss": alpha_loss.item(),
            "alpha": float(alpha),
            "entropy": float(-log_prob.detach().mean()),
            "q_mean": float(q.detach().mean()),
        }
        return self._td_errors(errors.detach().abs().mean(dim=0))


class _LogAlpha(nn.Module):
    """The learned log entropy coefficient, a module so it checkpoints like the networks."""

    def __init__(self, initial_alpha: float) -> None:
        super().__init__()
        self.log_alpha = nn.Parameter(torch.tensor(math.log(initial_alpha)))
