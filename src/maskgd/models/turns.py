"""A grasp detector that looks at each view in quarter turns and ranks by what the turns agree on.

The detector's angle classes are 180/19 degrees wide, so a quarter turn moves a grasp by nine and
a half bins: each turn sees the grasp at another place within its bin, and its boxes are regressed
along other image axes. :class:`QuarterTurnEnsemble` keeps the detections of the unturned view and
scores each by the mean, over the turns, of the best score among that turn's detections that match
it under the rectangle metric (its own score in the unturned view, nothing from a turn with no
match). The ranking then favours a grasp every turn finds over one a single look found a little
likelier. On a synthetic world of other objects than the test's (``benchmarks/bench_turns.py``,
docs/benchmarks.md), four looks lifted Mask-GD's top-1 with predicted masks 88.7 -> 91.9% with 30
proposals a look, but only 92.4 -> 93.9% with the 10 the default keeps, and nothing with true masks,
at four times the detector's time: an option (``evaluate.turns``), not the default.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from maskgd.grasp import DEFAULT_ANGLE_BINS, from_detections, turn_quarters
from maskgd.metrics import match_matrix

# The quarter turns (counter-clockwise) the looks take, in order: the unturned view, then the two
# that move the angle bins by half a bin, then the half turn, which maps every bin onto itself.
LOOKS = (0, 1, 3, 2)


class QuarterTurnEnsemble(nn.Module):
    """``detector`` on each image in its first ``turns`` :data:`LOOKS`; the output is the detector's
    own (``boxes``, ``labels``, ``scores`` per image, best first), the unturned view's detections
    with the looks' agreement as score."""

    def __init__(self, detector: nn.Module, turns: int = 4, angle_bins: int = DEFAULT_ANGLE_BINS) -> None:
        super().__init__()
        if not 1 <= turns <= 4:
            raise ValueError(f"turns must be 1 to 4 quarter turns, got {turns}")
        self.detector, self.turns, self.angle_bins = detector, turns, angle_bins

    def forward(self, images: Sequence[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
        turned = [torch.rot90(image, k, (-2, -1)) for image in images for k in LOOKS[: self.turns]]
        outputs = self.detector(turned)
        return [self._agreed(image, outputs[i * self.turns : (i + 1) * self.turns]) for i, image in enumerate(images)]

    def _agreed(self, image: torch.Tensor, looks: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
        own, *others = looks
        if len(own["scores"]) == 0 or not others:
            return own
        height, width = image.shape[-2:]
        grasps = self._grasps(own)
        score = own["scores"].detach().float().cpu().numpy().astype(np.float64)
        for k, look in zip(LOOKS[1:], others, strict=False):  # the first turns - 1 of them
            if len(look["scores"]) == 0:
                continue
            # The turned view is height wide after an odd number of turns.
            size = (height, width) if k % 2 else (width, height)
            back = turn_quarters(self._grasps(look), -k, *size)
            agree = match_matrix(grasps, back) * look["scores"].detach().float().cpu().numpy()[None, :]
            score += agree.max(axis=1)
        score /= self.turns
        order = torch.from_numpy(np.argsort(-score, kind="stable"))
        return {
            "boxes": own["boxes"][order],
            "labels": own["labels"][order],
            "scores": torch.from_numpy(score[order.numpy()]).to(own["scores"].dtype),
        }

    def _grasps(self, detection: dict[str, torch.Tensor]) -> np.ndarray:
        boxes = detection["boxes"].detach().float().cpu().numpy().astype(np.float64)
        return from_detections(detection["labels"].cpu().numpy(), boxes, self.angle_bins)
