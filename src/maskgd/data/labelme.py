"""Hand-drawn object masks from LabelMe JSON files (how the paper's authors labelled Cornell)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from maskgd.data.sample import DatasetError


def read_labelme_mask(path: Path, shape: tuple[int, int] | None = None, labels: set[str] | None = None) -> np.ndarray:
    """Rasterise the polygons (and rectangles) of a LabelMe file into one ``(H, W)`` bool mask.

    ``shape`` defaults to the file's ``imageHeight`` and ``imageWidth``; ``labels`` keeps only the
    shapes with those labels (all shapes by default).
    """
    path = Path(path)
    try:
        document = json.loads(path.read_text())
        height, width = shape or (int(document["imageHeight"]), int(document["imageWidth"]))
        shapes = document["shapes"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise DatasetError(f"{path}: not a LabelMe annotation ({error})") from error
    mask = np.zeros((height, width), dtype=np.uint8)
    drawn = 0
    for index, shape_record in enumerate(shapes):
        if labels is not None and shape_record.get("label") not in labels:
            continue
        kind = shape_record.get("shape_type") or "polygon"
        points = np.asarray(shape_record.get("points", []), dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2 or not np.all(np.isfinite(points)):
            raise DatasetError(f"{path}: shape {index} has malformed points")
        if kind == "rectangle" and len(points) == 2:
            (x0, y0), (x1, y1) = points
            points = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        elif kind != "polygon" or len(points) < 3:
            raise DatasetError(
                f"{path}: shape {index} is a {kind!r} with {len(points)} points; polygons and rectangles are supported"
            )
        cv2.fillPoly(mask, [np.round(points).astype(np.int32)], 1)
        drawn += 1
    if drawn == 0:
        raise DatasetError(f"{path}: no shape to draw a mask from")
    return mask.astype(bool)
