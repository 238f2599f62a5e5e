"""The principal-axis heuristic's fixed rectangle (``evaluate.heuristic``: opening and jaw, in view
pixels) on validation data: a synthetic world of another seed (its views' true masks, and the
project's segmenter's masks) and the validation objects' frames of each set of real frames with a
grouping file (the segmenter's masks; the reported frames are not read). Each size is paired with the
project's own view by view, with an interval that resamples objects.

The heuristic is the baseline Mask-GD is read against, so its rectangle is chosen as well as the data
allows: a weak baseline would flatter the pipeline. No training; the segmenter's masks are predicted once.

    python benchmarks/bench_heuristic.py --project /tmp/run-a --world /tmp/world1 --openings 20 25 30 --jaws 8 12 16
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np
import yaml

from maskgd.evaluation import Methods
from maskgd.metrics import image_successes, paired_difference
from maskgd.training.run import load_trained
from maskgd.training.segmentation import SegmenterLitModule

from bench_knobs import WORLD_PARTS, read_parts, read_world, validation_frames
from common import context

# Each measure: the masks the heuristic reads (a row of maskgd.evaluation.ROWS).
WORLD_ROWS = {"world": "heuristic_gt_mask", "world_predicted": "heuristic"}


def validation_parts(project: Path, params: dict, world: Path) -> dict[str, tuple[dict, list]]:
    """Per measure, a part to score and each of its views' object: the world's views (true masks and
    the project's segmenter's, predicted once) and each grouped real set's validation frames."""
    segmenter = load_trained(SegmenterLitModule, project / "models/segmenter").model.eval()
    _, world_prepared = read_world(world)
    loaded = read_parts(world_prepared, WORLD_PARTS, segmenter)
    world_part: dict[str, list] = {}
    objects: list = []
    for records, part in loaded.values():
        for key in ("truths", "true_masks", "target_masks"):
            world_part.setdefault(key, []).extend(part[key])
        objects += [r.object_id for r in records]
    parts = {name: (world_part, objects) for name in WORLD_ROWS}
    prepared = project / "data/prepared" / params["dataset"]
    for name, data in validation_frames(project, params, prepared, segmenter).items():
        parts[f"real:{name}"] = (data, data["object_ids"])
    return parts


def heuristic_hits(part: dict, row: str, opening: float, jaw: float) -> list[bool]:
    methods = Methods(angle_bins=0, heuristic={"opening": opening, "jaw": jaw})
    return list(image_successes(methods.predict(row, part), part["truths"]))


def compare_sizes(parts: dict, sizes: list[tuple[float, float]], default: tuple[float, float]) -> dict:
    """Per measure and rectangle: the heuristic's accuracy, and its difference from ``default``'s on the
    same views with a 95% interval over objects."""
    results = {}
    for name, (part, objects) in parts.items():
        row = WORLD_ROWS.get(name, "heuristic")
        base = heuristic_hits(part, row, *default)
        by_size = {}
        for opening, jaw in sizes:
            hits = heuristic_hits(part, row, opening, jaw)
            difference, low, high = paired_difference(hits, base, groups=objects)
            by_size[f"{opening:g}x{jaw:g}"] = {
                "accuracy": round(float(np.mean(hits)), 4),
                "right": int(np.sum(hits)),
                "minus_default": [round(difference, 4), round(low, 4), round(high, 4)],
            }
        results[name] = {"views": len(base), "objects": len(set(objects)), "sizes": by_size}
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--project", type=Path, required=True, help="a project where the default dvc repro has run")
    parser.add_argument("--world", type=Path, required=True, help="a bench_turns.py world of another seed")
    parser.add_argument("--openings", type=float, nargs="+", required=True, help="openings to try, view pixels")
    parser.add_argument("--jaws", type=float, nargs="+", required=True, help="jaw sizes to try, view pixels")
    args = parser.parse_args()
    params = yaml.safe_load((args.project / "params.yaml").read_text())
    default = (float(params["evaluate"]["heuristic"]["opening"]), float(params["evaluate"]["heuristic"]["jaw"]))
    sizes = list(itertools.product(args.openings, args.jaws))
    results = compare_sizes(validation_parts(args.project, params, args.world), sizes, default)
    header = {"benchmark": "the heuristic's rectangle on validation data", **context(), "default": default}
    print(json.dumps(header | {"results": results}, indent=1))


if __name__ == "__main__":
    main()
