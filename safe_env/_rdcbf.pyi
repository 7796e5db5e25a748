"""Type stubs of the native module safe_env._rdcbf (checked by mypy.stubtest in the tests)."""

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "__version__",
    "cuboid_bounding_box_batch",
    "point_segment_batch",
    "segment_cuboid_batch",
    "segment_rectangle_batch",
    "segment_segment_batch",
]

__version__: str

_F1 = NDArray[np.float64]
_F2 = NDArray[np.float64]

def point_segment_batch(p: _F2, a0: _F2, a1: _F2) -> tuple[_F1, _F1, _F2]: ...
def segment_segment_batch(
    a0: _F2, a1: _F2, b0: _F2, b1: _F2
) -> tuple[_F1, _F1, _F1, _F2, _F2]: ...
def segment_rectangle_batch(
    p0: _F2, p1: _F2, center: _F2, axes: NDArray[np.float64], half_sizes: _F2
) -> tuple[_F1, _F1, _F2, _F2]: ...
def segment_cuboid_batch(
    p0: _F2,
    p1: _F2,
    center: _F2,
    rotation: NDArray[np.float64],
    half_extents: _F2,
    exact: bool = True,
) -> tuple[_F1, _F1, _F2, _F2]: ...
def cuboid_bounding_box_batch(half_extents: _F2) -> tuple[_F1, _F1, _F1]: ...
