"""Hand-built obstacle scenes in the robot frame (x forward, y left), as (M, 2) point arrays."""

import numpy as np


def segment(x0, y0, x1, y1, spacing=0.01):
    n = max(2, int(np.hypot(x1 - x0, y1 - y0) / spacing) + 1)
    t = np.linspace(0.0, 1.0, n)
    return np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)])


def scene(*segments):
    return np.vstack(segments) if segments else np.zeros((0, 2))


def open_space():
    """Nothing within 10 m: an empty scan."""
    return np.zeros((0, 2))


def block_ahead_right(distance=0.5):
    """A short wall ahead covering the robot's right half and centre; free to the left."""
    return scene(segment(distance, -0.6, distance, 0.05))


def dead_end(depth=0.45, half_width=0.4):
    """A corridor closed ahead: side walls at +-half_width and a wall ahead at depth."""
    return scene(
        segment(-0.6, half_width, depth, half_width),
        segment(depth, half_width, depth, -half_width),
        segment(depth, -half_width, -0.6, -half_width),
    )
