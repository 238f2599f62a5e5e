"""How well each table model holds the official Cornell board, and what the labeller makes of the frames.

For every official frame in ../shared/realdata (61, depth only: no label is read for the fit), the share of
the board's central region (below the wall at the back, inside the board's edges, 20 px clear of the
grasps' extent) that stands more than 5 mm off a plane, a quadric and :func:`maskgd.table.fit_table`'s
surface, each fitted by the same RANSAC. Then the automatic labeller on every frame: its masks' area, its
confidence and flags, and its IoU against the outlines drawn by hand in tests/data/cornell_outlines.

    python benchmarks/bench_table_surface.py
"""

from __future__ import annotations

import json
import time

import numpy as np
from skimage.measure import ransac

from maskgd.data import read_cornell
from maskgd.data.labelme import read_labelme_mask
from maskgd.grasp import as_array, corners_from_array
from maskgd.labeller import LabellerConfig, label_mask
from maskgd.masks import mask_iou
from maskgd.table import Surface, table_height

from common import REPO, context

FRAMES = REPO.parent / "shared" / "realdata" / "cornell_01_XiongCaiyu_Tensorrt-robotic-grasping"
OUTLINES = REPO / "tests" / "data" / "cornell_outlines"
INLIER_M = 0.005


def polynomial_height(depth: np.ndarray, degree: int) -> np.ndarray:
    """Height above a surface of ``degree`` (1: a plane, 2: a quadric) found by RANSAC on a grid, as the
    library's fit starts, without its second start or its choice of degree."""
    rows, cols = np.mgrid[0 : depth.shape[0] : 8, 0 : depth.shape[1] : 8]
    x, y = (cols - depth.shape[1] / 2) / depth.shape[1], (rows - depth.shape[0] / 2) / depth.shape[1]
    powers = [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]
    terms = np.stack([(x**i * y**j).ravel() for i, j in powers], axis=-1)
    depths = depth[::8, ::8].ravel().astype(np.float64)
    surface, _ = ransac((terms, depths), Surface, len(powers), 2 * INLIER_M, max_trials=300, rng=0)
    every_row, every_col = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    x, y = (every_col - depth.shape[1] / 2) / depth.shape[1], (every_row - depth.shape[0] / 2) / depth.shape[1]
    fitted = np.stack([x**i * y**j for i, j in powers], axis=-1) @ surface.coefficients
    return fitted - depth


def board_region(shape: tuple[int, int], grasps) -> np.ndarray:
    corners = corners_from_array(as_array(grasps)).reshape(-1, 2)
    (left, top), (right, bottom) = corners.min(axis=0).astype(int) - 20, corners.max(axis=0).astype(int) + 20
    board = np.zeros(shape, dtype=bool)
    board[160:460, 120:520] = True
    board[max(top, 0) : bottom, max(left, 0) : right] = False
    return board


def main() -> None:
    dataset = read_cornell(FRAMES)
    off = {"plane": [], "quadric": [], "maskgd.table": []}
    labels, outline_ious = [], {}
    start = time.perf_counter()
    for entry in dataset.entries:
        sample = dataset.load(entry)
        board = board_region(sample.depth.shape, sample.grasps)
        heights = {
            "plane": polynomial_height(sample.depth, 1),
            "quadric": polynomial_height(sample.depth, 2),
            "maskgd.table": table_height(sample.depth),
        }
        for name, height in heights.items():
            off[name].append(float(np.mean(np.abs(height[board]) > INLIER_M)))
        label = label_mask(sample.rgb, sample.grasps, sample.depth, sample.background)
        labels.append((label.mask.sum(), label.confidence, "depth" in label.cues))
        outline = OUTLINES / f"pcd{entry.sample_id}r.json"
        if outline.exists():
            outline_ious[entry.sample_id] = mask_iou(label.mask, read_labelme_mask(outline))
    areas = np.array([area for area, _, _ in labels])
    confidences = np.array([confidence for _, confidence, _ in labels])
    threshold = 0.6  # params.yaml's mask_label.confidence_threshold
    report = {
        "benchmark": "table surface and labeller on the official Cornell frames",
        **context(),
        "frames": len(labels),
        "board_off_by_5mm": {
            name: {"mean": round(float(np.mean(v)), 4), "max": round(float(np.max(v)), 4)} for name, v in off.items()
        },
        "labeller": {
            "mask_px": {"median": int(np.median(areas)), "mean": int(areas.mean()), "max": int(areas.max())},
            "over_max_area": int(np.sum(areas > LabellerConfig().max_area * 480 * 640)),
            "mean_confidence": round(float(confidences.mean()), 3),
            "flagged": int(np.sum(confidences < threshold)),
            "by_colour_alone": int(sum(not used_depth for _, _, used_depth in labels)),
            # The mean of the IoUs themselves, not of their rounded figures (which put 0.9105 at 0.91).
            "iou_against_hand_outlines": {frame: round(iou, 3) for frame, iou in outline_ious.items()},
            "mean_iou_against_hand_outlines": round(float(np.mean(list(outline_ious.values()))), 4),
        },
        "seconds": round(time.perf_counter() - start, 1),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
