"""Evaluation: top-1 predictions on test parts, threshold sweeps, angle confusion, latency, and the
report laid out like the paper's tables.

Every accuracy here goes through :mod:`maskgd.metrics`, the implementation training validates with.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import torch

from maskgd.augment import ViewConfig, make_view
from maskgd.data import read_dataset
from maskgd.data.cornell import read_cornell
from maskgd.data.images import to_tensor
from maskgd.data.synthetic import read_scene_objects
from maskgd.grasp import Grasp, angle_difference, as_array, encode_angle
from maskgd.masks import whiten
from maskgd.metrics import bootstrap_interval, image_successes, jaccard_matrix, rectangle_match, top1_accuracy
from maskgd.models.detector import top1
from maskgd.models.segmenter import Segmenter
from maskgd.pipeline import Pipeline
from maskgd.segment import predict_masks

JACCARD_THRESHOLDS = (0.20, 0.225, 0.25, 0.275, 0.30, 0.325, 0.35)
ANGLE_THRESHOLDS = (10, 15, 20, 25, 30)

# The Mask-GD paper's figures (accuracy in %), for the report.
PAPER = {
    "cornell": {"image_wise": {"rgb": 95.9, "rgd": 96.4}, "object_wise": {"rgb": 96.1, "rgd": 96.5}, "fps": 9.43},
    "jacquard": {"rgb": 97.1, "rgd": 97.6},
    "scene_change": {"traditional": (93.6, 89.4), "seg_grasp": (97.1, 96.8)},
    "peers": {"Chu et al. (RGD)": (96.0, 96.1, 8.33), "ROI-GD": (93.6, 93.5, 25.16)},
}


# Stricter readings of the metric, beside the standard one (angle < 30, Jaccard > 0.25).
STRICT = {"angle15": {"max_angle": 15.0}, "jaccard40": {"min_jaccard": 0.40}}


def summarise(successes: dict[str, Sequence[bool]], seed: int = 0, groups: Sequence | None = None) -> dict:
    """Accuracy and seeded bootstrap 95% interval of each method's successes, in one block of
    ``metrics/evaluate.json``; the interval resamples images (or targets), or, given ``groups`` (each
    image's object), whole objects (``interval_over`` says which)."""
    block: dict = {method: round(float(np.mean(s)) if len(s) else 0.0, 4) for method, s in successes.items()}
    block["ci95"] = {
        method: [round(v, 4) for v in bootstrap_interval(s, groups, seed=seed)] for method, s in successes.items()
    }
    block["interval_over"] = "images" if groups is None else "objects"
    return block


def score_methods(
    predictions: dict[str, Sequence[Grasp | None]],
    truths: Sequence[Sequence[Grasp]],
    seed: int = 0,
    groups: Sequence | None = None,
) -> dict:
    """Each method's top-1 accuracy under the standard metric, with its interval (over ``groups``
    where given, see :func:`summarise`), and under the stricter readings; ``images``: how many were
    scored."""
    block = summarise({method: image_successes(p, truths) for method, p in predictions.items()}, seed, groups)
    block["strict"] = {
        name: {
            method: round(float(np.mean(image_successes(p, truths, **limits))), 4) for method, p in predictions.items()
        }
        for name, limits in STRICT.items()
    }
    block["images"] = len(truths)
    return block


def load_real_frames(
    path: Path, dataset_format: str, crop: int | None, view: ViewConfig, segmenter: Segmenter
) -> dict[str, list]:
    """Real frames (a dataset at ``path`` with true masks) as a test part: each frame framed by its
    centred ``crop`` square (the side that shows what the training crop showed), its true mask and
    grasps carried into the view, the segmenter's mask predicted here."""
    dataset = read_dataset(path, dataset_format)
    framing = replace(view, crop=crop)
    samples = [s for s in dataset if s.mask is not None]
    views = [make_view(s.rgb, s.depth, s.mask, s.grasps, framing) for s in samples]
    predicted = predict_masks(segmenter, [v.image for v in views], [v.depth for v in views])
    return {
        "truths": [v.grasps for v in views],
        "images": [v.image for v in views],
        "true_whitened": [whiten(v.image, v.mask) for v in views],
        "whitened": [whiten(v.image, mask) for v, mask in zip(views, predicted, strict=True)],
        "true_masks": [v.mask for v in views],
        "predicted_masks": predicted,
        "object_ids": [s.object_id for s in samples],
        "sample_ids": [s.sample_id for s in samples],
    }


def scores_by_family(
    families: Sequence[str | None],
    predictions: dict[str, Sequence[Grasp | None]],
    truths: Sequence[Sequence[Grasp]],
    ious: Sequence[float],
    seed: int = 0,
) -> dict[str, dict]:
    """A test taken apart by table family (``families``: each image's, None where unknown): per
    family its images, the segmenter's mean IoU (``ious``: each image's) and each method's accuracy
    with its interval over images, as :func:`summarise` gives them."""
    if not len(families) == len(truths) == len(ious):
        raise ValueError(f"{len(families)} families and {len(ious)} IoUs for {len(truths)} images")
    blocks = {}
    for family in sorted({f for f in families if f is not None}):
        chosen = [i for i, f in enumerate(families) if f == family]
        successes = {
            method: image_successes([p[i] for i in chosen], [truths[i] for i in chosen])
            for method, p in predictions.items()
        }
        blocks[family] = summarise(successes, seed) | {
            "images": len(chosen),
            "segmentation_iou": round(float(np.mean([ious[i] for i in chosen])), 4),
        }
    return blocks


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


def threshold_sweeps(predictions: list[Grasp | None], truths: list[list[Grasp]]) -> dict[str, list[dict]]:
    """Accuracy against the Jaccard threshold (angle fixed at 30) and the angle threshold (Jaccard
    fixed at 0.25): the curves of the DVC plots."""
    return {
        "jaccard": [
            {"threshold": t, "accuracy": top1_accuracy(predictions, truths, min_jaccard=t).accuracy}
            for t in JACCARD_THRESHOLDS
        ],
        "angle": [
            {"threshold": t, "accuracy": top1_accuracy(predictions, truths, max_angle=t).accuracy}
            for t in ANGLE_THRESHOLDS
        ],
    }


def angle_confusion(predictions: list[Grasp | None], truths: list[list[Grasp]], bins: int) -> list[dict]:
    """(actual, predicted) angle bins per image with a prediction: the actual bin is that of the
    truth the prediction overlaps most (the one it was meant to find)."""
    rows = []
    for prediction, image_truths in zip(predictions, truths, strict=True):
        if prediction is None or not image_truths:
            continue
        overlap = jaccard_matrix([prediction], image_truths)[0]
        nearest = image_truths[int(np.argmax(overlap))]
        rows.append(
            {"actual": int(encode_angle(nearest.theta, bins)), "predicted": int(encode_angle(prediction.theta, bins))}
        )
    return rows


def ranked_examples(
    predictions: list[Grasp | None], truths: list[list[Grasp]], count: int
) -> tuple[list[int], list[int]]:
    """Indices of the best and the worst images: by the best Jaccard index of the prediction with a
    truth whose angle is within 30 degrees (no prediction ranks lowest)."""
    scores = []
    for prediction, image_truths in zip(predictions, truths, strict=True):
        if prediction is None:
            scores.append(-1.0)
            continue
        overlap = jaccard_matrix([prediction], image_truths)[0]
        close = angle_difference(prediction.theta, as_array(image_truths)[:, 2]) < 30
        scores.append(float(overlap[close].max()) if close.any() else 0.0)
    order = list(np.argsort(scores))
    return order[::-1][:count], order[:count]


def target_pixel(mask: np.ndarray) -> tuple[float, float]:
    """The pixel deepest inside ``mask``: where a person would click to name that object."""
    distance = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    y, x = np.unravel_index(int(np.argmax(distance)), distance.shape)
    return float(x), float(y)


def target_successes(pipeline: Pipeline, scenes_dir: Path, on_target: bool = False, top_k: int = 10) -> list[bool]:
    """Multi-object scenes (:func:`maskgd.data.synthetic.generate_multi_object`), each object the
    target in turn, named by a pixel on it: whether the pipeline's top-1 grasp for it matches one of
    that object's own grasps (a good grasp on a neighbour is a failure).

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
            successes.append(best is not None and rectangle_match(best.grasp, placed.grasps))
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


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def _with_interval(block: dict, method: str) -> str:
    """``96.3 (92.5-98.8)``: the accuracy and its 95% interval, or ``-``."""
    if method not in block:
        return "-"
    interval = block.get("ci95", {}).get(method)
    return _pct(block[method]) + (f" ({_pct(interval[0])}-{_pct(interval[1])})" if interval else "")


# The rows of our tables: (key in a test's block, label).
METHODS = (
    ("maskgd", "**ours: Mask-GD (predicted masks)**"),
    ("maskgd_gt_mask", "ours: Mask-GD with true masks (upper bound)"),
    ("whole_image", "ours: whole-image detector"),
    ("heuristic", "baseline: principal-axis heuristic (predicted masks)"),
    ("heuristic_gt_mask", "baseline: principal-axis heuristic (true masks)"),
)


def _ranking_note(detection: dict | None) -> list[str]:
    """How the detectors ranked their grasps (``metrics["detection"]``), as report lines."""
    if not detection:
        return []
    looks = "one look" if detection["turns"] == 1 else f"{detection['turns']} quarter-turn looks"
    check = detection["opening_check"]
    checked = (
        f"Mask-GD's grasps re-scored by the opening check against their mask (weight {check['weight']}, "
        f"finger margin {check['finger_margin']} px); the whole-image detector has no mask to check against."
        if check["weight"]
        else "no opening check."
    )
    return ["", f"Both detectors: {looks} a view; {checked}"]


# The rows of the per-family breakdown: the methods a change of table can move (the heuristic on
# true masks cannot; on predicted masks it follows the segmenter's IoU, which is there).
FAMILY_METHODS = tuple((key, label) for key, label in METHODS if key in {"maskgd", "maskgd_gt_mask", "whole_image"})


def _family_lines(metrics: dict) -> list[str]:
    """Table III taken apart by table family: each family's test scenes on their own tables and the same
    scenes on the held-out family, per method, and the segmenter's IoU on both."""
    before = metrics.get("pooled_test_by_family")
    if not before:
        return []
    after = metrics.get("background_shift_by_family", {})
    shifted = metrics.get("background_shift", {}).get("family")
    lines = [
        "By table family: the test scenes drawn on each training family, on their own tables"
        + (f" and the same scenes on `{shifted}` (drop: the difference)." if after else "."),
        "",
        f"| family (images) | method | own tables | {f'on `{shifted}`' if after else '-'} | drop |",
        "|---|---|---|---|---|",
    ]
    for family, block in before.items():
        moved = after.get(family, {})
        own_iou, new_iou = block["segmentation_iou"], moved.get("segmentation_iou")
        lines.append(
            f"| {family} ({block['images']}) | segmentation IoU | {own_iou:.3f} | "
            + ("- | - |" if new_iou is None else f"{new_iou:.3f} | {own_iou - new_iou:.3f} |")
        )
        for key, label in FAMILY_METHODS:
            drop = f"{100 * (block[key] - moved[key]):.1f}" if key in moved else "-"
            lines.append(f"| | {label} | {_with_interval(block, key)} | {_with_interval(moved, key)} | {drop} |")
    return [*lines, ""]


def render_report(metrics: dict, dataset: str, input_kind: str) -> str:
    """Markdown laid out like the paper's Tables I to III, with the paper's figures beside ours and
    every accuracy of ours with its bootstrap 95% interval."""
    iw, ow = metrics.get("image_wise", {}), metrics.get("object_wise", {})
    paper_iw, paper_ow = PAPER["cornell"]["image_wise"], PAPER["cornell"]["object_wise"]
    fps = f"{metrics.get('fps', 0):.1f} (CPU)"
    lines = [
        f"# Evaluation on `{dataset}` ({input_kind.upper()} input)",
        "",
        "Top-1 rectangle metric (angle within 30 degrees, Jaccard above 0.25), accuracy in %, with the seeded",
        "bootstrap 95% interval in brackets: over test images, and over objects where the test is of unseen",
        "objects (object-wise, real frames: the views of one object succeed or fail together). The paper's",
        "figures are for the real Cornell and Jacquard datasets on a GPU; ours are for the data and profile named",
        "above. The heuristic puts a fixed rectangle at the mask's centroid, closing across its minor principal",
        "axis: a figure it matches says little.",
        *_ranking_note(metrics.get("detection")),
        "",
        "## Table I: image-wise and object-wise accuracy",
        "",
        f"Test images: {iw.get('images', 0)} image-wise, {ow.get('images', 0)} object-wise"
        + (f" ({ow['objects']} objects)." if "objects" in ow else "."),
        "",
        "| method | image-wise | object-wise | FPS |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {label} | {_with_interval(iw, key)} | {_with_interval(ow, key)} | {fps if key == 'maskgd' else '-'} |"
        for key, label in METHODS
    ]
    lines += [
        f"| paper: Mask-GD, Cornell RGB | {paper_iw['rgb']} | {paper_ow['rgb']} | {PAPER['cornell']['fps']} (GPU) |",
        f"| paper: Mask-GD, Cornell RGD | {paper_iw['rgd']} | {paper_ow['rgd']} | - |",
    ]
    lines += [f"| paper: {name} | {a} | {b} | {peer_fps} |" for name, (a, b, peer_fps) in PAPER["peers"].items()]
    lines += [
        "",
        "Stricter readings of the metric: angle within 15 degrees (Jaccard above 0.25), and Jaccard above 0.4",
        "(angle within 30 degrees).",
        "",
        "| method | image-wise | angle < 15 | Jaccard > 0.4 | object-wise | angle < 15 | Jaccard > 0.4 |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, label in METHODS:
        cells = []
        for block in (iw, ow):
            strict = block.get("strict", {})
            cells += [_pct(block.get(key)), _pct(strict.get("angle15", {}).get(key))]
            cells.append(_pct(strict.get("jaccard40", {}).get(key)))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Table II: Jacquard (paper)",
        "",
        "| input | paper |",
        "|---|---|",
        f"| RGB | {PAPER['jacquard']['rgb']} |",
        f"| RGD | {PAPER['jacquard']['rgd']} |",
        "",
    ]
    shift, pooled = metrics.get("background_shift"), metrics.get("pooled_test", {})
    if shift:
        lines += [
            "## Table III: change of background",
            "",
            "The same test scenes before (both tests pooled) and after the background changes (ours: the test",
            f"scenes on `{shift.get('family', '?')}` tables, a family no training or validation view was drawn from,",
            f"{shift.get('images', 0)} images; trained on: {', '.join(metrics.get('training_families', [])) or '?'};",
            "the paper: trained on Jacquard, tested on Cornell). Mask-GD with true masks shows how much of a drop is",
            "the segmenter's.",
            "",
            "| method | before | after | drop |",
            "|---|---|---|---|",
        ]
        for key, label in METHODS:
            start, after = pooled.get(key), shift.get(key)
            drop = "-" if start is None or after is None else f"{100 * (start - after):.1f}"
            lines.append(f"| {label} | {_with_interval(pooled, key)} | {_with_interval(shift, key)} | {drop} |")
        (t_before, t_after), (s_before, s_after) = (
            PAPER["scene_change"]["traditional"],
            PAPER["scene_change"]["seg_grasp"],
        )
        lines += [
            f"| paper: traditional detector | {t_before} | {t_after} | {t_before - t_after:.1f} |",
            f"| paper: Seg + Grasp | {s_before} | {s_after} | {s_before - s_after:.1f} |",
            "",
        ]
    lines += [
        f"Segmentation IoU of the predicted masks on the test views: {metrics.get('segmentation_iou', 0):.3f}"
        + (
            f"; on the background-shift views: {metrics['segmentation_iou_background_shift']:.3f}."
            if "segmentation_iou_background_shift" in metrics
            else "."
        ),
        "",
    ]
    lines += _family_lines(metrics)
    real = metrics.get("real_frames")
    if real and "skipped" in real:
        lines += [f"Real frames: skipped ({real['skipped']}).", ""]
    elif real:
        lines += [
            "## Real frames, zero-shot",
            "",
            f"{real['images']} real frames of {real['objects']} objects (`{real['path']}`), none trained on, each",
            f"framed by its centred {real['crop']}-pixel square. Segmentation IoU {real['segmentation_iou']:.3f}.",
            "",
            "| method | top-1 accuracy |",
            "|---|---|",
            *(f"| {label} | {_with_interval(real, key)} |" for key, label in METHODS),
            "",
        ]
    if "multi_object" in metrics:
        multi = metrics["multi_object"]
        lines += [
            "## Choosing the target among several objects",
            "",
            f"Multi-object scenes of the test objects, each object named in turn by a pixel on it "
            f"({multi['targets']} targets): top-1 accuracy against that object's own grasps.",
            "",
            "| method | per-target accuracy |",
            "|---|---|",
            f"| ours: Mask-GD (the object's mask component, whitened alone) | {_with_interval(multi, 'maskgd')} |",
            "| ours: whole-image detector told the target (its best detection centred on the object) | "
            f"{_with_interval(multi, 'whole_image_on_target')} |",
            f"| ours: whole-image detector, not told the target | {_with_interval(multi, 'whole_image')} |",
            "",
        ]
    lines += [
        f"Latency per image at batch 1 (CPU): segmentation {metrics.get('latency_ms', {}).get('segment', 0):.1f} ms, "
        f"detection {metrics.get('latency_ms', {}).get('detect', 0):.1f} ms.",
        "",
    ]
    return "\n".join(lines)
