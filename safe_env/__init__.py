"""safe_env: an 8-DoF mobile manipulator in MuJoCo with a Rust RDCBF safety shield.

``import safe_env`` registers ``safe_env/MobileManipulatorApproach-v0`` (the paper's scenario A),
``safe_env/MobileManipulatorClutter-v0`` (scenario B) and ``safe_env/MobileManipulatorRandom-v0``
(a generated scenario at every reset, see :func:`generate_scenario`); ``gymnasium.make(id,
shield="rdcbf")`` wraps the environment in the shield.
"""

from safe_env import (
    _headless,  # noqa: F401  (first: see its docstring)
    geometry,
)
from safe_env._rdcbf import __version__
from safe_env.envs import register_envs
from safe_env.errors import (
    InfeasibleError,
    InvalidInputError,
    ModelError,
    NoRouteError,
    ParameterError,
    RdcbfError,
    SolverError,
)

register_envs()

from safe_env.generator import generate_scenario  # noqa: E402
from safe_env.planners import (  # noqa: E402  (after the registration)
    GoalPlanner,
    RandomPlanner,
    RoutePlanner,
)
from safe_env.shield import ShieldStats, ShieldWrapper  # noqa: E402

__all__ = [
    "GoalPlanner",
    "InfeasibleError",
    "InvalidInputError",
    "ModelError",
    "NoRouteError",
    "ParameterError",
    "RandomPlanner",
    "RdcbfError",
    "RoutePlanner",
    "ShieldStats",
    "ShieldWrapper",
    "SolverError",
    "__version__",
    "generate_scenario",
    "geometry",
    "register_envs",
]
