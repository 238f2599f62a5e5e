"""Where the methods miss on the real frames of the zero-shot check (``evaluate.real_frames``), and why.

For a project whose default `dvc repro` has run (a `bench_repro.py --keep DIR` clone), each set's frames
are read and framed as its evaluate stage reads them, and each method's top-1 is put beside the frame's
labelled grasps: Mask-GD with the segmenter's and with the true masks (the opening check as the stage
sets it), the whole-image detector and the principal-axis heuristic on the true masks; a set without
true masks (Cornell's official frames) has the heuristic on the predicted masks instead and no
true-mask rows. For a height-reading segmenter, Mask-GD as a colour camera runs it too (``--colour-only``:
its objects found by colour). A miss is put down to one cause:
`no grasp`; `angle` (the labelled grasps that overlap the top-1 by more than the Jaccard threshold are
all beyond the angle, or none is within it); or `overlap` (those within the angle overlap it too little),
for which the top-1's opening and jaw are printed beside those of the labelled grasp within the angle
that overlaps it most, and the frame's median labelled opening and jaw (view pixels).

With ``--role validation`` a set with a grouping file is read for its validation objects instead
(the frames kept apart for choices); ``--crop 448`` frames every set by that centred square instead of
its own (another camera's scale). ``--opening-weights 0 0.2`` and ``--turns 1 4`` are test-time
settings to compare: the methods run once per opening-check weight and quarter-turn count (each pair of
them; the stage's own where one is not given), and each variant's hits are put against the first
variant's, frame by frame, for Mask-GD and the whole-image detector, with an interval that resamples
objects.

    python benchmarks/bench_real_frames.py DIR [--set cornell] [--role validation]
    python benchmarks/bench_real_frames.py DIR --set cornell --role validation --opening-weights 0 0.2 --turns 1 4
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml
from torch import nn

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


def stage_checkpoint(folder: Path, name: str) -> Path:
    """A training stage's ``name`` checkpoint in ``folder``. A training that ran no epoch (``max_epochs:
    0``, which keeps the parent) leaves no ``last.ckpt``: its last weights are its start, ``best.ckpt``."""
    path = folder / name
    if name == "last.ckpt" and not path.exists():
        return folder / "best.ckpt"
    return path


def stage_methods(
    models: Path,
    stage: dict,
    bins: int,
    whole_image: nn.Module,
    weight: float | None = None,
    turns: int | None = None,
    checkpoint: str = "best.ckpt",
) -> tuple[Pipeline, Methods]:
    """Mask-GD's pipeline from a project's ``models`` (each stage's ``checkpoint``) and the evaluate
    stage's method table around it, as ``stage`` (its ``params.yaml`` block) sets them, or with another
    opening-check ``weight`` or count of quarter ``turns``."""
    turns = stage["turns"] if turns is None else turns
    opening = OpeningCheckConfig(**(stage["opening_check"] | ({} if weight is None else {"weight": weight})))
    segmenter = stage_checkpoint(models / "segmenter", checkpoint)
    detector = stage_checkpoint(models / "grasp", checkpoint)
    pipeline = Pipeline.from_checkpoints(segmenter, detector, turns=turns, opening=opening)
    return pipeline, Methods(bins, pipeline.detect, QuarterTurnEnsemble(whole_image, turns, bins), stage["heuristic"])


def diagnose_set(frames: RealFrameSet, pipeline: Pipeline, methods: Methods) -> dict:
    """Each frame of a set, each row's hit or miss and its cause, and the misses summed up."""
    data = load_real_frames(frames, pipeline.view, pipeline.segmenter)
    names = WITH_TRUE_MASKS if "true_masks" in data else WITHOUT_TRUE_MASKS
    colour_camera = ("maskgd_without_depth",) if "whitened_without_depth" in data else ()
    predictions = methods.predict_all(data, names + colour_camera)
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


def variants_compared(sets: dict[str, dict], variants: list[str]) -> dict:
    """Per set and method, each variant's hits minus the first variant's on the same frames, resampling
    objects."""
    compared = {}
    for name, by_variant in sets.items():
        first = by_variant[variants[0]]["per_frame"]
        objects = [row["object"] for row in first]
        compared[name] = {}
        for variant in variants[1:]:
            rows = by_variant[variant]["per_frame"]
            for method in ("maskgd", "whole_image"):
                difference, low, high = paired_difference(
                    [row[method]["hit"] for row in rows], [row[method]["hit"] for row in first], objects
                )
                compared[name][f"{method}: {variant} - {variants[0]}"] = {
                    "difference": round(difference, 4), "interval": [round(low, 4), round(high, 4)], "unit": "objects",
                }  # fmt: skip
    return compared


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("project", type=Path, help="a project whose default dvc repro has run")
    parser.add_argument("--set", dest="names", action="append", help="only this set of real frames (repeatable)")
    parser.add_argument("--role", help="read this role's objects of a set with a grouping file (validation, test)")
    parser.add_argument("--crop", type=int, help="frame every set by this centred square instead of its own")
    parser.add_argument("--opening-weights", type=float, nargs="+", help="opening-check weights to compare")
    parser.add_argument("--turns", type=int, nargs="+", help="quarter-turn counts (1-4) to compare")
    args = parser.parse_args()
    project = args.project.resolve()
    params = yaml.safe_load((project / "params.yaml").read_text())
    stage, bins = params["evaluate"], params["train_grasp"]["model"]["angle_bins"]
    models = project / "models"
    weights = args.opening_weights or [stage["opening_check"]["weight"]]
    turns = args.turns or [stage["turns"]]
    variants = {}  # label -> (opening weight, turns); a label names only the settings compared
    for weight in weights:
        for turn in turns:
            named = [f"weight={weight}"] if args.opening_weights else []
            named += [f"turns={turn}"] if args.turns else []
            variants[" ".join(named) or "stage"] = (weight, turn)
    whole_image = load_trained(GraspLitModule, models / "grasp_whole_image").model
    # Relative paths are the evaluate stage's, which runs in the project.
    sets = [s for s in real_frame_sets(stage["real_frames"], project) if not args.names or s.name in args.names]
    if args.role:
        sets = [replace(s, role=args.role) if s.objects is not None else s for s in sets]
    if args.crop:
        sets = [replace(s, crop=args.crop) for s in sets]
    pipelines = {label: stage_methods(models, stage, bins, whole_image, *chosen) for label, chosen in variants.items()}
    diagnosed = {frames.name: {} for frames in sets}
    for label, (pipeline, methods) in pipelines.items():
        for frames in sets:
            diagnosed[frames.name][label] = diagnose_set(frames, pipeline, methods)
    labels = list(variants)
    report = {
        "benchmark": "real-frame misses, zero-shot",
        **context(),
        "project": str(project),
        "role": args.role,
        "crop": args.crop,
        "view_size": pipelines[labels[0]][0].view.size,
        "opening_weights": weights,
        "turns": turns,
    }
    if len(labels) == 1:
        report["sets"] = {name: by_variant[labels[0]] for name, by_variant in diagnosed.items()}
    else:
        report["sets"] = diagnosed
        report["against_first_variant"] = variants_compared(diagnosed, labels)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
