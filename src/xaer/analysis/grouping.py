"""Runs grouped into *cells* for tables and figures: task rows, variant columns, and arms.

A cell is (variant, arm). A variant's runs normally differ only in their seed, and then the
arm is empty. Runs of one variant that differ in another setting (a second study folder with
``xi=100``, ``eviction=reference`` or ``num_envs=1``) are told apart by their arm: the config
fields whose values differ among the runs of that (task, variant), found automatically
(``label_by="auto"``) or named (``"xi,num_envs"``). ``xaer table``, ``xaer plot`` and the
statistics all group runs this one way."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from xaer.analysis.results import Result
from xaer.training.config import BOOKKEEPING_FIELDS, ConfigError, TrainConfig, resolve

VARIANTS = ("baseline", "how", "why", "how+why", "how+why-sans-simplicity")
VARIANT_TITLES = ("baseline", "HOW", "WHY", "HOW+WHY", "HOW+WHY sans simp.")
#: What each variant is, in words, for the legend under a table (the ids stay as they are)
VARIANT_MEANINGS = {
    "baseline": "PER (prioritized experience replay, no explanations)",
    "how": "XAER, the replay buffer clustered by HOW (reward better or worse than the "
           "recent mean)",
    "why": "XAER, clustered by WHY (one cluster per explanation label)",
    "how+why": "XAER, clustered by HOW and WHY (two clusters per label)",
    "how+why-sans-simplicity": "HOW+WHY with clusters drawn uniformly (no simplicity "
                               "priority)",
    "uniform": "uniform replay (no priorities, no explanations)",
}
# The paper's budget: environment steps per run behind every figure of its Table I (xaer's
# own default total_steps)
PAPER_STEPS = 40_000_000

# Table I of the paper: median of the best region per (task, variant).
PAPER_TABLE: dict[str, tuple[float, float, float, float, float]] = {
    "DQN Grid Easy": (17.13, 14.84, 13.68, 14.70, 14.88),
    "DQN Grid Medium": (7.99, 7.59, 8.06, 11.62, 9.21),
    "DQN Grid Hard": (1.99, 1.97, 1.75, 3.14, 0.95),
    "TD3 Graph Easy": (75.48, 0.0, 88.75, 103.72, 84.23),
    "TD3 Graph Medium": (75.48, 41.31, 64.8, 78.34, 69.36),
    "TD3 Graph Hard": (-0.01, -0.01, 20.65, 14.54, 10.31),
    "TD3 Graph Easy (sparse)": (2.65, -0.04, 2.61, 2.55, 2.47),
    "TD3 Graph Medium (sparse)": (0.34, -0.04, 2.54, 2.75, 1.84),
    "TD3 Graph Hard (sparse)": (-0.03, -0.04, -0.04, -0.05, -0.05),
    "SAC Graph Easy": (65.9, 79.46, 138.81, 141.11, 116.39),
    "SAC Graph Medium": (65.78, 76.61, 112.16, 111.4, 97.81),
    "SAC Graph Hard": (26.85, 22.92, 32.14, 32.58, 17.85),
    "SAC Graph Easy (sparse)": (3.57, 3.07, 4.82, 4.83, 2.01),
    "SAC Graph Medium (sparse)": (2.61, 2.66, 2.64, 2.47, 2.31),
    "SAC Graph Hard (sparse)": (1.15, 1.53, 1.11, -0.09, 0.81),
}
ROW_ORDER = tuple(PAPER_TABLE)


def task_title(algo: str, env_id: str) -> str:
    """The paper's row name of an (algo, env id) pair, e.g. 'DQN Grid Medium'."""
    name = env_id.split("/")[-1].rsplit("-v", 1)[0]
    family, _, rest = name.partition("-")
    short = {"GridDrive": "Grid", "GraphDrive": "Graph"}.get(family, family)
    sparse = rest.endswith("-Sparse")
    level = rest.removesuffix("-Sparse")
    title = f"{algo.upper()} {short} {level}".strip()
    return f"{title} (sparse)" if sparse else title


Arm = tuple[tuple[str, str], ...]  # (config field, value) pairs that tell a cell's runs apart
Cell = tuple[str, Arm]  # (variant, arm)
LABEL_AUTO = "auto"


def flat_config(config: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """A config's fields as dotted names (``agent.lr``) with their values as printed text."""
    out: dict[str, str] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flat_config(value, name + "."))
        elif isinstance(value, float) and value.is_integer():
            out[name] = str(int(value))
        else:
            out[name] = f"{value:g}" if isinstance(value, float) else str(value)
    return out


def full_config(result: Result) -> dict[str, Any]:
    """A run's config with every field this version knows filled in (defaults, the preset's
    values, the agent's hyperparameters), so that runs written before a field existed
    compare equal to runs that hold its default; an option whose default changed since takes
    the value the run had (``xaer.training.compat.recorded``)."""
    try:
        config = TrainConfig.from_dict(result.config, source=str(result.path), record=True)
        return resolve(config, result.algo, warn=False).to_dict()
    except (ConfigError, KeyError) as exc:
        raise ValueError(f"{result.path}: its config.yaml does not load: {exc}") from None


def run_arms(runs: Sequence[Result], label_by: str = LABEL_AUTO) -> list[Arm]:
    """Each run's arm: with ``auto``, the config fields whose values differ among the runs of
    its (task, variant), seeds and bookkeeping aside; else those of a comma list of fields."""
    flats = [flat_config(full_config(r)) for r in runs]
    if label_by == LABEL_AUTO:
        cells: dict[tuple[str, str, str], list[int]] = defaultdict(list)
        for i, r in enumerate(runs):
            cells[(r.algo, r.env_id, r.variant)].append(i)
        fields_of: dict[int, list[str]] = {}
        for members in cells.values():
            names = sorted({k for i in members for k in flats[i]} - BOOKKEEPING_FIELDS)
            differ = [k for k in names if len({flats[i].get(k) for i in members}) > 1]
            fields_of.update(dict.fromkeys(members, differ))
        return [tuple((k, flats[i].get(k, "—")) for k in fields_of[i]) for i in range(len(runs))]
    fields = [f.strip() for f in label_by.split(",") if f.strip()]
    known = {k for flat in flats for k in flat}
    unknown = [f for f in fields if f not in known]
    if not fields or unknown:
        raise ValueError(f"--label-by: no config field named {unknown or label_by!r} in these "
                         f"runs; fields: {', '.join(sorted(known))}")
    return [tuple((k, flat.get(k, "—")) for k in fields) for flat in flats]


def arm_label(arm: Arm) -> str:
    """An arm as text, e.g. 'xi=100, num_envs=1' (empty when a variant has one arm)."""
    return ", ".join(f"{k}={v}" for k, v in arm)


def cell_title(cell: Cell) -> str:
    """A cell's column or row name: the variant's title, then its arm in brackets."""
    variant, arm = cell
    title = VARIANT_TITLES[VARIANTS.index(variant)] if variant in VARIANTS else variant
    return f"{title} [{arm_label(arm)}]" if arm else title


def group_runs(
    runs: Sequence[Result], label_by: str = LABEL_AUTO
) -> dict[str, dict[Cell, list[Result]]]:
    """Runs by task title, then by cell: variant and arm (see :func:`run_arms`)."""
    groups: dict[str, dict[Cell, list[Result]]] = defaultdict(lambda: defaultdict(list))
    for run, arm in zip(runs, run_arms(runs, label_by), strict=True):
        groups[task_title(run.algo, run.env_id)][(run.variant, arm)].append(run)
    return groups


def ordered_tasks(groups: Mapping[str, Any]) -> list[str]:
    """Task titles in the paper's row order, then the others sorted."""
    return [t for t in ROW_ORDER if t in groups] + sorted(t for t in groups if t not in ROW_ORDER)


def ordered_cells(cells: Iterable[Cell]) -> list[Cell]:
    """Cells in the paper's variant order (others after, sorted), arms sorted within."""
    def key(cell: Cell) -> tuple[int, str, Arm]:
        variant, arm = cell
        return (VARIANTS.index(variant) if variant in VARIANTS else len(VARIANTS), variant, arm)

    return sorted(set(cells), key=key)


def mixed_provenance(runs: Sequence[Result], label_by: str = LABEL_AUTO) -> list[str]:
    """One warning per cell whose runs came from more than one git commit or CPU type (their
    ``status.json`` provenance; runs without one are not counted): such runs are comparable
    statistically, not bit for bit."""
    warnings = []
    groups = group_runs(runs, label_by)
    for task in ordered_tasks(groups):
        for cell in ordered_cells(groups[task]):
            for field, what in (("git_commit", "git commits"), ("cpu", "CPU types")):
                seen = sorted({str(entry.get(field)) for run in groups[task][cell]
                               for entry in run.provenance if entry.get(field)})
                if len(seen) > 1:
                    shown = ", ".join(s[:12] for s in seen) if field == "git_commit" else \
                        "; ".join(seen)
                    warnings.append(f"{task}, {cell_title(cell)}: its runs mix {what} "
                                    f"({shown})")
    return warnings


def steps_text(steps: int) -> str:
    """A step budget, short: ``4·10⁴`` for 40,000 and ``1.2·10⁵`` for 120,000 (at most two
    significant digits), the digits with thousands separators otherwise."""
    steps = int(steps)
    if steps >= 1000:
        exponent = len(str(steps)) - 1
        for digits in (1, 2):
            unit = 10 ** (exponent - digits + 1)
            if steps % unit == 0:
                mantissa = f"{steps / 10 ** exponent:.{digits - 1}f}"
                power = str(exponent).translate(str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹"))
                return f"{mantissa}·10{power}"
    return f"{steps:,}"


def budgets_text(runs: Iterable[Result]) -> str:
    """The step budgets (``total_steps``) of some runs: one, or the lowest and highest."""
    budgets = sorted({int(r.total_steps) for r in runs})
    if not budgets:
        return "—"
    if len(budgets) == 1:
        return steps_text(budgets[0])
    return f"{steps_text(budgets[0])}–{steps_text(budgets[-1])}"


def variant_legend(variants: Iterable[str]) -> list[str]:
    """Legend lines, ``- title: meaning``, for the variants among ``variants`` that have one,
    in the paper's order."""
    shown = set(variants)
    order = [*VARIANTS, *sorted(shown - set(VARIANTS))]
    return [f"- {cell_title((v, ()))}: {VARIANT_MEANINGS[v]}" for v in order
            if v in shown and v in VARIANT_MEANINGS]
