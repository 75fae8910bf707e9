"""TD3 (twin delayed deep deterministic policy gradient). With an XAER buffer this is XATD3;
with ``PrioritizedReplayBuffer`` TD3-PER."""

from __future__ import annotations

from types import MappingProxyType
from typing import Any

import numpy as np
import torch
from torch import nn

from xaer.agents.base import ContinuousAgent, frozen, require, soft_update
from xaer.agents.networks import DeterministicActor

# Alike SAC_DEFAULTS (and _modules alike SAC's) in shape: each algorithm's table lists all it
# runs with; equal values (gamma, tau, batch_size) are each algorithm's setting, free to differ.
TD3_DEFAULTS = MappingProxyType(
    {
        "hidden_sizes": (400, 300),
        "gamma": 0.999,
        "actor_learning_rate": 1e-3,
        "critic_learning_rate": 1e-3,
        "tau": 1e-4,
        "policy_delay": 2,
        "target_update": "every_step",
        "exploration_noise": 0.1,
        "target_noise": 0.2,
        "target_noise_clip": 0.5,
        "preactivation_penalty": 0.0,
        "random_steps": 10_000,
        "batch_size": 256,
        "precision": "fp32",
    }
)
# When the soft (τ) updates of the actor target and the critic targets run: after every
# gradient step (RLlib 1.2's TD3, the paper's code) or with the actor, every ``policy_delay``
# gradient steps (the TD3 paper's, Fujimoto et al. 2018).
TARGET_UPDATES = ("every_step", "delayed")
# Options whose default is not what TD3 did before the option existed: the value a config or
# agent state written then, which lacks the option, ran with.
TD3_EARLIER_DEFAULTS = MappingProxyType({"target_update": "delayed"})
#: How near a bound (in units of half the action range) an action counts as saturated.
SATURATION_MARGIN = 0.01


class TD3Agent(ContinuousAgent):
    """TD3 on a 1-d ``Box`` action space.

    The actor and the twin critics are MLPs of ``hidden_sizes``. Actions are uniform random for
    the first ``random_steps`` environment steps, then the actor's plus Gaussian noise of standard
    deviation ``exploration_noise`` (in units of half the action range), clipped to the bounds.
    Critics regress on ``r + γ·(1 − terminated)·min(Q1', Q2')(s', π'(s') + clipped noise)``,
    weighted by the importance weights; the actor is trained every ``policy_delay`` gradient
    steps. ``target_update`` says when the soft (τ) updates of the actor target and the critic
    targets run: ``"every_step"`` (the default) after every gradient step, as RLlib 1.2's TD3
    (the paper's code) does; ``"delayed"`` with the actor, every ``policy_delay`` gradient
    steps, as the original TD3 (Fujimoto et al. 2018) and xaer before the option existed (a
    run folder's config or an agent state saved without the option means ``"delayed"``:
    ``earlier_defaults``).
    ``preactivation_penalty`` adds that coefficient times the mean squared pre-tanh actor
    output to the actor's loss (0, the default, is RLlib 1.2's and the TD3 paper's actor):
    a deterministic tanh actor whose outputs reach the bounds gets no gradient back from
    there, and the penalty, whose gradient does not vanish, keeps it off them
    (docs/reproduction.md, "Why TD3 stops driving").
    The |TD error| returned is the mean over the two critics.
    ``precision="bf16"`` runs the learner's matrix products in bfloat16 with float32
    accumulation (``torch.autocast``); weights, gradients, Adam's state, losses, TD errors and
    ``act`` stay float32.
    """

    algo = "td3"
    loss_metric = "critic_loss"
    defaults = TD3_DEFAULTS
    earlier_defaults = TD3_EARLIER_DEFAULTS
    actor: DeterministicActor

    def _check_config(self, config: dict[str, Any]) -> None:
        super()._check_config(config)
        require(0.0 < config["tau"] <= 1.0, "td3 tau must be in (0, 1]")
        require(config["policy_delay"] >= 1, "td3 policy_delay must be >= 1")
        require(config["target_update"] in TARGET_UPDATES, "td3 target_update must be one of "
                f"{', '.join(TARGET_UPDATES)}, got {config['target_update']!r}")
        require(config["random_steps"] >= 0, "td3 random_steps must be >= 0")
        for name in ("exploration_noise", "target_noise", "target_noise_clip",
                     "preactivation_penalty"):
            require(config[name] >= 0.0, f"td3 {name} must be >= 0")

    def _build(self) -> None:
        hidden = self.config["hidden_sizes"]
        self.actor = DeterministicActor(self.obs_dim, self.act_dim, hidden)
        self._build_critics(hidden)
        self.actor_target = DeterministicActor(self.obs_dim, self.act_dim, hidden)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.actor_target.requires_grad_(False)

    def _modules(self) -> dict[str, nn.Module]:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "actor_target": self.actor_target,
            "critic_target": self.critic_target,
        }

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_optimizer, "critic": self.critic_optimizer}

    def act(self, obs: np.ndarray, step: int, deterministic: bool = False) -> np.ndarray:
        """Actions (N, act_dim) float32 within the bounds; ``deterministic`` gives the actor's
        own action and draws no random numbers."""
        obs_t = self._obs_tensor(obs)
        n = obs_t.shape[0]
        if not deterministic and step < self.config["random_steps"]:
            return self._to_env_action(self._random_unit_actions(n))
        with torch.inference_mode():
            unit = self.actor(obs_t).cpu().numpy()
        if not deterministic:
            noise = self.np_random.normal(0.0, self.config["exploration_noise"], unit.shape)
            unit = np.clip(unit + noise, -1.0, 1.0)
        return self._to_env_action(unit)

    def _target(
        self,
        reward: torch.Tensor,
        next_obs: torch.Tensor,
        not_done: torch.Tensor,
        generator: torch.Generator,
    ) -> torch.Tensor:
        """The critics' regression target (B,), its smoothing noise drawn from ``generator``."""
        c = self.config
        with torch.no_grad(), self._autocast():
            noise = torch.randn(
                (next_obs.shape[0], self.act_dim), generator=generator, device=self.device
            ).mul_(c["target_noise"]).clamp_(-c["target_noise_clip"], c["target_noise_clip"])
            next_action = (self.actor_target(next_obs) + noise).clamp_(-1.0, 1.0)
            next_q = self.critic_target(next_obs, next_action).min(dim=0).values
            return reward + c["gamma"] * not_done * next_q

    def _record_saturation(self, unit_action: torch.Tensor) -> None:
        """Per action dimension, the share of the batch's actor actions within
        ``SATURATION_MARGIN`` of a bound (``actor_saturated_<i>``): where tanh is saturated
        its gradient vanishes, so a saturated deterministic actor stays so, and exploration
        noise clipped at the bound barely moves it."""
        saturated = (unit_action.abs() >= 1.0 - SATURATION_MARGIN).float().mean(dim=0)
        for i, share in enumerate(saturated.tolist()):
            self.metrics[f"actor_saturated_{i}"] = share

    def td_errors(self, batch: Any) -> np.ndarray:
        """|Q − target| averaged over the two critics, as ``learn`` returns it. The smoothing
        noise comes from a copy of the agent's generator, so called just before ``learn`` on
        the same batch it gives exactly ``learn``'s values, and the agent's stream is untouched
        (every call until the next ``learn`` reuses the same noise)."""
        obs, action, reward, next_obs, not_done, _ = self._common_tensors(batch)
        action_t = self._unit_action_tensor(action, obs.shape[0])
        target = self._target(reward, next_obs, not_done, self._generator_copy())
        return self._critic_td_errors(obs, action_t, target)

    def learn(self, batch: Any, step: int) -> np.ndarray:
        """One critic step, every ``policy_delay`` steps one actor step, and the soft target
        updates after it (``target_update``: every step, or with the actor)."""
        c = self.config
        obs, action, reward, next_obs, not_done, weights = self._common_tensors(batch)
        action_t = self._unit_action_tensor(action, obs.shape[0])
        target = self._target(reward, next_obs, not_done, self.torch_generator)
        q, errors, critic_loss = self._critic_step(obs, action_t, target, weights, half=False)
        self.gradient_steps += 1

        self.metrics["critic_loss"] = critic_loss.item()
        self.metrics["q_mean"] = float(q.detach().mean())
        actor_step = self.gradient_steps % c["policy_delay"] == 0
        if actor_step:
            with frozen(self.critic), self._autocast():
                preactivation = self.actor.preactivation(obs)
                policy_action = torch.tanh(preactivation)
                actor_loss = -self.critic(obs, policy_action)[0].mean()
                if c["preactivation_penalty"] > 0.0:
                    actor_loss = actor_loss + c["preactivation_penalty"] * preactivation.square(
                    ).mean()
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_optimizer.step()
            self.metrics["actor_loss"] = actor_loss.item()
            self._record_saturation(policy_action.detach())
        if actor_step or c["target_update"] == "every_step":
            soft_update(self.actor_target, self.actor, c["tau"])
            soft_update(self.critic_target, self.critic, c["tau"])
        return self._td_errors(errors.detach().abs().mean(dim=0))
