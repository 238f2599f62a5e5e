"""The generator's grasp labels: what a parallel gripper can really do on the rendered object.

A candidate closes along a direction normal to one of a part's edges, through a point of that part.
Along that direction, within the jaw's band, the fingers close on the stretch of object that holds
the point (a ring's rim, one arm of a U) and must come down in free space just beyond it; the grasp
is kept when that opening fits the gripper and its centre lies on the object. Negatives are
plausible but wrong: a positive turned by 90 degrees where a finger would land on the object, that
matches no positive under the rectangle metric.
"""

from __future__ import annotations

import numpy as np

from maskgd.data.synthetic.config import HEIGHT, WIDTH, SyntheticConfig
from maskgd.data.synthetic.drawing import fill
from maskgd.grasp import Grasp
from maskgd.gripper import band_occupancy, closing_extent, jaw_contact
from maskgd.metrics import match_matrix

MIN_JAW_CONTACT = 0.6
ROUND = 12  # a part with more vertices than this is round (an ellipse)


def find_grasps(
    parts: list[np.ndarray], config: SyntheticConfig, rng: np.random.Generator
) -> tuple[list[Grasp], list[Grasp]]:
    """Positive grasps across stretches of the object narrower than the gripper, and negatives.

    Each try picks a part first, then one of its edge normals and a point inside it, so that every
    part gets its share of the labels: drawn over the whole object, a big round head would take
    them all and leave a handle that is just as graspable unlabelled.
    """
    mask = fill(parts)
    part_points = [np.argwhere(fill([part]) & mask)[:, ::-1].astype(np.float64) for part in parts]
    part_normals = [edge_normals(part, rng) for part in parts]
    usable = [i for i, points in enumerate(part_points) if len(points)]
    reach = config.max_opening
    positives: list[Grasp] = []
    negatives: list[Grasp] = []
    for _ in range(config.label_tries):
        if len(positives) >= config.max_grasps:
            break
        part = usable[int(rng.integers(len(usable)))]
        theta = float(rng.choice(part_normals[part])) + rng.normal(0, 2)
        jaw = rng.uniform(*config.jaw_size)
        if len(parts[part]) > ROUND:
            # Across a round part, the fingers hold only when the closing line passes near its centre
            # (off-centre, the contact normals lean out of the closing direction and it slips).
            centre_of_part = parts[part].mean(axis=0)
            radius = np.abs(parts[part] - centre_of_part).max()
            rad = np.deg2rad(theta)
            start = centre_of_part + np.array([np.sin(rad), np.cos(rad)]) * rng.uniform(-0.2, 0.2) * radius
        else:
            start = part_points[part][rng.integers(len(part_points[part]))]
        extent = closing_extent(mask, start, theta, jaw, reach, config.finger_margin)
        if extent is None:
            continue
        lo, hi = extent
        opening = hi - lo + 2 * config.finger_margin
        if opening > config.max_opening:
            continue
        rad = np.deg2rad(theta)
        centre = start + np.array([np.cos(rad), -np.sin(rad)]) * (lo + hi) / 2
        x, y = centre
        if not (0 <= x < WIDTH and 0 <= y < HEIGHT and mask[int(y), int(x)]):
            continue
        if jaw_contact(mask, centre, theta, jaw) < MIN_JAW_CONTACT:
            continue  # the jaws would pinch a sliver: the cap of a disc too wide to grasp
        grasp = Grasp(x, y, theta, opening, jaw)
        if not (0 <= grasp.corners()).all() or not (grasp.corners() < [WIDTH, HEIGHT]).all():
            continue
        if any(np.hypot(x - g.x, y - g.y) < 12 and abs(((theta - g.theta + 90) % 180) - 90) < 20 for g in positives):
            continue
        positives.append(grasp)
        # Turned a quarter, the grasp is wrong where a finger would come down on the object.
        if band_occupancy(mask, centre, theta + 90, jaw, np.array([-opening / 2, opening / 2])).any():
            negatives.append(Grasp(x, y, theta + 90, opening, jaw))
    if negatives:
        # A turned grasp can coincide with another positive (a square box is grasped both ways).
        wrong = ~match_matrix(negatives, positives).any(axis=1)
        negatives = [n for n, keep in zip(negatives, wrong, strict=True) if keep][: config.max_negatives]
    return positives, negatives


def edge_normals(part: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Closing directions normal to a part's edges, in degrees (any direction for a round part)."""
    if len(part) > ROUND:
        # Round: every direction is a normal. Label them 15 degrees apart: a good grasp must match one
        # label in angle (within 30 degrees) and in overlap (Jaccard 0.25) at once, and with labels at
        # random offsets 30 degrees apart, grasps through the centre often matched neither.
        return rng.uniform(0, 15) + np.arange(-90, 90, 15)
    # Edge direction (dx, dy) has the normal (dy, -dx); the angle is counter-clockwise on screen.
    edges = np.roll(part, -1, axis=0) - part
    return np.degrees(np.arctan2(edges[:, 0], edges[:, 1]))
