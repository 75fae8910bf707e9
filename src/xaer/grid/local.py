"""A grid of independent runs (task × algo × variant × seed), spread over processes.

``xaer grid --tasks xaer/GridDrive-Medium-v0 --variants baseline,how+why --seeds 3
--steps 2e6 --workers 2 --root runs/grid``: one run folder per combination, named
``<task>__<algo>__<variant>__seed<seed>`` under ``--root``; complete runs are skipped,
interrupted ones resumed from their checkpoint, so the same command can be rerun until the
whole grid is done. ``--backend ray`` runs the cells as Ray Tune trials on a cluster
(``xaer.grid.ray_backend``).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

from xaer.training import runs
from xaer.training.config import (
    ALGOS,
    SCHEME_VARIANTS,
    VARIANTS,
    ConfigError,
    TrainConfig,
    learning_budget_error,
    resolve,
)
from xaer.training.projection import clock_text
from xaer.training.runs import GridRun
from xaer.training.train import run_one

BACKENDS = ("local", "ray")
# The ray backend's own options (None when not given) and their defaults.
RAY_OPTIONS = {"address": None, "cpus_per_run": 1.0, "gpus_per_run": 0.0, "retries": 3}


def auto_algos(env_id: str) -> tuple[str, ...]:
    """The paper's agents for a task: DQN on GridDrive, TD3 and SAC on GraphDrive."""
    if "GridDrive" in env_id:
        return ("dqn",)
    if "GraphDrive" in env_id:
        return ("td3", "sac")
    raise ConfigError(f"--algos auto knows GridDrive and GraphDrive tasks, not {env_id!r}; "
                      f"name the algorithms ({', '.join(ALGOS)})")


def plan(tasks: Sequence[str], algos: Sequence[str] | str, variants: Sequence[str],
         seeds: Sequence[int], total_steps: int, root: str | Path,
         base: dict[str, Any] | None = None) -> list[GridRun]:
    """Every run of the grid, in a stable order; ``base`` holds the other config fields.
    Each run's config is resolved as far as it can be before its env exists (:func:`resolve`
    without the algorithm: the variant named, the preset's settings filled in)."""
    from xaer.training.train import run_name

    base = dict(base or {})
    for name in ("env_id", "algo", "variant", "seed", "total_steps", "replay",
                 "cluster_priority"):
        if name in base:
            raise ConfigError(f"the grid sets {name} itself; drop it from the base config")
    unknown = [v for v in variants if v not in (*VARIANTS, *SCHEME_VARIANTS)]
    if unknown:
        raise ConfigError(f"unknown variant(s) {unknown}; choose from "
                          f"{[*VARIANTS, *SCHEME_VARIANTS]}")
    out = []
    for task in tasks:
        task_algos = auto_algos(task) if algos == "auto" else tuple(algos)
        for algo in task_algos:
            if algo not in ALGOS:
                raise ConfigError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
            for variant in variants:
                for seed in seeds:
                    config = resolve(TrainConfig.from_dict(
                        {"env_id": task, "algo": algo, "variant": variant, "seed": seed,
                         "total_steps": total_steps, **base}, source="grid"), warn=False)
                    out.append(GridRun(config, Path(root) / run_name(config)))
    names = [r.run_dir for r in out]
    if len(set(names)) != len(names):
        raise ConfigError("the grid names the same run twice; remove duplicate tasks, "
                          "algorithms, variants or seeds")
    return out


class GridInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a grid; ``outcomes`` holds what its runs did until then."""

    def __init__(self, outcomes: dict[Path, str]) -> None:
        super().__init__("interrupted")
        self.outcomes = outcomes


def _worker(config_dict: dict[str, Any], run_dir: str, force: bool, conn: Any,
            grid_pid: int) -> None:
    """One run in its own spawned process; its outcome goes back through ``conn``. The
    worker stops (SIGTERM: a checkpoint, then exit) when its grid process ``grid_pid`` dies
    (:func:`stop_with_parent`)."""
    stop_with_parent(grid_pid)
    try:
        outcome = run_one(TrainConfig.from_dict(config_dict), Path(run_dir), force=force)
    except KeyboardInterrupt:  # a second Ctrl-C: stopped at once, no checkpoint
        outcome = "interrupted (resumes from its last checkpoint)"
    except Exception as exc:  # reported, and the other runs go on
        outcome = f"failed: {type(exc).__name__}: {exc}"
    with contextlib.suppress(OSError):  # a grid that died reads no outcome
        conn.send(outcome)
        conn.close()


PR_SET_PDEATHSIG = 1  # linux/prctl.h
WATCH_INTERVAL = 1.0  # seconds between a watchdog's looks at the parent, where prctl is not


def stop_with_parent(parent_pid: int) -> None:
    """Send this process one SIGTERM when ``parent_pid``, its parent, dies, so that a grid's
    workers do not train on after the grid was killed (SIGTERM stops a run's loop with a
    checkpoint, as Ctrl-C does). On Linux the kernel signals it (``prctl(PR_SET_PDEATHSIG)``:
    no thread, no delay), with SIGHUP, which a handler turns into that one SIGTERM: the
    kernel sends the parent-death signal once per thread of the dying parent the child is
    handed to, and a second SIGTERM would abort the run without its checkpoint. Elsewhere a
    daemon thread looks at ``os.getppid()`` every ``WATCH_INTERVAL`` seconds. A parent that
    died before this ran is caught either way."""
    stopped: list[bool] = []

    def parent_died(signum: int = 0, frame: Any = None) -> None:
        if not stopped:
            stopped.append(True)
            os.kill(os.getpid(), signal.SIGTERM)

    armed = False
    if sys.platform.startswith("linux"):
        import ctypes

        signal.signal(signal.SIGHUP, parent_died)
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGHUP), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:  # died before the kernel (or the thread) could watch
        parent_died()
        return
    if not armed:
        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(WATCH_INTERVAL)
            parent_died()

        threading.Thread(target=watch, name="xaer-grid-parent-watch", daemon=True).start()


class Progress:
    """What a grid's running runs are doing (steps, steps/s, time left), from a thread, so a
    long grid is never silent, and the grid's projected wall time, from rates measured on
    this machine. On a terminal: tqdm's nested bars, one per running run under a bar of runs
    done. Otherwise (a log file, ``make run`` piped): a plain line every ``interval``
    seconds.

    A run's rate is measured from when the grid first saw its step count at or past its
    ``learning_starts`` (collecting alone is several times faster than learning), so it is
    real from the second reading on. Once the grid has run ``CALIBRATION_S`` seconds, it
    prints its projected wall time (:meth:`projection`) and keeps it up to date beside the
    runs done."""

    POLL = 1.0  # seconds between readings of the runs' step counts
    CALIBRATION_S = 60.0  # seconds of the grid timed before it projects its wall time
    clock = staticmethod(time.monotonic)

    def __init__(self, total: int, interval: float, live: bool | None = None,
                 file: Any = None, workers: int = 1) -> None:
        self.total, self.interval, self.workers = total, interval, workers
        self.file = sys.stdout if file is None else file
        self.live = (interval > 0 and getattr(self.file, "isatty", lambda: False)()
                     if live is None else live)
        self.running: dict[Path, int] = {}  # run folder -> its step budget
        self.learning_from: dict[Path, int] = {}  # run folder -> its learning_starts
        self.left: dict[Path, int] = {}  # steps left of each run not finished (plan)
        self.done = 0
        self._first: dict[Path, tuple[float, int]] = {}  # first sighting: (time, steps)
        self._bars: dict[Path, Any] = {}
        self._total_bar: Any = None
        self._started = self.clock()
        self._projected = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def expect(self, grid: Sequence[GridRun]) -> None:
        """Note the runs of the grid and the steps each has left (for :meth:`projection`)."""
        for cell in grid:
            self.left[cell.run_dir] = max(0, cell.config.total_steps - _steps_done(cell))
            self.learning_from[cell.run_dir] = cell.config.learning_starts

    def start(self, run_dir: Path, budget: int) -> None:
        """A run starts."""
        self.running[run_dir] = budget

    def finish(self, run_dir: Path) -> None:
        """A run ended (its outcome reported)."""
        self.running.pop(run_dir, None)
        self.left.pop(run_dir, None)
        self.done += 1

    def __enter__(self) -> Progress:
        self._started = self.clock()
        if self.interval > 0:
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        if self._total_bar is not None:  # the last runs' outcomes: the bar shows them done
            self._total_bar.n = self.done
            self._total_bar.set_postfix_str("", refresh=False)
            self._total_bar.refresh()
        for bar in [*self._bars.values(), self._total_bar]:
            if bar is not None:
                bar.close()

    def report(self, text: str) -> None:
        """Print a grid message (a run's outcome) without breaking the live display."""
        if self.live:
            from tqdm import tqdm

            tqdm.write(text, file=self.file)
        else:
            print(text, file=self.file, flush=True)

    def readings(self) -> list[tuple[Path, int, int, float]]:
        """(run folder, steps, budget, steps/s) of every running run (rate 0 until a run
        has been seen twice, from its learning_starts on)."""
        now, out = self.clock(), []
        for run_dir, budget in list(self.running.items()):
            steps = runs.last_episode_step(run_dir)
            if steps >= min(self.learning_from.get(run_dir, 0), budget):
                then, before = self._first.setdefault(run_dir, (now, steps))
            else:
                then, before = now, steps
            rate = (steps - before) / (now - then) if now > then else 0.0
            out.append((run_dir, steps, budget, rate))
        return out

    def projection(self, readings: list[tuple[Path, int, int, float]] | None = None
                   ) -> tuple[float, float] | None:
        """The grid's projected time left in seconds and the rate it comes from (env steps/s
        of the running runs together), or None before ``CALIBRATION_S`` seconds or any
        rate: the steps every unfinished run has left, at the running runs' measured rates,
        and no less than the longest running run's own time left."""
        if self.clock() - self._started < self.CALIBRATION_S:
            return None
        readings = self.readings() if readings is None else readings
        measured = [(budget - steps, rate) for _, steps, budget, rate in readings if rate > 0]
        if not measured:
            return None
        running = {run_dir: max(0, budget - steps) for run_dir, steps, budget, _ in readings}
        steps_left = sum(running.get(run_dir, left) for run_dir, left in self.left.items())
        steps_left += sum(left for run_dir, left in running.items() if run_dir not in self.left)
        # the mean run's rate, times the runs that go side by side while enough are left
        slots = max(1, min(self.workers, max(len(self.left), len(running))))
        rate = sum(r for _, r in measured) / len(measured) * slots
        longest = max(max(0, left) / r for left, r in measured)
        return max(steps_left / rate, longest), rate

    def projection_text(self, readings: list[tuple[Path, int, int, float]] | None = None
                        ) -> str | None:
        """``about 2 h 05 min left`` (None before the grid has been timed)."""
        projected = self.projection(readings)
        return None if projected is None else f"about {clock_text(projected[0])} left"

    def line(self) -> str:
        """One line: every running run's steps, rate and time left, the runs done, and the
        grid's projected time left once measured."""
        parts = []
        readings = self.readings()
        for run_dir, steps, budget, rate in readings:
            left = f", {clock_text((budget - steps) / rate)} left" if rate > 0 else ""
            parts.append(f"{run_dir.name} {steps:,}/{budget:,} ({rate:,.0f} steps/s{left})")
        projected = self.projection_text(readings)
        grid = f" (grid: {projected})" if projected else ""
        return f"progress: {self.done} of {self.total} runs done{grid}; " + "; ".join(parts)

    def draw(self) -> None:
        """Update the live bars to the runs' current step counts."""
        from tqdm import tqdm

        if self._total_bar is None:
            self._total_bar = tqdm(total=self.total, desc="runs done", unit="run",
                                   position=0, file=self.file, dynamic_ncols=True)
        readings = self.readings()
        self._total_bar.n = self.done
        projected = self.projection_text(readings)
        if projected:
            self._total_bar.set_postfix_str(f"grid {projected}", refresh=False)
        self._total_bar.refresh()
        for run_dir in [d for d in self._bars if d not in self.running]:
            self._bars.pop(run_dir).close()
        for run_dir, steps, budget, _ in readings:
            bar = self._bars.get(run_dir)
            if bar is None:
                # smoothing 0: the average rate since the bar began, not a jumpy recent one
                bar = self._bars[run_dir] = tqdm(
                    total=budget, initial=steps, desc=run_dir.name, unit="step",
                    unit_scale=True, smoothing=0,
                    position=len(self._bars) + 1, leave=False, file=self.file,
                    dynamic_ncols=True)
            bar.update(steps - bar.n)  # tqdm's own rate and time left follow

    def _announce(self) -> None:
        """Print the projected wall time once, when it is first known."""
        if self._projected:
            return
        projected = self.projection()
        if projected is not None:
            self._projected = True
            left, rate = projected
            self.report(f"projected wall time: about {clock_text(left)} left, at "
                        f"{rate:,.0f} env steps/s ({self.workers} worker(s)) measured over "
                        f"the grid's first {clock_text(self.clock() - self._started)} "
                        "on this machine")

    def _loop(self) -> None:
        next_line = self.clock() + self.interval
        while not self._stop.wait(self.POLL if self.live else min(self.POLL * 10,
                                                                  self.interval)):
            if self.live:
                self.draw()
            elif self.clock() >= next_line:
                next_line += self.interval
                if self.running:
                    print(self.line(), file=self.file, flush=True)
            else:
                self.readings()  # first sightings, for the rates
            if self.running:
                self._announce()


def run_grid(grid: Sequence[GridRun], workers: int = 1, force: bool = False,
             progress_interval: float = 0.0) -> dict[Path, str]:

    """Run every cell (``workers`` spawned processes, one per run; 1 = in this process);
    outcome per run.

    A run that fails is reported as ``"failed: <error>"`` and the others go on, and so does a
    worker process that dies (killed, out of memory): only its own run fails. A folder holding
    a run of other settings is reported as ``"differs: ..."`` and left alone, or with
    ``force`` replaced. Ctrl-C reaches the runs too: each checkpoints and stops, no new run
    starts, and once they have stopped ``KeyboardInterrupt`` is raised; a second Ctrl-C
    stops the workers at once. ``progress_interval`` > 0 prints a progress line that often.
    """
    progress = Progress(len(grid), progress_interval, workers=workers)
    progress.expect(grid)
    with progress:
        return _run_grid(grid, workers, force, progress)


def _run_grid(grid: Sequence[GridRun], workers: int, force: bool, progress: Progress
              ) -> dict[Path, str]:
    outcomes: dict[Path, str] = {}
    if workers == 1:
        for cell in grid:
            progress.start(cell.run_dir, cell.config.total_steps)
            try:
                outcomes[cell.run_dir] = run_one(cell.config, cell.run_dir, force=force)
            except Exception as exc:  # reported, and the other runs go on
                outcomes[cell.run_dir] = f"failed: {type(exc).__name__}: {exc}"
            progress.report(f"{cell.run_dir}: {outcomes[cell.run_dir]}")
            progress.finish(cell.run_dir)
            if "stopped at step" in outcomes[cell.run_dir]:
                # a grid's runs stop early only at Ctrl-C (the loop checkpointed and
                # stopped): no further run starts
                raise GridInterrupted(outcomes)
        return outcomes
    context = multiprocessing.get_context("spawn")
    queue = list(grid)
    running: dict[Any, tuple[GridRun, Any]] = {}
    interrupted = False

    def collect(process: Any) -> bool:
        """Record a finished worker's outcome; whether its run stopped early, which a grid's
        runs do only at a SIGINT (their loop checkpointed and stopped)."""
        cell, conn = running.pop(process)
        try:
            outcome = conn.recv()
        except EOFError:  # it died before it could say how its run went
            outcome = (f"failed: its worker process died (exit code {process.exitcode}); "
                       "the other runs go on")
        conn.close()
        outcomes[cell.run_dir] = outcome
        progress.finish(cell.run_dir)
        progress.report(f"{cell.run_dir}: {outcome}")
        return "stopped at step" in outcome

    try:
        while running or (queue and not interrupted):
            try:
                while queue and len(running) < workers and not interrupted:
                    cell = queue.pop(0)
                    parent, child = context.Pipe(duplex=False)
                    process = context.Process(target=_worker, args=(
                        cell.config.to_dict(), str(cell.run_dir), force, child, os.getpid()))
                    process.start()
                    child.close()
                    running[process] = (cell, parent)
                    progress.start(cell.run_dir, cell.config.total_steps)
                wait([p.sentinel for p in running], timeout=1.0)
                for process in [p for p in running if not p.is_alive()]:
                    process.join()
                    # a run stopped by a SIGINT this process did not get (sent to the
                    # worker only): no new run starts either
                    interrupted = collect(process) or interrupted
            except KeyboardInterrupt:
                if interrupted:
                    raise
                interrupted = True  # the runs got it too: wait for their checkpoints
                print(f"interrupted: no new run starts; waiting for {len(running)} running "
                      "run(s) to checkpoint and stop (Ctrl-C again to stop them at once)",
                      file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        for process in running:
            process.terminate()
        for process in list(running):
            process.join()
            collect(process)
        raise GridInterrupted(outcomes) from None
    if interrupted:
        raise GridInterrupted(outcomes)
    return outcomes


def machine_plan(runs_left: int, cores: int) -> tuple[int, int]:
    """Workers and torch threads per run that fill ``cores`` without oversubscription: one
    worker per core (no more than there are runs), the cores left over shared out as
    threads."""
    workers = max(1, min(cores, runs_left))
    return workers, max(1, cores // workers)


def check_learns(grid: Sequence[GridRun]) -> None:
    """Refuse (:class:`ConfigError`) a grid with a run whose budget ends before its
    ``learning_starts``: it would take no gradient step (``train`` refuses it too)."""
    for cell in grid:
        config = cell.config
        reason = learning_budget_error(
            config, f"Give a budget past it (e.g. --steps {10 * config.learning_starts}) or "
            f"lower it (--set learning_starts=N, at least batch_size {config.batch_size})")
        if reason is not None:
            raise ConfigError(f"{cell.run_dir.name}: {reason}")


def steps_left(grid: Sequence[GridRun]) -> int:
    """The env steps the grid's runs have left (their budgets less the steps their
    status.json says are done; an unreadable status counts as not begun)."""
    return sum(max(0, cell.config.total_steps - _steps_done(cell)) for cell in grid)


def _steps_done(cell: GridRun) -> int:
    """The steps a grid run's status.json says are done (0 when unreadable: not begun)."""
    try:
        return runs.read_status(cell.run_dir).steps_done
    except (KeyError, TypeError, ValueError, OSError, runs.CheckpointError):
        return 0
