"""Baselines a learned grasp detector must beat on the same test: a few lines of geometry.

The principal-axis heuristic puts the grasp at the mask's centroid, closing across the mask's minor
principal axis, with a fixed rectangle. On single, centred, convex objects it already scores well
under the rectangle metric, so every accuracy of the pipeline is read beside it.
"""

from __future__ import annotations

import numpy as np

from maskgd.grasp import Grasp


def principal_axis_grasp(mask: np.ndarray, opening: float = 25.0, jaw: float = 12.0) -> Grasp | None:
    """The centroid of ``mask`` with the jaws closing across its minor principal axis, a fixed
    ``opening`` by ``jaw`` rectangle; None for an empty mask."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    x, y = xs.mean(), ys.mean()
    if len(xs) < 2:
        return Grasp(float(x), float(y), 0.0, opening, jaw)
    eigenvalues, eigenvectors = np.linalg.eigh(np.cov(np.stack([xs - x, ys - y])))
    minor = eigenvectors[:, int(np.argmin(eigenvalues))]
    # Our angle is counter-clockwise on screen (y down): the direction (dx, dy) has angle atan2(-dy, dx).
    theta = float(np.degrees(np.arctan2(-minor[1], minor[0])))
    theta = (theta + 90.0) % 180.0 - 90.0
    return Grasp(float(x), float(y), theta, opening, jaw)
