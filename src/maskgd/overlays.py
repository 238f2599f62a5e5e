"""Pictures for people: masks and grasp rectangles drawn over images (MLflow artifacts, reports, CLI)."""

from __future__ import annotations

import cv2
import numpy as np

from maskgd.grasp import Grasp
from maskgd.prediction import Prediction

JAW_COLOUR = (0, 200, 0)  # RGB: the gripper plates (the sides p1-p2 and p3-p0)
OPENING_COLOUR = (230, 30, 30)  # the opening edges (p0-p1 and p2-p3)
TRUE_COLOUR = (255, 255, 0)
PREDICTED_COLOUR = (255, 0, 255)


def _outline(image: np.ndarray, mask: np.ndarray, colour: tuple[int, int, int]) -> None:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(image, contours, -1, colour, 1)


def mask_overlay(rgb: np.ndarray, true_mask: np.ndarray | None, predicted_mask: np.ndarray | None) -> np.ndarray:
    """The image with the true mask's outline in yellow and the predicted one's in magenta."""
    image = np.ascontiguousarray(rgb.copy())
    if true_mask is not None:
        _outline(image, true_mask, TRUE_COLOUR)
    if predicted_mask is not None:
        _outline(image, predicted_mask, PREDICTED_COLOUR)
    return image


def draw_grasps(rgb: np.ndarray, grasps: list[Grasp], thickness: int = 1, dim: bool = False) -> np.ndarray:
    """Grasp rectangles: jaws in green, opening edges in red (dimmer when ``dim``, for truths)."""
    image = np.ascontiguousarray(rgb.copy())
    scale = 0.5 if dim else 1.0
    jaw = tuple(int(c * scale) for c in JAW_COLOUR)
    opening = tuple(int(c * scale) for c in OPENING_COLOUR)
    for grasp in grasps:
        p0, p1, p2, p3 = (tuple(int(round(v)) for v in point) for point in grasp.corners())
        cv2.line(image, p0, p1, opening, thickness, cv2.LINE_AA)
        cv2.line(image, p2, p3, opening, thickness, cv2.LINE_AA)
        cv2.line(image, p1, p2, jaw, thickness + 1, cv2.LINE_AA)
        cv2.line(image, p3, p0, jaw, thickness + 1, cv2.LINE_AA)
    return image


def draw_prediction(rgb: np.ndarray, prediction: Prediction) -> np.ndarray:
    """A pipeline's answer: every object's outline (targets in magenta, others in yellow), the
    targets' grasps, and the best one drawn thicker."""
    image, best = np.ascontiguousarray(rgb.copy()), prediction.best
    for found in prediction.objects:
        _outline(image, found.mask, PREDICTED_COLOUR if found.target else TRUE_COLOUR)
        image = draw_grasps(image, [g.grasp for g in found.grasps if g is not best], dim=True)
    return draw_grasps(image, [best.grasp], thickness=2) if best else image
