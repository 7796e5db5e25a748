"""Obstacles of a scenario at run time: kinematic trajectories and the state handed to a shield."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from safe_env.robot_model import quat_to_mat
from safe_env.scenario import Obstacle

__all__ = ["SHIELD_TYPES", "ObstacleState", "ObstacleTrajectories", "shield_shape"]

FloatArray = NDArray[np.float64]

#: Obstacle primitive types handed to the shield (a cylinder is handed over as a capsule).
SHIELD_TYPES = ("sphere", "capsule", "box")


@dataclass(frozen=True)
class ObstacleState:
    """One obstacle primitive as the shield (and the observation) is told about it.

    Attributes:
        name: Obstacle name (unique in the scenario).
        type: ``"sphere"``, ``"capsule"`` or ``"box"``. A scenario cylinder is handed over as the
            capsule of the same radius whose segment is the cylinder's axis (it contains the
            cylinder).
        position: Center in the world frame (m), shape (3,).
        rotation: World-from-local rotation, shape (3, 3). A capsule's segment is its local z
            axis; a box's half extents are along its local axes.
        size: ``[radius]`` (sphere), ``[half_height, radius]`` (capsule: the segment is
            ``position -+ rotation[:, 2] * half_height``) or ``[hx, hy, hz]`` (box half extents).
        velocity: Measured velocity (m/s): ``scale * true_velocity + bias + noise``, the same
            numbers the observation shows, shape (3,).
        true_velocity: The true velocity (m/s), shape (3,).
        group: Composite-obstacle group name, or None.
    """

    name: str
    type: str
    position: FloatArray
    rotation: FloatArray
    size: FloatArray
    velocity: FloatArray
    true_velocity: FloatArray
    group: str | None

    @property
    def radius(self) -> float:
        """Sphere or capsule radius; 0 for a box."""
        if self.type == "sphere":
            return float(self.size[0])
        if self.type == "capsule":
            return float(self.size[1])
        return 0.0

    @property
    def half_height(self) -> float:
        """Half length of a capsule's segment; 0 for a sphere or a box."""
        return float(self.size[0]) if self.type == "capsule" else 0.0

    @property
    def half_extents(self) -> FloatArray:
        """Box half extents; zeros for a sphere or a capsule."""
        return self.size.copy() if self.type == "box" else np.zeros(3)


def shield_shape(obstacle: Obstacle) -> tuple[str, FloatArray]:
    """The shield's primitive type and ``size`` vector of a scenario obstacle."""
    if obstacle.type == "sphere":
        return "sphere", np.array([obstacle.radius])
    if obstacle.type == "cylinder":
        return "capsule", np.array([obstacle.half_height, obstacle.radius])
    return "box", obstacle.half_extents.copy()


class ObstacleTrajectories:
    """Positions and velocities of every obstacle as functions of time.

    Constant-velocity and oscillating obstacles are evaluated together with numpy; waypoint paths
    one by one (:meth:`evaluate`), or everything at many times at once (:meth:`positions`, what
    the environment calls once per control step for all its physics substeps). ``speed_scale``
    multiplies every speed: velocities and path speeds directly, oscillations through their
    frequency (so the peak speed scales, not the amplitude). A constant-velocity obstacle is at
    its ``position`` (plus jitter) at its ``anchor_time``.

    Args:
        obstacles: The scenario's obstacles.
        speed_scale: The scenario's ``obstacle_speed`` (>= 0).
        offsets: Position offset of each obstacle (jitter), shape (n, 3).
    """

    def __init__(
        self, obstacles: Sequence[Obstacle], speed_scale: float, offsets: FloatArray
    ) -> None:
        n = len(obstacles)
        self.n = n
        self._p0 = np.array([o.position for o in obstacles]).reshape(n, 3) + offsets
        self._vel = np.zeros((n, 3))
        self._amp = np.zeros((n, 3))
        self._omega = np.zeros(n)
        self._phase = np.zeros(n)
        # waypoint paths: (obstacle index, points (k, 3), cumulative lengths (k,), speed)
        self._paths: list[tuple[int, FloatArray, FloatArray, float]] = []
        for i, o in enumerate(obstacles):
            m = o.motion
            if m.kind == "velocity":
                self._vel[i] = m.velocity * speed_scale
                self._p0[i] -= self._vel[i] * m.anchor_time
            elif m.kind == "oscillate":
                self._amp[i] = m.amplitude
                self._omega[i] = m.angular_frequency(speed_scale)
                self._phase[i] = m.phase
            elif m.kind == "waypoints":
                points = np.vstack([o.position, m.waypoints]) + offsets[i]
                if m.mode == "loop":
                    points = np.vstack([points, points[:1]])
                else:
                    points = np.vstack([points, points[-2::-1]])
                seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
                cum = np.concatenate([[0.0], np.cumsum(seg)])
                self._paths.append((i, points, cum, m.speed * speed_scale))
        self._pack_paths()

    def _pack_paths(self) -> None:
        """The waypoint paths as padded arrays, for :meth:`positions`: every path's points,
        cumulative lengths (padded with +inf, so that no time falls in a padding segment) and
        segment directions, computed once with the same operations :meth:`evaluate` uses."""
        n_paths = len(self._paths)
        n_seg = max((len(cum) - 1 for _, _, cum, _ in self._paths), default=0)
        self._path_index = np.array([i for i, *_ in self._paths], dtype=np.intp)
        self._path_rows = np.arange(n_paths)
        self._path_last = np.array([len(cum) - 2 for _, _, cum, _ in self._paths], dtype=np.intp)
        self._path_total = np.array([cum[-1] for _, _, cum, _ in self._paths], dtype=np.float64)
        self._path_speed = np.array([speed for *_, speed in self._paths], dtype=np.float64)
        self._path_cum = np.full((n_paths, n_seg + 1), np.inf)
        self._path_points = np.zeros((n_paths, n_seg + 1, 3))
        self._path_direction = np.zeros((n_paths, max(n_seg, 1), 3))
        for row, (_, points, cum, _) in enumerate(self._paths):
            self._path_cum[row, : len(cum)] = cum
            self._path_points[row, : len(points)] = points
            with np.errstate(divide="ignore", invalid="ignore"):
                for k in range(len(cum) - 1):
                    self._path_direction[row, k] = (points[k + 1] - points[k]) / (
                        cum[k + 1] - cum[k]
                    )

    def evaluate(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Positions and true velocities at time ``t``.

        Returns:
            ``(positions, velocities)``, each of shape (n, 3).
        """
        arg = self._omega * t + self._phase
        pos = self._p0 + self._vel * t + self._amp * np.sin(arg)[:, None]
        vel = self._vel + self._amp * (self._omega * np.cos(arg))[:, None]
        for i, points, cum, speed in self._paths:
            total = cum[-1]
            s = (speed * t) % total
            k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(cum) - 2)
            direction = (points[k + 1] - points[k]) / (cum[k + 1] - cum[k])
            pos[i] = points[k] + direction * (s - cum[k])
            vel[i] = direction * speed
        return pos, vel

    def positions(self, times: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions and true velocities at every time of ``times`` in one vectorised
        evaluation: the same numbers as :meth:`evaluate` at each time.

        Args:
            times: Times (s), shape (T,).

        Returns:
            ``(positions, velocities)``, each of shape (T, n, 3).
        """
        t = np.asarray(times, dtype=np.float64)
        arg = self._omega * t[:, None] + self._phase
        pos = self._p0 + self._vel * t[:, None, None] + self._amp * np.sin(arg)[:, :, None]
        vel = self._vel + self._amp * (self._omega * np.cos(arg))[:, :, None]
        if len(self._paths):
            s = (self._path_speed * t[:, None]) % self._path_total
            # searchsorted(cum, s, side="right") - 1, clipped to the last segment
            k = np.minimum(
                np.count_nonzero(self._path_cum <= s[:, :, None], axis=2) - 1, self._path_last
            )
            rows = self._path_rows
            start = self._path_cum[rows, k]
            direction = self._path_direction[rows, k]
            pos[:, self._path_index] = (
                self._path_points[rows, k] + direction * (s - start)[:, :, None]
            )
            vel[:, self._path_index] = direction * self._path_speed[:, None]
        return pos, vel


def rotations(obstacles: Sequence[Obstacle]) -> FloatArray:
    """World-from-local rotation of every obstacle, shape (n, 3, 3)."""
    return np.array([quat_to_mat(o.orientation) for o in obstacles]).reshape(len(obstacles), 3, 3)
