"""``xaer grid --backend ray``: every cell of a grid as one Ray Tune trial.

Each trial runs :func:`xaer.training.train.run_one` on its run folder (an absolute path
under ``--root``, which several nodes must share), so a complete run is skipped, a
checkpointed one resumed and a new one trained, exactly as with the local process pool. A
trial whose worker dies is restarted by Tune (``retries`` times) and resumes from the run's
last checkpoint; rerunning the same command does the same for whatever is left.

Ctrl-C reaches only the driver (Ray's workers block SIGINT, and a trial runs in a thread of
its worker, where xaer's own SIGINT handler cannot be installed). The driver therefore runs
Tune in a background thread and answers the first Ctrl-C by setting a stop flag, a small Ray
actor that every trial polls from ``train``'s callback: each running run writes a checkpoint
and returns, trials not started yet return at once, and the grid ends with
``KeyboardInterrupt``. A second Ctrl-C aborts at once (runs keep their last checkpoint).

RLlib is not used (``ray[rllib]`` pins an older gymnasium); Ray Tune only schedules runs.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from xaer.training.config import ConfigError
from xaer.training.runs import GridRun

INSTALL_HINT = 'pip install "xaer[ray]"'
STOP_POLL_S = 0.5  # how often a running trial asks whether the grid was told to stop
CONNECT_TIMEOUT_S = 5.0
TUNE_FOLDER = "_tune"  # Tune's own experiment records, beside the run folders
NOT_STARTED = "not started (grid stopped)"


class RayError(ConfigError):
    """Ray Tune is not installed, or the cluster named by ``--address`` cannot be reached."""


def import_ray() -> tuple[Any, Any]:
    """``ray`` and ``ray.tune``, or a :class:`RayError` that says how to install them."""
    try:
        import ray
        from ray import tune
    except ImportError as exc:
        raise RayError(f"--backend ray needs Ray Tune, which is not installed ({exc}); "
                       f"{INSTALL_HINT}") from None
    return ray, tune


def check_resources(cpus_per_run: float, gpus_per_run: float, retries: int,
                    max_concurrent: int | None) -> None:
    """Raise :class:`ConfigError` for resources a trial cannot have."""
    if not cpus_per_run > 0:
        raise ConfigError(f"--cpus-per-run must be > 0, got {cpus_per_run:g}")
    if not gpus_per_run >= 0:
        raise ConfigError(f"--gpus-per-run must be >= 0, got {gpus_per_run:g}")
    if retries < 0:
        raise ConfigError(f"--retries must be >= 0, got {retries}")
    if max_concurrent is not None and max_concurrent < 1:
        raise ConfigError(f"--workers must be >= 1, got {max_concurrent}")


def connect(address: str | None = None) -> bool:
    """Join Ray: ``None`` starts a local instance on this machine, ``"auto"`` joins the
    running cluster (``RAY_ADDRESS`` or the one ``ray start`` began here), ``HOST:PORT`` (or
    ``ray://HOST:PORT``) that cluster. Nothing is done if Ray is initialised already (e.g. by
    ``ray.init(num_cpus=2)``). Returns whether this call connected (the caller shuts down)."""
    ray, _ = import_ray()
    if ray.is_initialized():
        return False
    if address not in (None, "auto", "local"):
        _check_reachable(address)
    try:
        ray.init(address="local" if address is None else address,
                 logging_level="WARNING", include_dashboard=False if address is None else None)
    except (ConnectionError, TimeoutError, RuntimeError, ValueError) as exc:
        raise RayError(f"cannot connect to Ray at --address {address}: {exc}") from None
    return True


def _check_reachable(address: str) -> None:
    """Fail fast, with a clear message, when nothing listens at HOST:PORT (``ray.init``
    itself waits a minute or more for an absent cluster)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise RayError(f"--address expects auto or HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise RayError(f"cannot reach a Ray cluster at --address {address}: {exc}") from None


class StopFlag:
    """The grid's stop request, held by a Ray actor that every trial can ask."""

    def __init__(self) -> None:
        self._stop = False

    def set(self) -> None:
        """Ask every trial to checkpoint and return."""
        self._stop = True

    def is_set(self) -> bool:
        """Whether the grid was told to stop."""
        return self._stop


class _StopPoll:
    """``train``'s callback in a trial: True once the flag is set (asked every STOP_POLL_S)."""

    def __init__(self, flag: Any) -> None:
        self.flag, self.stop, self.next_poll = flag, False, 0.0

    def __call__(self, record: Any = None) -> bool:
        """Whether the grid asked to stop (``record``: the loop's StepRecord, unused)."""
        now = time.monotonic()
        if not self.stop and now >= self.next_poll:
            import ray

            self.stop = bool(ray.get(self.flag.is_set.remote()))
            self.next_poll = now + STOP_POLL_S
        return self.stop


def _trial(params: dict[str, Any], stop_flag: Any) -> None:
    """One Tune trial: bring one run folder to completion (or to a checkpoint on stop).

    xaer's own errors (a config, task or checkpoint that cannot work) are reported as the
    outcome, not raised, so that Tune does not retry what would fail the same way; anything
    else (a crash, a lost node) is raised and retried.
    """
    from ray import tune

    from xaer.training import runs
    from xaer.training.builders import TrainError
    from xaer.training.config import TrainConfig
    from xaer.training.train import run_one

    run_dir = Path(params["cell"]["run_dir"])
    poll = _StopPoll(stop_flag)
    if poll():
        outcome = NOT_STARTED
    else:
        try:
            outcome = run_one(TrainConfig.from_dict(params["cell"]["config"]), run_dir,
                              callback=poll)
        except (ConfigError, TrainError, runs.CheckpointError) as exc:
            outcome = f"failed: {type(exc).__name__}: {exc}"
    tune.report({"outcome": outcome, "steps_done": runs.read_status(run_dir).steps_done})


def run_grid_ray(grid: Sequence[GridRun], cpus_per_run: float = 1.0,
                 gpus_per_run: float = 0.0, retries: int = 3,
                 max_concurrent: int | None = None, address: str | None = None
                 ) -> dict[Path, str]:
    """Run every cell of ``grid`` as a Ray Tune trial with ``cpus_per_run`` CPUs and
    ``gpus_per_run`` GPUs (fractions allowed); outcome per run, as ``grid.run_grid`` gives.

    Complete runs are skipped here without a trial. ``retries``: how often Tune restarts a
    trial whose worker failed (it resumes from the run's checkpoint). ``max_concurrent``:
    most trials at once (default: as many as the cluster's resources hold). Ray is joined
    with :func:`connect` (``address``) unless it is initialised already. Ctrl-C: every
    running run checkpoints, then ``KeyboardInterrupt`` is raised.
    """
    check_resources(cpus_per_run, gpus_per_run, retries, max_concurrent)
    ray, tune = import_ray()
    outcomes: dict[Path, str] = {}
    cells = _cells_to_run(grid, outcomes)
    if not cells:
        return outcomes
    # Tune's own result loggers would duplicate what every run writes, and its TensorBoard
    # hint would point at Tune's records instead of the runs' own tb/ folders
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    started = connect(address)
    try:
        flag = ray.remote(num_cpus=0)(StopFlag).remote()
        tuner = _tuner(tune, cells, flag, {"cpu": cpus_per_run, "gpu": gpus_per_run}, retries,
                       max_concurrent)
        results, interrupted = _fit(tuner, flag)
        _read_outcomes(results, cells, grid, outcomes)
    finally:
        if started:
            ray.shutdown()
    if interrupted:
        raise KeyboardInterrupt
    return {cell.run_dir: outcomes[cell.run_dir] for cell in grid}


def _cells_to_run(grid: Sequence[GridRun], outcomes: dict[Path, str]) -> list[dict[str, Any]]:
    """Each trial's ``{"config": its to_dict(), "run_dir"}`` for the runs not complete; the
    complete ones are reported and get ``"skipped (complete)"`` in ``outcomes``."""
    from xaer.training import runs

    cells: list[dict[str, Any]] = []
    for cell in grid:
        run_dir = cell.run_dir.resolve()
        if runs.is_complete(run_dir):
            outcomes[cell.run_dir] = "skipped (complete)"
            print(f"{cell.run_dir}: {outcomes[cell.run_dir]}", flush=True)
        else:
            cells.append({"config": cell.config.to_dict(), "run_dir": str(run_dir)})
    return cells


def _tuner(tune: Any, cells: list[dict[str, Any]], flag: Any, resources: dict[str, float],
           retries: int, max_concurrent: int | None) -> Any:
    """The Tune experiment of one trial per cell, its records under the runs' common parent
    folder (whose TensorBoard command is printed)."""
    parents = {str(Path(c["run_dir"]).parent) for c in cells}
    root = Path(os.path.commonpath(sorted(parents)))
    print(f"TensorBoard of the runs: tensorboard --logdir {root}", flush=True)
    storage = root / TUNE_FOLDER
    return tune.Tuner(
        tune.with_resources(tune.with_parameters(_trial, stop_flag=flag), resources),
        param_space={"cell": tune.grid_search(cells)},
        tune_config=tune.TuneConfig(
            max_concurrent_trials=max_concurrent, reuse_actors=False,
            trial_name_creator=_trial_name, trial_dirname_creator=_trial_name),
        run_config=tune.RunConfig(
            name=time.strftime("xaer-grid-%Y-%m-%d_%H-%M-%S"), storage_path=str(storage),
            failure_config=tune.FailureConfig(max_failures=retries), verbose=0,
            callbacks=[_printer(tune)]),
    )


def _fit(tuner: Any, flag: Any) -> tuple[Any, bool]:
    """``tuner.fit()`` off the main thread (Tune installs no SIGINT handler there), Ctrl-C
    handled by :func:`_wait`: its results, and whether the grid was interrupted."""
    box: dict[str, Any] = {}
    done = threading.Event()

    def fit() -> None:
        try:
            box["results"] = tuner.fit()
        except BaseException as exc:  # re-raised in the calling thread
            box["error"] = exc
        finally:
            done.set()

    threading.Thread(target=fit, name="xaer-grid-tune", daemon=True).start()
    interrupted = _wait(done, flag)
    if "error" in box:
        raise box["error"]
    return box["results"], interrupted


def _read_outcomes(results: Any, cells: list[dict[str, Any]], grid: Sequence[GridRun],
                   outcomes: dict[Path, str]) -> None:
    """Each trial's outcome into ``outcomes``, under the grid's own path of its run folder;
    a trial that never reported at all has failed."""
    by_dir = {Path(c["run_dir"]): c for c in cells}
    for result in results:
        run_dir = Path(result.config["cell"]["run_dir"])
        if result.error is not None:
            outcome = f"failed: {_last_line(result.error)}"
        else:
            outcome = (result.metrics or {}).get("outcome", "failed: no result reported")
        by_dir.pop(run_dir, None)
        outcomes[_original(grid, run_dir)] = outcome
    for run_dir in by_dir:
        outcomes[_original(grid, run_dir)] = "failed: no result reported"


def _wait(done: threading.Event, flag: Any) -> bool:
    """Wait for Tune to finish; the first Ctrl-C sets the stop flag and waits on, a second
    aborts. Returns whether the grid was interrupted. (An event, not ``Thread.join``: a
    join interrupted by Ctrl-C can leave ``is_alive()`` false for a running thread.)"""
    interrupted = False
    while True:
        try:
            while not done.wait(0.25):
                pass
            return interrupted
        except KeyboardInterrupt:
            if interrupted:
                raise
            interrupted = True
            print("stopping: every running run writes a checkpoint (Ctrl-C again aborts)",
                  file=sys.stderr, flush=True)
            flag.set.remote()


def _trial_name(trial: Any) -> str:
    """A trial's name and folder: its run folder's name (and Tune's trial id)."""
    return f"{Path(trial.config['cell']['run_dir']).name}_{trial.trial_id}"


def _original(grid: Sequence[GridRun], run_dir: Path) -> Path:
    """The grid's own (maybe relative) path of a resolved run folder."""
    return next(cell.run_dir for cell in grid if cell.run_dir.resolve() == run_dir)


def _last_line(error: BaseException) -> str:
    """The last line of a trial error's message (Tune wraps the cause in a traceback)."""
    lines = [line for line in str(error).strip().splitlines() if line.strip()]
    return lines[-1].strip() if lines else type(error).__name__


def _printer(tune: Any) -> Any:
    """A Tune callback that prints each run's outcome as its trial ends (like the pool)."""

    class _PrintOutcome(tune.Callback):
        def on_trial_result(self, iteration: int, trials: list, trial: Any, result: dict,
                            **info: Any) -> None:
            if "outcome" in result:
                print(f"{trial.config['cell']['run_dir']}: {result['outcome']}", flush=True)

        def on_trial_recover(self, iteration: int, trials: list, trial: Any,
                             **info: Any) -> None:
            print(f"{trial.config['cell']['run_dir']}: trial failed, retrying (it resumes "
                  "from its checkpoint)", flush=True)

        def on_trial_error(self, iteration: int, trials: list, trial: Any,
                           **info: Any) -> None:
            print(f"{trial.config['cell']['run_dir']}: failed after retries", flush=True)

    return _PrintOutcome()
