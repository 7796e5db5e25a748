"""Closest-point queries between segments and obstacle primitives (the Rust core, vectorised).

Every function accepts lists or arrays of any float dtype. Each argument is either a single
item (a 3-vector, a 2x3 axes matrix, ...) or a stack of N of them with a leading axis; single
items are broadcast against the stacks. When every argument is single the results are Python
floats and 1-D arrays, otherwise arrays with a leading axis of length N.

Distances are *squared* (``d2``), as in the paper; ``xi`` and ``tau`` are the parameters of the
closest points on the segments, in [0, 1].

Example:
    >>> from safe_env import geometry
    >>> d2, xi = geometry.point_segment([0, 1, 0], [-1, 0, 0], [1, 0, 0])
    >>> round(d2, 12), round(xi, 12)
    (1.0, 0.5)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safe_env import _rdcbf
from safe_env.errors import InvalidInputError

__all__ = [
    "cuboid_bounding_box",
    "point_segment",
    "segment_cuboid",
    "segment_rectangle",
    "segment_segment",
]

Float = float | NDArray[np.float64]


def _prepare(args: Sequence[tuple[str, ArrayLike, tuple[int, ...]]]) -> tuple[list[Any], bool]:
    """Converts each (name, value, item shape) to a float64 stack of a common length N.

    Returns the stacks and whether every argument was a single item.
    """
    arrays: list[NDArray[np.float64]] = []
    n: int | None = None
    n_from = ""
    for name, value, item_shape in args:
        try:
            a = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"argument `{name}` must be an array of numbers, got {value!r}"
            ) from exc
        if a.shape == item_shape:
            pass
        elif a.ndim == len(item_shape) + 1 and a.shape[1:] == item_shape:
            if n is not None and a.shape[0] != n:
                raise InvalidInputError(
                    f"argument `{name}` stacks {a.shape[0]} items but `{n_from}` stacks {n}"
                )
            n, n_from = a.shape[0], name
        else:
            expected = (
                "("
                + ", ".join(str(d) for d in item_shape)
                + (",)" if len(item_shape) == 1 else ")")
            )
            raise InvalidInputError(
                f"argument `{name}` has shape {a.shape}, expected {expected} or (N, *{expected})"
            )
        if not np.all(np.isfinite(a)):
            bad = a[~np.isfinite(a)].flat[0]
            raise InvalidInputError(f"argument `{name}` must be finite, got {bad}")
        arrays.append(a)
    single = n is None
    count = 1 if n is None else n
    stacks = [
        np.ascontiguousarray(np.broadcast_to(a, (count, *item_shape)))
        for a, (_, _, item_shape) in zip(arrays, args, strict=True)
    ]
    return stacks, single


def _unpack(single: bool, *outputs: NDArray[np.float64]) -> tuple[Any, ...]:
    if not single:
        return outputs
    return tuple(float(o[0]) if o.ndim == 1 else o[0] for o in outputs)


def point_segment(p: ArrayLike, a0: ArrayLike, a1: ArrayLike) -> tuple[Float, Float]:
    """Squared distance from point ``p`` to segment ``a0``-``a1`` and the parameter ``xi``.

    Returns:
        ``(d2, xi)``: the closest point on the segment is ``a0 + xi (a1 - a0)``.
    """
    (p_, a0_, a1_), single = _prepare([("p", p, (3,)), ("a0", a0, (3,)), ("a1", a1, (3,))])
    d2, xi, _ = _rdcbf.point_segment_batch(p_, a0_, a1_)
    return _unpack(single, d2, xi)  # type: ignore[return-value]


def segment_segment(
    a0: ArrayLike, a1: ArrayLike, b0: ArrayLike, b1: ArrayLike
) -> tuple[Float, Float, Float]:
    """Squared distance between segments ``a0``-``a1`` and ``b0``-``b1`` (paper Algorithm 1).

    Returns:
        ``(d2, xi, tau)``: the closest points are ``a0 + xi (a1 - a0)`` and ``b0 + tau (b1 - b0)``.
    """
    args = [("a0", a0, (3,)), ("a1", a1, (3,)), ("b0", b0, (3,)), ("b1", b1, (3,))]
    stacks, single = _prepare(args)
    d2, xi, tau, _, _ = _rdcbf.segment_segment_batch(*stacks)
    return _unpack(single, d2, xi, tau)  # type: ignore[return-value]


def segment_rectangle(
    p0: ArrayLike, p1: ArrayLike, center: ArrayLike, axes: ArrayLike, half_sizes: ArrayLike
) -> tuple[Float, NDArray[np.float64], NDArray[np.float64]]:
    """Squared distance between segment ``p0``-``p1`` and a rectangle (paper Algorithm 2).

    Args:
        center: the rectangle's centre.
        axes: 2x3, its two orthonormal in-plane directions (rows).
        half_sizes: 2 entries, half the side lengths along ``axes[0]`` and ``axes[1]``.

    Returns:
        ``(d2, point_on_segment, point_on_rectangle)``.
    """
    args = [
        ("p0", p0, (3,)),
        ("p1", p1, (3,)),
        ("center", center, (3,)),
        ("axes", axes, (2, 3)),
        ("half_sizes", half_sizes, (2,)),
    ]
    stacks, single = _prepare(args)
    d2, _, on_seg, on_rect = _rdcbf.segment_rectangle_batch(*stacks)
    return _unpack(single, d2, on_seg, on_rect)  # type: ignore[return-value]


def segment_cuboid(
    p0: ArrayLike,
    p1: ArrayLike,
    center: ArrayLike,
    rotation: ArrayLike,
    half_extents: ArrayLike,
    exact: bool = True,
) -> tuple[Float, NDArray[np.float64], NDArray[np.float64]]:
    """Squared distance between segment ``p0``-``p1`` and a solid box.

    Args:
        rotation: 3x3, maps box coordinates to the world (its columns are the box axes):
            ``world = center + rotation @ local``.
        half_extents: 3 entries.
        exact: measure to the box itself (0 when the segment enters it). With ``False``, measure
            to the paper's bounding shape (the rectangle R2 swept by ``r_e``), which contains
            the box, so ``d2`` never exceeds the exact one.

    Returns:
        ``(d2, point_on_segment, point_on_cuboid)``.
    """
    args = [
        ("p0", p0, (3,)),
        ("p1", p1, (3,)),
        ("center", center, (3,)),
        ("rotation", rotation, (3, 3)),
        ("half_extents", half_extents, (3,)),
    ]
    stacks, single = _prepare(args)
    d2, _, on_seg, on_box = _rdcbf.segment_cuboid_batch(*stacks, exact=bool(exact))
    return _unpack(single, d2, on_seg, on_box)  # type: ignore[return-value]


def cuboid_bounding_box(half_extents: ArrayLike) -> tuple[Float, Float, Float]:
    """The paper's bounding box of a cuboid with the given half extents (any order).

    With half extents ``a >= b >= h``, the rectangle R2 has half sizes ``a - d_re`` and
    ``b - d_re`` and is swept by ``r_e = sqrt(2 d_re^2 + h^2)``; ``d_re`` in ``[0, b]``
    minimises the swept volume.

    Returns:
        ``(d_re, r_e, volume)``.
    """
    (he,), single = _prepare([("half_extents", half_extents, (3,))])
    if np.any(he < 0):
        raise InvalidInputError(
            f"argument `half_extents` must be >= 0, got {np.asarray(half_extents).tolist()}"
        )
    d_re, r_e, volume = _rdcbf.cuboid_bounding_box_batch(he)
    return _unpack(single, d_re, r_e, volume)  # type: ignore[return-value]
