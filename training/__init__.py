"""PPO training, shield-vs-no-shield evaluation, reports and benchmarks for safe_env.

Importing this package first loads triton's native library when it is installed: with
``MUJOCO_GL=osmesa``, Mesa's software renderer brings its own LLVM, and triton (which torch
imports when an optimizer is built) segfaults if it is loaded after it. Loading triton first
avoids the clash; import ``training`` before ``safe_env``/``mujoco`` in a process that renders
with OSMesa and builds a PPO model.
"""

import importlib.util as _util

if _util.find_spec("triton") is not None:  # pragma: no branch - depends on the torch wheel
    try:
        import triton  # noqa: F401
    except Exception:  # a broken triton must not break training without it
        pass
