"""Elementary homogeneous transforms (4×4, metres and radians)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def rot_x(angle: float) -> Array:
    """Rotation about x by ``angle`` [rad] as a 4×4 homogeneous transform."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0, 0.0], [0.0, c, -s, 0.0], [0.0, s, c, 0.0], [0.0, 0.0, 0.0, 1.0]])


def rot_z(angle: float) -> Array:
    """Rotation about z by ``angle`` [rad] as a 4×4 homogeneous transform."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def trans(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Array:
    """Pure translation by (x, y, z) [m] as a 4×4 homogeneous transform."""
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t
