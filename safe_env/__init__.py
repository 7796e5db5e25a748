"""safe_env: an 8-DoF mobile manipulator in MuJoCo with a Rust RDCBF safety shield."""

from safe_env import geometry
from safe_env._rdcbf import __version__

__all__ = ["__version__", "geometry"]
