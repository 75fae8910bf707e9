"""GridDrive: a 15×15 torus of roads whose properties a culture judges; the single env
(``env``), the vector env (``vector``), their compiled kernels (``kernels``), the sizes and
observation layout (``layout``) and the renderer (``render``)."""

from xaer.envs.griddrive.env import GridDriveEnv
from xaer.envs.griddrive.vector import GridDriveVectorEnv

__all__ = ["GridDriveEnv", "GridDriveVectorEnv"]
