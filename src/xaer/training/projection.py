"""What a run says about its time: its budget when it starts and, once it has been timed on
this machine, its projected wall time.

No rate is taken from elsewhere (a benchmark table, another machine): the projection is the
run's own env steps per second over its first ``CALIBRATION_S`` seconds of learning (from
the first vector step at or past ``learning_starts``, since collecting alone is several
times faster than learning), so it holds for this machine, this config and this load.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from xaer.training.config import TrainConfig, key_default, resolved_field

CALIBRATION_S = 10.0  # seconds of learning timed before the projection is printed


def clock_text(seconds: float) -> str:
    """``42 s``, ``7 min``, ``3 h 05 min``, ``2 d 4 h``."""
    if seconds < 60:
        return f"{max(0, round(seconds))} s"
    minutes = int(seconds // 60)
    if minutes < 60:
        return f"{minutes} min"
    hours = minutes // 60
    if hours < 48:
        return f"{hours} h {minutes % 60:02d} min"
    return f"{hours // 24} d {hours % 24} h"


def learns(config: TrainConfig, end: int) -> bool:
    """Whether a run that goes on to step ``end`` takes a gradient step: its last vector
    step, the first multiple of ``num_envs`` at or past ``end``, reaches ``learning_starts``."""
    n = resolved_field(config.num_envs, "num_envs")
    return -(-end // n) * n >= config.learning_starts


def budget_line(config: TrainConfig, steps_done: int, end: int) -> str:
    """The line a run starts with: its budget, how far it is, where learning starts, and
    when the projection follows."""
    total = config.total_steps
    default = " (the default, the paper's budget: --steps sets it)" if (
        total == key_default("total_steps")) else ""
    head = f"budget: {total:,} env steps{default}"
    if steps_done:
        head += f", {steps_done:,} done"
    if end < total:
        head += f", this stretch to step {end:,} (stop_at)"
    if not learns(config, end):
        learning, phase = (f"no gradient step before step {end:,} (learning_starts "
                           f"{config.learning_starts:,})"), "collecting"
    elif steps_done >= config.learning_starts:
        learning, phase = "learning", "learning"
    else:
        learning, phase = f"learning from step {config.learning_starts:,}", "learning"
    return (f"{head}; {config.num_envs} env(s), {learning}; the projected wall time follows "
            f"after {clock_text(CALIBRATION_S)} of {phase} on this machine")


class WallClock:
    """Times a run's loop and prints its projected wall time once, after
    ``CALIBRATION_S`` seconds of learning (of collecting, for a run that never learns)."""

    def __init__(self, config: TrainConfig, steps_done: int, end: int,
                 write: Callable[[str], None] | None = None) -> None:
        self.end = end
        self.write = write or _write
        self.started = time.perf_counter()
        self.steps_at_start = steps_done
        # timed from the first vector step at or past this step
        self.timed_from = config.learning_starts if learns(config, end) else 0
        self.mark: tuple[float, int] | None = None
        self.done = steps_done >= end

    def tick(self, steps_done: int) -> None:
        """Called after every vector step with the env steps done."""
        if self.done:
            return
        now = time.perf_counter()
        if self.mark is None:
            if steps_done >= self.timed_from:
                self.mark = (now, steps_done)
            return
        then, before = self.mark
        if now - then < CALIBRATION_S or steps_done <= before:
            return
        self.done = True
        rate = (steps_done - before) / (now - then)
        left = max(0, self.end - steps_done) / rate
        elapsed = now - self.started
        phase = "learning" if self.timed_from else "collecting"
        self.write(f"projected wall time: {clock_text(elapsed + left)} to step {self.end:,} "
                   f"({clock_text(left)} left), at {rate:,.0f} env steps/s measured over "
                   f"{clock_text(now - then)} of {phase} on this machine")


def _write(text: str) -> None:
    """A line on stderr that leaves a tqdm progress bar whole."""
    from tqdm import tqdm

    tqdm.write(text, file=sys.stderr)
