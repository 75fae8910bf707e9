"""The protocol every xaer agent follows, with the shared parts: option checking, seeding,
batch conversion to tensors, soft/hard target updates and exact-resume state."""

from __future__ import annotations

import abc
import contextlib
import copy
import math
from collections.abc import Iterator, Mapping, Sequence
from types import MappingProxyType
from typing import Any, ClassVar, cast

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from xaer.agents.networks import TwinCritic
from xaer.agents.protocol import LearnMetrics

BATCH_FIELDS = ("obs", "action", "reward", "next_obs", "terminated", "weights")
PRECISIONS = ("fp32", "bf16")


def _check_option(algo: str, name: str, value: Any, default: Any) -> Any:
    """Validate one hyperparameter against the type of its default; return it normalised."""
    where = f"{algo} option {name!r}"
    if isinstance(default, bool):
        if not isinstance(value, bool | np.bool_):
            raise TypeError(f"{where} must be a bool, got {value!r}")
        return bool(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise TypeError(f"{where} must be an int, got {value!r}")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float | np.number):
            raise TypeError(f"{where} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{where} must be finite, got {value!r}")
        return value
    if isinstance(default, tuple):
        if isinstance(value, str | bytes) or not isinstance(value, Sequence):
            raise TypeError(f"{where} must be a sequence of layer widths, got {value!r}")
        widths = tuple(value)
        may_be_empty = not default  # an option whose default has no layers may have none
        if (not widths and not may_be_empty) or any(
            isinstance(w, bool) or not isinstance(w, int | np.integer) or w < 1 for w in widths
        ):
            what = "positive ints (or empty)" if may_be_empty else "non-empty positive ints"
            raise ValueError(f"{where} must be {what}, got {value!r}")
        return tuple(int(w) for w in widths)
    return value


def resolve_options(
    algo: str, defaults: Mapping[str, Any], overrides: Mapping[str, Any]
) -> dict[str, Any]:
    """Defaults updated by ``overrides``; an unknown name or a wrongly typed value is an error."""
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise ValueError(
            f"unknown {algo} option(s) {', '.join(map(repr, unknown))}; "
            f"valid options: {', '.join(sorted(defaults))}"
        )
    config = dict(defaults)
    for name, value in overrides.items():
        config[name] = _check_option(algo, name, value, defaults[name])
    return config


def _all_finite(array: np.ndarray) -> bool:
    """No NaN or infinity in ``array``. A finite sum proves it in one pass; a sum that is not
    finite (a bad value, or an overflow of finite ones) is settled element by element."""
    return bool(np.isfinite(array.sum())) or bool(np.isfinite(array).all())


def check_device(device: str | torch.device) -> torch.device:
    """``device`` as a ``torch.device`` this process can use: an unknown name, or CUDA on a
    torch built without it or on a machine without a GPU, is a one-line ``ValueError``."""
    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError) as error:
        raise ValueError(f"unknown device {device!r}: {error}") from None
    if parsed.type == "cuda":
        if torch.version.cuda is None:
            raise ValueError(f"device {str(device)!r}: this torch ({torch.__version__}) is "
                             "built without CUDA; install a CUDA build of torch, or use cpu")
        if not torch.cuda.is_available():
            raise ValueError(f"device {str(device)!r}: no CUDA GPU is visible to torch")
        if parsed.index is not None and parsed.index >= torch.cuda.device_count():
            raise ValueError(f"device {str(device)!r}: only {torch.cuda.device_count()} "
                             "CUDA device(s) visible")
    elif parsed.type != "cpu":
        raise ValueError(f"device {str(device)!r}: xaer's agents run on cpu or cuda")
    return parsed


def require(condition: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``condition``."""
    if not condition:
        raise ValueError(message)


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging ``target ← (1 − τ)·target + τ·source`` of every parameter."""
    with torch.no_grad():
        for target_param, source_param in zip(target.parameters(), source.parameters(),
                                              strict=True):
            target_param.lerp_(source_param, tau)


def hard_update(target: nn.Module, source: nn.Module) -> None:
    """Copy every parameter of ``source`` into ``target``."""
    with torch.no_grad():
        for target_param, source_param in zip(target.parameters(), source.parameters(),
                                              strict=True):
            target_param.copy_(source_param)


@contextlib.contextmanager
def frozen(module: nn.Module) -> Iterator[None]:
    """Within the block, gradients flow through ``module`` to its inputs but not into its
    parameters (an actor loss through the critic must not touch the critic's gradients)."""
    module.requires_grad_(False)
    try:
        yield
    finally:
        module.requires_grad_(True)


class Agent(abc.ABC):
    """An off-policy agent learning from replay batches of any ``xaer.replay`` buffer.

    ``act`` maps a batch of observations (N, *obs_shape) to a batch of actions; exploration
    depends on the global environment step. ``learn`` does one gradient step on a replay batch
    (fields ``obs, action, reward, next_obs, terminated, weights`` as NumPy arrays, read as
    attributes or mapping keys), weights the TD losses by the importance weights, and returns the
    per-sample |TD error| (B,) float64 that the buffer's ``update_priorities`` expects. Only
    ``terminated`` stops bootstrapping: a truncated transition is stored with its real final
    observation as ``next_obs`` and bootstraps from it as any other.
    """

    algo: ClassVar[str]
    defaults: ClassVar[Mapping[str, Any]]
    #: Options added with a default other than what the agent did before they existed: the
    #: value that reproduces it, which a config or state saved by an earlier version (one
    #: that lacks the option) means. Other options' defaults reproduce it themselves.
    earlier_defaults: ClassVar[Mapping[str, Any]] = MappingProxyType({})
    #: The name in ``metrics`` of the loss a gradient step minimises.
    loss_metric: ClassVar[str] = "loss"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        seed: int = 0,
        device: str = "cpu",
        num_threads: int | None = None,
        **hyperparameters: Any,
    ) -> None:
        if not isinstance(observation_space, spaces.Box):
            raise TypeError(
                f"{self.algo} needs a Box observation space (use the flat Box variant of a task "
                f"with a Dict observation), got {observation_space}"
            )
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        if num_threads is not None and (
            isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 1
        ):
            raise ValueError(f"num_threads must be a positive int or None, got {num_threads!r}")
        self._check_action_space(action_space)
        self.config: dict[str, Any] = resolve_options(self.algo, self.defaults, hyperparameters)
        self._check_config(self.config)
        self.observation_space = observation_space
        self.action_space = action_space
        self.obs_shape: tuple[int, ...] = tuple(observation_space.shape)
        self.obs_dim = int(np.prod(self.obs_shape, dtype=np.int64))
        self.seed = int(seed)
        self.device = check_device(device)
        if num_threads is not None:  # only once every argument is known to be good
            torch.set_num_threads(num_threads)
        self.np_random = np.random.default_rng(self.seed)
        self.torch_generator = torch.Generator(device=self.device)
        self.torch_generator.manual_seed(self.seed)
        self.gradient_steps = 0
        self.metrics: dict[str, float] = {}
        # Build the networks from the seed without touching torch's global generator.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self._build()
        for module in self._modules().values():
            module.to(self.device)
        self._optimizers_built()

    def learn_metrics(self) -> LearnMetrics | None:
        """The last gradient step's figures as a typed record (``metrics`` by name, the loss
        and the mean Q picked out); None before the first step."""
        if not self.metrics:
            return None
        return LearnMetrics(self.metrics[self.loss_metric], self.metrics["q_mean"],
                            dict(self.metrics))

    # ---- to be provided by each algorithm -------------------------------------------------
    @abc.abstractmethod
    def _check_action_space(self, action_space: spaces.Space) -> None:
        """Raise a clear TypeError/ValueError if the action space does not fit the algorithm."""

    def _check_config(self, config: dict[str, Any]) -> None:
        """Range checks of the resolved hyperparameters (types are already checked)."""
        require(config["batch_size"] >= 1, f"{self.algo} batch_size must be >= 1")
        if "gamma" in config:
            require(0.0 <= config["gamma"] <= 1.0, f"{self.algo} gamma must be in [0, 1]")
        for name, value in config.items():
            if name.endswith("learning_rate"):
                require(value > 0, f"{self.algo} {name} must be > 0, got {value}")
        if "precision" in config:
            require(config["precision"] in PRECISIONS, f"{self.algo} precision must be one of "
                    f"{', '.join(PRECISIONS)}, got {config['precision']!r}")

    def _autocast(self) -> torch.autocast:
        """bfloat16 matrix products with float32 accumulation under ``precision="bf16"``;
        a no-op otherwise (and for agents without the option)."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16,
                              enabled=self.config.get("precision") == "bf16")

    @abc.abstractmethod
    def _build(self) -> None:
        """Create networks (under the agent's seed) and everything that does not hold state."""

    @abc.abstractmethod
    def _optimizers_built(self) -> None:
        """Create optimisers once the networks are on their device."""

    @abc.abstractmethod
    def _modules(self) -> dict[str, nn.Module]:
        """Every network (online and target) by name, for checkpoints."""

    @abc.abstractmethod
    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser by name, for checkpoints."""

    def _counters(self) -> dict[str, int]:
        return {"gradient_steps": self.gradient_steps}

    def _set_counters(self, counters: Mapping[str, int]) -> None:
        self.gradient_steps = int(counters["gradient_steps"])
        if self.gradient_steps < 0:
            raise ValueError(f"gradient_steps {self.gradient_steps} is negative")

    @abc.abstractmethod
    def act(self, obs: np.ndarray, step: int, deterministic: bool = False) -> np.ndarray:
        """Actions for a batch of observations at global environment step ``step``."""

    @abc.abstractmethod
    def learn(self, batch: Any, step: int) -> np.ndarray:
        """One gradient step on a replay batch; returns the per-sample |TD error| (B,) float64."""

    @abc.abstractmethod
    def td_errors(self, batch: Any) -> np.ndarray:
        """The per-sample |TD error| (B,) float64 of a batch under the current networks, as
        ``learn`` would return it, without a gradient or optimiser step and without advancing
        the agent's random generators: a priority for transitions about to be stored."""

    # ---- shared helpers ------------------------------------------------------------------
    def _obs_tensor(self, obs: np.ndarray, name: str = "obs") -> torch.Tensor:
        """(N, *obs_shape) array → (N, obs_dim) float32 tensor, without a copy when possible."""
        array = np.asarray(obs)
        if array.ndim != len(self.obs_shape) + 1 or array.shape[1:] != self.obs_shape:
            raise ValueError(
                f"{name} must have shape (N, {', '.join(map(str, self.obs_shape))}), "
                f"got {array.shape}"
            )
        tensor = torch.from_numpy(np.ascontiguousarray(array)).reshape(len(array), self.obs_dim)
        return tensor.to(device=self.device, dtype=torch.float32)

    def _vector(self, value: Any, name: str, size: int) -> torch.Tensor:
        array = np.asarray(value)
        if array.shape != (size,):
            raise ValueError(f"batch {name} must have shape ({size},), got {array.shape}")
        return torch.from_numpy(np.ascontiguousarray(array)).to(self.device, torch.float32)

    def _batch_fields(self, batch: Any) -> tuple[Any, ...]:
        """The six batch fields, read as attributes or mapping keys (``weights`` may be None)."""
        get = batch.get if isinstance(batch, Mapping) else lambda k: getattr(batch, k, None)
        values = tuple(get(name) for name in BATCH_FIELDS)
        missing = [n for n, v in zip(BATCH_FIELDS[:-1], values, strict=False) if v is None]
        if missing:
            raise ValueError(f"replay batch lacks field(s) {', '.join(missing)}")
        return values

    def _common_tensors(
        self, batch: Any
    ) -> tuple[torch.Tensor, Any, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """obs, raw action, reward, next_obs, not_done = 1 − terminated, weights as tensors."""
        obs, action, reward, next_obs, terminated, weights = self._batch_fields(batch)
        for name, value in (("obs", obs), ("reward", reward), ("next_obs", next_obs),
                            ("weights", weights), ("action", action)):
            array = np.asarray(value) if value is not None else None
            if array is not None and array.dtype.kind == "f" and not _all_finite(array):
                raise ValueError(f"batch {name} contains NaN or infinite values")
        obs_t = self._obs_tensor(obs, "batch obs")
        size = obs_t.shape[0]
        next_obs_t = self._obs_tensor(next_obs, "batch next_obs")
        require(next_obs_t.shape[0] == size, "batch next_obs and obs differ in length")
        reward_t = self._vector(reward, "reward", size)
        not_done = 1.0 - self._vector(terminated, "terminated", size)
        if weights is None:
            weights_t = torch.ones(size, device=self.device)
        else:
            weights_t = self._vector(weights, "weights", size)
        return obs_t, action, reward_t, next_obs_t, not_done, weights_t

    @staticmethod
    def _td_errors(errors: torch.Tensor) -> np.ndarray:
        return errors.detach().to("cpu", torch.float64).numpy()

    def _generator_copy(self) -> torch.Generator:
        """A new generator in the agent's torch generator's current state: what is drawn from
        it leaves the agent's own stream, and so all later training, unchanged."""
        generator = torch.Generator(device=self.device)
        generator.set_state(self.torch_generator.get_state())
        return generator

    # ---- checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: networks, optimisers, counters, RNG states.

        The returned tensors are copies, so training on does not change a saved state.
        """
        return copy.deepcopy(
            {
                "algo": self.algo,
                "config": dict(self.config),
                "obs_shape": self.obs_shape,
                "networks": {k: m.state_dict() for k, m in self._modules().items()},
                "optimizers": {k: o.state_dict() for k, o in self._optimizers().items()},
                "counters": self._counters(),
                "numpy_rng": self.np_random.bit_generator.state,
                "torch_rng": self.torch_generator.get_state(),
            }
        )

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a ``state_dict``; an incompatible or corrupt state raises and changes nothing.

        Options added since the state was saved take the values that reproduce what the agent
        did before they existed: ``earlier_defaults`` where it names them, else their
        defaults."""
        if not isinstance(state, Mapping):
            raise ValueError(f"agent state must be a mapping, got {type(state).__name__}")
        expected = {"algo", "config", "obs_shape", "networks", "optimizers", "counters",
                    "numpy_rng", "torch_rng"}
        missing = sorted(expected - set(state))
        if missing:
            raise ValueError(f"corrupt agent state: missing {', '.join(missing)}")
        if state["algo"] != self.algo:
            raise ValueError(f"agent state is for {state['algo']!r}, not {self.algo!r}")
        config = ({**self.defaults, **self.earlier_defaults, **state["config"]}
                  if isinstance(state["config"], Mapping) else None)
        if config != self.config:
            diff = sorted(
                k for k in set(self.config) | set(config or {})
                if (config or {}).get(k) != self.config.get(k)
            )
            raise ValueError(f"agent state has different hyperparameters: {', '.join(diff)}")
        if tuple(state["obs_shape"]) != self.obs_shape:
            raise ValueError(
                f"agent state is for observations of shape {tuple(state['obs_shape'])}, "
                f"not {self.obs_shape}"
            )
        backup = self.state_dict()
        try:
            self._load(state)
        except Exception as error:
            self._load(backup)
            raise ValueError(f"corrupt or incompatible agent state: {error}") from error

    def _load(self, state: Mapping[str, Any]) -> None:
        modules, optimizers = self._modules(), self._optimizers()
        if set(state["networks"]) != set(modules) or set(state["optimizers"]) != set(optimizers):
            raise ValueError("the networks or optimisers stored differ from this agent's")
        for name, module in modules.items():
            module.load_state_dict(state["networks"][name])
            for key, tensor in module.state_dict().items():
                if tensor.is_floating_point() and not torch.isfinite(tensor).all():
                    raise ValueError(f"network {name}: {key} holds non-finite values")
        for name, optimizer in optimizers.items():
            optimizer.load_state_dict(copy.deepcopy(state["optimizers"][name]))
            _check_optimizer_state(name, optimizer)
        rng = np.random.default_rng()
        rng.bit_generator.state = state["numpy_rng"]
        torch_rng = state["torch_rng"]
        if not isinstance(torch_rng, torch.Tensor):
            raise ValueError("torch_rng must be a tensor")
        self.torch_generator.set_state(torch_rng.clone())
        self.np_random = rng
        self._set_counters(state["counters"])

    def __repr__(self) -> str:
        options = ", ".join(f"{k}={v!r}" for k, v in self.config.items())
        return f"{type(self).__name__}(seed={self.seed}, {options})"


def _check_optimizer_state(name: str, optimizer: torch.optim.Optimizer) -> None:
    """Every tensor a loaded optimiser keeps per parameter (Adam's moments, its step) is
    finite and, unless a scalar, shaped like its parameter: the learners use them in place."""
    for group in optimizer.param_groups:
        for param in group["params"]:
            for key, value in optimizer.state.get(param, {}).items():
                if not isinstance(value, torch.Tensor):
                    continue
                if value.dim() and value.shape != param.shape:
                    raise ValueError(f"optimiser {name}: {key} has shape {tuple(value.shape)}, "
                                     f"its parameter {tuple(param.shape)}")
                if value.is_floating_point() and not torch.isfinite(value).all():
                    raise ValueError(f"optimiser {name}: {key} holds non-finite values")


class ContinuousAgent(Agent):
    """Shared parts of the ``Box``-action agents (TD3, SAC): they act in [-1, 1]^act_dim
    internally and rescale linearly to the action space's bounds at the boundary, and train
    twin critics the same way."""

    actor: nn.Module
    actor_optimizer: torch.optim.Optimizer
    critic: TwinCritic
    critic_target: TwinCritic
    critic_optimizer: torch.optim.Optimizer

    def _optimizers_built(self) -> None:
        """Adam for the actor and for the twin critics, at their learning rates."""
        c = self.config
        self.actor_optimizer = torch.optim.Adam(
            self.actor.parameters(), lr=c["actor_learning_rate"], fused=True
        )
        self.critic_optimizer = torch.optim.Adam(
            self.critic.parameters(), lr=c["critic_learning_rate"], fused=True
        )

    def _check_action_space(self, action_space: spaces.Space) -> None:
        if not isinstance(action_space, spaces.Box):
            raise TypeError(
                f"{self.algo} needs a Box action space, got {action_space}; use dqn for Discrete"
            )
        if len(action_space.shape) != 1:
            raise ValueError(f"{self.algo} needs a 1-d Box action space, got {action_space}")
        low, high = np.asarray(action_space.low, np.float64), np.asarray(action_space.high)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
            raise ValueError(f"{self.algo} needs finite action bounds with low < high, "
                             f"got {action_space}")
        self.act_dim = int(action_space.shape[0])
        self._low = low.astype(np.float32)
        self._half_range = ((high - low) / 2.0).astype(np.float32)

    def _to_env_action(self, unit: np.ndarray) -> np.ndarray:
        """[-1, 1] → the action space's bounds, float32, clipped against rounding."""
        action = self._low + (unit.astype(np.float32) + 1.0) * self._half_range
        box = cast(spaces.Box, self.action_space)  # checked by _check_action_space
        return np.clip(action, box.low, box.high).astype(np.float32)

    def _unit_action_tensor(self, action: Any, size: int) -> torch.Tensor:
        """A batch of environment actions (B, act_dim) → tensor in [-1, 1]."""
        array = np.asarray(action)
        if array.shape != (size, self.act_dim):
            raise ValueError(f"batch action must have shape ({size}, {self.act_dim}), "
                             f"got {array.shape}")
        unit = (array - self._low) / self._half_range - 1.0
        return torch.from_numpy(np.ascontiguousarray(unit, dtype=np.float32)).to(self.device)

    def _random_unit_actions(self, n: int) -> np.ndarray:
        return self.np_random.uniform(-1.0, 1.0, size=(n, self.act_dim))

    # ---- the twin critics, as TD3 and SAC train them ----------------------------------------
    def _build_critics(self, hidden: Any) -> None:
        """Twin critics and their frozen target copy (``critic``, ``critic_target``)."""
        self.critic = TwinCritic(self.obs_dim, self.act_dim, hidden)
        self.critic_target = TwinCritic(self.obs_dim, self.act_dim, hidden)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)

    def _critic_td_errors(self, obs: torch.Tensor, action: torch.Tensor,
                          target: torch.Tensor) -> np.ndarray:
        """|Q − target| of the batch, averaged over the two critics, without a gradient."""
        with torch.no_grad(), self._autocast():
            errors = self.critic(obs, action) - target
        return self._td_errors(errors.abs().mean(dim=0))

    def _critic_step(self, obs: torch.Tensor, action: torch.Tensor, target: torch.Tensor,
                     weights: torch.Tensor, half: bool) -> tuple[torch.Tensor, torch.Tensor,
                                                                  torch.Tensor]:
        """One gradient step of both critics on the importance-weighted squared errors,
        summed over the critics (halved with ``half``, as SAC's loss is); returns the
        critics' values (2, B), their errors and the loss."""
        with self._autocast():
            q = self.critic(obs, action)  # (2, B)
        errors = q - target
        critic_loss = (weights * errors.square()).mean(dim=1).sum()
        if half:
            critic_loss = 0.5 * critic_loss
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()
        return q, errors, critic_loss

