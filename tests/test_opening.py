import numpy as np
import pytest
import torch
from torch import nn

from maskgd.grasp import Grasp, as_array
from maskgd.gripper import opening_mismatch, required_opening
from maskgd.masks import whiten
from maskgd.models.detector import decode_detections
from maskgd.models.opening import OpeningCheck, OpeningCheckConfig

from conftest import detection

SIZE = 64
# A bar 10 pixels wide (columns 27..36) and 48 long (rows 8..55): closed across (theta 0, an angle
# bin's centre, so that detections keep it exactly) it asks 10 pixels plus the fingers' room.
BAR = np.zeros((SIZE, SIZE), dtype=bool)
BAR[8:56, 27:37] = True
MARGIN = 3.0


def test_required_opening_is_the_stretch_across_plus_the_fingers_room():
    across = Grasp(32, 30, 0, 20, 8)
    # The run of pixel centres 27..36 is 9 pixels long; the fingers need MARGIN beyond each end.
    assert required_opening(BAR, across, MARGIN) == pytest.approx(9 + 2 * MARGIN)
    assert required_opening(BAR, Grasp(32, 30, 90, 20, 8), MARGIN) == pytest.approx(47 + 2 * MARGIN)  # along it
    assert required_opening(BAR, Grasp(10, 30, 0, 20, 8), MARGIN) is None  # centred off the object
    hole = BAR.copy()
    hole[8:56, 38:40] = True  # something 1 pixel beyond the bar: no room for a finger of 3
    assert required_opening(hole, across, MARGIN) is None
    assert required_opening(hole, across, 1.0) == pytest.approx(9 + 2)


def test_mismatch_is_the_log_ratio_capped_at_one():
    fits, wide, narrow = Grasp(32, 30, 0, 15, 8), Grasp(32, 30, 0, 30, 8), Grasp(32, 30, 0, 3, 8)
    mismatch = opening_mismatch(BAR, as_array([fits, wide, narrow, Grasp(10, 30, 0, 15, 8)]), MARGIN)
    np.testing.assert_allclose(mismatch, [0.0, np.log(2), 1.0, 1.0])  # the last is off the object


class Scripted(nn.Module):
    def __init__(self, answer: dict[str, torch.Tensor]) -> None:
        super().__init__()
        self.answer = answer

    def forward(self, images):
        return [self.answer for _ in images]


def whitened_bar() -> torch.Tensor:
    image = np.full((SIZE, SIZE, 3), 90, dtype=np.uint8)
    image[::7] = 254  # bright stripes on the object are still object: only pure white is background
    return torch.from_numpy(whiten(image, BAR)).permute(2, 0, 1).float() / 255


def test_the_check_ranks_a_fitting_opening_over_a_likelier_one_that_pinches():
    # The detector likes the opening that would put its fingers on the bar a little more.
    pinches, fits = Grasp(32, 30, 0, 6, 8), Grasp(32, 40, 0, 15, 8)
    answer = detection([pinches, fits], [0.9, 0.8])
    out = OpeningCheck(Scripted(answer), OpeningCheckConfig(weight=0.2, finger_margin=MARGIN))([whitened_bar()])[0]
    ranked = decode_detections(out)
    assert [g.grasp.w for g in ranked] == pytest.approx([15, 6])
    np.testing.assert_allclose([g.score for g in ranked], [0.8, 0.9 - 0.2 * np.log(15 / 6)], rtol=1e-6)
    assert set(out) == {"boxes", "labels", "scores"} and out["scores"].dtype == torch.float32
    # Weight 0 is no check: the detector's own answer, untouched.
    unchecked = OpeningCheck(Scripted(answer), OpeningCheckConfig(weight=0.0))([whitened_bar()])[0]
    assert unchecked is answer


def test_an_empty_answer_and_bad_settings():
    empty = detection([], [])
    assert OpeningCheck(Scripted(empty), OpeningCheckConfig(weight=0.2))([whitened_bar()])[0] is empty
    for bad in ({"weight": -0.1}, {"finger_margin": -1}, {"jaw_share": 0}, {"jaw_share": 1.5}):
        with pytest.raises(ValueError, match="opening check"):
            OpeningCheckConfig(**bad)
