"""The Python geometry API against an independent numpy reference, plus shapes, dtypes, errors.

The reference: along a segment, the squared distance to a convex set is a convex function of
the segment parameter, and the closest point of a convex set (segment, rectangle, box) to a
point has a simple clamp formula. So the minimum is found by golden-section search over xi
using only those clamp formulas, which share no code with the Rust algorithms.
"""

from __future__ import annotations

import numpy as np
import pytest

from safe_env import geometry
from safe_env.errors import InvalidInputError, RdcbfError

RNG = np.random.default_rng(20261213)
N = 400


def _golden_min(f, lo: float = 0.0, hi: float = 1.0, iters: int = 100) -> float:
    g = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iters):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return min(fc, fd, f(lo), f(hi))


def _point_to_segment2(p, a0, a1) -> float:
    d = a1 - a0
    dd = float(d @ d)
    t = 0.0 if dd == 0.0 else float(np.clip((p - a0) @ d / dd, 0.0, 1.0))
    r = p - (a0 + t * d)
    return float(r @ r)


def _point_to_rect2(p, center, axes, half) -> float:
    rel = p - center
    s = np.clip(rel @ axes[0], -half[0], half[0])
    t = np.clip(rel @ axes[1], -half[1], half[1])
    r = rel - s * axes[0] - t * axes[1]
    return float(r @ r)


def _point_to_box2(p, center, rot, half) -> float:
    local = rot.T @ (p - center)
    excess = np.maximum(np.abs(local) - half, 0.0)
    return float(excess @ excess)


def _seg_min(p0, p1, dist2) -> float:
    return _golden_min(lambda x: dist2(p0 + x * (p1 - p0)))


def _random_rotation() -> np.ndarray:
    q, r = np.linalg.qr(RNG.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _check_against(d2_fast: float, d2_ref: float, scale2: float) -> None:
    # The closed form must never be above the true minimum, and must match it.
    assert d2_fast <= d2_ref + 1e-9 * max(1.0, scale2)
    assert d2_fast == pytest.approx(d2_ref, rel=1e-6, abs=1e-9 * max(1.0, scale2))


def test_point_segment_matches_reference():
    p, a0, a1 = (RNG.normal(size=(N, 3)) for _ in range(3))
    d2, xi = geometry.point_segment(p, a0, a1)
    assert d2.shape == xi.shape == (N,)
    for i in range(N):
        ref = _golden_min(lambda x, i=i: float(np.sum((a0[i] + x * (a1[i] - a0[i]) - p[i]) ** 2)))
        _check_against(d2[i], ref, 1.0)
        on = a0[i] + xi[i] * (a1[i] - a0[i])
        assert np.sum((on - p[i]) ** 2) == pytest.approx(d2[i], rel=1e-9, abs=1e-12)


def test_segment_segment_matches_reference():
    a0, a1, b0, b1 = (RNG.normal(size=(N, 3)) for _ in range(4))
    d2, xi, tau = geometry.segment_segment(a0, a1, b0, b1)
    for i in range(N):
        ref = _seg_min(a0[i], a1[i], lambda x, i=i: _point_to_segment2(x, b0[i], b1[i]))
        _check_against(d2[i], ref, 1.0)
        pa = a0[i] + xi[i] * (a1[i] - a0[i])
        pb = b0[i] + tau[i] * (b1[i] - b0[i])
        assert np.sum((pa - pb) ** 2) == pytest.approx(d2[i], rel=1e-9, abs=1e-12)
    assert np.all((xi >= 0) & (xi <= 1) & (tau >= 0) & (tau <= 1))


def test_segment_rectangle_matches_reference():
    p0, p1, center = (RNG.normal(size=(N, 3)) for _ in range(3))
    rots = np.stack([_random_rotation() for _ in range(N)])
    axes = rots[:, :, :2].transpose(0, 2, 1)  # two orthonormal rows
    half = RNG.uniform(0.05, 1.0, size=(N, 2))
    d2, on_seg, on_rect = geometry.segment_rectangle(p0, p1, center, axes, half)
    assert on_seg.shape == on_rect.shape == (N, 3)
    for i in range(N):
        ref = _seg_min(p0[i], p1[i], lambda x, i=i: _point_to_rect2(x, center[i], axes[i], half[i]))
        _check_against(d2[i], ref, 1.0)
        assert np.sum((on_seg[i] - on_rect[i]) ** 2) == pytest.approx(d2[i], rel=1e-9, abs=1e-12)
        # the rectangle witness lies on the rectangle
        assert _point_to_rect2(on_rect[i], center[i], axes[i], half[i]) < 1e-18


@pytest.mark.parametrize("exact", [True, False])
def test_segment_cuboid_matches_reference(exact):
    p0, p1 = RNG.normal(scale=1.5, size=(N, 3)), RNG.normal(scale=1.5, size=(N, 3))
    center = RNG.normal(scale=0.2, size=(N, 3))
    rots = np.stack([_random_rotation() for _ in range(N)])
    half = RNG.uniform(0.05, 0.8, size=(N, 3))
    d2, on_seg, on_box = geometry.segment_cuboid(p0, p1, center, rots, half, exact=exact)
    for i in range(N):
        ref = _seg_min(p0[i], p1[i], lambda x, i=i: _point_to_box2(x, center[i], rots[i], half[i]))
        if exact:
            _check_against(d2[i], ref, 1.0)
        else:
            # the bounding shape contains the box: never farther than the box itself
            assert d2[i] <= ref + 1e-9
        assert np.sum((on_seg[i] - on_box[i]) ** 2) == pytest.approx(d2[i], rel=1e-9, abs=1e-12)


def test_bounding_box_minimises_swept_volume():
    half = np.array([0.5, 0.3, 0.05])
    d_re, r_e, volume = geometry.cuboid_bounding_box(half)
    a, b, h = np.sort(half)[::-1]
    d = np.linspace(0.0, b, 20001)
    x, y, r = 2 * (a - d), 2 * (b - d), np.sqrt(2 * d**2 + h**2)
    v = 2 * x * y * r + np.pi * r**2 * (x + y) + 4.0 / 3.0 * np.pi * r**3
    assert volume <= v.min() + 1e-12
    assert volume == pytest.approx(v.min(), rel=1e-6)
    assert r_e == pytest.approx(np.sqrt(2 * d_re**2 + h**2), rel=1e-12)
    # order of the half extents does not matter
    assert geometry.cuboid_bounding_box(half[::-1].tolist()) == pytest.approx((d_re, r_e, volume))


def test_single_inputs_give_scalars_and_lists_float32_are_accepted():
    d2, xi = geometry.point_segment([0, 1, 0], [-1, 0, 0], [1, 0, 0])
    assert isinstance(d2, float) and d2 == pytest.approx(1.0) and xi == pytest.approx(0.5)
    d2_32, _ = geometry.point_segment(
        np.array([0, 1, 0], np.float32), np.array([-1, 0, 0], np.float32), [1, 0, 0]
    )
    assert d2_32 == pytest.approx(1.0)
    d2, on_seg, on_rect = geometry.segment_rectangle(
        [0, 0, 1], [0, 0, 2], [0, 0, 0], [[1, 0, 0], [0, 1, 0]], [1, 1]
    )
    assert d2 == pytest.approx(1.0) and on_seg.shape == (3,) and on_rect.shape == (3,)


def test_single_items_broadcast_against_stacks():
    p = RNG.normal(size=(5, 3))
    d2, _ = geometry.point_segment(p, [0, 0, 0], [1, 0, 0])
    assert d2.shape == (5,)
    for i in range(5):
        assert d2[i] == pytest.approx(geometry.point_segment(p[i], [0, 0, 0], [1, 0, 0])[0])


def test_piercing_segment_and_segment_inside_box_have_zero_distance():
    d2, _, _ = geometry.segment_rectangle(
        [0, 0, -1], [0, 0, 1], [0, 0, 0], [[1, 0, 0], [0, 1, 0]], [1, 1]
    )
    assert d2 == pytest.approx(0.0, abs=1e-15)
    d2, _, _ = geometry.segment_cuboid([0, 0, -0.1], [0, 0, 0.1], [0, 0, 0], np.eye(3), [1, 1, 1])
    assert d2 == 0.0


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: geometry.point_segment([0, 0], [0, 0, 0], [1, 0, 0]), "p"),
        (lambda: geometry.point_segment([0, 0, 0], [0, np.nan, 0], [1, 0, 0]), "a0"),
        (lambda: geometry.point_segment([0, 0, 0], [0, 0, 0], "abc"), "a1"),
        (
            lambda: geometry.segment_segment(
                np.zeros((4, 3)), np.zeros((5, 3)), [0, 0, 0], [1, 0, 0]
            ),
            "a1",
        ),
        (
            lambda: geometry.segment_rectangle(
                [0, 0, 0], [1, 0, 0], [0, 0, 0], [[1, 0, 0], [1, 0, 0]], [1, 1]
            ),
            "axes",
        ),
        (
            lambda: geometry.segment_rectangle([0, 0, 0], [1, 0, 0], [0, 0, 0], np.eye(3), [1, 1]),
            "axes",
        ),
        (
            lambda: geometry.segment_cuboid(
                [0, 0, 0], [1, 0, 0], [0, 0, 0], 2 * np.eye(3), [1, 1, 1]
            ),
            "rotation",
        ),
        (
            lambda: geometry.segment_cuboid([0, 0, 0], [1, 0, 0], [0, 0, 0], np.eye(3), [1, -1, 1]),
            "half_extents",
        ),
        (lambda: geometry.cuboid_bounding_box([1, np.inf, 1]), "half_extents"),
    ],
)
def test_bad_input_raises_value_error_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=f"`{name}`") as info:
        call()
    assert isinstance(info.value, InvalidInputError)
    assert isinstance(info.value, RdcbfError)
