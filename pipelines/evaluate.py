"""Stage evaluate: the paper's tables on the test parts, DVC metrics and plots, and promotion.

Rows: Mask-GD with the segmenter's masks, Mask-GD with the true masks (the upper bound), the
whole-image detector, and the principal-axis heuristic on the predicted and on the true masks; on the
image-wise and object-wise tests, pooled, and on the background-shift set; each with its bootstrap
interval and stricter readings of the metric. Multi-object scenes compare Mask-GD with the
whole-image detector told the target too. The pooled test and the background shift are also taken apart
by table family (the same scenes on their own tables and on the held-out one, with the segmenter's IoU),
and, zero-shot, the same rows are scored on real frames (``evaluate.real_frames``) that no stage trained on.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import mlflow
import numpy as np

from maskgd.baselines import principal_axis_grasp
from maskgd.data import DatasetError
from maskgd.data.images import read_depth, read_mask, read_rgb, write_rgb
from maskgd.data.prepared import read_index
from maskgd.data.synthetic import read_image_families
from maskgd.evaluation import (
    MemoisedDetector,
    angle_confusion,
    load_real_frames,
    measure_latency,
    ranked_examples,
    render_report,
    score_methods,
    scores_by_family,
    summarise,
    target_successes,
    threshold_sweeps,
    top1_predictions,
)
from maskgd.masks import mask_iou, mean_mask_iou, whiten
from maskgd.models.opening import OpeningCheckConfig
from maskgd.models.turns import QuarterTurnEnsemble
from maskgd.overlays import draw_grasps, mask_overlay
from maskgd.pipeline import Pipeline, WholeView
from maskgd.registry import record_and_promote
from maskgd.serving import log_pipeline_model
from maskgd.tracking import (
    GRASP,
    GRASP_WHOLE_IMAGE,
    PIPELINE,
    SEGMENTER,
    experiment_id,
    provenance_tags,
    use_store,
)
from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import load_trained

from common import ROOT, dataset_params, load_params, write_json

REPORTS, PLOTS = Path("reports"), Path("plots")


def load_part(prepared: Path, segmented: Path, part: str) -> dict:
    records = read_index(prepared / part)
    images = [read_rgb(prepared / part / "images" / f"{r.key}.png") for r in records]
    depths = [read_depth(prepared / part / "depth" / f"{r.key}.tiff") if r.has_depth else None for r in records]
    masks = [read_mask(prepared / part / "masks" / f"{r.key}.png") for r in records]
    return {
        "records": records,
        "truths": [r.grasp_list for r in records],
        "images": images,
        "depths": depths,
        "true_whitened": [whiten(image, mask) for image, mask in zip(images, masks, strict=True)],
        "whitened": [read_rgb(segmented / part / "images" / f"{r.key}.png") for r in records],
        "true_masks": masks,
        "predicted_masks": [read_mask(segmented / part / "masks" / f"{r.key}.png") for r in records],
    }


def view_ious(data: dict) -> list[float]:
    """Each view's IoU of the segmenter's mask with the true one."""
    return [mask_iou(a, b) for a, b in zip(data["predicted_masks"], data["true_masks"], strict=True)]


def main() -> None:
    params = load_params()
    name, _ = dataset_params(params)
    stage, split_params = params["evaluate"], params["split"]
    prepared, segmented = Path("data/prepared") / name, Path("data/segmented") / name
    bins = params["train_grasp"]["model"]["angle_bins"]
    # The deployable pipeline (registered as `maskgd` below): its segmenter and detector are Mask-GD's
    # rows, its detections checked against the mask of the view they come from.
    turns, opening = stage["turns"], OpeningCheckConfig(**stage["opening_check"])
    deployable = Pipeline.from_checkpoints(Path("models/segmenter"), Path("models/grasp"), turns=turns, opening=opening)
    segmenter, maskgd = deployable.segmenter, deployable.detect
    # The baseline looks as Mask-GD does, with no mask to check against. The multi-object test shows
    # it each scene once per target: answered from memory.
    whole_image = MemoisedDetector(load_trained(GraspLitModule, Path("models/grasp_whole_image")).model)
    whole = QuarterTurnEnsemble(whole_image, turns, bins)

    heuristic, seed = stage["heuristic"], stage["seed"]

    def predict_all(data: dict) -> dict[str, list]:
        return {
            "maskgd": top1_predictions(maskgd, data["whitened"], bins),
            "maskgd_gt_mask": top1_predictions(maskgd, data["true_whitened"], bins),
            "whole_image": top1_predictions(whole, data["images"], bins),
            "heuristic": [principal_axis_grasp(m, **heuristic) for m in data["predicted_masks"]],
            "heuristic_gt_mask": [principal_axis_grasp(m, **heuristic) for m in data["true_masks"]],
        }

    metrics: dict = {"detection": {"turns": turns, "opening_check": asdict(opening)}}
    pooled: dict[str, list] = {}
    pooled_truths: list = []
    ious, examples, sweeps, confusion = [], {}, {}, []
    # Each test image's table family (synthetic data; None where unknown), for the per-family blocks.
    families: dict[str, str] = {}
    pooled_families: list[str | None] = []
    if (Path("data/raw") / name / "synthetic.json").exists():
        families = read_image_families(Path("data/raw") / name)
        synthetic = params["datasets"][name]["synthetic"]
        metrics["training_families"] = list(synthetic["backgrounds"])
    parts = [p for p in ("image_wise", "object_wise") if (prepared / f"test_{p}" / "index.json").exists()]
    for kind in parts:
        data = load_part(prepared, segmented, f"test_{kind}")
        if kind == parts[0]:
            # Timed below, once accuracy is done.
            latency_views = data["images"][: stage["latency_images"]], data["depths"][: stage["latency_images"]]
        predictions = predict_all(data)
        # A test of unseen objects: its interval resamples objects, not their views.
        objects = [r.object_id for r in data["records"]] if kind == "object_wise" else None
        metrics[kind] = score_methods(predictions, data["truths"], seed, objects)
        if objects:
            metrics[kind]["objects"] = len(set(objects))
        for key, values in predictions.items():
            pooled.setdefault(key, []).extend(values)
        pooled_truths += data["truths"]
        part_ious = view_ious(data)
        ious += part_ious
        pooled_families += [families.get(r.sample_id) for r in data["records"]]
        sweeps[kind] = {key: threshold_sweeps(predictions[key], data["truths"]) for key in ("maskgd", "whole_image")}
        confusion += angle_confusion(predictions["maskgd"], data["truths"], bins)
        best, worst = ranked_examples(predictions["maskgd"], data["truths"], stage["overlays"])
        for label, indices in (("best", best), ("worst", worst)):
            for rank, i in enumerate(indices):
                picture = mask_overlay(data["images"][i], data["true_masks"][i], data["predicted_masks"][i])
                picture = draw_grasps(
                    draw_grasps(picture, data["truths"][i], dim=True),
                    [predictions["maskgd"][i]] if predictions["maskgd"][i] else [],
                    thickness=2,
                )
                examples[f"{kind}_{label}_{rank}_{data['records'][i].key}.png"] = picture
    metrics["segmentation_iou"] = round(float(np.mean(ious)), 4)
    metrics["pooled_test"] = score_methods(pooled, pooled_truths, seed)
    if families:
        metrics["pooled_test_by_family"] = scores_by_family(pooled_families, pooled, pooled_truths, ious, seed)

    if (prepared / "background_shift" / "index.json").exists():
        data = load_part(prepared, segmented, "background_shift")
        predictions = predict_all(data)
        metrics["background_shift"] = score_methods(predictions, data["truths"], seed)
        metrics["background_shift"]["family"] = split_params["background_shift"]
        shift_ious = view_ious(data)
        metrics["segmentation_iou_background_shift"] = round(float(np.mean(shift_ious)), 4)
        if families:
            # The same scenes, grouped by the family they were drawn on before the shift: like with like.
            original = [families.get(r.sample_id) for r in data["records"]]
            metrics["background_shift_by_family"] = scores_by_family(
                original, predictions, data["truths"], shift_ious, seed
            )

    # Zero-shot on real frames: nothing trained on them; skipped, with the reason, where they are absent.
    frames = stage["real_frames"]
    if frames and frames.get("path"):
        try:
            source = Path(frames["path"]).expanduser()
            data = load_real_frames(source, frames["format"], frames["crop"], deployable.view, segmenter)
        except (DatasetError, FileNotFoundError, ValueError) as error:
            metrics["real_frames"] = {"skipped": f"{frames['path']}: {error}"}
        else:
            objects = data["object_ids"]
            metrics["real_frames"] = score_methods(predict_all(data), data["truths"], seed, objects) | {
                "segmentation_iou": mean_mask_iou(data["predicted_masks"], data["true_masks"]),
                "path": frames["path"],
                "crop": frames["crop"],
                "objects": len(set(objects)),
            }

    # The deployable pipeline on multi-object frames, each object the target in turn, beside the
    # whole-image detector told the target too: its best detection centred on the named object.
    multi_dir = Path("data/splits") / name / "multi_object"
    if multi_dir.exists():
        baseline = Pipeline(WholeView(), whole_image, deployable.view, bins, turns=turns)
        detections = params["train_grasp"]["model"]["detections_per_img"]
        results = {
            "maskgd": target_successes(deployable, multi_dir),
            "whole_image": target_successes(baseline, multi_dir),
            "whole_image_on_target": target_successes(baseline, multi_dir, on_target=True, top_k=detections),
        }
        metrics["multi_object"] = summarise(results, seed) | {"targets": len(results["maskgd"])}

    latency = measure_latency(segmenter, maskgd, *latency_views)
    metrics["latency_ms"] = {"segment": round(latency.segment_ms, 1), "detect": round(latency.detect_ms, 1)}
    metrics["fps"] = round(latency.fps, 2)
    write_json("metrics/evaluate.json", metrics)

    # DVC plots: one CSV per curve, a row per threshold, a column per test and model.
    PLOTS.mkdir(exist_ok=True)
    for curve in ("jaccard", "angle"):
        columns = [(kind, model) for kind, by_model in sweeps.items() for model in by_model]
        thresholds = [point["threshold"] for point in sweeps[parts[0]]["maskgd"][curve]]
        rows = ["threshold," + ",".join(f"{model}_{kind}" for kind, model in columns)] + [
            f"{threshold}," + ",".join(f"{sweeps[kind][model][curve][i]['accuracy']:.4f}" for kind, model in columns)
            for i, threshold in enumerate(thresholds)
        ]
        (PLOTS / f"accuracy_vs_{curve}_threshold.csv").write_text("\n".join(rows) + "\n")
    (PLOTS / "angle_confusion.csv").write_text(
        "actual,predicted\n" + "".join(f"{r['actual']},{r['predicted']}\n" for r in confusion)
    )
    overlay_dir = REPORTS / "overlays"
    overlay_dir.mkdir(parents=True, exist_ok=True)
    for old in overlay_dir.glob("*.png"):
        old.unlink()
    for file_name, picture in examples.items():
        write_rgb(overlay_dir / file_name, picture)
    report = render_report(metrics, name, params["augment"]["input"])
    (REPORTS / "evaluation.md").write_text(report)

    # Provenance, the evaluation's MLflow run, and promotion of the versions just trained.
    protocol, fold, folds, seed = (split_params[k] for k in ("protocol", "fold", "folds", "seed"))
    split_id = f"{name}:{protocol}:fold{fold}/{folds}:seed{seed}"
    client = use_store(ROOT)
    decisions = []
    with mlflow.start_run(
        experiment_id=experiment_id(ROOT, "maskgd-evaluation"),
        run_name=f"{name}-evaluate",
        tags=provenance_tags(ROOT, [str(prepared), str(segmented)]) | {"split": split_id},
    ):
        mlflow.log_params({"dataset": name, "split": split_id})
        mlflow.log_metrics(flatten(metrics))
        mlflow.log_artifact(str(REPORTS / "evaluation.md"))
        mlflow.log_artifacts(str(overlay_dir), "overlays")
        mlflow.log_artifacts(str(PLOTS), "plots")
        primary = parts[0]
        for model, metrics_file, score in (
            (SEGMENTER, "metrics/train_segmenter.json", metrics["segmentation_iou"]),
            (GRASP, "metrics/train_grasp_maskgd.json", metrics[primary]["maskgd"]),
            (GRASP_WHOLE_IMAGE, "metrics/train_grasp_whole_image.json", metrics[primary]["whole_image"]),
        ):
            version = json.loads(Path(metrics_file).read_text())["registered_version"]
            extra = {
                f"accuracy_{kind}": str(metrics[kind].get("maskgd" if model == GRASP else "whole_image"))
                for kind in parts
                if model != SEGMENTER
            }
            decisions.append(vars(record_and_promote(client, model, version, score, f"{split_id}:{primary}", extra)))
        # The deployable model: segmenter and Mask-GD detector in one pyfunc, scored as Mask-GD.
        bundle = log_pipeline_model(deployable, PIPELINE)
        extra = {f"accuracy_{kind}": str(metrics[kind]["maskgd"]) for kind in parts}
        score = metrics[primary]["maskgd"]
        decision = record_and_promote(
            client, PIPELINE, bundle.registered_model_version, score, f"{split_id}:{primary}", extra
        )
        decisions.append(vars(decision))
    write_json(REPORTS / "promotion.json", {"decisions": decisions})
    print(report)
    print(json.dumps(decisions, indent=2))


def flatten(tree: dict, prefix: str = "") -> dict[str, float]:
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat |= flatten(value, f"{prefix}{key}.")
        elif isinstance(value, int | float):
            flat[f"{prefix}{key}"] = float(value)
    return flat


if __name__ == "__main__":
    main()
