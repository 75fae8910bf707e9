"""GraphDrive: continuous driving on random planar road networks (``roadnet``) whose roads a
culture judges; the single env (``env``), the vector env (``vector``), their compiled
kernels (``kernels``) and the renderer (``render``)."""

from xaer.envs.graphdrive.env import GraphDriveEnv
from xaer.envs.graphdrive.vector import GraphDriveVectorEnv

__all__ = ["GraphDriveEnv", "GraphDriveVectorEnv"]
