"""Fine-tuning on a few real frames (issue 14): from scratch against from the synthetic champions.

Needs a project whose default `dvc repro` has run, so that its MLflow store holds the synthetic models:
a `bench_repro.py --keep DIR` clone. There it runs `profiles/finetune.yaml` (the Jacquard samples, its
views, epochs and learning rates) twice as `dvc exp run`: once with every `init_from` set to `none`
(and nothing frozen), once from the versions the champions point to when the benchmark starts (pinned, so
that the first run's promotions cannot move them). It reports each run's wall time and stages, the
held-out accuracies with the frame counts and intervals, the segmenter's IoU on the test frames, each
training's validation figure beside its parent's (and whether it kept the parent), the lineage the
fine-tuned versions carry, whether the evaluate stage promoted each (against its parent scored on the
same test part), the last epochs' figures on the held-out frames (``last_epochs``: what the checkpoint
chosen on validation is read against), which frames trained, validated and tested, and (``zero_shot``)
the clone's own models on the same held-out frames, scored as the evaluate stage scores real frames.
``held_out`` scores each run's chosen epochs the same way, and every such column lists each frame's hit
per method (``per_frame``), so that ``differences`` pairs them over the held-out objects (fine-tuned
Mask-GD against zero-shot and against the whole-image detector fine-tuned the same way) and
``compare_knobs.py`` pairs two runs of this script (a setting against the recipe) frame by frame.
The clone is left as it was found: its files, models and registry aliases.

    python benchmarks/bench_finetune.py DIR
    python benchmarks/bench_finetune.py DIR --set dataset=cornell_frames --set split.protocol=object_wise \
        --set split.folds=3 --set augment.copies=8 --runs fine_tuned from_scratch

``--set KEY=VALUE`` changes the profile (another dataset, split or number of views; values read as YAML);
``--runs`` says which of the two runs to make.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

import yaml

from maskgd.data import read_dataset
from maskgd.data.grouping import group_objects
from maskgd.evaluation import RealFrameSet, load_real_frames, score_methods
from maskgd.metrics import image_successes, paired_difference
from maskgd.registry import CHAMPION
from maskgd.tracking import GRASP, GRASP_WHOLE_IMAGE, SEGMENTER, use_store
from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import load_trained

from bench_real_frames import stage_checkpoint, stage_methods
from common import REPO, context, timed_dvc, workspace_kept

PROFILE = REPO / "profiles" / "finetune.yaml"
RUNS = ("from_scratch", "fine_tuned")
INIT_FROM = {
    "train_segmenter.init_from": SEGMENTER,
    "train_grasp.init_from.maskgd": GRASP,
    "train_grasp.init_from.whole_image": GRASP_WHOLE_IMAGE,
}


def champions(project: Path) -> dict[str, str]:
    client = use_store(project)
    return {name: str(client.get_model_version_by_alias(name, CHAMPION).version) for name in INIT_FROM.values()}


def profile_settings(changes: dict) -> dict:
    return yaml.safe_load(PROFILE.read_text()) | changes


def profile_arguments(settings: dict) -> list[str]:
    return [f"-S{key}={value if isinstance(value, str) else json.dumps(value)}" for key, value in settings.items()]


def rows_of(block: dict) -> dict:
    """An evaluation block's frame count and each method's accuracy, frames right and interval."""
    return {
        "images": block["images"],
        **{
            method: {"accuracy": block[method], "right": round(block[method] * block["images"]), "ci95": ci}
            for method, ci in block["ci95"].items()
        },
    }


def held_out(project: Path, settings: dict, test_ids: list[str], scratch: Path, checkpoint: str = "best.ckpt") -> dict:
    """The clone's models as they are (each stage's ``checkpoint``) on the experiments' held-out frames,
    read and scored as the evaluate stage reads and scores a set of real frames. Before the experiments,
    a `bench_repro.py --keep` clone's: the champions, zero-shot, the column to read the fine-tuned
    figures against; after one, with ``last.ckpt``, its last epochs, whatever the validation chose."""
    params = yaml.safe_load((project / "params.yaml").read_text())
    source = params["datasets"][settings["dataset"]]
    dataset = read_dataset(project / source["path"], source["format"])
    if source.get("objects"):
        dataset = group_objects(dataset, project / source["objects"])
    # The held-out frames as a grouping file's test role: the other frames are left out. A role is an
    # object's, so where a split holds out frames and not objects (image-wise), an object's other frames
    # stand as an object of their own.
    held_out = set(test_ids)
    grouping = scratch / "held_out_frames.csv"
    grouping.write_text(
        "image_id,object,role\n"
        + "".join(
            f"{e.sample_id},{e.object_id},test\n"
            if e.sample_id in held_out
            else f"{e.sample_id},{e.object_id}:not-held-out,validation\n"
            for e in dataset.entries
        )
    )
    frames = RealFrameSet("held_out", project / source["path"], source["format"], source["crop"], grouping, "test")
    stage, bins = params["evaluate"], params["train_grasp"]["model"]["angle_bins"]
    models = project / "models"
    whole_image = load_trained(GraspLitModule, stage_checkpoint(models / "grasp_whole_image", checkpoint)).model
    pipeline, methods = stage_methods(models, stage, bins, whole_image, checkpoint=checkpoint)
    # The frames read, masked and predicted once: the rows as score_real_frames scores them (its
    # score_methods), and each frame's hit per method, so that columns and runs pair frame by frame.
    part = load_real_frames(frames, pipeline.view, pipeline.segmenter)
    predictions = methods.predict_all(part)
    block = rows_of(score_methods(predictions, part["truths"], stage["seed"], part["object_ids"]))
    hits = {method: image_successes(grasps, part["truths"]) for method, grasps in predictions.items()}
    block["per_frame"] = [
        [frame, obj, {method: bool(h[i]) for method, h in hits.items()}]
        for i, (frame, obj) in enumerate(zip(part["sample_ids"], part["object_ids"], strict=True))
    ]
    return block


# The differences each run is read by, paired over the held-out objects: (column, method) minus (column,
# method), a column being a run's chosen epochs (``held_out``) or the champions (``zero_shot``).
DIFFERENCES = {
    "maskgd_minus_zero_shot": (("held_out", "maskgd"), ("zero_shot", "maskgd")),
    "maskgd_minus_whole_image": (("held_out", "maskgd"), ("held_out", "whole_image")),
    "whole_image_minus_zero_shot": (("held_out", "whole_image"), ("zero_shot", "whole_image")),
}


def paired_differences(run: dict, zero_shot: dict) -> dict:
    """A run's :data:`DIFFERENCES` in points, each ``[difference, low, high]`` (95%, objects resampled)."""
    columns = {"held_out": run["held_out"]["per_frame"], "zero_shot": zero_shot["per_frame"]}
    objects = [obj for _, obj, _ in columns["held_out"]]
    figures = {}
    for name, ((first, a), (second, b)) in DIFFERENCES.items():
        hits_a = [hits[a] for _, _, hits in columns[first]]
        hits_b = [hits[b] for _, _, hits in columns[second]]
        figures[name] = [round(100 * value, 1) for value in paired_difference(hits_a, hits_b, groups=objects)]
    return figures


def results_of(project: Path, stages: dict, total: float) -> dict:
    evaluation = json.loads((project / "metrics/evaluate.json").read_text())
    tests = {}
    for kind in ("image_wise", "object_wise", "pooled_test"):
        if kind not in evaluation:  # a split with one test part (protocol object_wise) has no other
            continue
        tests[kind] = rows_of(evaluation[kind])
    trainings = {
        name: json.loads((project / f"metrics/{name}.json").read_text())
        for name in ("train_segmenter", "train_grasp_maskgd", "train_grasp_whole_image")
    }
    return {
        "total_seconds": total,
        "stage_seconds": stages,
        "fit_seconds": {name: metrics["train_seconds"] for name, metrics in trainings.items()},
        "parents": {name: metrics.get("parent") for name, metrics in trainings.items()},
        "validation": {
            name: {key: metrics.get(key) for key in ("val_iou", "val_accuracy", "parent_val_score", "kept_parent")}
            for name, metrics in trainings.items()
        },
        "segmentation_iou_test": evaluation["segmentation_iou"],
        "tests": tests,
        # Whether each fine-tuned version would be served: against its parent scored on the same test part.
        "promotion": {
            decision["name"]: {key: decision[key] for key in ("promoted", "score", "champion_score_before")}
            for decision in json.loads((project / "reports/promotion.json").read_text())["decisions"]
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("project", type=Path, help="a project where the default dvc repro has run")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a change of the profile")
    parser.add_argument("--runs", nargs="+", choices=("from_scratch", "fine_tuned"), default=RUNS)
    arguments = parser.parse_args()
    project = arguments.project.resolve()
    changes = {key: yaml.safe_load(value) for key, value in (item.split("=", 1) for item in arguments.set)}
    pinned = champions(project)
    runs = {
        "from_scratch": {key: "none" for key in INIT_FROM}
        | {"train_segmenter.freeze_epochs": 0, "train_grasp.freeze_epochs": 0},
        "fine_tuned": {key: f"models:/{name}/{pinned[name]}" for key, name in INIT_FROM.items()},
    }
    results = {}
    dataset = profile_settings(changes)["dataset"]
    with workspace_kept(project), tempfile.TemporaryDirectory() as scratch:
        for name in arguments.runs:
            # Each experiment starts from the committed workspace, not from the previous one's changes.
            subprocess.run(["git", "checkout", "-q", "--", "."], cwd=project, check=True)
            settings = profile_settings(changes | runs[name])
            # -f: a second benchmark on the clone replaces its experiments of the same name.
            command = ("exp", "run", "-f", "-n", f"bench-{name}", *profile_arguments(settings))
            stages, total, _ = timed_dvc(project, *command)
            results[name] = results_of(project, stages, total)
            split = json.loads((project / f"data/splits/{dataset}/split.json").read_text())
            test_ids = [frame for frames in split["test"].values() for frame in frames]
            results[name]["held_out"] = held_out(project, settings, test_ids, Path(scratch))
            results[name]["last_epochs"] = held_out(project, settings, test_ids, Path(scratch), "last.ckpt")
        results["frames"] = {"train": split["train"], "val": split["val"], "test": split["test"]}
    with tempfile.TemporaryDirectory() as scratch:
        results["zero_shot"] = held_out(project, profile_settings(changes), test_ids, Path(scratch))
    for name in arguments.runs:
        results[name]["differences"] = paired_differences(results[name], results["zero_shot"])
    report = {"benchmark": f"fine-tuning on {dataset}", **context(), "changes": changes, "parents": pinned}
    report["results"] = results
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
