"""What a pipeline finds in one image: :class:`Prediction`, its :class:`DetectedObject` s and their
scored grasps, as plain records with their JSON form.

Below both the pipeline that makes them and the pictures that draw them (:mod:`maskgd.overlays`),
so that neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maskgd.grasp import Grasp


@dataclass(frozen=True)
class ScoredGrasp:
    """A grasp and the detector's score for it (higher is better)."""

    grasp: Grasp
    score: float


@dataclass(frozen=True)
class DetectedObject:
    """One object the segmenter found: ``area`` in input pixels, ``bbox`` ``(x0, y0, x1, y1)`` with
    ``x1, y1`` exclusive, ``mask`` over the input frame, and its grasps (best first; none unless the
    object is a target)."""

    index: int
    area: int
    bbox: tuple[int, int, int, int]
    mask: np.ndarray
    grasps: tuple[ScoredGrasp, ...]
    target: bool

    def to_dict(self) -> dict:
        return {
            "index": self.index,
            "area": self.area,
            "bbox": list(self.bbox),
            "target": self.target,
            "grasps": [grasp_dict(g) for g in self.grasps],
        }


def grasp_dict(scored: ScoredGrasp) -> dict:
    x, y, theta, w, h = (round(float(v), 2) for v in scored.grasp.as_tuple())
    return {"x": x, "y": y, "theta": theta, "w": w, "h": h, "score": round(scored.score, 4)}


@dataclass(frozen=True)
class Prediction:
    """Everything found in one image; objects are ordered by area, largest first."""

    width: int
    height: int
    objects: tuple[DetectedObject, ...]
    note: str = ""

    @property
    def best(self) -> ScoredGrasp | None:
        """The top-1 grasp over the target objects, or None."""
        grasps = [g for o in self.objects if o.target for g in o.grasps]
        return max(grasps, key=lambda g: g.score) if grasps else None

    def to_dict(self) -> dict:
        best = self.best
        return {
            "width": self.width,
            "height": self.height,
            "objects": [o.to_dict() for o in self.objects],
            "best": grasp_dict(best) if best else None,
        } | ({"note": self.note} if self.note else {})
