"""Where the methods miss on the real frames of the zero-shot check (``evaluate.real_frames``), and why.

For a project whose default `dvc repro` has run (a `bench_repro.py --keep DIR` clone), each set's frames
are read and framed as its evaluate stage reads them, and each method's top-1 is put beside the frame's
labelled grasps: Mask-GD with the segmenter's and with the true masks (the opening check as the stage
sets it), the whole-image detector and the principal-axis heuristic on the true masks; a set without
true masks (Cornell's official frames) has the heuristic on the predicted masks instead and no
true-mask rows. A miss is put down to one cause:
`no grasp`; `angle` (the labelled grasps that overlap the top-1 by more than the Jaccard threshold are
all beyond the angle, or none is within it); or `overlap` (those within the angle overlap it too little),
for which the top-1's opening and jaw are printed beside those of the labelled grasp within the angle
that overlaps it most, and the frame's median labelled opening and jaw (view pixels).

With ``--role validation`` a set with a grouping file is read for its validation objects instead
(the frames kept apart for choices); with ``--opening-weights 0 0.2`` Mask-GD runs once per opening-check
weight (the stage's other opening settings kept) and each weight's Mask-GD hits are put against the first
weight's, frame by frame, with an interval that resamples objects.

    python benchmarks/bench_real_frames.py DIR [--set cornell] [--role validation] [--opening-weights 0 0.2]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from maskgd.evaluation import Methods, RealFrameSet, load_real_frames, real_frame_sets
from maskgd.grasp import Grasp, angle_difference, as_array
from maskgd.metrics import MAX_ANGLE, MIN_JACCARD, jaccard_matrix, paired_difference
from maskgd.models.opening import OpeningCheckConfig
from maskgd.models.turns import QuarterTurnEnsemble
from maskgd.pipeline import Pipeline
from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import load_trained

from common import context


def diagnose(prediction: Grasp | None, truths: list[Grasp]) -> dict:
    """Whether ``prediction`` matches a truth under the rectangle metric, and if not, why."""
    if prediction is None:
        return {"hit": False, "cause": "no grasp"}
    array = as_array(truths)
    overlap = jaccard_matrix([prediction], truths)[0]
    close = angle_difference(prediction.theta, array[:, 2]) < MAX_ANGLE
    if (overlap[close] > MIN_JACCARD).any():
        return {"hit": True}
    # On the right spot at the wrong angle, or no labelled grasp near its angle at all: the angle.
    row = {"hit": False, "cause": "overlap" if close.any() and not (overlap > MIN_JACCARD).any() else "angle"}
    if row["cause"] == "overlap":
        nearest = int(np.flatnonzero(close)[np.argmax(overlap[close])])
        row |= {
            "jaccard": round(float(overlap[nearest]), 3),
            "opening": [round(prediction.w, 1), round(float(array[nearest, 3]), 1)],
            "jaw": [round(prediction.h, 1), round(float(array[nearest, 4]), 1)],
        }
    return row


# The rows diagnosed on a set with true masks (the heuristic on them: on the predicted ones it adds
# nothing), and on one without.
WITH_TRUE_MASKS = ("maskgd", "maskgd_gt_mask", "whole_image", "heuristic_gt_mask")
WITHOUT_TRUE_MASKS = ("maskgd", "whole_image", "heuristic")


def diagnose_set(frames: RealFrameSet, pipeline: Pipeline, methods: Methods) -> dict:
    """Each frame of a set, each row's hit or miss and its cause, and the misses summed up."""
    data = load_real_frames(frames, pipeline.view, pipeline.segmenter)
    predictions = methods.predict_all(data, WITH_TRUE_MASKS if "true_masks" in data else WITHOUT_TRUE_MASKS)
    rows = []
    for i, truths in enumerate(data["truths"]):
        array = as_array(truths)
        rows.append(
            {
                "frame": data["sample_ids"][i],
                "object": data["object_ids"][i],
                "labelled_grasps": len(truths),
                "median_opening_jaw": [round(float(np.median(array[:, k])), 1) for k in (3, 4)],
                **{method: diagnose(p[i], truths) for method, p in predictions.items()},
            }
        )
    summary = {
        method: {
            "hits": sum(row[method]["hit"] for row in rows),
            "misses_by_cause": dict(Counter(row[method]["cause"] for row in rows if not row[method]["hit"])),
            "misses_by_object": dict(Counter(row["object"] for row in rows if not row[method]["hit"])),
        }
        for method in predictions
    }
    return {
        "frames": str(frames.path),
        "crop": frames.crop,
        "frames_skipped": [{"path": str(s.path), "reason": s.reason} for s in data["skipped"]],
        "summary": summary,
        "per_frame": rows,
    }


def opening_weights_compared(sets: dict[str, dict], weights: list[float]) -> dict:
    """Per set, each weight's Mask-GD hits minus the first weight's on the same frames, resampling objects."""
    compared = {}
    for name, by_weight in sets.items():
        rows = {weight: report["per_frame"] for weight, report in by_weight.items()}
        objects = [row["object"] for row in rows[weights[0]]]
        first = [row["maskgd"]["hit"] for row in rows[weights[0]]]
        compared[name] = {}
        for weight in weights[1:]:
            difference, low, high = paired_difference([row["maskgd"]["hit"] for row in rows[weight]], first, objects)
            compared[name][f"{weight} - {weights[0]}"] = {
                "difference": round(difference, 4), "interval": [round(low, 4), round(high, 4)], "unit": "objects",
            }  # fmt: skip
    return compared


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("project", type=Path, help="a project whose default dvc repro has run")
    parser.add_argument("--set", dest="names", action="append", help="only this set of real frames (repeatable)")
    parser.add_argument("--role", help="read this role's objects of a set with a grouping file (validation, test)")
    parser.add_argument("--opening-weights", type=float, nargs="+", help="opening-check weights to compare")
    args = parser.parse_args()
    project = args.project.resolve()
    params = yaml.safe_load((project / "params.yaml").read_text())
    stage, bins = params["evaluate"], params["train_grasp"]["model"]["angle_bins"]
    models = project / "models"
    weights = args.opening_weights or [stage["opening_check"]["weight"]]
    pipelines = {
        weight: Pipeline.from_checkpoints(
            models / "segmenter",
            models / "grasp",
            turns=stage["turns"],
            opening=OpeningCheckConfig(**(stage["opening_check"] | {"weight": weight})),
        )
        for weight in weights
    }
    whole = QuarterTurnEnsemble(load_trained(GraspLitModule, models / "grasp_whole_image").model, stage["turns"], bins)
    # Relative paths are the evaluate stage's, which runs in the project.
    sets = [s for s in real_frame_sets(stage["real_frames"], project) if not args.names or s.name in args.names]
    if args.role:
        sets = [replace(s, role=args.role) if s.objects is not None else s for s in sets]
    diagnosed = {
        frames.name: {
            weight: diagnose_set(frames, pipeline, Methods(bins, pipeline.detect, whole, stage["heuristic"]))
            for weight, pipeline in pipelines.items()
        }
        for frames in sets
    }
    report = {
        "benchmark": "real-frame misses, zero-shot",
        **context(),
        "project": str(project),
        "role": args.role,
        "view_size": pipelines[weights[0]].view.size,
        "opening_weights": weights,
    }
    if len(weights) == 1:
        report["sets"] = {name: by_weight[weights[0]] for name, by_weight in diagnosed.items()}
    else:
        report["sets"] = {name: {str(w): r for w, r in by_weight.items()} for name, by_weight in diagnosed.items()}
        report["maskgd_against_first_weight"] = opening_weights_compared(diagnosed, weights)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
