"""Upright boxes, the obstacles of every world: centre, full extents and heading about z (m, rad)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    """An upright box obstacle: centre (m), full extents (m), heading about z (rad)."""

    name: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    def pose(self) -> np.ndarray:
        """[4, 4] world pose of the box centre."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        pose = np.eye(4)
        pose[:2, :2] = [[c, -s], [s, c]]
        pose[:3, 3] = self.center
        return pose

    def corners(self) -> np.ndarray:
        """[8, 3] world coordinates of the corners."""
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
        local = signs * (np.asarray(self.size) / 2.0)
        pose = self.pose()
        return local @ pose[:3, :3].T + pose[:3, 3]

    @property
    def top(self) -> float:
        """Height of the top face (m)."""
        return self.center[2] + self.size[2] / 2.0

    def contains_xy(self, xy: np.ndarray) -> np.ndarray:
        """[N] bool: which of the points xy [N, 2] lie over the box's top face (inclusive)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = np.asarray(xy, dtype=float) - np.asarray(self.center[:2])
        local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
        return np.all(np.abs(local) <= np.asarray(self.size[:2]) / 2.0, axis=1)
