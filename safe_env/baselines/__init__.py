"""The paper's baseline planners, used in place of nominal planner + shield.

* :class:`~safe_env.baselines.apf.ApfPlanner`: artificial potential field on the Rust geometry
  (obstacles enclosed in spheres, repulsion mapped to joint space through the Jacobians).
* :class:`~safe_env.baselines.mpc.MpcPlanner`: CasADi/IPOPT model predictive control over a
  horizon of N steps with the paper's distance algorithms as constraints (needs the
  ``baselines`` extra: ``pip install safe_env[baselines]``).

Both follow :class:`safe_env.planners.Planner` (``reset``, ``velocity``, ``predict``), like
:class:`~safe_env.planners.GoalPlanner`. ``training.reproduce_paper`` compares them with the
shield in the paper's Tables I and II.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ApfPlanner", "MpcPlanner"]


def __getattr__(name: str) -> Any:
    # Lazy, so that importing the package does not need casadi unless MPC is used.
    if name == "ApfPlanner":
        from safe_env.baselines.apf import ApfPlanner

        return ApfPlanner
    if name == "MpcPlanner":
        from safe_env.baselines.mpc import MpcPlanner

        return MpcPlanner
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
