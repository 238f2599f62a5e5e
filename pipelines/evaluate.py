"""Stage evaluate: the paper's tables on the test parts, DVC metrics and plots, and promotion.

Rows: Mask-GD with the segmenter's masks, Mask-GD with the true masks (the upper bound), the
whole-image detector, and the principal-axis heuristic on the predicted and on the true masks; on the
image-wise and object-wise tests, pooled, and on the background-shift set; each with its interval over
objects, paired differences against the baselines, and stricter readings of the metric; the shift's drop
paired scene by scene. Multi-object scenes (intervals over scenes) compare Mask-GD with the
whole-image detector told the target too. The pooled test and the background shift are also taken apart
by table family (the same scenes on their own tables and on the held-out one, with the segmenter's IoU),
and, zero-shot, the same rows are scored on each set of real frames (``evaluate.real_frames``) that no stage
trained on (a set without true masks has no true-mask rows).
The tests are :mod:`maskgd.evaluation`'s; this script chooses them, writes what they give and promotes.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import mlflow

from maskgd.data.prepared import INDEX
from maskgd.data.synthetic import read_image_families
from maskgd.evaluation import (
    MemoisedDetector,
    Methods,
    flatten,
    measure_latency,
    read_part,
    real_frame_sets,
    render_report,
    score_background_shift,
    score_champions,
    score_multi_object,
    score_real_frames,
    score_test_parts,
    write_overlays,
    write_plot_tables,
)
from maskgd.models.opening import OpeningCheckConfig
from maskgd.models.turns import QuarterTurnEnsemble
from maskgd.pipeline import Pipeline
from maskgd.registry import measured_elsewhere, promote_evaluated
from maskgd.serving import log_pipeline_model
from maskgd.tracking import (
    GRASP,
    GRASP_WHOLE_IMAGE,
    PIPELINE,
    PIPELINE_RGB_ONLY,
    SEGMENTER,
    experiment_id,
    provenance_tags,
    use_store,
)
from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import load_trained

from common import ROOT, dataset_params, load_params, write_json

REPORTS, PLOTS = Path("reports"), Path("plots")


def main() -> None:
    params = load_params()
    name, _ = dataset_params(params)
    stage, split_params = params["evaluate"], params["split"]
    prepared, segmented, raw = (Path("data") / kind / name for kind in ("prepared", "segmented", "raw"))
    bins = params["train_grasp"]["model"]["angle_bins"]
    # The deployable pipeline (registered as `maskgd` below): its segmenter and detector are Mask-GD's
    # rows, its detections checked against the mask of the view they come from.
    turns, opening = stage["turns"], OpeningCheckConfig(**stage["opening_check"])
    deployable = Pipeline.from_checkpoints(Path("models/segmenter"), Path("models/grasp"), turns=turns, opening=opening)
    # The baseline looks as Mask-GD does, with no mask to check against. The multi-object test shows
    # it each scene once per target: answered from memory.
    whole_image_detector = load_trained(GraspLitModule, Path("models/grasp_whole_image")).model
    whole_image = MemoisedDetector(whole_image_detector)
    methods = Methods(bins, deployable.detect, QuarterTurnEnsemble(whole_image, turns, bins), stage["heuristic"])
    seed = stage["seed"]

    metrics: dict = {"detection": {"turns": turns, "opening_check": asdict(opening)}}
    # Each test image's table family (synthetic data; none where unknown), for the per-family blocks.
    families: dict[str, str] = {}
    if (raw / "synthetic.json").exists():
        families = read_image_families(raw)
        metrics["training_families"] = list(params["datasets"][name]["synthetic"]["backgrounds"])
    # Each part also as a colour camera gives it: the segmenter without depth (a height-reading one: blank).
    segmenter = deployable.segmenter
    tests = score_test_parts(
        methods, prepared, segmented, families, seed, stage["overlays"], stage["latency_images"], segmenter
    )
    metrics |= tests.metrics
    if (prepared / "background_shift" / INDEX).exists():
        shifted = split_params["background_shift"]
        before = tests.successes
        metrics |= score_background_shift(methods, prepared, segmented, families, seed, shifted, before, segmenter)
    # Zero-shot on each set of real frames: nothing trained on them; a set is skipped, with the reason,
    # where its frames are absent.
    real = {
        frames.name: score_real_frames(methods, frames, deployable, seed)
        for frames in real_frame_sets(stage["real_frames"])
    }
    if real:
        metrics["real_frames"] = real
    multi_dir = Path("data/splits") / name / "multi_object"
    if multi_dir.exists():
        top_k = params["train_grasp"]["model"]["detections_per_img"]
        metrics["multi_object"] = score_multi_object(deployable, whole_image, multi_dir, top_k, seed)
    metrics |= measure_latency(deployable.segmenter, deployable.detect, *tests.timing_views).metrics()
    write_json("metrics/evaluate.json", metrics)
    write_plot_tables(PLOTS, tests.sweeps, tests.confusion)
    write_overlays(REPORTS / "overlays", tests.overlays)
    report = render_report(metrics, name, params["augment"]["input"])
    (REPORTS / "evaluation.md").write_text(report)

    # Provenance, the evaluation's MLflow run, and promotion of the versions just trained.
    protocol, fold, folds, split_seed = (split_params[k] for k in ("protocol", "fold", "folds", "seed"))
    split_id = f"{name}:{protocol}:fold{fold}/{folds}:seed{split_seed}"
    client = use_store(ROOT)
    with mlflow.start_run(
        experiment_id=experiment_id(ROOT, "maskgd-evaluation"),
        run_name=f"{name}-evaluate",
        tags=provenance_tags(ROOT, [str(prepared), str(segmented)]) | {"split": split_id},
    ):
        mlflow.log_params({"dataset": name, "split": split_id})
        mlflow.log_metrics(flatten(metrics))
        mlflow.log_artifact(str(REPORTS / "evaluation.md"))
        mlflow.log_artifacts(str(REPORTS / "overlays"), "overlays")
        mlflow.log_artifacts(str(PLOTS), "plots")
        trained = {SEGMENTER: "segmenter", GRASP: "grasp_maskgd", GRASP_WHOLE_IMAGE: "grasp_whole_image"}
        versions = {
            model: json.loads(Path(f"metrics/train_{stem}.json").read_text())["registered_version"]
            for model, stem in trained.items()
        }
        # Champions measured on another split (a fine-tuning's parents) are scored on this one first.
        elsewhere = measured_elsewhere(client, [*trained, PIPELINE, PIPELINE_RGB_ONLY], split_id, tests.tests[0])
        champion_scores = {}
        if elsewhere:
            test_views = [read_part(prepared / f"test_{test}")[1] for test in tests.tests]
            champion_scores = score_champions(elsewhere, deployable, test_views, ROOT)
        decisions = promote_evaluated(client, versions, metrics, tests.tests, split_id, champion_scores)
        # The deployable models: segmenter and Mask-GD detector in one pyfunc, scored as Mask-GD; and for
        # cameras without depth the whole-image detector as a pipeline, scored as its row.
        colours_only = Pipeline.whole_image(whole_image_detector, deployable.view, bins, turns)
        bundle = {
            PIPELINE: log_pipeline_model(deployable, PIPELINE).registered_model_version,
            PIPELINE_RGB_ONLY: log_pipeline_model(colours_only, PIPELINE_RGB_ONLY).registered_model_version,
        }
        decisions += promote_evaluated(client, bundle, metrics, tests.tests, split_id, champion_scores)
    promotion = [vars(decision) for decision in decisions]
    write_json(REPORTS / "promotion.json", {"decisions": promotion, "champions_scored_on_this_split": champion_scores})
    print(report)
    print(json.dumps(promotion, indent=2))


if __name__ == "__main__":
    main()
