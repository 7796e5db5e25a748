"""PPO training, shield-vs-no-shield evaluation, reports and benchmarks for safe_env.

Importing this package imports ``safe_env._headless`` first, which makes PPO safe to build in a
process that renders with ``MUJOCO_GL=osmesa`` (see that module).
"""

from safe_env import _headless  # noqa: F401
