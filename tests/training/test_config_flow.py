"""A run's config, followed through ``train``: resolved in one pass, then handed once to each
module that needs it (builders, the run folder, the logs, the loop), never back and forth."""

import sys

from xaer.replay.options import ReplayOptions
from xaer.training.config import TrainConfig
from xaer.training.train import train


def _follow(config, run_dir):
    """The xaer functions that received ``config`` or a replay-options record, in call order,
    as (module, function, calling module)."""
    calls = []

    def profile(frame, event, arg):
        if event != "call" or not frame.f_globals.get("__name__", "").startswith("xaer"):
            return
        code = frame.f_code
        names = code.co_varnames[:code.co_argcount + code.co_kwonlyargcount]
        if any(isinstance(frame.f_locals.get(n), (TrainConfig, ReplayOptions)) for n in names):
            caller = frame.f_back.f_globals.get("__name__", "") if frame.f_back else ""
            calls.append((frame.f_globals["__name__"], code.co_name, caller))

    sys.setprofile(profile)
    try:
        train(config, run_dir)
    finally:
        sys.setprofile(None)
    return calls


def _visits(calls):
    """The modules in the order the config reached them, a module's consecutive calls as one
    visit."""
    modules = []
    for module, _, _ in calls:
        if not modules or modules[-1] != module:
            modules.append(module)
    return modules


def test_the_config_enters_each_training_module_once(tmp_path):
    config = TrainConfig(env_id="xaer/GridDrive-Easy-v0", algo="dqn", variant="how+why",
                         total_steps=512, num_envs=8, buffer_size=256, learning_starts=64,
                         batch_size=32, train_every=64, log_interval=256,
                         checkpoint_interval=256, tensorboard=False, progress=False,
                         threads=1, agent={"hidden_sizes": [16]})
    calls = _follow(config, tmp_path / "run")
    visits = _visits(calls)
    for module in ("training.builders", "training.runs", "training.run_logs", "training.loop",
                   "replay.explanation_aware", "replay.clustered"):
        assert visits.count(f"xaer.{module}") == 1, visits
    # The replay options are built with the resolved config, and checked once, by the
    # buffer's engine, which takes the record itself.
    checking = {(caller, function) for module, function, caller in calls
                if module == "xaer.replay.options" and caller not in (module, "dataclasses")}
    assert checking == {("xaer.replay.clustered", "require_set"),
                        ("xaer.replay.clustered", "needs_explanations")}, checking
    # Resolution builds the run's config once, with no intermediate copies.
    built = [c for c in calls if c[0] == "xaer.training.config" and c[1] == "__init__"]
    assert len(built) == 1, built
    # Only train itself calls into the config module: to check that the budget learns and
    # resolve it; the run folder, to write it once (config.yaml; checkpoints repeat that
    # record).
    entering = {(caller, function) for module, function, caller in calls
                if module == "xaer.training.config" and caller != module
                and caller != "dataclasses"}
    assert entering == {("xaer.training.train", "learning_budget_error"),
                        ("xaer.training.train", "run_value"),
                        ("xaer.training.train", "resolved"),
                        ("xaer.training.runs", "to_dict")}, entering
    # Every other module is entered from one module only.
    callers = {}
    for module, _, caller in calls:
        if caller != module and caller != "dataclasses":
            callers.setdefault(module, set()).add(caller)
    for module, sources in callers.items():
        if module not in ("xaer.training.config", "xaer.replay.options"):
            assert len(sources) == 1, (module, sources)
