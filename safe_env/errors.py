"""Exceptions raised by safe_env and its native filter (one base class, one subclass per kind).

Every exception the Rust core can raise is a subclass of :class:`RdcbfError`, so callers can
catch all of them at once, and the input errors are also :class:`ValueError` so that generic
code (gymnasium's checkers, argument parsing) treats them as bad input.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "InfeasibleError",
    "InvalidInputError",
    "ModelError",
    "NoRouteError",
    "ParameterError",
    "RdcbfError",
    "SolverError",
    "check_action",
]


class RdcbfError(Exception):
    """Base class of every error raised by the RDCBF core and the safe_env package."""


class InvalidInputError(RdcbfError, ValueError):
    """An argument is non-finite, out of its domain or of the wrong shape; the message names it."""


class ParameterError(RdcbfError, ValueError):
    """Filter parameters that break the conditions of the RDCBF theorem."""


class ModelError(RdcbfError, ValueError):
    """A kinematic model that cannot be built (bad parent, unknown body, missing dof)."""


class InfeasibleError(RdcbfError):
    """A QP that has no solution, as certified by the solver."""


class SolverError(RdcbfError):
    """A solver failure other than infeasibility, or an internal error caught at the boundary."""


class NoRouteError(RdcbfError):
    """The route planner found no route to the goal that keeps its clearance from the static
    obstacles (the message names the start, the goal and the clearance)."""


def check_action(action: Any, n: int) -> np.ndarray:
    """``action`` as a finite float64 vector of length ``n``, else :class:`InvalidInputError`
    (a ``ValueError``) naming what is wrong. The env's ``step`` and the shield share it."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InvalidInputError(
            f"action must be a numeric array of shape ({n},), got {action!r}"
        ) from err
    if a.shape != (n,):
        raise InvalidInputError(f"action must have shape ({n},), got shape {a.shape}")
    # a . a is finite when every entry is (the full check only when it is not: a NaN, an
    # infinity, or entries so large that the sum of squares overflows)
    if not math.isfinite(a @ a) and not np.isfinite(a).all():
        raise InvalidInputError(f"action must be finite, got {a.tolist()}")
    return a
