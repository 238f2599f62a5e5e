"""What the segmenter's height channel buys: the default segmenter trained the same number of steps
with colours only (``inputs: rgb``) and with colours and height above the table (``rgbh``), on the
default training families, scored on held-out images of those families and of the held-out family.

Generates ``--images`` scenes of the default training families and ``--test`` scenes of the held-out
one, cuts the default views (true masks: this measures the segmenter, not the labeller), trains each
variant for ``--steps`` optimiser steps through the training stage's own LightningModule and
DataModule, and prints each variant's mean IoU per part.

    python benchmarks/bench_segmenter_inputs.py [--images 400] [--steps 600]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import lightning as L
import yaml

from maskgd.augment import ViewConfig
from maskgd.data import read_cornell
from maskgd.data.prepared import MaskChoice, prepare_part, read_index, read_view
from maskgd.data.synthetic import SyntheticConfig, generate
from maskgd.masks import mean_mask_iou
from maskgd.segment import predict_masks
from maskgd.training.run import TrainerConfig
from maskgd.training.segmentation import SegmentationDataModule, SegmenterLitModule

from common import REPO, context


def prepare(out: Path, config: SyntheticConfig, view: ViewConfig, parts: dict[str, slice]) -> None:
    generate(out / "raw", config)
    dataset = read_cornell(out / "raw")
    for part, chosen in parts.items():
        prepare_part(dataset, dataset.sample_ids[chosen], out / part, view, MaskChoice(None, {}))


def segmenter_iou(model, part_dir: Path) -> float:
    views = [read_view(part_dir, record) for record in read_index(part_dir)]
    predicted = predict_masks(model, [v.image for v in views], [v.depth for v in views])
    return mean_mask_iou(predicted, [v.mask for v in views])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--images", type=int, default=400)
    parser.add_argument("--test", type=int, default=80)
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--batch-size", type=int, default=8)
    args = parser.parse_args()
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    entry = params["datasets"]["synthetic"]
    stage = params["train_segmenter"]
    view = ViewConfig(crop=entry["crop"], size=params["augment"]["size"])
    training = SyntheticConfig(**entry["synthetic"] | {"images": args.images})
    held_out = replace(training, images=args.test, backgrounds=(params["split"]["background_shift"],), seed=1)
    results = {}
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        split = int(args.images * 0.8)
        prepare(root, training, view, {"train": slice(0, split), "val": slice(split, None)})
        prepare(root / "held_out", held_out, view, {"test": slice(None)})
        for inputs in ("rgb", "rgbh"):
            L.seed_everything(stage["seed"], workers=True)
            module = SegmenterLitModule(model=stage["model"] | {"inputs": inputs}, lr=stage["lr"])
            data = SegmentationDataModule(root, args.batch_size, inputs=inputs)
            # Whole epochs (the module's cosine schedule runs over max_epochs) of about --steps steps.
            epochs = max(1, round(args.steps * args.batch_size / len(read_index(root / "train"))))
            trainer = L.Trainer(
                max_epochs=epochs,
                accelerator="cpu",
                precision=TrainerConfig(**params["trainer"]).on_this_machine().precision,
                logger=False,
                enable_checkpointing=False,
                enable_progress_bar=False,
                enable_model_summary=False,
                num_sanity_val_steps=0,
                limit_val_batches=0,
            )
            start = time.perf_counter()
            trainer.fit(module, data)
            results[inputs] = {
                "epochs": epochs,
                "train_seconds": round(time.perf_counter() - start, 1),
                "iou_training_families": segmenter_iou(module.model, root / "val"),
                "iou_held_out_family": segmenter_iou(module.model, root / "held_out" / "test"),
            }
    print(
        json.dumps(
            {
                "benchmark": "segmenter inputs",
                **context(),
                "images": args.images,
                "steps": args.steps,
                "batch_size": args.batch_size,
                "training_families": list(training.backgrounds),
                "held_out_family": held_out.backgrounds[0],
                "results": results,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
