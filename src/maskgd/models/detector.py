"""Stage 2: the grasp detector, a Faster R-CNN assembled from torchvision's detection parts.

After Chu et al., as Mask-GD uses it:

* backbone: a ResNet (18/34/50/101; ``width`` scales its channels) cut after ``layer3``, the
  shared stride-16 map;
* grasp proposal network: torchvision's RPN with 3 scales x 3 aspect ratios of anchors on that map;
* RoIAlign (7x7) of the proposals, then ``layer4`` and average pooling as the box head;
* predictor: ``bins + 1`` classes (angle bins and background) with class-specific box regression.

A grasp is an angle class plus the axis-aligned box of its un-rotated rectangle
(:func:`maskgd.grasp.to_detection_targets`), which is what lets a standard detector find rotated
rectangles. :class:`CredibleGraspHeads` replaces torchvision's fixed score threshold with a
credibility rule (``DetectorConfig.scoring``): the paper's, an angle class credible where it beats
the background class of the same proposal, or a proposal credible where its chance of being a grasp
at all beats the background. Boxes are not clipped to the image, since an un-rotated box may rightly
reach past it.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models import ResNet18_Weights, ResNet34_Weights, ResNet50_Weights, ResNet101_Weights, resnet
from torchvision.models.detection import FasterRCNN
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor
from torchvision.models.detection.roi_heads import RoIHeads
from torchvision.models.detection.rpn import AnchorGenerator
from torchvision.ops import MultiScaleRoIAlign, batched_nms, remove_small_boxes
from torchvision.ops.misc import FrozenBatchNorm2d

from maskgd.grasp import DEFAULT_ANGLE_BINS, Grasp, from_detections
from maskgd.models import to_tensor
from maskgd.models.weights import apply_weights, load_weights, names_weights
from maskgd.prediction import ScoredGrasp

# How a proposal's class probabilities become detections (see CredibleGraspHeads).
SCORINGS = ("angle_class", "proposal")

# depth: torchvision's block and blocks per layer for that ResNet, and its ImageNet weights.
RESNETS = {
    18: (resnet.BasicBlock, [2, 2, 2, 2], ResNet18_Weights.IMAGENET1K_V1),
    34: (resnet.BasicBlock, [3, 4, 6, 3], ResNet34_Weights.IMAGENET1K_V1),
    50: (resnet.Bottleneck, [3, 4, 6, 3], ResNet50_Weights.IMAGENET1K_V2),
    101: (resnet.Bottleneck, [3, 4, 23, 3], ResNet101_Weights.IMAGENET1K_V2),
}


class ScaledResNet(resnet.ResNet):
    """torchvision's ResNet with the channels of the stem and of every layer scaled by ``width``
    (at least 8 each); at ``width=1`` torchvision's own network, initialised draw for draw. Its
    ImageNet classifier ``fc``, which the detector does not use, keeps torchvision's size."""

    def __init__(self, block: type[nn.Module], layers: list[int], width: float, **kwargs) -> None:
        self.width = width  # read by _make_layer, which ResNet.__init__ calls
        super().__init__(block, layers, **kwargs)

    def _channels(self, planes: int) -> int:
        return max(8, round(planes * self.width))

    def _make_layer(self, block, planes, blocks, stride=1, dilate=False):
        if planes == 64 and self.width != 1.0:
            # layer1 comes first: the stem that feeds it is made again at its width.
            self.inplanes = self._channels(64)
            self.conv1 = nn.Conv2d(3, self.inplanes, kernel_size=7, stride=2, padding=3, bias=False)
            self.bn1 = self._norm_layer(self.inplanes)
        return super()._make_layer(block, self._channels(planes), blocks, stride, dilate)


@dataclass(frozen=True)
class DetectorConfig:
    """``image_size``: the side the detector's transform resizes inputs to (Chu upscales to 600);
    ``anchor_sizes`` and ``aspect_ratios`` (height / width) in those pixels; ``sampled_rois``:
    proposals per image the box head trains on (its cost grows with them), at most
    ``positive_fraction`` of them grasps; ``rpn_pre_nms_top_n_*``: the best-scored anchors the
    proposal network's NMS ranks (its CPU cost grows with their square); ``roi_sampling_ratio``:
    RoIAlign's samples per bin and axis. Both are torchvision's by default; on a CPU the NMS and
    RoIAlign's backward are single-threaded, and smaller values make a step cheaper
    (``benchmarks/bench_detector_step.py``). ``width``: the ResNet's channel multiplier (a step's
    convolutions cost about its square; only 1.0 takes ImageNet weights). ``scoring``: the
    credibility rule, one of :data:`SCORINGS` (:class:`CredibleGraspHeads`); the default is the
    paper's."""

    depth: int = 101
    width: float = 1.0
    pretrained: str = "none"
    angle_bins: int = DEFAULT_ANGLE_BINS
    image_size: int = 600
    anchor_sizes: tuple[float, float, float] = (32.0, 64.0, 128.0)
    aspect_ratios: tuple[float, float, float] = (0.5, 1.0, 2.0)
    rpn_batch_size_per_image: int = 256
    rpn_pre_nms_top_n_train: int = 2000
    rpn_pre_nms_top_n_test: int = 1000
    rpn_post_nms_top_n_train: int = 2000
    rpn_post_nms_top_n_test: int = 300
    sampled_rois: int = 128
    roi_sampling_ratio: int = 2
    positive_fraction: float = 0.25
    nms_thresh: float = 0.3
    detections_per_img: int = 20
    scoring: str = "angle_class"

    def __post_init__(self) -> None:
        if self.depth not in RESNETS:
            raise ValueError(f"depth must be one of {sorted(RESNETS)}, got {self.depth}")
        if not 0 < self.width <= 1:
            raise ValueError(f"width must be in (0, 1], got {self.width}")
        if names_weights(self.pretrained) and self.width != 1.0:
            raise ValueError("pretrained ResNet weights need width 1.0")
        if self.scoring not in SCORINGS:
            raise ValueError(f"scoring must be one of {SCORINGS}, got {self.scoring!r}")
        if len(self.anchor_sizes) != 3 or len(self.aspect_ratios) != 3:
            raise ValueError("the grasp proposal network uses 3 anchor scales x 3 aspect ratios")


class CredibleGraspHeads(RoIHeads):
    """torchvision's RoI heads, with a credibility rule in post-processing (``scoring``):

    * ``angle_class`` (the paper's): every angle class of a proposal is a detection, scored by its
      probability and credible where that beats the proposal's background;
    * ``proposal``: every proposal is one detection, at its likeliest angle class, scored by its
      probability of being a grasp at all (one minus the background's) and credible where that beats
      the background. An object graspable at many angles (a disc, through its centre) spreads the
      probability over their classes, so that under the paper's rule no class at its centre beats the
      background and the top-1 is a chord beside it; counted per proposal, the centre wins.
    """

    def __init__(self, *args, scoring: str = "angle_class", **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.scoring = scoring

    def postprocess_detections(self, class_logits, box_regression, proposals, image_shapes):
        num_classes = class_logits.shape[-1]
        per_image = [len(p) for p in proposals]
        all_boxes = self.box_coder.decode(box_regression, proposals).reshape(-1, num_classes, 4).split(per_image)
        all_scores = F.softmax(class_logits, -1).split(per_image)
        results_boxes, results_scores, results_labels = [], [], []
        for boxes, scores in zip(all_boxes, all_scores, strict=True):
            background = scores[:, 0]
            if self.scoring == "angle_class":
                labels = torch.arange(num_classes, device=scores.device).expand_as(scores)
                credible = scores[:, 1:] > background[:, None]
                boxes, scores, labels = boxes[:, 1:][credible], scores[:, 1:][credible], labels[:, 1:][credible]
            else:
                labels = scores[:, 1:].argmax(dim=1) + 1
                boxes = boxes[torch.arange(len(boxes), device=boxes.device), labels]
                credible = 1 - background > background
                boxes, scores, labels = boxes[credible], (1 - background)[credible], labels[credible]
            keep = remove_small_boxes(boxes, min_size=1e-2)
            boxes, scores, labels = boxes[keep], scores[keep], labels[keep]
            keep = batched_nms(boxes, scores, labels, self.nms_thresh)[: self.detections_per_img]
            results_boxes.append(boxes[keep])
            results_scores.append(scores[keep])
            results_labels.append(labels[keep])
        return results_boxes, results_scores, results_labels


class _Backbone(nn.Sequential):
    """ResNet stem and ``layer1..3``: the shared stride-16 feature map."""

    def __init__(self, net: resnet.ResNet) -> None:
        super().__init__(
            OrderedDict(
                (name, getattr(net, name)) for name in ("conv1", "bn1", "relu", "maxpool", "layer1", "layer2", "layer3")
            )
        )
        self.out_channels = net.layer4[0].conv1.in_channels


class _Layer4Head(nn.Module):
    """``layer4`` and global average pooling: each RoI becomes one feature vector."""

    def __init__(self, net: resnet.ResNet) -> None:
        super().__init__()
        self.layer4 = net.layer4
        self.out_channels = net.inplanes  # what the last layer built, layer4, puts out

    def forward(self, rois: torch.Tensor) -> torch.Tensor:
        return torch.flatten(F.adaptive_avg_pool2d(self.layer4(rois), 1), 1)


def build_detector(config: DetectorConfig, initial_weights: bool = True) -> FasterRCNN:
    """The detector, with the pretrained weights ``config.pretrained`` names loaded when
    ``initial_weights`` (False when a checkpoint's trained weights are loaded next: they need the
    same network, not the download)."""
    block, layers, imagenet = RESNETS[config.depth]
    state = load_weights(config.pretrained, imagenet) if initial_weights else None
    # Pretrained statistics are kept as they are (frozen batch norm), as torchvision's detectors do.
    norm_layer = FrozenBatchNorm2d if names_weights(config.pretrained) else nn.BatchNorm2d
    net = ScaledResNet(block, layers, config.width, norm_layer=norm_layer)
    if state is not None:
        apply_weights(net, state, config.pretrained)
    backbone, box_head = _Backbone(net), _Layer4Head(net)
    roi_pool = MultiScaleRoIAlign(featmap_names=["0"], output_size=7, sampling_ratio=config.roi_sampling_ratio)
    predictor = FastRCNNPredictor(box_head.out_channels, config.angle_bins + 1)
    box_settings = dict(
        fg_iou_thresh=0.5,
        bg_iou_thresh=0.5,
        batch_size_per_image=config.sampled_rois,
        positive_fraction=config.positive_fraction,
        bbox_reg_weights=None,
        score_thresh=0.0,
        nms_thresh=config.nms_thresh,
        detections_per_img=config.detections_per_img,
    )
    model = FasterRCNN(
        backbone,
        min_size=config.image_size,
        max_size=config.image_size,
        rpn_anchor_generator=AnchorGenerator(
            sizes=(tuple(config.anchor_sizes),), aspect_ratios=(tuple(config.aspect_ratios),)
        ),
        rpn_batch_size_per_image=config.rpn_batch_size_per_image,
        rpn_pre_nms_top_n_train=config.rpn_pre_nms_top_n_train,
        rpn_pre_nms_top_n_test=config.rpn_pre_nms_top_n_test,
        rpn_post_nms_top_n_train=config.rpn_post_nms_top_n_train,
        rpn_post_nms_top_n_test=config.rpn_post_nms_top_n_test,
        box_roi_pool=roi_pool,
        box_head=box_head,
        box_predictor=predictor,
    )
    model.roi_heads = CredibleGraspHeads(roi_pool, box_head, predictor, scoring=config.scoring, **box_settings)
    # Channels-last convolutions: 8-14% faster training steps on this project's CPUs (oneDNN), and
    # what tensor cores want on a GPU.
    return model.to(memory_format=torch.channels_last)


def top1(detections: list[dict[str, torch.Tensor]], bins: int = DEFAULT_ANGLE_BINS) -> list[Grasp | None]:
    """Each image's top-1 prediction: its best credible grasp, or None when it has none."""
    return [ranked[0].grasp if ranked else None for ranked in (decode_detections(d, bins) for d in detections)]


@torch.no_grad()
def top1_predictions(
    detector: torch.nn.Module, images: Sequence[np.ndarray], bins: int, batch_size: int = 8
) -> list[Grasp | None]:
    """The highest-scoring credible grasp of each image, or None."""
    detector.eval()
    predictions: list[Grasp | None] = []
    for start in range(0, len(images), batch_size):
        predictions.extend(top1(detector([to_tensor(image) for image in images[start : start + batch_size]]), bins))
    return predictions


def decode_detections(detection: dict[str, torch.Tensor], bins: int = DEFAULT_ANGLE_BINS) -> list[ScoredGrasp]:
    """One image's detections as grasps, best first (the first is the top-1 prediction)."""
    order = torch.argsort(detection["scores"], descending=True)
    labels = detection["labels"][order].cpu().numpy()
    if len(labels) == 0:
        return []
    # float(): under bf16 autocast the heads return bfloat16, which numpy has no type for.
    boxes = detection["boxes"][order].detach().float().cpu().numpy().astype(np.float64)
    scores = detection["scores"][order].detach().float().cpu().numpy()
    grasps = from_detections(labels, boxes, bins)
    return [
        ScoredGrasp(Grasp(*row), float(score))
        for row, score in zip(grasps, scores, strict=True)
        if row[3] > 0 and row[4] > 0
    ]
