"""PPO training, shield-vs-no-shield evaluation, reports and benchmarks for safe_env.

With ``MUJOCO_GL=osmesa`` (headless software rendering, what ``make`` uses), ``import mujoco``
loads Mesa's libOSMesa and its LLVM; triton's native library, which torch imports when the first
optimizer is built, bundles another LLVM and segfaults when it is loaded after Mesa's. Under
OSMesa this package therefore hides triton from torch (``sys.modules["triton"] = None``, so torch
sees no triton, which it only needs for GPU kernels): importing ``training`` anywhere in a
process, before or after ``mujoco``, makes PPO safe to build there.
"""

import os as _os
import sys as _sys

if _os.environ.get("MUJOCO_GL", "").lower() == "osmesa" and "triton" not in _sys.modules:
    _sys.modules["triton"] = None  # type: ignore[assignment]
