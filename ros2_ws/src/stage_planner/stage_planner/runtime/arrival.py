"""Arrival detection and odometry sanity checks (pure).

Odometry is taken in the map frame (the sim publishes odom == map; on a real robot the odom ->
map offset must be zero or the pose source must be a map-frame localisation).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np


class OdomFilter:
    """Rejects odometry that cannot be a pose on the map.

    Args:
        positions: ``[n, 2]`` node coordinates (metres).
        max_edge_length: longest map edge (metres).
        factor: a pose farther than ``factor * max_edge_length`` from every node is rejected.
    """

    def __init__(self, positions: np.ndarray, max_edge_length: float, factor: float = 3.0):
        self.positions = np.asarray(positions, dtype=np.float64)
        self.limit = factor * max(max_edge_length, 1e-6)

    def check(self, x: float, y: float) -> Optional[str]:
        """None if the pose is usable, else a one-line reason."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return f'odometry pose is not finite ({x}, {y})'
        d = float(np.min(np.hypot(self.positions[:, 0] - x, self.positions[:, 1] - y)))
        if d > self.limit:
            return f'odometry pose ({x:.2f}, {y:.2f}) is {d:.1f} m from the nearest node (limit {self.limit:.1f} m)'
        return None


def max_edge_length(positions: np.ndarray, pairs: np.ndarray) -> float:
    """Longest edge (metres) given ``[n, 2]`` positions and ``[E, 2]`` dense endpoint pairs."""
    if len(pairs) == 0:
        return 1.0
    d = positions[pairs[:, 0]] - positions[pairs[:, 1]]
    return float(np.max(np.hypot(d[:, 0], d[:, 1])))


def edge_yaw(positions: np.ndarray, a: int, b: int) -> float:
    """Heading (rad, ROS/Nav2 convention: atan2(dy, dx)) of travel from node a to node b."""
    dx, dy = positions[b] - positions[a]
    return math.atan2(float(dy), float(dx))


def yaw_from_quaternion(qz: float, qw: float, qx: float = 0.0, qy: float = 0.0) -> float:
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def quaternion_from_yaw(yaw: float) -> tuple:
    """(x, y, z, w) of a rotation about z."""
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
