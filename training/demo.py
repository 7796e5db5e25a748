"""The README's main job. Until the environment lands it is a small geometry demo: it runs each
distance query of the Rust core on a batch of random inputs and prints a table of example
results and throughput measured in this run."""

from __future__ import annotations

import time

import numpy as np

from safe_env import geometry


def _throughput(fn, n: int) -> float:
    start = time.perf_counter()
    fn()
    return n / (time.perf_counter() - start)


def geometry_demo(n: int = 200_000, seed: int = 0) -> list[dict[str, object]]:
    """Runs every query on `n` random inputs; returns one row per query."""
    rng = np.random.default_rng(seed)
    p0, p1, p, center = (rng.normal(size=(n, 3)) for _ in range(4))
    rot = np.broadcast_to(np.eye(3), (n, 3, 3))
    axes = np.broadcast_to(np.eye(3)[:2], (n, 2, 3))
    half2 = rng.uniform(0.1, 1.0, size=(n, 2))
    half3 = rng.uniform(0.1, 1.0, size=(n, 3))
    queries = {
        "point-segment": lambda: geometry.point_segment(p, p0, p1),
        "segment-segment": lambda: geometry.segment_segment(p0, p1, p, center),
        "segment-rectangle": lambda: geometry.segment_rectangle(p0, p1, center, axes, half2),
        "segment-cuboid (exact)": lambda: geometry.segment_cuboid(p0, p1, center, rot, half3),
        "segment-cuboid (bounding box)": lambda: geometry.segment_cuboid(
            p0, p1, center, rot, half3, exact=False
        ),
    }
    rows = []
    for name, fn in queries.items():
        d2 = np.asarray(fn()[0])
        rows.append(
            {
                "query": name,
                "mean distance [m]": float(np.sqrt(d2).mean()),
                "zero-distance share": float(np.mean(d2 == 0.0)),
                "queries/s (Python batch)": _throughput(fn, n),
            }
        )
    return rows


def main() -> None:
    rows = geometry_demo()
    d_re, r_e, vol = geometry.cuboid_bounding_box([0.5, 0.3, 0.05])
    header = list(rows[0])
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print(
            f"| {r['query']} | {r['mean distance [m]']:.4f} | {r['zero-distance share']:.3f} "
            f"| {r['queries/s (Python batch)']:.3g} |"
        )
    print(
        f"\nbounding box of a 1.0 x 0.6 x 0.1 m plate: d_re = {d_re:.4f} m, r_e = {r_e:.4f} m, "
        f"volume = {vol:.4f} m^3 (box: {1.0 * 0.6 * 0.1:.4f} m^3)"
    )


if __name__ == "__main__":
    main()
