"""The detectors' credibility rule, measured: the same trained detectors of a project that has run the
default pipeline, decoded under each rule of ``train_grasp.model.scoring`` (angle_class, the paper's;
proposal), on training views (every third of the first 600), validation views and both test parts;
top-1 accuracy overall and per synthetic shape. Mask-GD reads the views whitened with their labelled
masks, the whole-image detector the views as they are. Trains nothing.

    python benchmarks/bench_scoring.py --project /tmp/maskgd-benchmark-clone
"""

from __future__ import annotations

import json

import numpy as np

from maskgd.data.images import read_mask, read_rgb
from maskgd.data.prepared import read_index
from maskgd.data.synthetic import SyntheticConfig
from maskgd.data.synthetic.objects import make_object
from maskgd.evaluation import top1_predictions
from maskgd.masks import whiten
from maskgd.metrics import image_successes
from maskgd.models.detector import SCORINGS

from common import context, right_by_shape, trained_project

PARTS = ("train", "val", "test_image_wise", "test_object_wise")


def main() -> None:
    project, params, detectors = trained_project(__doc__)
    bins = params["train_grasp"]["model"]["angle_bins"]
    name = params["dataset"]
    config = SyntheticConfig(**params["datasets"][name]["synthetic"])
    prepared = project / "data/prepared" / name
    results: dict = {}
    for part in PARTS:
        records = read_index(prepared / part)
        records = records[:600:3] if part == "train" else records
        images = [read_rgb(prepared / part / "images" / f"{r.key}.png") for r in records]
        inputs = {
            "maskgd": [
                whiten(image, read_mask(prepared / part / "masks" / f"{r.key}.png"))
                for image, r in zip(images, records, strict=True)
            ],
            "whole_image": images,
        }
        shapes = [make_object(config, int(r.object_id)).shape for r in records]
        truths = [r.grasp_list for r in records]
        for name, detector in detectors.items():
            for scoring in SCORINGS:
                detector.roi_heads.scoring = scoring
                successes = image_successes(top1_predictions(detector, inputs[name], bins), truths)
                results.setdefault(part, {}).setdefault(name, {})[scoring] = {
                    "accuracy": round(float(np.mean(successes)), 4),
                    "images": len(records),
                    "by_shape": right_by_shape(shapes, successes),
                }
    header = {"benchmark": "credibility rule of the detectors", **context(), "project": str(project)}
    print(json.dumps(header | {"results": results}, indent=1))


if __name__ == "__main__":
    main()
