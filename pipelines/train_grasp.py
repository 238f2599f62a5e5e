"""Stages train_grasp and train_grasp_whole_image: the grasp detector on whitened or original views.

`python pipelines/train_grasp.py maskgd` trains Mask-GD's stage 2 (on whitened views, selected on
views whitened by the trained segmenter); `... whole_image` trains the same detector the same way on
the original views: the "traditional" baseline of the paper's Table III.

With ``init_from.<variant>`` (resolved by the resolve_parents stage) a detector starts from the
parent's weights, the backbone frozen for the first ``freeze_epochs`` (throughout where
``trainable.<variant>`` is ``heads``; with ``none`` no epoch runs), and the run and the registered
version name the parent; the parent's own weights are kept unless an epoch beats them on validation
(``kept_parent`` in the metrics).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

import lightning as L

from maskgd.augment import AppearanceConfig
from maskgd.data.prepared import read_view_config
from maskgd.metrics import top1_accuracy
from maskgd.models.detector import top1_predictions
from maskgd.tracking import GRASP, GRASP_WHOLE_IMAGE, provenance_tags, register_pytorch_model
from maskgd.training.grasping import MONITOR, GraspDataModule, GraspLitModule, training_epochs, variant_whitening
from maskgd.training.run import FreezeFirstEpochs, TrainerConfig, fit, load_trained, make_logger

from common import ROOT, dataset_params, load_params, start_from_parent, write_json

VARIANTS = {
    # name: (registered model, checkpoint folder)
    "maskgd": (GRASP, Path("models/grasp")),
    "whole_image": (GRASP_WHOLE_IMAGE, Path("models/grasp_whole_image")),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("variant", choices=sorted(VARIANTS))
    variant = parser.parse_args().variant
    params = load_params()
    name, _ = dataset_params(params)
    stage = params["train_grasp"]
    registered, checkpoints = VARIANTS[variant]
    train_whitening, val_whitening = variant_whitening(variant, stage["whiten_training_with"])
    L.seed_everything(stage["seed"], workers=True)

    prepared, segmented = Path("data/prepared") / name, Path("data/segmented") / name
    data_paths = [str(prepared)] + ([str(segmented)] if variant == "maskgd" else [])
    bins = stage["model"]["angle_bins"]
    datamodule = GraspDataModule(
        prepared, segmented, train_whitening, val_whitening, bins, stage["batch_size"], stage["num_workers"],
        AppearanceConfig(**stage["appearance"]), stage["seed"],
    )  # fmt: skip
    module = GraspLitModule.from_settings(stage, asdict(read_view_config(prepared)))
    parent = start_from_parent(checkpoints.name, module.model)
    epochs, frozen_epochs = training_epochs(
        stage["trainable"][variant], stage["max_epochs"], stage["freeze_epochs"], fine_tuning=parent is not None
    )
    lineage = parent.tags() if parent else {}
    tags = provenance_tags(ROOT, data_paths) | {"dataset": name, "stage": f"train_grasp:{variant}"} | lineage
    result = fit(
        module,
        datamodule,
        checkpoints,
        settings={"variant": variant, "stage": stage, "trainer": params["trainer"], "data": tags, "parent": lineage},
        trainer_config=TrainerConfig(**params["trainer"]),
        max_epochs=epochs,
        monitor=MONITOR,
        make_logger=lambda run_id: make_logger(ROOT, registered, f"{name}-{variant}", tags, run_id),
        val_check_interval=stage["val_check_interval"],
        callbacks=(FreezeFirstEpochs("model.backbone", frozen_epochs),),
        start_competes=parent is not None,
        keep=stage["keep"],
    )
    if not result.is_global_zero:  # DDP: the other ranks only train
        return
    best = load_trained(GraspLitModule, result.best_checkpoint)
    val = datamodule.val_set
    predictions = top1_predictions(best.model, [image.permute(1, 2, 0).numpy() for image in val.images], bins)
    accuracy = top1_accuracy(predictions, val.grasps)
    version = register_pytorch_model(ROOT, result.run_id, best.model, registered, lineage)
    metrics = {
        "val_accuracy": round(accuracy.accuracy, 4),
        "val_images": accuracy.total,
        "val_without_prediction": accuracy.without_prediction,
        **result.figures(version.version, parent.uri if parent else None),
    }
    write_json(f"metrics/train_grasp_{variant}.json", metrics)
    print(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    main()
