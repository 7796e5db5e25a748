"""safe_env: an 8-DoF mobile manipulator in MuJoCo with a Rust RDCBF safety shield."""

from safe_env import geometry
from safe_env._rdcbf import __version__
from safe_env.envs import register_envs

register_envs()

__all__ = ["__version__", "geometry", "register_envs"]
