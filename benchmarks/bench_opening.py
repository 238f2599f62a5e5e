"""The opening check's settings (``evaluate.opening_check``), chosen on a world the test never comes from.

The world is bench_turns' (the default data stages with another synthetic seed, made in ``--world``
unless it is there): every object is new to the project's trained models and none is a test
object. Mask-GD's detector runs once on each of its non-training views, whitened with the true and
with the segmenter's masks; then each setting of :class:`maskgd.models.opening.OpeningCheckConfig`
re-scores those detections, and its top-1 accuracy is printed per part of the world, with the
time the check takes a view; and the whole-image detector's top-1, which has no mask to check against.

    python benchmarks/bench_opening.py --project /tmp/run-a --world /tmp/world1
"""

from __future__ import annotations

import itertools
import json
import time

import numpy as np

from maskgd.evaluation import MemoisedDetector
from maskgd.metrics import image_successes
from maskgd.models.detector import top1_predictions
from maskgd.models.opening import OpeningCheck, OpeningCheckConfig
from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import load_trained
from maskgd.training.segmentation import SegmenterLitModule

from bench_turns import PARTS, views_of, world_arguments
from common import context

WEIGHTS = (0.0, 0.1, 0.2, 0.4)
FINGER_MARGINS = (2.0, 3.0, 4.0)  # view pixels; the generator's fingers have 3 (6 at the 640 x 480 frame)
JAW_SHARES = (0.25, 0.5, 1.0)


def main() -> None:
    args, prepared = world_arguments(__doc__)
    models = args.project / "models"
    segmenter = load_trained(SegmenterLitModule, models / "segmenter").model
    module = load_trained(GraspLitModule, models / "grasp")
    bins = module.config.angle_bins
    data = views_of(prepared, segmenter)
    results: dict = {"context": context(), "world": str(args.world), "seed": args.seed, "views": {}}
    results["views"] = {part: data["part"].count(part) for part in PARTS}
    # The baseline beside them, which has no mask to check against.
    whole = load_trained(GraspLitModule, models / "grasp_whole_image").model
    right = image_successes(top1_predictions(whole, data["images"], bins), data["truths"])
    results["whole_image"] = {"all": f"{int(np.sum(right))}/{len(right)}", "accuracy": round(float(np.mean(right)), 4)}
    print("whole_image", results["whole_image"], flush=True)
    for masks, images in (("true", "true_whitened"), ("predicted", "whitened")):
        memory = MemoisedDetector(module.model)  # the detector once a view; each setting re-scores
        for weight, margin, share in itertools.product(WEIGHTS, FINGER_MARGINS, JAW_SHARES):
            if weight == 0 and (margin, share) != (FINGER_MARGINS[0], JAW_SHARES[0]):
                continue  # no check: one row
            check = OpeningCheck(memory, OpeningCheckConfig(weight, margin, share), bins)
            start = time.perf_counter()
            predictions = top1_predictions(check, data[images], bins)
            seconds = time.perf_counter() - start
            right = image_successes(predictions, data["truths"])
            key = f"maskgd/{masks}/weight={weight}/finger_margin={margin}/jaw_share={share}"
            results[key] = {
                "all": f"{int(np.sum(right))}/{len(right)}",
                "accuracy": round(float(np.mean(right)), 4),
                **{p: int(np.sum([r for r, q in zip(right, data["part"], strict=True) if q == p])) for p in PARTS},
            }
            if weight:  # the detector answers from memory: this is the check's own time
                results[key]["check_ms_per_view"] = round(1000 * seconds / len(right), 2)
            print(key, results[key], flush=True)
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
