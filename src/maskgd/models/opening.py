"""Mask-GD's opening check: each detection re-scored by how well its opening fits the object's mask.

The detector sees the whitened view, whose pure-white pixels are the background and the rest the
object (the segmenter's mask, or the true one). Along each detected grasp's closing line the mask
says how wide the stretch of object is that the fingers would close on, with room for them beyond
it (:func:`maskgd.gripper.required_opening`). A grasp whose opening is far from that, fingers that
would come down on the object or close far out in the air, loses ``weight`` times the mismatch
``|log(w / required)|`` (capped at 1; 1 where its line finds no stretch to close on), and the
detections are ranked again. It is what segmenting first makes possible: the whole-image detector
has no mask to check against. Chosen on a synthetic world of other objects than the test's
(``benchmarks/bench_opening.py``, docs/benchmarks.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from maskgd.grasp import DEFAULT_ANGLE_BINS, from_detections
from maskgd.gripper import opening_mismatch


@dataclass(frozen=True)
class OpeningCheckConfig:
    """``weight``: score a detection loses at full mismatch (0: no check); ``finger_margin``: the
    fingers' room beyond the object, in view pixels; ``jaw_share``: the middle share of the jaw
    the stretch is judged over."""

    weight: float = 0.0
    finger_margin: float = 3.0
    jaw_share: float = 0.5

    def __post_init__(self) -> None:
        if self.weight < 0 or self.finger_margin < 0 or not 0 < self.jaw_share <= 1:
            raise ValueError(
                "opening check: weight and finger_margin must be >= 0 and jaw_share in (0, 1], got "
                f"{self.weight}, {self.finger_margin}, {self.jaw_share}"
            )


class OpeningCheck(nn.Module):
    """``detector`` on whitened views, its detections re-scored by :class:`OpeningCheckConfig`; the
    output is the detector's own format (``boxes``, ``labels``, ``scores`` per image, best first)."""

    def __init__(self, detector: nn.Module, config: OpeningCheckConfig, angle_bins: int = DEFAULT_ANGLE_BINS) -> None:
        super().__init__()
        self.detector, self.config, self.angle_bins = detector, config, angle_bins

    def forward(self, images: Sequence[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
        outputs = self.detector(images)
        if self.config.weight == 0:
            return outputs
        return [self._checked(image, output) for image, output in zip(images, outputs, strict=True)]

    def _checked(self, image: torch.Tensor, detection: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        if len(detection["scores"]) == 0:
            return detection
        mask = (image < 1.0).any(dim=0).cpu().numpy()  # whitening paints the background 255 in every channel
        boxes = detection["boxes"].detach().float().cpu().numpy().astype(np.float64)
        grasps = from_detections(detection["labels"].cpu().numpy(), boxes, self.angle_bins)
        mismatch = opening_mismatch(mask, grasps, self.config.finger_margin, self.config.jaw_share)
        score = detection["scores"].detach().float().cpu().numpy().astype(np.float64) - self.config.weight * mismatch
        order = torch.from_numpy(np.argsort(-score, kind="stable"))
        return {
            "boxes": detection["boxes"][order],
            "labels": detection["labels"][order],
            "scores": torch.from_numpy(score[order.numpy()]).to(detection["scores"].dtype),
        }
