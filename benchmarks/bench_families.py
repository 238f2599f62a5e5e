"""Top-1 accuracy per table family, from a project that has run the default pipeline: Mask-GD with
predicted and with true masks and the whole-image detector on each family's test views (both tests
pooled), and the background-shift views as the held-out family. Reads the project's prepared and
segmented views and its checkpoints; trains nothing.

    python benchmarks/bench_families.py --project /tmp/maskgd-benchmark-clone
"""

from __future__ import annotations

import json

from maskgd.data.images import read_mask, read_rgb
from maskgd.data.prepared import read_index
from maskgd.data.synthetic import read_image_families
from maskgd.evaluation import summarise, top1_predictions
from maskgd.masks import whiten
from maskgd.metrics import image_successes

from common import context, trained_project


def main() -> None:
    project, params, detectors = trained_project(__doc__)
    maskgd, whole = detectors["maskgd"], detectors["whole_image"]
    held_out = params["split"]["background_shift"]
    prepared, segmented = project / "data/prepared/synthetic", project / "data/segmented/synthetic"
    families = read_image_families(project / "data/raw/synthetic")
    bins = params["train_grasp"]["model"]["angle_bins"]
    successes: dict[str, dict[str, list[bool]]] = {}
    for part in ("test_image_wise", "test_object_wise", "background_shift"):
        for record in read_index(prepared / part):
            family = f"{held_out} (held out)" if part == "background_shift" else families[record.sample_id]
            image = read_rgb(prepared / part / "images" / f"{record.key}.png")
            true_white = whiten(image, read_mask(prepared / part / "masks" / f"{record.key}.png"))
            white = read_rgb(segmented / part / "images" / f"{record.key}.png")
            truths = [record.grasp_list]
            rows = successes.setdefault(family, {"maskgd": [], "maskgd_gt_mask": [], "whole_image": []})
            rows["maskgd"].extend(image_successes(top1_predictions(maskgd, [white], bins), truths))
            rows["maskgd_gt_mask"].extend(image_successes(top1_predictions(maskgd, [true_white], bins), truths))
            rows["whole_image"].extend(image_successes(top1_predictions(whole, [image], bins), truths))
    results = {family: summarise(rows) | {"images": len(rows["maskgd"])} for family, rows in sorted(successes.items())}
    print(
        json.dumps(
            {"benchmark": "accuracy per table family", **context(), "project": str(project), "results": results},
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
