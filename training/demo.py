"""The README's main job (``make demo`` runs ``python -m training.demo``).

1. A short geometry section: each distance query of the Rust core on a batch of random inputs,
   with example results and the throughput measured in this run.
2. The end-to-end job of :mod:`training.run_demo`: PPO trained with the RDCBF shield and without
   it on scenario A, both evaluated with and without the shield (and the GoalPlanner as a
   reference); the comparison table and the path of the report. ``--timesteps`` and
   ``--episodes`` set the budget (see ``python -m training.demo --help``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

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


def print_geometry(n: int = 50_000) -> None:
    """The geometry section: one row per query, and the bounding box of a plate."""
    rows = geometry_demo(n)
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


def main(argv: Sequence[str] | None = None) -> Path:
    """The geometry section, then the end-to-end training and evaluation job."""
    from training import run_demo

    run_demo.build_parser().parse_args(argv)  # --help and bad flags before any work
    print("## Geometry queries of the Rust core\n")
    print_geometry()
    print("\n## PPO with and without the RDCBF shield (scenario A)\n")
    return run_demo.main(argv)


if __name__ == "__main__":
    main()
