"""A run's config, followed through ``train``: resolved in one pass, then handed once to each
module that needs it (builders, the run folder, the logs, the loop), never back and forth."""

import sys

from xaer.replay.options import ReplayOptions
from xaer.training.config import TrainConfig
from xaer.training.train import train


def _follow(config, run_dir, kinds=(TrainConfig, ReplayOptions)):
    """The xaer functions that received an argument of one of ``kinds`` (by default the config
    or a replay-options record), in call order, as (module, function, calling module, the
    kinds' names it received)."""
    calls = []

    def profile(frame, event, arg):
        if event != "call" or not frame.f_globals.get("__name__", "").startswith("xaer"):
            return
        code = frame.f_code
        names = code.co_varnames[:code.co_argcount + code.co_kwonlyargcount]
        received = tuple(type(frame.f_locals.get(n)).__name__ for n in names
                         if isinstance(frame.f_locals.get(n), kinds))
        if received:
            caller = frame.f_back.f_globals.get("__name__", "") if frame.f_back else ""
            calls.append((frame.f_globals["__name__"], code.co_name, caller, received))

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
    for module, *_ in calls:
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
    checking = {(caller, function) for module, function, caller, _ in calls
                if module == "xaer.replay.options" and caller not in (module, "dataclasses")}
    assert checking == {("xaer.replay.clustered", "require_set"),
                        ("xaer.replay.clustered", "needs_explanations")}, checking
    # Resolution builds the run's config once, with no intermediate copies.
    built = [c for c in calls if c[0] == "xaer.training.config" and c[1] == "__init__"]
    assert len(built) == 1, built
    # Train hands the config to the config module once, to resolve it (the budget checked
    # there too); after that only the resolved record's own to_dict is called, by the run
    # folder, which writes it once (config.yaml; checkpoints repeat that record).
    entering = [(caller, function) for module, function, caller, _ in calls
                if module == "xaer.training.config" and caller != module
                and caller != "dataclasses"]
    assert entering == [("xaer.training.train", "resolve"),
                        ("xaer.training.runs", "to_dict")], entering
    # Every other module is entered from one module only.
    callers = {}
    for module, _, caller, _ in calls:
        if caller != module and caller != "dataclasses":
            callers.setdefault(module, set()).add(caller)
    for module, sources in callers.items():
        if module not in ("xaer.training.config", "xaer.replay.options"):
            assert len(sources) == 1, (module, sources)


def test_the_loop_gets_one_config(tmp_path):
    """The training loop is handed the resolved config once, as the record itself: the run
    folder's record of it (``RunRecord``, what checkpoints repeat) goes to the checkpoint
    writer, never into the loop."""
    from xaer.training.runs import RunRecord

    config = TrainConfig(env_id="CartPole-v1", algo="dqn", variant="how", total_steps=256,
                         num_envs=4, buffer_size=256, learning_starts=64, batch_size=32,
                         train_every=64, log_interval=128, checkpoint_interval=128,
                         tensorboard=False, progress=False, threads=1,
                         agent={"hidden_sizes": [16]})
    received = _follow(config, tmp_path / "run", (TrainConfig, RunRecord))
    loop = [(function, kinds) for module, function, _, kinds in received
            if module == "xaer.training.loop"]
    assert ("run_loop", ("TrainConfig",)) in loop
    assert all(kinds == ("TrainConfig",) for _, kinds in loop), loop
    holders = {(module, function) for module, function, _, kinds in received
               if "RunRecord" in kinds} - {("xaer.training.runs", "__init__")}  # its own
    assert holders == {("xaer.training.checkpoints", "__init__")}, holders
