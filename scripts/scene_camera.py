"""The camera placement shared by the scene scripts (numpy only, so both the project venv and Blender's can import it)."""

import numpy as np


def look_at(pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """camera_to_world: columns = camera x, y, z axes and position (camera looks down its -z)."""
    pos = np.asarray(pos, float)
    z = pos - np.asarray(target, float)
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(up, float), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, pos
    return m
