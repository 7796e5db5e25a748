"""Gymnasium environments of safe_env and their registration.

Gymnasium >= 1.0 has no plugin entry points: :func:`register_envs` runs when ``safe_env`` is
imported, and ``gymnasium.make("safe_env:safe_env/<Name>-v0")`` imports ``safe_env`` first.
"""

from __future__ import annotations

import gymnasium

from safe_env.envs.obstacles import ObstacleState
from safe_env.scenario import load_scenario

__all__ = ["ENV_IDS", "ObstacleState", "register_envs"]

# A factory, so that `gymnasium.make(id, shield="rdcbf", shield_params={...})` returns the
# environment wrapped in the shield (and the plain environment for shield=None).
_ENTRY_POINT = "safe_env.shield:make_shielded"

#: Registered ids and the shipped scenario each one loads by default.
ENV_IDS: dict[str, str] = {
    "safe_env/MobileManipulatorApproach-v0": "scenario_a",
    "safe_env/MobileManipulatorClutter-v0": "scenario_b",
}


def register_envs() -> None:
    """Register the environments (idempotent: ids already registered are left as they are)."""
    for env_id, scenario in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point=_ENTRY_POINT,
            max_episode_steps=load_scenario(scenario).max_episode_steps,
            kwargs={"scenario": scenario},
        )
