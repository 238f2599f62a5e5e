"""Stage segment: the prepared views whitened with the trained segmenter's mask (stage 2's input at
validation and test time; its training views too when `train_grasp.whiten_training_with: predicted`)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from maskgd.segment import segment_part
from maskgd.training.run import load_trained
from maskgd.training.segmentation import SegmenterLitModule

from common import dataset_params, load_params, write_json


def main() -> None:
    params = load_params()
    name, _ = dataset_params(params)
    model = load_trained(SegmenterLitModule, Path("models/segmenter")).model
    prepared, out_dir = Path("data/prepared") / name, Path("data/segmented") / name
    shutil.rmtree(out_dir, ignore_errors=True)
    parts = sorted(p for p in prepared.iterdir() if (p / "index.json").exists())
    if params["train_grasp"]["whiten_training_with"] != "predicted":
        parts = [p for p in parts if p.name != "train"]  # stage 2 trains on the labelled masks: not needed
    report = {
        part.name: segment_part(model, part, out_dir / part.name, params["segment"]["batch_size"]) for part in parts
    }
    write_json("metrics/segment.json", report)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
