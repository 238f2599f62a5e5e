"""The methods the evaluation compares, as one table (:class:`Methods`): each a way to a top-1 grasp
for every view of a part; the multi-object check of a pipeline told its target; and the latency.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from maskgd.augment import grasp_in_frame
from maskgd.baselines import principal_axis_grasp
from maskgd.data.cornell import read_cornell
from maskgd.data.synthetic import read_scene_objects
from maskgd.grasp import Grasp
from maskgd.masks import whiten
from maskgd.metrics import rectangle_match
from maskgd.models import to_tensor
from maskgd.models.detector import top1_predictions
from maskgd.models.segmenter import Segmenter
from maskgd.pipeline import Pipeline
from maskgd.segment import predict_masks

# Each method's row: what gives its grasps, and which of a part's lists it reads (:mod:`maskgd.evaluation.parts`).
ROWS = {
    "maskgd": ("maskgd", "whitened"),
    "maskgd_gt_mask": ("maskgd", "true_whitened"),
    "maskgd_without_depth": ("maskgd", "whitened_without_depth"),
    "whole_image": ("whole_image", "images"),
    "heuristic": ("heuristic", "target_masks"),
    "heuristic_gt_mask": ("heuristic", "true_masks"),
}


@dataclass
class Methods:
    """The evaluation's method table: Mask-GD's detector (``maskgd``, the deployable pipeline's, with
    its looks and opening check) on a part's views whitened with the segmenter's masks and with the
    true ones, the whole-image detector (``whole_image``) on the views as they are, and the
    principal-axis heuristic (``heuristic``: its rectangle) on either mask. A caller with only some
    of the detectors asks for only their rows."""

    angle_bins: int
    maskgd: nn.Module | None = None
    whole_image: nn.Module | None = None
    heuristic: dict = field(default_factory=dict)

    def predict(self, row: str, part: dict[str, list]) -> list[Grasp | None]:
        """Row ``row``'s top-1 grasp (or None) for each view of ``part``."""
        source, inputs = ROWS[row]
        if source == "heuristic":
            return [principal_axis_grasp(mask, **self.heuristic) for mask in part[inputs]]
        detector = getattr(self, source)
        if detector is None:
            raise ValueError(f"the row {row!r} needs the {source} detector, which these methods were not given")
        predictions = top1_predictions(detector, part[inputs], self.angle_bins)
        # A view whitened in a wider framing (where the part says so) answers in its own pixels.
        squares = part.get(f"{inputs}_squares", [None] * len(predictions))
        return [
            grasp if grasp is None or square is None else grasp_in_frame(grasp, square, image.shape[0])
            for grasp, square, image in zip(predictions, squares, part[inputs], strict=True)
        ]

    def predict_all(self, part: dict[str, list], rows: Sequence[str] | None = None) -> dict[str, list[Grasp | None]]:
        """Each of ``rows``' top-1 grasps for every view of ``part`` (None: every row ``part`` has the
        inputs of)."""
        rows = [row for row, (_, inputs) in ROWS.items() if inputs in part] if rows is None else rows
        return {row: self.predict(row, part) for row in rows}


class MemoisedDetector(torch.nn.Module):
    """A detector in eval mode that answers an image it has seen before from memory: in the
    multi-object test the whole-image detector, which whitens nothing, sees each scene once for
    every target and once more when told the target (117 passes for 30 scenes on the default run)."""

    def __init__(self, detector: torch.nn.Module) -> None:
        super().__init__()
        self.detector = detector.eval()
        self.answers: dict[bytes, dict[str, torch.Tensor]] = {}

    @torch.no_grad()
    def forward(self, images: Sequence[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
        keys = [_content_key(image) for image in images]
        unseen = {key: image for key, image in zip(keys, images, strict=True) if key not in self.answers}
        if unseen:
            self.answers.update(zip(unseen, self.detector(list(unseen.values())), strict=True))
        return [self.answers[key] for key in keys]


def _content_key(image: torch.Tensor) -> bytes:
    digest = hashlib.blake2b(image.contiguous().numpy().tobytes(), digest_size=16)
    digest.update(repr((tuple(image.shape), str(image.dtype))).encode())
    return digest.digest()


def target_pixel(mask: np.ndarray) -> tuple[float, float]:
    """The pixel deepest inside ``mask``: where a person would click to name that object."""
    distance = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    y, x = np.unravel_index(int(np.argmax(distance)), distance.shape)
    return float(x), float(y)


def target_successes(
    pipeline: Pipeline, scenes_dir: Path, on_target: bool = False, top_k: int = 10
) -> list[tuple[str, bool]]:
    """Multi-object scenes (:func:`maskgd.data.synthetic.generate_multi_object`), each object the
    target in turn, named by a pixel on it: each target's scene and whether the pipeline's top-1 grasp
    for it matches one of that object's own grasps (a good grasp on a neighbour is a failure).

    ``on_target``: the top-1 among the pipeline's grasps whose centre lies on the named object (how
    a whole-image detector, which finds no objects, is told the target), from its ``top_k`` best."""
    successes = []
    dataset = read_cornell(scenes_dir)
    for entry in dataset.entries:
        sample = dataset.load(entry)
        rgb, depth = sample.rgb, sample.depth
        instances, objects = read_scene_objects(entry.rgb_path)
        # Told the target by where its grasps lie, the answer for every object comes from one prediction.
        everything = pipeline.predict(rgb, depth, target="all", top_k=top_k) if on_target else None
        for placed in objects:
            own = instances == placed.instance
            if on_target:
                prediction = everything
                on_object = [
                    g
                    for o in prediction.objects
                    for g in o.grasps
                    if own[int(np.clip(g.grasp.y, 0, own.shape[0] - 1)), int(np.clip(g.grasp.x, 0, own.shape[1] - 1))]
                ]
                best = max(on_object, key=lambda g: g.score, default=None)
            else:
                best = pipeline.predict(rgb, depth, target=target_pixel(own), top_k=1).best
            successes.append((entry.sample_id, best is not None and rectangle_match(best.grasp, placed.grasps)))
    return successes


@dataclass(frozen=True)
class Latency:
    segment_ms: float
    detect_ms: float

    @property
    def total_ms(self) -> float:
        return self.segment_ms + self.detect_ms

    @property
    def fps(self) -> float:
        return 1000.0 / self.total_ms

    def metrics(self) -> dict:
        """Its blocks of ``metrics/evaluate.json``."""
        segment, detect = round(self.segment_ms, 1), round(self.detect_ms, 1)
        return {"latency_ms": {"segment": segment, "detect": detect}, "fps": round(self.fps, 2)}


@torch.no_grad()
def measure_latency(
    segmenter: Segmenter,
    detector: torch.nn.Module,
    images: Sequence[np.ndarray],
    depths: Sequence[np.ndarray | None] | None = None,
    warmup: int = 3,
) -> Latency:
    """Per-image time of each stage at batch 1, after a warm-up: mask (the height channel made from
    the view's depth included, for a segmenter that reads it), whiten, detect."""
    segmenter.eval()
    detector.eval()
    depths = depths if depths is not None else [None] * len(images)
    for image, depth in list(zip(images, depths, strict=True))[:warmup]:
        detector([to_tensor(whiten(image, predict_masks(segmenter, [image], [depth])[0]))])
    segment_s = detect_s = 0.0
    for image, depth in zip(images, depths, strict=True):
        start = time.perf_counter()
        white = whiten(image, predict_masks(segmenter, [image], [depth])[0])
        middle = time.perf_counter()
        detector([to_tensor(white)])
        segment_s += middle - start
        detect_s += time.perf_counter() - middle
    return Latency(1000 * segment_s / len(images), 1000 * detect_s / len(images))
