"""Registration of the xaer/ Gymnasium environment ids."""

from __future__ import annotations

import gymnasium as gym

LEVELS = ("Easy", "Medium", "Hard")


def register_all() -> None:
    """Register every xaer/ task id (idempotent)."""
    registry = gym.envs.registration.registry
    for level in LEVELS:
        culture = level.lower()
        env_id = f"xaer/GridDrive-{level}-v0"
        if env_id not in registry:
            gym.register(
                id=env_id,
                entry_point="xaer.envs.griddrive:GridDriveEnv",
                vector_entry_point="xaer.envs.griddrive_vector:GridDriveVectorEnv",
                kwargs={"culture": culture},
            )
