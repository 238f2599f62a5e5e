import numpy as np
import pytest
import torch
from torch import nn

from maskgd.grasp import Grasp, as_array, turn_quarters
from maskgd.models.detector import DetectorConfig, build_detector, decode_detections
from maskgd.models.turns import LOOKS, QuarterTurnEnsemble

from conftest import detection

HEIGHT, WIDTH = 48, 64  # not square, so that a turn that forgot the sides' swap lands elsewhere


class Scripted(nn.Module):
    """Answers every call with its scripted detections, one per image in order, and records the images' shapes."""

    def __init__(self, answers: list[dict[str, torch.Tensor]]) -> None:
        super().__init__()
        self.answers, self.seen = answers, []

    def forward(self, images):
        self.seen += [tuple(image.shape) for image in images]
        return self.answers[: len(images)]


# Two grasps of the unturned view: A scores a little higher, B is what every turn finds.
A, B = Grasp(20, 14, 0, 16, 6), Grasp(44, 30, 35, 18, 6)


def turned(grasp: Grasp, k: int) -> Grasp:
    return Grasp(*turn_quarters(as_array([grasp]), k, WIDTH, HEIGHT)[0])


@pytest.mark.parametrize("turns", [2, 3, 4])
def test_what_every_turn_finds_ranks_first(turns):
    looks = LOOKS[:turns]
    answers = [detection([A, B], [0.6, 0.5])] + [detection([turned(B, k)], [0.9]) for k in looks[1:]]
    detector = Scripted(answers)
    out = QuarterTurnEnsemble(detector, turns=turns)([torch.zeros(3, HEIGHT, WIDTH)])[0]
    assert detector.seen == [(3, WIDTH, HEIGHT) if k % 2 else (3, HEIGHT, WIDTH) for k in looks]
    ranked = decode_detections(out)
    # B: (0.5 + 0.9 a turn) / turns; A: matched in no turn. Boxes and labels are the unturned view's.
    decoded_a, decoded_b = (g.grasp for g in decode_detections(answers[0]))
    assert [g.grasp for g in ranked] == [decoded_b, decoded_a]
    np.testing.assert_allclose([g.score for g in ranked], [(0.5 + 0.9 * (turns - 1)) / turns, 0.6 / turns], rtol=1e-6)


def test_a_turn_that_finds_it_elsewhere_does_not_count():
    # The turns find B's rectangle, but where B lies in the unturned view, not turned with the view.
    answers = [detection([A, B], [0.6, 0.5])] + [detection([B], [0.9]) for _ in range(3)]
    out = QuarterTurnEnsemble(Scripted(answers), turns=4)([torch.zeros(3, HEIGHT, WIDTH)])[0]
    assert decode_detections(out)[0].grasp.x == pytest.approx(A.x)


def test_one_turn_is_the_detector_itself_and_no_detection_stays_none():
    answers = [detection([A, B], [0.6, 0.5])]
    out = QuarterTurnEnsemble(Scripted(answers), turns=1)([torch.zeros(3, HEIGHT, WIDTH)])[0]
    assert out is answers[0]
    empty = [detection([], [])] + [detection([B], [0.9])] * 3
    out = QuarterTurnEnsemble(Scripted(empty), turns=4)([torch.zeros(3, HEIGHT, WIDTH)])[0]
    assert decode_detections(out) == []
    with pytest.raises(ValueError, match="1 to 4"):
        QuarterTurnEnsemble(Scripted([]), turns=5)


def test_wraps_a_real_detector_in_its_output_format():
    torch.manual_seed(0)
    detector = build_detector(DetectorConfig(depth=18, image_size=64, rpn_post_nms_top_n_test=20)).eval()
    images = [torch.rand(3, 64, 64), torch.rand(3, 64, 64)]
    with torch.no_grad():
        outputs = QuarterTurnEnsemble(detector, turns=4)(images)
    assert len(outputs) == 2
    for out in outputs:
        assert set(out) == {"boxes", "labels", "scores"}
        assert torch.all(out["scores"][:-1] >= out["scores"][1:])
        assert torch.all((out["scores"] >= 0) & (out["scores"] <= 1))
