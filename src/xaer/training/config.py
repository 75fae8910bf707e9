"""The configuration of one training run: every field, its default, and its validation.

A :class:`TrainConfig` is what a run folder's ``config.yaml`` holds once resolved:
:func:`resolve` names the variant and fills in, in one copy, the preset's settings and the
defaults that depend on the task and the algorithm (the replay scheme, ξ, the agent's
hyperparameters), so a run can be reproduced from its folder alone. Configs written by
earlier versions read through ``xaer.training.compat``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from xaer import folder_io
from xaer.explainers import EXPLAINERS
from xaer.replay.options import ReplayOptions
from xaer.training.compat import VARIANT_ALIASES, recorded

_T = TypeVar("_T")

ALGOS = ("dqn", "td3", "sac")
INSERT_PRIORITIES = ("max", "computed", "one")
TIMEOUTS = ("bootstrap", "terminal")
PRESETS = ("modern", "paper")
# Table I's variants: name -> (replay scheme, cluster priority strategy).
VARIANTS: dict[str, tuple[str, str | None]] = {
    "baseline": ("per", "sum"),
    "how": ("how", "sum"),
    "why": ("why", "sum"),
    "how+why": ("how+why", "sum"),
    "how+why-sans-simplicity": ("how+why", None),
}
# Variants beside Table I's that are a replay scheme's name: the scheme alone decides them.
SCHEME_VARIANTS = ("uniform", "sset")
# The paper's ξ per algorithm (the cluster size proportion of the XAER buffer).
XI_DEFAULTS = {"dqn": 1.0, "td3": 1.0, "sac": 3.0}

# Settings a preset decides when the config leaves them unset (None). "modern" is xaer's
# default; "paper" is what the authors' public code ran (see docs/reproduction.md for the
# source of each value). ``insert_priority`` of the paper preset depends on the replay
# scheme (RLlib's PER baseline inserts with priority 1, the XAER buffer with the new
# transition's computed TD error); DQN's network and clipping are agent hyperparameters, and
# so is TD3's target_update (RLlib 1.2 soft-updates TD3's targets after every train step,
# which is also xaer's default; the preset says so, so a contradicting value is logged).
PRESET_FIELDS: dict[str, dict[str, Any]] = {
    "modern": {"num_envs": 64, "eviction": "bounded", "how_mean": "window",
               "insert_priority": "max", "timeouts": "bootstrap"},
    "paper": {"num_envs": 1, "eviction": "reference", "how_mean": "decay",
              "insert_priority": "computed", "timeouts": "terminal"},
}
PRESET_AGENT: dict[str, dict[str, dict[str, Any]]] = {
    "modern": {},
    "paper": {"dqn": {"activation": "tanh", "head_hidden": [256], "max_grad_norm": 0.0,
                      "compiled_acting": True},
              "td3": {"target_update": "every_step"}},
}


# One sentence per TrainConfig field: ``xaer train --help`` shows it beside the default.
FIELD_HELP: dict[str, str] = {
    "env_id": "the Gymnasium id of the task, e.g. xaer/GridDrive-Medium-v0 or CartPole-v1",
    "algo": "dqn, td3 or sac; null picks DQN for a Discrete action space, SAC for a Box",
    "variant": "a Table I name (baseline, how, why, how+why, how+why-sans-simplicity, "
               "uniform, sset; per is baseline) that sets replay and cluster_priority together",
    "seed": "seeds Python, NumPy, torch, the vector env, the agent and the buffer",
    "total_steps": "environment steps of the whole run",
    "preset": "modern or paper: fills num_envs, eviction, how_mean, insert_priority, timeouts "
              "and DQN's network when they are left null",
    "num_envs": "copies of the task in the vector env; null takes the preset's, 64 or 1",
    "env_kwargs": "keyword arguments of the env, e.g. culture=FILE.yaml",
    "explainer": "a ready explainer (highway) that labels a task without explanations of "
                 "its own; null for none",
    "buffer_size": "replay buffer capacity in transitions",
    "learning_starts": "environment steps before the first gradient step, at least "
                       "batch_size",
    "batch_size": "transitions per gradient step",
    "train_every": "environment steps per gradient_steps gradient steps and per stored "
                   "rollout fragment",
    "gradient_steps": "gradient steps per train_every environment steps",
    "insert_priority": "priority of new transitions, max, one or computed; null takes the "
                       "preset's",
    "timeouts": "whether a time limit bootstraps (bootstrap) or is stored as terminal "
                "(terminal); null takes the preset's",
    "replay_buffer_class": "a replay buffer class built instead of the one replay names, with "
                           "the same arguments plus replay_buffer_kwargs: an import path "
                           "package.module:Class in YAML, or the class itself in Python; "
                           "null for xaer's own",
    "replay_buffer_kwargs": "more keyword arguments of replay_buffer_class, e.g. my_option=3",
    "agent": "agent hyperparameters over xaer.agents.DEFAULTS, e.g. learning_rate=1e-3",
    "log_interval": "environment steps between rows of metrics.csv and clusters.csv and "
                    "TensorBoard scalars",
    "checkpoint_interval": "environment steps between checkpoints, plus one at the end and "
                           "one on Ctrl-C",
    "threads": "torch threads, as torch.set_num_threads; null leaves torch's default",
    "device": "torch device of the agent, e.g. cpu or cuda",
    "tensorboard": "also write TensorBoard scalars to tb/ (CleanRL's tags: "
                   "charts/episodic_return, losses/...)",
    "track": "also log the run to Weights & Biases under TensorBoard's tags, as CleanRL's "
             "--track (needs the wandb extra: pip install 'xaer[wandb]'; WANDB_MODE=offline "
             "keeps it on disk); --track alone means true",
    "wandb_project": "the Weights & Biases project of a tracked run",
    "wandb_entity": "the Weights & Biases entity (user or team) of a tracked run; null for "
                    "the account's default",
    "progress": "show a progress bar, and print the budget and projected wall time",
}


_log = logging.getLogger("xaer.config")


class ConfigError(ValueError):
    """A run configuration that names an unknown field or holds an invalid value."""


@dataclass
class TrainConfig:
    """Every setting of one training run (the paper's defaults; see docs/training.md).

    ``algo=None`` picks DQN for discrete action spaces and SAC for continuous ones when the
    environment is built. The buffer's options are one record, ``replay_options``
    (:class:`xaer.replay.ReplayOptions`); in YAML, on the command line and in
    :meth:`to_dict` / :meth:`from_dict` they are top-level keys (``replay`` for its scheme,
    ``xi``, ``alpha``, ...). ``variant`` (a Table I name) sets the scheme and
    ``cluster_priority`` together, and is otherwise derived from them. ``preset``
    (``"modern"`` or ``"paper"``) fills the settings left unset (None): ``num_envs``,
    ``eviction``, ``how_mean``, ``insert_priority``, ``timeouts``, for DQN the network and
    gradient clipping, and for TD3 ``target_update``; a value given explicitly wins over the
    preset (and a warning says so when it contradicts it). ``explainer`` names a ready
    explainer (``xaer.explainers.EXPLAINERS``) that labels the transitions of a task without
    its own.
    """

    env_id: str
    algo: str | None = None
    variant: str | None = None
    seed: int = 0
    total_steps: int = 40_000_000
    preset: str = "modern"
    num_envs: int | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    explainer: str | None = None
    buffer_size: int = 2**14
    learning_starts: int = 2**14
    batch_size: int = 256
    train_every: int = 64
    gradient_steps: int = 1
    replay_options: ReplayOptions = field(default_factory=ReplayOptions)
    insert_priority: str | None = None
    timeouts: str | None = None
    replay_buffer_class: str | type | None = None
    replay_buffer_kwargs: dict[str, Any] = field(default_factory=dict)
    agent: dict[str, Any] = field(default_factory=dict)
    log_interval: int = 10_000
    checkpoint_interval: int = 1_000_000
    threads: int | None = None
    device: str = "cpu"
    tensorboard: bool = True
    progress: bool = True
    track: bool = False
    wandb_project: str = "xaer"
    wandb_entity: str | None = None

    def __post_init__(self) -> None:
        if self.variant is not None:
            self.variant = VARIANT_ALIASES.get(self.variant, self.variant)
        self.validate()
        # YAML has no tuples: keep only plain lists so config.yaml reads back equal.
        self.agent = _plain(self.agent)
        self.env_kwargs = _plain(self.env_kwargs)
        self.replay_buffer_kwargs = _plain(self.replay_buffer_kwargs)

    # -- validation -------------------------------------------------------------------------

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid field; change nothing."""
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ConfigError(f"env_id must be a non-empty string, got {self.env_id!r}")
        if self.algo is not None and self.algo not in ALGOS:
            raise ConfigError(f"unknown algo {self.algo!r}; choose one of {list(ALGOS)}")
        if not isinstance(self.replay_options, ReplayOptions):
            raise ConfigError("replay_options must be a xaer.replay.ReplayOptions, got "
                              f"{type(self.replay_options).__name__}")
        if self.variant is not None and self.variant not in (*VARIANTS, *SCHEME_VARIANTS):
            names = [*VARIANTS, *SCHEME_VARIANTS]
            raise ConfigError(f"unknown variant {self.variant!r}; choose one of {names}")
        _choice("preset", self.preset, PRESETS)
        if self.explainer is not None:
            _choice("explainer", self.explainer, tuple(EXPLAINERS))
        for name, choices in (("insert_priority", INSERT_PRIORITIES), ("timeouts", TIMEOUTS)):
            if getattr(self, name) is not None:
                _choice(name, getattr(self, name), choices)
        if self.replay_options.scheme == "uniform" and self.insert_priority not in (None, "max"):
            raise ConfigError(f"insert_priority {self.insert_priority!r} needs a prioritised "
                              "replay; uniform replay has no priorities")
        _integer("seed", self.seed, minimum=0)
        if self.num_envs is not None:
            _integer("num_envs", self.num_envs, minimum=1)
            if self.num_envs > MAX_NUM_ENVS:
                raise ConfigError(f"num_envs must be at most {MAX_NUM_ENVS:,} (copies of the "
                                  f"task stepped together), got {self.num_envs:,}")
        for name in ("total_steps", "buffer_size", "batch_size", "train_every",
                     "gradient_steps", "log_interval", "checkpoint_interval"):
            _integer(name, getattr(self, name), minimum=1)
        _integer("learning_starts", self.learning_starts, minimum=0)
        if self.threads is not None:
            _integer("threads", self.threads, minimum=1)
        if self.batch_size > self.buffer_size:
            raise ConfigError(
                f"batch_size ({self.batch_size}) exceeds buffer_size ({self.buffer_size})"
            )
        if self.learning_starts < self.batch_size:
            raise ConfigError(
                f"learning_starts ({self.learning_starts}) must be at least batch_size "
                f"({self.batch_size}): the first batch needs that many stored transitions"
            )
        _buffer_class_path(self.replay_buffer_class)
        if self.replay_buffer_kwargs and self.replay_buffer_class is None:
            raise ConfigError("replay_buffer_kwargs needs a replay_buffer_class; xaer's own "
                              "buffers take their options as config fields")
        for name in ("env_kwargs", "agent", "replay_buffer_kwargs"):
            value = getattr(self, name)
            if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
                raise ConfigError(f"{name} must be a mapping of names to values, got {value!r}")
        for name in ("tensorboard", "progress", "track"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if not isinstance(self.wandb_project, str) or not self.wandb_project:
            raise ConfigError(f"wandb_project must be a non-empty string, got "
                              f"{self.wandb_project!r}")
        if self.wandb_entity is not None and (not isinstance(self.wandb_entity, str)
                                              or not self.wandb_entity):
            raise ConfigError(f"wandb_entity must be a non-empty string or null, got "
                              f"{self.wandb_entity!r}")
        if not isinstance(self.device, str):
            raise ConfigError(f"device must be a string, got {self.device!r}")
        self._check_variant()

    def _check_variant(self) -> None:
        options = self.replay_options
        if self.variant is None or options.scheme is None:
            return
        if self.variant in SCHEME_VARIANTS:
            expected = (self.variant, options.cluster_priority)
        else:
            expected = VARIANTS[self.variant]
        if (options.scheme, options.cluster_priority) != expected:
            raise ConfigError(
                f"variant {self.variant!r} means replay={expected[0]!r} with "
                f"cluster_priority={expected[1]!r}, but the config has "
                f"replay={options.scheme!r} with cluster_priority={options.cluster_priority!r}"
            )

    # -- (de)serialisation ------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain data (for YAML): key -> value, the replay options as top-level keys
        (:func:`config_keys`), a buffer class as its import path."""
        fields = dataclasses.asdict(self)
        options = fields.pop("replay_options")
        fields["replay_buffer_class"] = _buffer_class_path(self.replay_buffer_class)
        return {key: options[REPLAY_KEYS[key]] if key in REPLAY_KEYS else fields[key]
                for key in config_keys()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "config",
                  record: bool = False) -> TrainConfig:
        """Build from a mapping of :func:`config_keys`; unknown keys and ill-typed values are a
        :class:`ConfigError`. ``record``: ``data`` is a run folder's record (``config.yaml``,
        a checkpoint's copy), read as it means today (:func:`xaer.training.compat.recorded`)."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"{source}: expected a mapping of fields, got {type(data).__name__}")
        if record:
            data = recorded(data)
        known = config_keys()
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ConfigError(f"{source}: unknown field(s) {unknown}; known: {sorted(known)}")
        if "env_id" not in data:
            raise ConfigError(f"{source}: env_id is required")
        values = {k: _coerce(k, v) for k, v in data.items()}
        options = {REPLAY_KEYS[k]: values.pop(k) for k in list(values) if k in REPLAY_KEYS}
        try:
            values["replay_options"] = ReplayOptions(**options)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: {exc}") from None
        return cls(**values)

    def to_yaml(self, path: str | Path) -> None:
        """Write the config as YAML (the run folder's ``config.yaml``)."""
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    @classmethod
    def from_yaml(cls, path: str | Path, **overrides: Any) -> TrainConfig:
        """Read a YAML config file; ``overrides`` (field -> value) replace its values."""
        path = Path(path)
        try:
            if path.stat().st_size > folder_io.CONFIG_LIMIT:
                raise ConfigError(f"config file {path} is {path.stat().st_size:,} bytes, more "
                                  f"than a config holds ({folder_io.CONFIG_LIMIT:,})")
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read config file {path}: {exc}") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"config file {path} is not UTF-8 text ({exc.reason})") from None
        return cls.from_yaml_text(text, path, **overrides)

    @classmethod
    def from_yaml_text(cls, text: str, source: str | Path, *, record: bool = False,
                       **overrides: Any) -> TrainConfig:
        """A config from YAML ``text`` (read from ``source``, named in errors): a plain tree,
        no aliases (:func:`xaer.folder_io.load_yaml`); ``overrides`` as for :meth:`from_yaml`,
        ``record`` as for :meth:`from_dict`."""
        try:
            data = folder_io.load_yaml(text, source)
        except folder_io.FolderError as exc:
            raise ConfigError(str(exc)) from None
        data = {} if data is None else data
        if not isinstance(data, Mapping):
            raise ConfigError(f"{source}: expected a mapping of fields, got "
                              f"{type(data).__name__}")
        return cls.from_dict({**data, **overrides}, source=str(source), record=record)


# The config's keys for the replay options: "replay" names the scheme, the others are the
# options' own names.
REPLAY_KEYS = {("replay" if name == "scheme" else name): name for name in ReplayOptions.names()}


def resolved_field(value: _T | None, name: str) -> _T:
    """``value``, the field ``name`` of a resolved config, where it is never None (``algo``,
    ``num_envs``: :func:`resolve` sets them, a run's config.yaml holds them); a
    :class:`ConfigError` on None, a config not resolved yet. It takes the value, not the
    config, so that only ``train`` hands the config to this module (tests/training/
    test_config_flow.py)."""
    if value is None:
        raise ConfigError(f"{name} is unset: the config is not resolved yet "
                          "(xaer.training.config.resolve)")
    return value


# -- resolution ----------------------------------------------------------------------------
#
# ``resolve`` works out every value it changes first (``_variant_settings``,
# ``_preset_settings``, ``_agent_settings``) and builds the copy once: no intermediate
# configs.


def resolve(config: TrainConfig, algo: str | None = None, *,
            agent_defaults: Mapping[str, Any] | None = None, labels: bool = True,
            warn: bool = True, learns: bool = False) -> TrainConfig:
    """The config a run of ``config`` takes, built in one copy: what its run folder records.

    The variant and the replay scheme agree: a given ``variant`` sets ``replay`` and
    ``cluster_priority``, otherwise it is named from them, the scheme defaulting to
    ``how+why``, or to ``how`` for a task that emits no explanations (``labels=False``). The
    preset fills the settings left unset (None). With ``algo``, the run's algorithm, ξ and
    the agent's hyperparameters are filled in too: ``agent_defaults`` (default
    ``xaer.agents.DEFAULTS[algo]``) under the preset's, under the explicit ones, keys of
    ``config.agent`` not among them an error; without it (a grid's plan, before any env
    tells the algorithm) they are left as they are. A resolved config resolves to itself.

    ``warn``: log each explicit value that contradicts the preset (it is used), and the
    ``how`` default. ``learns``: refuse (:class:`ConfigError`) a budget that ends before the
    first gradient step (:func:`learning_budget_error`).
    """
    top, options = _preset_settings(config, labels, warn)
    if learns:
        num_envs = resolved_field(top.get("num_envs", config.num_envs), "num_envs")
        reason = _budget_error(config, num_envs)
        if reason is not None:
            raise ConfigError(reason)
    if algo is not None:
        top["agent"] = _agent_settings(config, algo, agent_defaults, top, warn)
        top["algo"] = algo
        if options.get("xi", config.replay_options.xi) is None:
            options["xi"] = XI_DEFAULTS[algo]
    elif agent_defaults is not None:
        raise TypeError("resolve takes agent_defaults with the algo they belong to")
    return dataclasses.replace(config, **top, replay_options=dataclasses.replace(
        config.replay_options, **options))


def learning_budget_error(config: TrainConfig, fixes: str | None = None) -> str | None:
    """Why a run of ``config`` (resolved: :func:`resolve`) would end before its first
    gradient step, with what to change (``fixes`` in place of ``xaer train``'s and
    ``train``'s ways), or None when it learns. A run ends at the first multiple of
    ``num_envs`` at or past ``total_steps``, and learns from ``learning_starts`` on: a budget
    that ends before that trains nothing and leaves ``metrics.csv`` empty, which ``train``
    refuses unless asked (``allow_no_learning``)."""
    return _budget_error(config, resolved_field(config.num_envs, "num_envs"), fixes)


def _budget_error(config: TrainConfig, num_envs: int, fixes: str | None = None) -> str | None:
    """:func:`learning_budget_error` of ``config`` run with ``num_envs`` copies of its task."""
    last = -(-config.total_steps // num_envs) * num_envs
    if last >= config.learning_starts:
        return None
    if fixes is None:
        fixes = (f"Give a budget past learning_starts (e.g. --steps "
                 f"{10 * config.learning_starts}; total_steps in Python), lower "
                 "learning_starts (--learning-starts N, at least batch_size "
                 f"{config.batch_size}), or, to only collect transitions, allow it: "
                 "--allow-no-learning (train(..., allow_no_learning=True))")
    return (f"total_steps {config.total_steps:,} ends before learning_starts "
            f"{config.learning_starts:,}: the run would take no gradient step and learn "
            f"nothing (an empty metrics.csv). {fixes}")


def _variant_settings(config: TrainConfig, labels: bool, warn: bool
                      ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The top-level and replay-option values that name the variant and its scheme."""
    options = config.replay_options
    scheme, priority = options.scheme, options.cluster_priority
    if config.variant is not None and scheme is None:
        if config.variant in SCHEME_VARIANTS:
            scheme = config.variant
        else:
            scheme, priority = VARIANTS[config.variant]
    if scheme is None and not labels:
        if warn:
            _log.warning("%s emits no explanations (no explainer given): replay defaults to "
                         "'how' instead of 'how+why'", config.env_id)
        scheme = "how"
    if scheme is None:
        scheme = "how+why"
    variant = config.variant or variant_name(scheme, priority)
    return {"variant": variant}, {"scheme": scheme, "cluster_priority": priority}


def _preset_settings(config: TrainConfig, labels: bool, warn: bool
                     ) -> tuple[dict[str, Any], dict[str, Any]]:
    """:func:`_variant_settings` and the values the preset fills in where they are unset
    (explicit values kept; with ``warn``, each one that contradicts the preset is logged)."""
    top, options = _variant_settings(config, labels, warn)
    for name, value in _preset_values(config, options["scheme"]).items():
        into, source = ((options, config.replay_options) if name in ReplayOptions.names()
                        else (top, config))
        given = into[name] if name in into else getattr(source, name)
        if given is None:
            into[name] = value
        elif warn and given != value and config.preset != "modern":
            _log.warning("preset %r sets %s=%r; the explicit %s=%r is used",
                         config.preset, name, value, name, given)
    return top, options


def _preset_values(config: TrainConfig, scheme: str) -> dict[str, Any]:
    values = dict(PRESET_FIELDS[config.preset])
    if scheme == "uniform" or (scheme == "sset" and not config.replay_options.sset_per):
        values["insert_priority"] = "max"  # no priorities to compute
    elif config.preset == "paper" and scheme == "per":
        values["insert_priority"] = "one"
    return values


def _agent_settings(config: TrainConfig, algo: str, agent_defaults: Mapping[str, Any] | None,
                    top: Mapping[str, Any], warn: bool) -> dict[str, Any]:
    """The agent hyperparameters of a run of ``algo``: its defaults, the preset's over them,
    the config's over those (with ``warn``, each that contradicts the preset is logged), and
    the run's values (``top`` over ``config``) of the fields the agent shares."""
    if algo not in ALGOS:
        raise ConfigError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
    if config.algo is not None and config.algo != algo:
        raise ConfigError(f"config says algo={config.algo!r}, asked to resolve {algo!r}")
    if agent_defaults is None:
        from xaer.agents import DEFAULTS  # torch: only once an algorithm is resolved

        agent_defaults = DEFAULTS[algo]
    unknown = sorted(set(config.agent) - set(agent_defaults))
    if unknown:
        raise ConfigError(
            f"unknown {algo} hyperparameter(s) {unknown}; known: {sorted(agent_defaults)}"
        )
    for name in _SHARED_WITH_AGENT:
        if name in config.agent and config.agent[name] != getattr(config, name):
            raise ConfigError(
                f"agent hyperparameter {name}={config.agent[name]!r} differs from the "
                f"config's {name}={getattr(config, name)!r}; set it once, at the top level"
            )
    preset_agent = PRESET_AGENT[config.preset].get(algo, {})
    for name, value in preset_agent.items():
        if warn and name in config.agent and config.agent[name] != value:
            _log.warning("preset %r sets %s hyperparameter %s=%r; the explicit %s=%r is "
                         "used", config.preset, algo, name, value, name, config.agent[name])
    agent = {
        **dict(agent_defaults),
        **preset_agent,
        **{k: coerce_like(v, agent_defaults[k]) for k, v in config.agent.items()},
    }
    for name in _SHARED_WITH_AGENT:
        if name in agent_defaults:
            agent[name] = top.get(name, getattr(config, name))
    return agent


def config_keys() -> tuple[str, ...]:
    """The keys of a config in YAML, on the command line and in :meth:`TrainConfig.to_dict`:
    the fields, with ``replay`` after ``algo`` and the other replay options in place of
    ``replay_options``."""
    keys: list[str] = []
    for f in dataclasses.fields(TrainConfig):
        if f.name == "replay_options":
            keys += [k for k in REPLAY_KEYS if k != "replay"]
        else:
            keys.append(f.name)
            if f.name == "algo":
                keys.append("replay")
    return tuple(keys)


def key_help(key: str) -> str:
    """The one-line help of a config key (``xaer train --help``)."""
    return ReplayOptions.help(REPLAY_KEYS[key]) if key in REPLAY_KEYS else FIELD_HELP[key]


def key_default(key: str) -> Any:
    """The default of a config key (``dataclasses.MISSING`` for ``env_id``)."""
    if key in REPLAY_KEYS:
        return getattr(ReplayOptions(), REPLAY_KEYS[key])
    f = next(f for f in dataclasses.fields(TrainConfig) if f.name == key)
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def variant_name(replay: str, cluster_priority: str | None) -> str:
    """The Table I variant name of a replay scheme (``"per"`` is the baseline)."""
    if replay == "per":
        return "baseline"
    if replay == "how+why" and cluster_priority is None:
        return "how+why-sans-simplicity"
    return replay


def _coerce(name: str, value: Any) -> Any:
    # YAML and the command line write 2e6 and 1_000 for integers; accept integral floats.
    if name in _INT_FIELDS and isinstance(value, float) and value.is_integer():
        return int(value)
    if name in _INT_FIELDS and isinstance(value, str):
        try:
            number = float(value.replace("_", ""))
        except ValueError:
            return value
        return int(number) if number.is_integer() else value
    if name in _FLOAT_FIELDS and isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    if name == "cluster_priority" and isinstance(value, str) and value.lower() in ("none", "null"):
        return None
    return value



def coerce_like(value: Any, default: Any) -> Any:
    """``value`` converted to the type of ``default`` when it is a number written as text."""
    if isinstance(value, str) and isinstance(default, int | float) and not isinstance(
        default, bool
    ):
        try:
            number = float(value.replace("_", ""))
        except ValueError:
            return value
        return int(number) if isinstance(default, int) and number.is_integer() else number
    return value


# The most copies of a task one vector env steps (xaer's benchmarks use up to 4,096).
MAX_NUM_ENVS = 2**16
# Config keys that differ between runs without changing what is learned.
BOOKKEEPING_FIELDS = frozenset({"seed", "device", "threads", "progress", "tensorboard",
                                "log_interval", "checkpoint_interval", "track",
                                "wandb_project", "wandb_entity"})
# Fields a resumed run may change (``xaer train --resume RUN --threads 2``): how it runs and
# logs, not what it learns (other thread counts may change the last bits of torch's sums).
RESUME_SETTINGS = ("threads", "progress", "tensorboard", "log_interval", "checkpoint_interval",
                   "track", "wandb_project", "wandb_entity")
# Fields the agent also takes as a hyperparameter: the top-level value is passed on.
_SHARED_WITH_AGENT = ("batch_size",)
_FLOAT_FIELDS = {"xi", "alpha", "beta", "eps"}
_INT_FIELDS = {
    "seed", "total_steps", "num_envs", "buffer_size", "learning_starts", "batch_size",
    "train_every", "gradient_steps", "how_window", "log_interval", "checkpoint_interval",
    "threads",
}


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _buffer_class_path(value: Any) -> str | None:
    """The import path of a ``replay_buffer_class`` value (checked for form, not imported:
    reading a run folder's config runs no code)."""
    if value is None:
        return None
    if isinstance(value, type):
        return f"{value.__module__}:{value.__qualname__}"
    if not isinstance(value, str):
        raise ConfigError("replay_buffer_class must be a class or an import path "
                          f"'package.module:Class', got {value!r}")
    module, sep, qualname = value.partition(":") if ":" in value else value.rpartition(".")
    if not sep or not module or not qualname or not all(
            part.isidentifier() for part in (*module.split("."), *qualname.split("."))):
        raise ConfigError(f"replay_buffer_class {value!r} is not an import path like "
                          "'package.module:Class' or 'package.module.Class'")
    return value


def _integer(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{name} must be >= {minimum}, got {value}")


def _choice(name: str, value: Any, choices: tuple) -> None:
    if value not in choices:
        raise ConfigError(f"unknown {name} {value!r}; choose one of {list(choices)}")
