"""What lets a config or a checkpoint written by an earlier version of xaer read as it meant.

A config's spellings and defaults change over time; a run folder's ``config.yaml`` (and
each checkpoint's copy of it) keeps the ones it was written with. This module holds every
translation from an earlier record to today's, in one place:

* :data:`VARIANT_ALIASES`: variant names that name another variant (``per`` is
  ``baseline``), applied by :class:`~xaer.training.config.TrainConfig` itself;
* :func:`recorded`: a run folder's record, with the agent options it predates set to what
  the run did (``xaer.agents.EARLIER_DEFAULTS``);
* :data:`MOVED_CLASSES`: env classes by the names checkpoints of earlier versions give them,
  read by :mod:`xaer.training.env_state`.

The replay scheme ``none`` (the one-cluster XAER buffer, which is PER) is read as ``per`` by
:class:`~xaer.replay.ReplayOptions` itself (``xaer.replay.options.SCHEME_ALIASES``): that
record is built without a training config too, and the replay package comes before this
one. Two earlier formats are read by their format's own reader, as one more version of it:
checkpoints of version 2 (no checksum header; ``xaer.training.checkpoints.READABLE_VERSIONS``)
and summary folders made before ``iterations.csv`` existed (``RunSummary.iterations`` is
None; ``xaer.analysis.results``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

# Variant names that mean another variant: PER is the baseline variant (one-cluster XAER).
VARIANT_ALIASES: Mapping[str, str] = {"per": "baseline"}

# xaer's env classes by the names checkpoints of earlier versions give them (before the
# environments became the packages xaer.envs.griddrive and xaer.envs.graphdrive).
MOVED_CLASSES: Mapping[str, str] = {
    "xaer.envs.griddrive.GridDriveEnv": "xaer.envs.griddrive.env.GridDriveEnv",
    "xaer.envs.griddrive_vector.GridDriveVectorEnv":
        "xaer.envs.griddrive.vector.GridDriveVectorEnv",
    "xaer.envs.graphdrive.GraphDriveEnv": "xaer.envs.graphdrive.env.GraphDriveEnv",
    "xaer.envs.graphdrive_vector.GraphDriveVectorEnv":
        "xaer.envs.graphdrive.vector.GraphDriveVectorEnv",
}


def recorded(record: Mapping[str, Any]) -> Mapping[str, Any]:
    """``record``, a config as a run folder holds it (``config.yaml``, a checkpoint's copy:
    :meth:`~xaer.training.config.TrainConfig.to_dict`'s keys), as it means today.

    A record is resolved, so it holds every hyperparameter of its agent: one it lacks was
    added after the run was written. Where the agent's ``earlier_defaults``
    (``xaer.agents.EARLIER_DEFAULTS``) name it, its default is not what the run did and the
    record takes the value that is (TD3's ``target_update``: ``"delayed"``), so the run
    resumes exactly as before and a new run of the record repeats it; other options'
    defaults do that themselves. A config that is no record (a YAML file given to ``xaer
    train --config``, the command line, a grid's cells) is not read so: a new run takes
    today's defaults. A record that is not a config (no mapping of agent options, no known
    algorithm) comes back as it is, for :meth:`~xaer.training.config.TrainConfig.from_dict`
    to say what is wrong."""
    algo, agent = record.get("algo"), record.get("agent", {})
    if not isinstance(algo, str) or not isinstance(agent, Mapping):
        return record
    from xaer.agents import EARLIER_DEFAULTS

    missing = {name: value for name, value in EARLIER_DEFAULTS.get(algo, {}).items()
               if name not in agent}
    if not missing:
        return record
    return {**record, "agent": {**agent, **missing}}
