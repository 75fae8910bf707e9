"""The ``xaer grid`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.grid.local`, whose docstring is the command's help."""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
from pathlib import Path
from typing import Any

import xaer.grid.local
from xaer.commands.config_options import parse_key_value
from xaer.commands.help import command_parser, description
from xaer.grid.local import (
    BACKENDS,
    RAY_OPTIONS,
    Progress,
    check_learns,
    machine_plan,
    plan,
    run_grid,
    steps_left,
)
from xaer.training import runs
from xaer.training.config import (
    SCHEME_VARIANTS,
    VARIANTS,
    ConfigError,
    TrainConfig,
)
from xaer.training.projection import clock_text
from xaer.training.runs import GridRun
from xaer.training.train import stored_differences


def _workers(text: str | None) -> int | None:
    """``--workers``: a positive count, or None (not given, or ``auto``: :func:`main` plans
    the count)."""
    if text is None or text == "auto":
        return None
    try:
        workers = int(text)
    except ValueError:
        raise ConfigError(f"--workers takes a positive count or auto, got {text!r}") from None
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    return workers


def _split(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def parse_seeds(text: str) -> list[int]:
    """``"3"`` → seeds 0, 1, 2; ``"0,4,7"`` → exactly those."""
    try:
        seeds = [int(s) for s in _split(text)] if "," in text else list(range(int(text)))
    except ValueError:
        raise ConfigError(f"--seeds expects a count or a comma list of seeds, got {text!r}"
                          ) from None
    if not seeds or min(seeds) < 0:
        raise ConfigError(f"--seeds must name at least one non-negative seed, got {text!r}")
    return seeds


def build_parser(prog: str = "xaer grid") -> argparse.ArgumentParser:
    """``xaer grid``'s options."""
    parser = command_parser(
        prog, description(xaer.grid.local.__doc__),
        "xaer grid --tasks xaer/GridDrive-Easy-v0 --variants baseline,how+why --seeds 3 "
        "--steps 2e6 --workers auto",
        "xaer grid --tasks xaer/GraphDrive-Medium-v0 --algos sac --seeds 0,4,7 --steps 1e6 "
        "--root runs/sac --set num_envs=64",
        "xaer grid --tasks xaer/GridDrive-Easy-v0 --steps 2e6 --dry-run   # list the runs")
    # xaer grid's own options, alike other commands' only as argparse calls.
    parser.add_argument("--tasks", required=True, help="comma list of env ids")
    parser.add_argument("--algos", default="auto",
                        help="comma list of dqn,td3,sac, or auto (DQN on GridDrive, TD3 and "
                             "SAC on GraphDrive; the default)")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help=f"comma list of {', '.join(VARIANTS)}, or a scheme's own: "
                             f"{', '.join(SCHEME_VARIANTS)} (default: Table I's)")
    parser.add_argument("--seeds", default="1", help="a count N (seeds 0..N-1) or a comma list")
    parser.add_argument("--steps", required=True, help="env steps per run, e.g. 2e6")
    parser.add_argument("--workers", default=None, metavar="N|auto",
                        help="local: processes (default 1), or auto: one per core up to "
                             "the runs left, the spare cores as torch threads; ray: most "
                             "trials at once (default: as many as the cluster's resources "
                             "hold)")
    parser.add_argument("--root", default="runs/grid",
                        help="folder of the run folders (ray on several nodes: a folder "
                             "every node sees at the same path)")
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help='local: a process pool on this machine (the default); ray: one '
                             'Ray Tune trial per run (pip install "xaer[ray]")')
    ray = parser.add_argument_group("ray backend")
    ray.add_argument("--address", metavar="auto|HOST:PORT",
                     help="the Ray cluster to join: auto (RAY_ADDRESS or the one `ray start` "
                          "began here) or HOST:PORT; default: start a local Ray instance")
    ray.add_argument("--cpus-per-run", type=float, metavar="N",
                     help="CPUs each trial reserves, also its torch threads (default 1)")
    ray.add_argument("--gpus-per-run", type=float, metavar="N",
                     help="GPUs each trial reserves, fractions allowed; above 0 the runs "
                          "default to device=cuda (default 0)")
    ray.add_argument("--retries", type=int, metavar="N",
                     help="times Tune restarts a failed trial, which resumes from its "
                          "checkpoint (default 3)")
    parser.add_argument("--config", metavar="FILE.yaml",
                        help="other config fields shared by every run (YAML)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="another config field shared by every run (repeatable)")
    parser.add_argument("--force", action="store_true",
                        help="replace run folders that hold a run of other settings than the "
                             "grid's (by default they are reported as 'differs' and left "
                             "alone; local backend)")
    parser.add_argument("--progress-every", type=float, default=60.0, metavar="SECONDS",
                        help="on a terminal, live bars of the running runs (steps, steps/s, "
                             "time left) and of the runs done; otherwise a progress line this "
                             "often (local backend; 0: neither; default 60)")
    parser.add_argument("--dry-run", action="store_true", help="list the runs and exit")
    return parser


def main(argv: list[str] | None = None, prog: str = "xaer grid") -> int:
    """``xaer grid --tasks ... --steps S [--algos ...] [--variants ...] [--seeds N] ...``."""
    args = build_parser(prog).parse_args(argv)
    try:
        ray_options, workers, grid = _planned(args)
        started = False
        if ray_options is not None and not args.dry_run:
            from xaer.grid import ray_backend

            started = ray_backend.connect(ray_options["address"])
    except (ConfigError, OSError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"{len(grid)} runs under {args.root}, {steps_left(grid):,} env steps to go",
          flush=True)
    if ray_options is None and not args.dry_run and args.progress_every > 0:
        print(f"projected wall time: after the grid's first "
              f"{clock_text(Progress.CALIBRATION_S)}, from the rates its runs reach on this "
              "machine", flush=True)
    if args.dry_run:
        _print_plan(grid)
        return 0
    try:
        outcomes = _run(args, grid, ray_options, workers)
    except KeyboardInterrupt as stop:
        so_far: dict[Path, str] = getattr(stop, "outcomes", {})
        finished = sum(1 for o in so_far.values() if "complete" in o)
        command = shlex.join(["xaer", "grid", *(sys.argv[1:] if argv is None else argv)])
        print(f"interrupted: {finished} of {len(grid)} runs complete; continue with: "
              f"{command}", file=sys.stderr)
        return 130
    except (runs.RunBusyError, runs.LinkError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if started:
            import ray

            ray.shutdown()
    failed = [p for p, o in outcomes.items() if o.startswith(("failed", "differs"))]
    print(f"{len(grid) - len(failed)} of {len(grid)} runs ok", flush=True)
    return 1 if failed else 0


def _planned(args: argparse.Namespace
             ) -> tuple[dict[str, Any] | None, int | None, list[GridRun]]:
    """The options checked (each wrong one a ``ConfigError``) and the grid planned: the ray
    backend's options (None: local), the workers (None: the default) and the runs. With
    ``--workers auto`` the workers and torch threads come from the runs left and the cores
    (printed)."""
    ray_options = _ray_options(args)
    workers = _workers(args.workers)
    auto_workers = args.workers == "auto"
    if args.force and ray_options is not None:
        raise ConfigError("--force is for the local backend")
    if auto_workers and ray_options is not None:
        raise ConfigError("--workers auto is for the local backend; with ray, leave it "
                          "out to run as many trials as the cluster holds")
    cores = os.cpu_count() or 1
    base = _shared_fields(args, ray_options, workers, cores)
    algos = "auto" if args.algos == "auto" else _split(args.algos)

    def make_plan() -> list[GridRun]:
        return plan(_split(args.tasks), algos, _split(args.variants),
                    parse_seeds(args.seeds), int(float(args.steps)), args.root,
                    {k: v for k, v in TrainConfig.from_dict(
                        {"env_id": "-", **base}).to_dict().items() if k in base})

    if auto_workers:
        left = sum(1 for cell in make_plan() if not runs.is_complete(cell.run_dir))
        workers, threads = machine_plan(left, cores)
        if "threads" in base:
            workers = max(1, min(workers, cores // max(1, int(base["threads"]))))
        base.setdefault("threads", threads)
        print(f"plan: {left} run(s) to do, {workers} worker(s) × {base['threads']} torch "
              f"thread(s) on {cores} core(s)", flush=True)
    grid = make_plan()
    if ray_options is not None and not args.dry_run:
        from xaer.grid import ray_backend

        ray_backend.check_resources(ray_options["cpus_per_run"], ray_options["gpus_per_run"],
                                    ray_options["retries"], workers)
    check_learns(grid)
    return ray_options, workers, grid


def _run(args: argparse.Namespace, grid: list[GridRun], ray_options: dict[str, Any] | None,
         workers: int | None) -> dict[Path, str]:
    """Run the grid on its backend: the local pool under the root's grid lock, or Ray
    Tune; the outcome per run."""
    if ray_options is not None:
        from xaer.grid import ray_backend

        return ray_backend.run_grid_ray(grid, ray_options["cpus_per_run"],
                                        ray_options["gpus_per_run"], ray_options["retries"],
                                        workers)
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        # started in the background (`xaer grid ... &` leaves SIGINT ignored): a SIGINT
        # sent to the grid stops it all the same, as it stops each run's loop
        signal.signal(signal.SIGINT, signal.default_int_handler)
    Path(args.root).mkdir(parents=True, exist_ok=True)
    with runs.run_lock(args.root, "grid"):
        return run_grid(grid, workers or 1, args.force, args.progress_every)


def _shared_fields(args: argparse.Namespace, ray_options: dict[str, Any] | None,
                   workers: int | None, cores: int) -> dict[str, Any]:
    """The config fields every run of the grid shares: ``--config``, then ``--set``, then the
    defaults a grid gives (no progress bars; torch threads from the cores per worker, or
    the trial's CPUs; ``device: cuda`` for trials with a GPU)."""
    import yaml

    base: dict[str, Any] = {}
    if args.config:
        base.update(yaml.safe_load(Path(args.config).read_text()) or {})
    base.update(dict(parse_key_value(item, "set") for item in args.set))
    base.setdefault("progress", False)
    if ray_options is None and args.workers != "auto":
        base.setdefault("threads", max(1, cores // (workers or 1)))
    elif ray_options is not None:
        base.setdefault("threads", max(1, int(ray_options["cpus_per_run"])))
        if ray_options["gpus_per_run"] > 0:
            base.setdefault("device", "cuda")
    return base


def _print_plan(grid: list[GridRun]) -> None:
    """``--dry-run``: each run folder and where it stands (or how it differs)."""
    for cell in grid:
        state = runs.read_status(cell.run_dir) if cell.run_dir.exists() else None
        done = "complete" if state and state.complete else (
            f"at step {state.steps_done}" if state else "not started")
        differences = stored_differences(cell.config, cell.run_dir)
        if differences:
            done += f", differs: {'; '.join(differences)}"
        print(f"{cell.run_dir}: {done}")


def _ray_options(args: argparse.Namespace) -> dict[str, Any] | None:
    """The ray backend's options with their defaults (None for the local backend, where
    giving one is an error)."""
    given = {name: getattr(args, name) for name in RAY_OPTIONS
             if getattr(args, name) is not None}
    if args.backend != "ray":
        if given:
            flags = ", ".join("--" + name.replace("_", "-") for name in given)
            raise ConfigError(f"{flags} belong(s) to --backend ray")
        return None
    return {**RAY_OPTIONS, **given}
