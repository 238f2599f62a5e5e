"""The evaluate stage's tests, each giving blocks of ``metrics/evaluate.json``: the image-wise and
object-wise test parts (each, pooled, and pooled by table family, with the curves, confusion and
pictures they feed), the background shift, the real frames and the multi-object scenes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from torch import nn

from maskgd.data import DatasetError
from maskgd.data.prepared import INDEX
from maskgd.evaluation.methods import Methods, target_successes
from maskgd.evaluation.parts import RealFrameSet, load_part, load_real_frames, mask_area_fraction, view_ious
from maskgd.evaluation.report import overlay_examples
from maskgd.evaluation.scoring import angle_confusion, score_methods, scores_by_family, summarise, threshold_sweeps
from maskgd.masks import mean_mask_iou
from maskgd.metrics import image_successes, paired_difference
from maskgd.models.segmenter import Segmenter
from maskgd.pipeline import Pipeline

TESTS = ("image_wise", "object_wise")


@dataclass
class ScoredTests:
    """What the test parts give: the ``tests`` there were, the first the primary one; ``metrics`` (a
    block per test, ``segmentation_iou``, ``pooled_test`` and, where families are known,
    ``pooled_test_by_family``); per test the threshold ``sweeps`` of Mask-GD and the whole-image
    detector; the angle ``confusion`` rows; the ``overlays``' pictures; the primary test's first views
    (images, depths) to time the pipeline on once accuracy is done; and ``successes``, per method each
    pooled test view's success by its sample, which the background shift pairs its views with."""

    tests: list[str]
    metrics: dict
    sweeps: dict[str, dict]
    confusion: list[dict]
    overlays: dict[str, np.ndarray]
    timing_views: tuple[list, list]
    successes: dict[str, dict[str, bool]]


def score_test_parts(
    methods: Methods,
    prepared: Path,
    segmented: Path,
    families: dict[str, str],
    seed: int,
    overlays: int,
    timing_views: int,
    segmenter: Segmenter | None = None,
) -> ScoredTests:
    """Every method on each test part there is (``test_image_wise``, ``test_object_wise``), with the
    segment stage's masks (and given its ``segmenter``, Mask-GD without depth too); ``families``: each
    sample's table family (empty where unknown); ``overlays``: how many best and worst views of each test
    to draw. Intervals count objects, not their views."""
    tests = [t for t in TESTS if (prepared / f"test_{t}" / INDEX).exists()]
    metrics: dict = {}
    pooled: dict[str, list] = {}
    pooled_truths: list = []
    pooled_families: list[str | None] = []
    pooled_objects: list[str] = []
    samples: list[str] = []
    ious, sweeps, confusion, pictures = [], {}, [], {}
    for test in tests:
        part = load_part(prepared, segmented, f"test_{test}", segmenter)
        if test == tests[0]:
            timed = part["images"][:timing_views], part["depths"][:timing_views]
        predictions = methods.predict_all(part)
        # Each object's views succeed or fail together (new poses of it, or an unseen one): the unit.
        objects = [r.object_id for r in part["records"]]
        metrics[test] = score_methods(predictions, part["truths"], seed, objects) | {"objects": len(set(objects))}
        pooled_objects += objects
        samples += [r.sample_id for r in part["records"]]
        for key, values in predictions.items():
            pooled.setdefault(key, []).extend(values)
        pooled_truths += part["truths"]
        ious += view_ious(part)
        pooled_families += [families.get(r.sample_id) for r in part["records"]]
        sweeps[test] = {key: threshold_sweeps(predictions[key], part["truths"]) for key in ("maskgd", "whole_image")}
        confusion += angle_confusion(predictions["maskgd"], part["truths"], methods.angle_bins)
        pictures |= overlay_examples(test, part, predictions["maskgd"], overlays)
    metrics["segmentation_iou"] = round(float(np.mean(ious)), 4)
    metrics["pooled_test"] = score_methods(pooled, pooled_truths, seed, pooled_objects)
    metrics["pooled_test"]["objects"] = len(set(pooled_objects))
    if families:
        metrics["pooled_test_by_family"] = scores_by_family(
            pooled_families, pooled, pooled_truths, ious, seed, pooled_objects
        )
    successes = {
        key: dict(zip(samples, image_successes(values, pooled_truths).tolist(), strict=True))
        for key, values in pooled.items()
    }
    return ScoredTests(tests, metrics, sweeps, confusion, pictures, timed, successes)


def score_background_shift(
    methods: Methods,
    prepared: Path,
    segmented: Path,
    families: dict[str, str],
    seed: int,
    family: str,
    before: dict[str, dict[str, bool]],
    segmenter: Segmenter | None = None,
) -> dict:
    """Every method on the background-shift part (the test scenes on the held-out ``family``'s tables),
    the segmenter's IoU there, each method's ``drop``: its accuracy on the same scenes before the shift
    (``before``: per method each view's success by sample, :attr:`ScoredTests.successes`) minus after,
    paired scene by scene, and, where families are known, the same taken apart by the family each scene
    was drawn on before the shift: like with like. Intervals count objects."""
    part = load_part(prepared, segmented, "background_shift", segmenter)
    predictions = methods.predict_all(part)
    ious = view_ious(part)
    objects = [r.object_id for r in part["records"]]
    samples = [r.sample_id for r in part["records"]]
    after = {key: image_successes(values, part["truths"]) for key, values in predictions.items()}
    drop = {
        key: [round(v, 4) for v in paired_difference([before[key][s] for s in samples], after[key], objects, seed=seed)]
        for key in after
    }
    block = score_methods(predictions, part["truths"], seed, objects)
    blocks = {
        "background_shift": block | {"family": family, "objects": len(set(objects)), "drop": drop},
        "segmentation_iou_background_shift": round(float(np.mean(ious)), 4),
    }
    if families:
        original = [families.get(r.sample_id) for r in part["records"]]
        blocks["background_shift_by_family"] = scores_by_family(
            original, predictions, part["truths"], ious, seed, objects
        )
    return blocks


def score_real_frames(methods: Methods, frames: RealFrameSet, pipeline: Pipeline, seed: int) -> dict:
    """Every method the set allows, zero-shot, on the real frames of ``frames``, framed for
    ``pipeline``'s view and masked by its segmenter; intervals count objects. A set without true masks
    (Cornell's official frames) has no true-mask rows and no IoU, and says so; every set gives the
    predicted masks' mean share of the view (``mask_area_fraction``: a mask that swallows the table
    shows here). Frames that cannot be used are listed with the reason (``frames_skipped``); a set
    that cannot be read, or leaves no frame, is skipped whole, with the reason."""
    try:
        part = load_real_frames(frames, pipeline.view, pipeline.segmenter)
    except (DatasetError, FileNotFoundError, ValueError) as error:
        return {"skipped": f"{frames.path}: {error}"}
    skipped = [{"path": str(s.path), "reason": s.reason} for s in part["skipped"]]
    if not part["truths"]:
        return {"skipped": f"{frames.path}: no usable frame", "frames_skipped": skipped}
    objects, masks = part["object_ids"], part["predicted_masks"]
    block = score_methods(methods.predict_all(part), part["truths"], seed, objects) | {
        "segmentation_iou": mean_mask_iou(masks, part["true_masks"]) if "true_masks" in part else None,
        "mask_area_fraction": mask_area_fraction(masks),
        "path": str(frames.path),
        "crop": frames.crop,
        "objects": len(set(objects)),
        "frames_skipped": skipped,
    }
    if "true_masks" not in part:
        block["true_masks"] = "absent: no true-mask rows, no segmentation IoU"
    if frames.objects is not None:
        block |= {"object_grouping": str(frames.objects), "role": frames.role}
    return block


def score_multi_object(pipeline: Pipeline, whole_image: nn.Module, scenes: Path, top_k: int, seed: int) -> dict:
    """The deployable ``pipeline`` on multi-object scenes, each object the target in turn, beside the
    whole-image detector (in a pipeline that whitens nothing, looking as ``pipeline`` does) not told
    the target and told it: its best detection, of its ``top_k``, centred on the named object."""
    baseline = Pipeline.whole_image(whole_image, pipeline.view, pipeline.angle_bins, pipeline.turns)
    scored = {
        "maskgd": target_successes(pipeline, scenes),
        "whole_image": target_successes(baseline, scenes),
        "whole_image_on_target": target_successes(baseline, scenes, on_target=True, top_k=top_k),
    }
    results = {key: [success for _, success in targets] for key, targets in scored.items()}
    # The targets of one scene share its clutter: scenes are the unit.
    in_scene = [scene for scene, _ in scored["maskgd"]]
    return summarise(results, seed, in_scene, unit="scenes") | {
        "targets": len(results["maskgd"]),
        "scenes": len(set(in_scene)),
    }
