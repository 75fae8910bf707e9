"""Reading finished or running training runs back: their config and episode curves."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

CONFIG_FILE = "config.yaml"
EPISODES_FILE = "episodes.csv"
STATUS_FILE = "status.json"


@dataclass(frozen=True)
class RunCurve:
    """A run's identity (task, algo, variant, seed) and its episode-return curve."""

    path: Path
    env_id: str
    algo: str
    variant: str
    seed: int
    total_steps: int
    steps_done: int
    complete: bool
    steps: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    config: dict[str, Any] = field(repr=False)

    @property
    def task(self) -> tuple[str, str]:
        """The (algo, env_id) pair that names a row of the results table."""
        return self.algo, self.env_id


def is_run_dir(path: Path) -> bool:
    """Whether ``path`` holds a run (a config and an episodes file)."""
    return (path / CONFIG_FILE).is_file() and (path / EPISODES_FILE).is_file()


def find_runs(root: str | Path) -> list[Path]:
    """Every run folder at or below ``root``, sorted."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"no such folder: {root}")
    if is_run_dir(root):
        return [root]
    return sorted(p.parent for p in root.rglob(CONFIG_FILE) if is_run_dir(p.parent))


def load_run(path: str | Path) -> RunCurve:
    """Load a run folder's config, status and episode curve."""
    path = Path(path)
    if not is_run_dir(path):
        raise FileNotFoundError(f"{path} is not a run folder (needs {CONFIG_FILE} and "
                                f"{EPISODES_FILE})")
    config = yaml.safe_load((path / CONFIG_FILE).read_text()) or {}
    missing = [k for k in ("env_id", "algo", "total_steps") if k not in config]
    if missing:
        raise ValueError(f"{path / CONFIG_FILE}: missing {missing}")
    status: dict[str, Any] = {}
    if (path / STATUS_FILE).is_file():
        status = json.loads((path / STATUS_FILE).read_text())
    with open(path / EPISODES_FILE, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or header[:3] != ["step", "return", "length"]:
            raise ValueError(f"{path / EPISODES_FILE}: header must start with step,return,length")
        rows = [r[:3] for r in reader if r]
    table = np.array(rows, dtype=np.float64).reshape(-1, 3)
    total = int(float(config["total_steps"]))
    return RunCurve(
        path=path,
        env_id=str(config["env_id"]),
        algo=str(config["algo"]),
        variant=str(config.get("variant", config.get("replay", "?"))),
        seed=int(config.get("seed", 0)),
        total_steps=total,
        steps_done=int(status.get("steps_done", table[-1, 0] if len(table) else 0)),
        complete=bool(status.get("complete", False)),
        steps=table[:, 0].astype(np.int64),
        returns=table[:, 1],
        lengths=table[:, 2].astype(np.int64),
        config=config,
    )
