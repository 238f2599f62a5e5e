"""How many quarter turns the detectors look in (``evaluate.turns``), and how many proposals each look
keeps (``train_grasp.model.rpn_post_nms_top_n_test``), chosen on a world the test never comes from.

The world: the default synthetic dataset generated with another seed (``--seed``, default 1), so
that every object in it is new to the trained models and none is a test object of the project. The
benchmark makes it in ``--world`` (a clone of this repository whose data stages run there) unless it
is there already, then scores the project's trained models on all its views but the training ones:
top-1 accuracy of Mask-GD's detector with the true and with the segmenter's masks, and of the
whole-image detector, for each number of looks and proposals; and the detector's time per view.

    python benchmarks/bench_turns.py --project /tmp/run-a --world /tmp/world1
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from maskgd.evaluation import MemoisedDetector, Methods, predicted_part, read_part
from maskgd.metrics import image_successes
from maskgd.models import to_tensor
from maskgd.models.turns import QuarterTurnEnsemble
from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import load_trained
from maskgd.training.segmentation import SegmenterLitModule

from common import clone_env, context, fresh_clone

PARTS = ("val", "test_image_wise", "test_object_wise", "background_shift")
PROPOSALS = (30, 10, 5)
# The method table's rows scored here, each by its label in the output: detector/views.
LABELS = {"maskgd": "maskgd/predicted", "maskgd_gt_mask": "maskgd/true", "whole_image": "whole_image/whole"}


def make_world(world: Path, seed: int) -> Path:
    """The data stages of the default pipeline, with the synthetic seed changed, in a clone at ``world``."""
    prepared = world / "data" / "prepared" / "synthetic"
    if (prepared / "view.json").exists():
        return prepared
    fresh_clone(world, see_shared=False)  # only its data stages run: no real frames read
    params = yaml.safe_load((world / "params.yaml").read_text())
    params["datasets"]["synthetic"]["synthetic"]["seed"] = seed
    (world / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    subprocess.run([sys.executable, "-m", "dvc", "repro", "augment"], cwd=world, env=clone_env(world), check=True)
    return prepared


def views_of(prepared: Path, segmenter) -> dict[str, list]:
    """Every part's views as one part (:func:`maskgd.evaluation.predicted_part`: the segmenter's masks
    predicted here), with each view's ``part``."""
    data: dict[str, list] = {"part": []}
    for part in PARTS:
        _, views = read_part(prepared / part)
        for key, values in predicted_part(views, segmenter).items():
            data.setdefault(key, []).extend(values)
        data["part"] += [part] * len(views)
    return data


def ms_per_view(detector, images: list[np.ndarray], turns: int, bins: int) -> float:
    ensemble = QuarterTurnEnsemble(detector, turns, bins).eval()
    tensors = [to_tensor(image) for image in images]
    with torch.no_grad():
        ensemble(tensors[:4])  # warm-up
        start = time.perf_counter()
        for i in range(0, len(tensors), 8):
            ensemble(tensors[i : i + 8])
    return round(1000 * (time.perf_counter() - start) / len(tensors), 1)


def world_arguments(description: str) -> tuple[argparse.Namespace, Path]:
    """The command line of a benchmark on the other world (``--project``, ``--world``, ``--seed``),
    and the world's prepared data, made first if it is not there."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--project", type=Path, required=True, help="a project whose default pipeline has run")
    parser.add_argument("--world", type=Path, required=True, help="where the other world's data is (or goes)")
    parser.add_argument("--seed", type=int, default=1, help="its synthetic seed (the project's is 0)")
    args = parser.parse_args()
    return args, make_world(args.world, args.seed)


def main() -> None:
    args, prepared = world_arguments(__doc__)
    models = args.project / "models"
    segmenter = load_trained(SegmenterLitModule, models / "segmenter").model
    modules = {
        "maskgd": load_trained(GraspLitModule, models / "grasp"),
        "whole_image": load_trained(GraspLitModule, models / "grasp_whole_image"),
    }
    detectors = {name: module.model for name, module in modules.items()}
    bins = modules["maskgd"].config.angle_bins
    data = views_of(prepared, segmenter)
    results: dict = {"context": context(), "world": str(args.world), "seed": args.seed, "views": {}}
    for part in PARTS:
        results["views"][part] = data["part"].count(part)
    for proposals in PROPOSALS:
        for detector in detectors.values():  # what DetectorConfig.rpn_post_nms_top_n_test sets
            detector.rpn._post_nms_top_n["testing"] = proposals
        for row, label in LABELS.items():
            # One memory per row: each count of looks reuses the looks of the smaller ones.
            memories = {name: MemoisedDetector(detector) for name, detector in detectors.items()}
            for turns in range(1, 5):
                looks = {name: QuarterTurnEnsemble(memory, turns, bins) for name, memory in memories.items()}
                right = image_successes(Methods(bins, **looks).predict(row, data), data["truths"])
                key = f"{label}/proposals={proposals}/turns={turns}"
                results[key] = {
                    "all": f"{int(np.sum(right))}/{len(right)}",
                    "accuracy": round(float(np.mean(right)), 4),
                    **{p: int(np.sum([r for r, q in zip(right, data["part"], strict=True) if q == p])) for p in PARTS},
                }
                print(key, results[key], flush=True)
        for turns in (1, 4):
            results[f"ms_per_view/proposals={proposals}/turns={turns}"] = ms_per_view(
                detectors["maskgd"], data["true_whitened"][:64], turns, bins
            )
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
