"""Stage train_segmenter: U-Net++ on the prepared training views, tracked and registered in MLflow.

With ``init_from`` (resolved by the resolve_parents stage) it starts from the parent's weights, the
encoder frozen for the first ``freeze_epochs``, and the run and the registered version name the parent;
the parent's own weights are kept unless an epoch beats them on validation (``kept_parent``).
"""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
import torch

from maskgd.augment import AppearanceConfig
from maskgd.tracking import SEGMENTER, provenance_tags, register_pytorch_model
from maskgd.training.run import FreezeFirstEpochs, TrainerConfig, fit, load_trained, make_logger
from maskgd.training.segmentation import (
    MONITOR,
    MaskDataset,
    SegmentationDataModule,
    SegmenterLitModule,
    iou_and_dice,
)

from common import ROOT, dataset_params, load_params, start_from_parent, write_json

CHECKPOINTS = Path("models/segmenter")


def main() -> None:
    params = load_params()
    name, _ = dataset_params(params)
    stage = params["train_segmenter"]
    L.seed_everything(stage["seed"], workers=True)
    prepared = Path("data/prepared") / name
    inputs = stage["model"].get("inputs", "rgb")
    module = SegmenterLitModule(model=stage["model"], lr=stage["lr"], weight_decay=stage["weight_decay"])
    parent = start_from_parent("segmenter", module.model)
    lineage = parent.tags() if parent else {}
    tags = provenance_tags(ROOT, [str(prepared)]) | {"dataset": name, "stage": "train_segmenter"} | lineage
    result = fit(
        module,
        SegmentationDataModule(
            prepared,
            stage["batch_size"],
            stage["num_workers"],
            AppearanceConfig(**stage["appearance"]),
            stage["seed"],
            inputs,
            stage["model"].get("height_dropout", 0.0),
        ),
        CHECKPOINTS,
        settings={"stage": stage, "trainer": params["trainer"], "data": tags, "parent": lineage},
        trainer_config=TrainerConfig(**params["trainer"]),
        max_epochs=stage["max_epochs"],
        monitor=MONITOR,
        make_logger=lambda run_id: make_logger(ROOT, SEGMENTER, f"{name}-segmenter", tags, run_id),
        callbacks=(FreezeFirstEpochs("model.encoder", stage["freeze_epochs"]),),
        start_competes=parent is not None,
        keep=stage["keep"],
    )
    if not result.is_global_zero:  # DDP: the other ranks only train
        return
    best = load_trained(SegmenterLitModule, result.best_checkpoint).model
    val = MaskDataset(prepared / "val", inputs=inputs)
    with torch.no_grad():
        iou, dice = iou_and_dice(torch.cat([best(val[i][0][None]) > 0 for i in range(len(val))]), val.masks)
    version = register_pytorch_model(ROOT, result.run_id, best, SEGMENTER, lineage)
    metrics = {
        "val_iou": round(float(iou.mean()), 4),
        "val_dice": round(float(dice.mean()), 4),
        **result.figures(version.version, parent.uri if parent else None),
    }
    write_json("metrics/train_segmenter.json", metrics)
    print(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    main()
