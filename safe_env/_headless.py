"""Headless-rendering guard, imported first by ``safe_env``.

With ``MUJOCO_GL=osmesa`` (software rendering, what ``make`` uses), ``import mujoco`` loads
Mesa's libOSMesa and its LLVM; triton's native library, which torch imports when the first
optimizer is built, bundles another LLVM and segfaults when loaded after Mesa's. Under OSMesa
triton is therefore hidden from torch (``sys.modules["triton"] = None``): torch then runs without
it, which only matters for GPU kernels.
"""

import os
import sys

if os.environ.get("MUJOCO_GL", "").lower() == "osmesa" and "triton" not in sys.modules:
    sys.modules["triton"] = None  # type: ignore[assignment]
