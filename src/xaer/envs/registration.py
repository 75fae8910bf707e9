"""Registration of the xaer/ Gymnasium environment ids."""

from __future__ import annotations

import gymnasium as gym

LEVELS = ("Easy", "Medium", "Hard")


def task_ids() -> list[str]:
    """Every registered xaer/ task id: the paper's 9 learning tasks."""
    ids = [f"xaer/GridDrive-{level}-v0" for level in LEVELS]
    ids += [f"xaer/GraphDrive-{level}-v0" for level in LEVELS]
    ids += [f"xaer/GraphDrive-{level}-Sparse-v0" for level in LEVELS]
    return ids


def _register(env_id: str, entry: str, vector_entry: str, **kwargs: object) -> None:
    if env_id not in gym.envs.registration.registry:
        gym.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry, kwargs=kwargs)


def register_all() -> None:
    """Register every xaer/ task id (idempotent)."""
    for level in LEVELS:
        culture = level.lower()
        _register(
            f"xaer/GridDrive-{level}-v0",
            "xaer.envs.griddrive.env:GridDriveEnv",
            "xaer.envs.griddrive.vector:GridDriveVectorEnv",
            culture=culture,
        )
        for suffix, sparse in (("", False), ("-Sparse", True)):
            _register(
                f"xaer/GraphDrive-{level}{suffix}-v0",
                "xaer.envs.graphdrive.env:GraphDriveEnv",
                "xaer.envs.graphdrive.vector:GraphDriveVectorEnv",
                culture=culture,
                sparse=sparse,
            )
